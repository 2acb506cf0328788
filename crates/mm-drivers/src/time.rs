//! Time as a driver sees it: the current instant and a way to wait.
//!
//! Drivers never read the system clock: they take a [`DriverClock`]. On hardware that is a
//! [`RealTime`] (monotonic clock, real sleeps). In tests it is a [`VirtualTime`]: sleeping
//! advances a shared [`SimClock`] instantly and then waits, in lockstep, until every fake device
//! that follows the clock ([`Follower`]) has caught up with the new instant, so a 2 s move or
//! the "not busy for 1 s" rule take milliseconds of real time and the same virtual time on
//! every run, however loaded the machine is.
//!
//! Only *device* time is virtual (motion, poll intervals, settle and completion rules). I/O
//! timeouts (waiting for a UDP ACK, for a serial reply) and the firmware's own input timing (the
//! pause inside Sutter's `S` command) are real time on either clock: they are properties of the
//! link, not of the motion.

use std::fmt;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use mm_core::{Clock, RealClock, SimClock, Timestamp};

/// How long [`VirtualTime::sleep`] waits (real time) for a follower to catch up before it gives
/// up on it (a fake that died must not hang the driver).
const CATCH_UP_BOUND: Duration = Duration::from_secs(2);

/// The current time and a way to wait, injected into every driver.
pub trait DriverClock: Send + Sync + fmt::Debug {
    /// The current instant.
    fn now(&self) -> Timestamp;
    /// Waits for `d` of this clock's time.
    fn sleep(&self, d: Duration);
}

/// Wall-clock time: a monotonic [`RealClock`] and real sleeps.
#[derive(Debug, Clone, Default)]
pub struct RealTime {
    clock: RealClock,
}

impl RealTime {
    /// A clock whose epoch is now.
    pub fn new() -> Self {
        Self::default()
    }
}

impl DriverClock for RealTime {
    fn now(&self) -> Timestamp {
        self.clock.now()
    }

    fn sleep(&self, d: Duration) {
        std::thread::sleep(d);
    }
}

#[derive(Debug, Default)]
struct Followers {
    next_id: u64,
    /// (follower id, last instant it has caught up with, ns).
    seen: Vec<(u64, u64)>,
}

#[derive(Debug, Default)]
struct Shared {
    clock: SimClock,
    followers: Mutex<Followers>,
    caught_up: Condvar,
}

/// Virtual time in lockstep with fake devices. Clones share one clock.
#[derive(Debug, Clone, Default)]
pub struct VirtualTime {
    shared: Arc<Shared>,
}

impl VirtualTime {
    /// A clock at the epoch with no followers.
    pub fn new() -> Self {
        Self::default()
    }

    /// The underlying simulated clock (to share it with a simulator or a camera).
    pub fn sim_clock(&self) -> SimClock {
        self.shared.clock.clone()
    }

    /// Registers a follower (a fake device) that [`DriverClock::sleep`] waits for.
    pub fn follower(&self) -> Follower {
        let mut f = lock(&self.shared.followers);
        let id = f.next_id;
        f.next_id += 1;
        f.seen.push((id, self.shared.clock.now().nanos));
        Follower {
            shared: Arc::clone(&self.shared),
            id,
        }
    }

    /// Advances the clock by `d` without waiting for the followers.
    pub fn advance(&self, d: Duration) {
        self.shared.clock.advance(d);
    }
}

fn lock(m: &Mutex<Followers>) -> std::sync::MutexGuard<'_, Followers> {
    // A follower that panicked leaves consistent data behind (plain numbers): keep going.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl DriverClock for VirtualTime {
    fn now(&self) -> Timestamp {
        self.shared.clock.now()
    }

    fn sleep(&self, d: Duration) {
        self.shared.clock.advance(d);
        let target = self.shared.clock.now().nanos;
        let real = RealClock::new();
        let mut f = lock(&self.shared.followers);
        while f.seen.iter().any(|&(_, seen)| seen < target) {
            let waited = real.now().saturating_since(Timestamp::ZERO);
            let Some(left) = CATCH_UP_BOUND.checked_sub(waited) else {
                return;
            };
            f = match self.shared.caught_up.wait_timeout(f, left) {
                Ok((guard, _)) => guard,
                Err(poisoned) => poisoned.into_inner().0,
            };
        }
    }
}

/// A fake device's view of a [`VirtualTime`]: it reads the time and reports how far it has
/// simulated. Dropping it unregisters it.
#[derive(Debug)]
pub struct Follower {
    shared: Arc<Shared>,
    id: u64,
}

impl Follower {
    /// The current virtual instant.
    pub fn now(&self) -> Timestamp {
        self.shared.clock.now()
    }

    /// Tells the clock that the device has simulated up to `t` (its notifications for that span
    /// are sent).
    pub fn caught_up(&self, t: Timestamp) {
        let mut f = lock(&self.shared.followers);
        if let Some(entry) = f.seen.iter_mut().find(|(id, _)| *id == self.id) {
            entry.1 = entry.1.max(t.nanos);
        }
        drop(f);
        self.shared.caught_up.notify_all();
    }
}

impl Drop for Follower {
    fn drop(&mut self) {
        lock(&self.shared.followers).seen.retain(|(id, _)| *id != self.id);
        self.shared.caught_up.notify_all();
    }
}

/// The time a fake device runs on: real, or following a [`VirtualTime`].
#[derive(Debug)]
pub enum FakeTime {
    /// Wall-clock time (a fake run from the command line).
    Real(RealClock),
    /// Lockstep virtual time (tests, benchmarks of driver overhead).
    Virtual(Follower),
}

impl FakeTime {
    /// Wall-clock time from now.
    pub fn real() -> Self {
        FakeTime::Real(RealClock::new())
    }

    /// The current instant.
    pub fn now(&self) -> Timestamp {
        match self {
            FakeTime::Real(c) => c.now(),
            FakeTime::Virtual(f) => f.now(),
        }
    }

    /// Reports progress to a virtual clock (no-op on real time).
    pub fn caught_up(&self, t: Timestamp) {
        if let FakeTime::Virtual(f) = self {
            f.caught_up(t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleep_advances_virtual_time_and_waits_for_followers() {
        let vt = VirtualTime::new();
        let follower = vt.follower();
        let seen = std::thread::spawn(move || {
            let mut last = Timestamp::ZERO;
            while last < Timestamp::from_nanos(50_000_000) {
                let now = follower.now();
                follower.caught_up(now);
                last = now;
                std::thread::yield_now();
            }
            last
        });
        for _ in 0..5 {
            vt.sleep(Duration::from_millis(10));
        }
        assert_eq!(vt.now(), Timestamp::from_nanos(50_000_000));
        assert_eq!(seen.join().unwrap(), Timestamp::from_nanos(50_000_000));
    }

    #[test]
    fn a_dropped_follower_does_not_hold_the_clock() {
        let vt = VirtualTime::new();
        drop(vt.follower());
        vt.sleep(Duration::from_secs(3));
        assert_eq!(vt.now().nanos, 3_000_000_000);
    }
}
