//! Protocol fakes: devices that speak the real wire protocols (UDP on loopback, a pty pair)
//! over the simulator's mechanics ([`axis::AxisModel`]), with switchable faults.
//!
//! Each fake starts on an address or a pty ([`sensapex::SensapexFake::start`],
//! [`scientifica::ScientificaFake::start_pty`], [`sutter::SutterFake::start_pty`]), runs on its own
//! thread until dropped, and lets a test (or a person running `micromanip devices fake …`)
//! read the true axis positions, see every command it received, and switch faults on and off
//! while it runs. Time is a [`crate::time::FakeTime`]: real, or following a
//! [`crate::time::VirtualTime`] in lockstep with the driver under test.
//!
//! Fault switches use counters, not chance: "drop every 3rd datagram" never drops two in a
//! row, so a test of the driver's retransmission cannot fail by bad luck.

pub mod axis;
pub mod scientifica;
pub mod sensapex;
pub mod sutter;

use std::collections::VecDeque;
use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use mm_core::{Clock, RealClock, Timestamp};

use crate::transport::Transport;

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

/// Fault switches of the serial fakes. Counters count replies, from 1.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SerialFaults {
    /// These replies are lost (the command still runs).
    pub drop_reply: Every,
    /// Random bytes (never a CR) go out before these replies.
    pub garbage: Every,
    /// These replies go out `delay` late (real time), where a later command may find them.
    pub delay_reply: Every,
    /// How late a delayed reply is.
    pub delay: Duration,
    /// Answer nothing at all.
    pub silent: bool,
}

/// Replies of a serial fake on their way out, through the fault switches.
#[derive(Debug)]
pub(crate) struct SerialOut {
    pub(crate) faults: SerialFaults,
    replies: u64,
    delayed: VecDeque<(Timestamp, Vec<u8>)>,
    garbage: Garbage,
    real: RealClock,
}

impl SerialOut {
    pub(crate) fn new(seed: u64) -> Self {
        Self {
            faults: SerialFaults::default(),
            replies: 0,
            delayed: VecDeque::new(),
            garbage: Garbage::new(seed),
            real: RealClock::new(),
        }
    }

    /// Sends one reply (bytes including their terminator).
    pub(crate) fn reply<T: Transport + ?Sized>(&mut self, link: &mut T, bytes: &[u8]) {
        if self.faults.silent {
            return;
        }
        self.replies += 1;
        let n = self.replies;
        if self.faults.drop_reply.hits(n) {
            return;
        }
        let mut out = Vec::with_capacity(bytes.len() + 16);
        if self.faults.garbage.hits(n) {
            let len = 1 + (self.garbage.next_u64() % 12) as usize;
            out.extend(
                self.garbage
                    .bytes(len)
                    .into_iter()
                    .map(|b| if b == b'\r' { b'?' } else { b }),
            );
        }
        out.extend_from_slice(bytes);
        if self.faults.delay_reply.hits(n) && !self.faults.delay.is_zero() {
            let due = self.real.now().after(self.faults.delay);
            self.delayed.push_back((due, out));
        } else {
            let _ = link.write_all(&out);
        }
    }

    /// Sends the delayed replies that are due.
    pub(crate) fn flush<T: Transport + ?Sized>(&mut self, link: &mut T) {
        let now = self.real.now();
        while self.delayed.front().is_some_and(|(due, _)| *due <= now) {
            if let Some((_, bytes)) = self.delayed.pop_front() {
                let _ = link.write_all(&bytes);
            }
        }
    }
}
