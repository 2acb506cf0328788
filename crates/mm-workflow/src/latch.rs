//! The software stop's latch: once tripped (a stop button, `POST /api/stop`, a lost client
//! during manual jogging), nothing moves until someone resets it on purpose.
//!
//! A tripped latch ends a running workflow within one frame, through its safe exit (the stop
//! and the lift are the only motion allowed), and refuses every later command but Stop, jog or
//! workflow, until [`StopLatch::reset`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// The latch, shared between the rig and whoever may trip it.
#[derive(Clone, Debug, Default)]
pub struct StopLatch {
    inner: Arc<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    tripped: AtomicBool,
    reason: Mutex<Option<String>>,
}

impl StopLatch {
    /// A latch that is not tripped.
    pub fn new() -> Self {
        Self::default()
    }

    /// Trips it, saying why (the first reason is kept until the reset).
    pub fn trip(&self, reason: impl Into<String>) {
        let mut slot = self.inner.reason.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some(reason.into());
        }
        self.inner.tripped.store(true, Ordering::SeqCst);
    }

    /// Whether it is tripped.
    pub fn is_tripped(&self) -> bool {
        self.inner.tripped.load(Ordering::SeqCst)
    }

    /// Why it was tripped.
    pub fn reason(&self) -> Option<String> {
        self.inner
            .reason
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Releases it: motion is allowed again (a deliberate act of the person at the rig).
    pub fn reset(&self) {
        *self.inner.reason.lock().unwrap_or_else(|p| p.into_inner()) = None;
        self.inner.tripped.store(false, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn trips_keeps_the_first_reason_and_resets_only_on_purpose() {
        let latch = StopLatch::new();
        let button = latch.clone();
        assert!(!latch.is_tripped());
        button.trip("STOP button");
        button.trip("Esc");
        assert!(latch.is_tripped());
        assert_eq!(latch.reason().as_deref(), Some("STOP button"));
        latch.reset();
        assert!(!button.is_tripped() && button.reason().is_none());
    }
}
