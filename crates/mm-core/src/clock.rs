//! Injected time: every timestamp in micromanip comes from a [`Clock`].
//!
//! Workflows take a clock rather than reading the system time, so the same code runs against
//! the simulator (a [`SimClock`] that the simulation advances frame by frame, deterministic) and
//! real hardware (a [`RealClock`], monotonic).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::error::CoreError;

const NANOS_PER_SEC: f64 = 1e9;

/// A point in time: nanoseconds since the clock's epoch (its creation, or the simulation start).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
pub struct Timestamp {
    /// Nanoseconds since the clock's epoch.
    pub nanos: u64,
}

impl Timestamp {
    /// The epoch.
    pub const ZERO: Timestamp = Timestamp { nanos: 0 };

    /// From nanoseconds.
    pub const fn from_nanos(nanos: u64) -> Self {
        Self { nanos }
    }

    /// From seconds; fails on NaN, negative or out-of-range input instead of panicking.
    pub fn try_from_secs(seconds: f64) -> Result<Self, CoreError> {
        let nanos = seconds * NANOS_PER_SEC;
        if !(nanos.is_finite() && nanos >= 0.0 && nanos < u64::MAX as f64) {
            return Err(CoreError::InvalidTime { seconds });
        }
        Ok(Self {
            nanos: nanos.round() as u64,
        })
    }

    /// Seconds since the epoch.
    pub fn as_secs_f64(&self) -> f64 {
        self.nanos as f64 / NANOS_PER_SEC
    }

    /// Time elapsed since `earlier`, zero if `earlier` is later.
    pub fn saturating_since(&self, earlier: Timestamp) -> Duration {
        Duration::from_nanos(self.nanos.saturating_sub(earlier.nanos))
    }

    /// This instant moved on by `d` (saturating at the far end of time).
    pub fn after(&self, d: Duration) -> Timestamp {
        let add = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        Timestamp {
            nanos: self.nanos.saturating_add(add),
        }
    }
}

/// A source of timestamps.
pub trait Clock: Send + Sync {
    /// The current time.
    fn now(&self) -> Timestamp;
}

/// Wall-clock monotonic time, epoch at creation.
#[derive(Debug, Clone)]
pub struct RealClock {
    start: Instant,
}

impl RealClock {
    /// A clock whose epoch is now.
    #[allow(clippy::disallowed_methods)] // The one place allowed to read the system clock.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
        }
    }
}

impl Default for RealClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for RealClock {
    fn now(&self) -> Timestamp {
        let nanos = self.start.elapsed().as_nanos();
        Timestamp {
            nanos: u64::try_from(nanos).unwrap_or(u64::MAX),
        }
    }
}

/// Simulated time, advanced explicitly. Clones share the same time, so a simulated camera and
/// manipulator see one clock.
#[derive(Debug, Clone, Default)]
pub struct SimClock {
    nanos: Arc<AtomicU64>,
}

impl SimClock {
    /// A clock at the epoch.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves time forward by `d`.
    pub fn advance(&self, d: Duration) {
        let add = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        let _ = self.nanos.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |t| {
            Some(t.saturating_add(add))
        });
    }

    /// Sets the time (used when restoring a saved simulation).
    pub fn set(&self, t: Timestamp) {
        self.nanos.store(t.nanos, Ordering::SeqCst);
    }
}

impl Clock for SimClock {
    fn now(&self) -> Timestamp {
        Timestamp {
            nanos: self.nanos.load(Ordering::SeqCst),
        }
    }
}

/// The current UTC date and time as ISO 8601 (`2026-12-14T20:43:20Z`), for file metadata
/// such as a calibration's date; never for timing (use a [`Clock`]).
#[allow(clippy::disallowed_methods)] // The one place allowed to read the system clock.
pub fn utc_now_iso8601() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    iso8601_from_unix_secs(secs)
}

/// Formats seconds since 1970-01-01 UTC as ISO 8601 (proleptic Gregorian calendar).
pub fn iso8601_from_unix_secs(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Howard Hinnant's days-from-civil inverse.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso8601_dates_match_known_instants() {
        assert_eq!(iso8601_from_unix_secs(0), "1970-01-01T00:00:00Z");
        assert_eq!(iso8601_from_unix_secs(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(iso8601_from_unix_secs(1_797_280_999), "2026-12-14T20:43:19Z");
    }

    #[test]
    fn sim_clock_is_shared_between_clones() {
        let a = SimClock::new();
        let b = a.clone();
        a.advance(Duration::from_millis(16));
        assert_eq!(b.now().nanos, 16_000_000);
        b.set(Timestamp::from_nanos(5));
        assert_eq!(a.now(), Timestamp::from_nanos(5));
    }

    #[test]
    fn real_clock_is_monotonic() {
        let c = RealClock::new();
        let t0 = c.now();
        let t1 = c.now();
        assert!(t1 >= t0);
    }

    #[test]
    fn bad_seconds_are_errors_not_panics() {
        assert!(Timestamp::try_from_secs(f64::NAN).is_err());
        assert!(Timestamp::try_from_secs(-1.0).is_err());
        assert!(Timestamp::try_from_secs(1e30).is_err());
        assert_eq!(Timestamp::try_from_secs(1.5).unwrap().nanos, 1_500_000_000);
    }
}
