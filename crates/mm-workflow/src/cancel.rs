//! Stopping a run from outside: a token any thread can trip, checked every frame.
//!
//! A person at the rig (the web UI's stop button, Ctrl-C in a terminal) or another program
//! trips the token; the run sees it at its next frame, sends Stop and goes through the one safe
//! exit (stop, lift). The first reason given is kept, so the report says who stopped the run.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// A cancel token: cheap to clone, shared between the run and whoever may stop it.
#[derive(Clone, Debug, Default)]
pub struct CancelToken {
    inner: Arc<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    cancelled: AtomicBool,
    reason: Mutex<Option<String>>,
}

impl CancelToken {
    /// A token that has not been tripped.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks the run to stop, saying why; a later call keeps the first reason.
    pub fn cancel(&self, reason: impl Into<String>) {
        let mut slot = self
            .inner
            .reason
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if slot.is_none() {
            *slot = Some(reason.into());
        }
        self.inner.cancelled.store(true, Ordering::SeqCst);
    }

    /// Whether the run was asked to stop.
    pub fn is_cancelled(&self) -> bool {
        self.inner.cancelled.load(Ordering::SeqCst)
    }

    /// Why it was asked to stop.
    pub fn reason(&self) -> Option<String> {
        self.inner
            .reason
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .clone()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_first_reason_is_kept_and_every_clone_sees_the_stop() {
        let token = CancelToken::new();
        let seen_by_run = token.clone();
        assert!(!seen_by_run.is_cancelled());
        std::thread::spawn(move || token.cancel("stop button"))
            .join()
            .unwrap();
        assert!(seen_by_run.is_cancelled());
        seen_by_run.cancel("later");
        assert_eq!(seen_by_run.reason().as_deref(), Some("stop button"));
    }
}
