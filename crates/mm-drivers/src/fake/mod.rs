//! Protocol fakes: devices that speak the real wire protocols (UDP on loopback, a pty pair)
//! over the simulator's mechanics ([`axis::AxisModel`]), with switchable faults.
//!
//! Each fake starts on an address or a pty ([`sensapex::SensapexFake::start`]), runs on its own
//! thread until dropped, and lets a test (or a person running `micromanip devices fake …`)
//! read the true axis positions, see every command it received, and switch faults on and off
//! while it runs. Time is a [`crate::time::FakeTime`]: real, or following a
//! [`crate::time::VirtualTime`] in lockstep with the driver under test.
//!
//! Fault switches use counters, not chance: "drop every 3rd datagram" never drops two in a
//! row, so a test of the driver's retransmission cannot fail by bad luck.

pub mod axis;
pub mod sensapex;

use std::sync::{Mutex, MutexGuard, PoisonError};

/// Locks a fake's state; a panic on another thread leaves plain data behind, so keep going.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// "Every n-th" counter: `Every(0)` never fires, `Every(1)` always, `Every(3)` on the 3rd,
/// 6th, … event.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Every(pub u32);

impl Every {
    /// Never.
    pub const NEVER: Every = Every(0);

    /// True when event number `count` (1-based) is one of the chosen ones.
    pub fn hits(self, count: u64) -> bool {
        self.0 != 0 && count.is_multiple_of(u64::from(self.0))
    }
}

/// A tiny deterministic generator for garbage bytes (xorshift64*).
#[derive(Clone, Debug)]
pub(crate) struct Garbage(u64);

impl Garbage {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed | 1)
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    pub(crate) fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next_u64() as u8).collect()
    }
}
