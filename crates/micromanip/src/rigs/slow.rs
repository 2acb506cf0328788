//! Slow moves on a Sutter MPC, whose slowest straight-line speed is 81.25 µm/s.
//!
//! Dissection cuts at about 10 µm/s and lowers the needle by a few µm; an MPC cannot move that
//! slowly, and ignores moves shorter than 1 µm (16 µsteps) on every axis without answering.
//! [`SlowSutter`] keeps a *set point* that moves along the commanded path at the commanded
//! speed on the driver's clock, and sends the controller a straight hop at its slowest speed
//! whenever the set point is at least [`HOP_UM`] from where the last hop ended on some axis;
//! the tool follows the set point in hops of about a micrometre. A new command continues from
//! the set point, so a controller that sends a new velocity every frame still moves. The last
//! remainder of a slow move, shorter than a hop, is reached by backing off [`BACK_OFF_UM`]
//! behind the target along its largest axis and approaching it from behind (no overshoot past
//! the target: a needle lowered into a section never goes deeper than asked). Fast moves go
//! straight to the driver.

use std::sync::Arc;

use mm_core::{Point3, Timestamp, Um, Vector3};
use mm_drivers::sutter::proto::SPEED_STEP_UM_PER_S;
use mm_drivers::sutter::{Sutter, SutterError};
use mm_drivers::time::DriverClock;
use mm_drivers::transport::SerialTransport;
use mm_rig::{Manipulator, ManipulatorStatus, MotionLimits};

/// A hop is sent once the set point is this far from the last hop's end on some axis, µm
/// (17 µsteps: the controller ignores moves under 16).
pub const HOP_UM: f64 = 17.0 / 16.0;
/// The last remainder of a slow move is approached from this far behind the target, µm.
pub const BACK_OFF_UM: f64 = 2.0 * HOP_UM;
/// Closer than this on every axis, a slow move has arrived, µm (one µstep).
const ARRIVED_UM: f64 = 1.0 / 16.0;
/// Poll interval of [`SlowSutter::wait_until_idle`].
const POLL: std::time::Duration = std::time::Duration::from_millis(5);

#[derive(Clone, Copy, Debug)]
struct SlowMove {
    from: Point3<Um>,
    to: Point3<Um>,
    speed_um_per_s: f64,
    started: Timestamp,
    /// Where the last hop was sent to.
    sent: Point3<Um>,
    /// The back-off point of the final approach, once it has been sent.
    backed_off: bool,
}

/// A Sutter driver with slow moves done in hops (module docs).
#[derive(Debug)]
pub struct SlowSutter {
    driver: Sutter<SerialTransport>,
    clock: Arc<dyn DriverClock>,
    slow: Option<SlowMove>,
    hops: u64,
}

fn max_axis(v: Vector3<Um>) -> (usize, f64) {
    [v.x, v.y, v.z]
        .into_iter()
        .enumerate()
        .fold(
            (0, 0.0),
            |best, (axis, d)| if d.abs() > best.1.abs() { (axis, d) } else { best },
        )
}

impl SlowSutter {
    /// Wraps `driver`, whose clock is `clock`.
    pub fn new(driver: Sutter<SerialTransport>, clock: Arc<dyn DriverClock>) -> Self {
        Self {
            driver,
            clock,
            slow: None,
            hops: 0,
        }
    }

    /// The driver.
    pub fn driver(&self) -> &Sutter<SerialTransport> {
        &self.driver
    }

    /// Polls [`Manipulator::status`] (which sends the hops) until the move has finished, at
    /// most `max_wait` of the driver's time.
    pub fn wait_until_idle(
        &mut self,
        max_wait: std::time::Duration,
    ) -> Result<ManipulatorStatus, SutterError> {
        let start = self.clock.now();
        loop {
            let s = self.status()?;
            if !s.moving {
                return Ok(s);
            }
            let waited = self.clock.now().saturating_since(start);
            if waited >= max_wait {
                return Err(SutterError::MoveTimeout {
                    waited_ms: waited.as_millis() as u64,
                    expected_ms: 0,
                });
            }
            self.clock.sleep(POLL);
        }
    }

    /// Hops sent for slow moves so far.
    pub fn hops(&self) -> u64 {
        self.hops
    }

    /// Where the set point of the slow move is now.
    fn set_point(m: &SlowMove, now: Timestamp) -> Point3<Um> {
        let path = m.to - m.from;
        let length = path.norm();
        if length == 0.0 {
            return m.to;
        }
        let along = (m.speed_um_per_s * now.saturating_since(m.started).as_secs_f64()).min(length);
        m.from + path * (along / length)
    }

    /// Sends the next hop when the controller is idle and one is due; ends the slow move when
    /// it has arrived.
    fn advance(&mut self) -> Result<(), SutterError> {
        let Some(mut m) = self.slow else {
            return Ok(());
        };
        let status = self.driver.status()?;
        if status.moving {
            return Ok(());
        }
        let now = self.clock.now();
        let point = Self::set_point(&m, now);
        let to_point = point - m.sent;
        let (_, largest) = max_axis(to_point);
        let hop = if largest.abs() >= HOP_UM {
            Some(point)
        } else if point == m.to {
            // The set point has arrived; the tool is within a hop of it.
            let rest = m.to - status.position;
            let (axis, d) = max_axis(rest);
            if d.abs() <= ARRIVED_UM {
                self.slow = None;
                return Ok(());
            }
            if d.abs() >= HOP_UM {
                Some(m.to)
            } else if !m.backed_off {
                m.backed_off = true;
                let mut back = [m.to.x, m.to.y, m.to.z];
                back[axis] -= d.signum() * BACK_OFF_UM;
                Some(Point3::new(back[0], back[1], back[2]))
            } else {
                // Backed off already: the approach from behind is a full hop.
                self.slow = None;
                Some(m.to)
            }
        } else {
            None
        };
        if let Some(target) = hop {
            self.driver.move_to(target, SPEED_STEP_UM_PER_S)?;
            self.hops += 1;
            m.sent = target;
            if self.slow.is_some() {
                self.slow = Some(m);
            }
        }
        Ok(())
    }
}

impl Manipulator for SlowSutter {
    type Error = SutterError;

    fn position(&mut self) -> Result<Point3<Um>, SutterError> {
        self.driver.position()
    }

    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), SutterError> {
        // NaN goes to the driver, which names it.
        if speed_um_per_s >= SPEED_STEP_UM_PER_S || speed_um_per_s.is_nan() {
            self.slow = None;
            return self.driver.move_to(target, speed_um_per_s);
        }
        if !(target.is_finite() && speed_um_per_s.is_finite() && speed_um_per_s > 0.0) {
            // The driver names what is wrong.
            return self.driver.move_to(target, speed_um_per_s);
        }
        let now = self.clock.now();
        // Continue from the set point of the move under way, or from where the tool is.
        let (from, sent) = match &self.slow {
            Some(m) => (Self::set_point(m, now), m.sent),
            None => {
                let here = self.driver.status()?.position;
                (here, here)
            }
        };
        self.slow = Some(SlowMove {
            from,
            to: target,
            speed_um_per_s,
            started: now,
            sent,
            backed_off: false,
        });
        self.advance()
    }

    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), SutterError> {
        let speed = velocity_um_per_s.norm();
        if speed >= SPEED_STEP_UM_PER_S || speed == 0.0 || !speed.is_finite() {
            self.slow = None;
            return self.driver.move_velocity(velocity_um_per_s);
        }
        // Towards the end of travel along the velocity (as the driver does for fast moves).
        let here = self.driver.status()?.position;
        let w = self.driver.limits().workspace;
        let mut t_max = f64::INFINITY;
        for (p, d, lo, hi) in [
            (here.x, velocity_um_per_s.x, w.min.x, w.max.x),
            (here.y, velocity_um_per_s.y, w.min.y, w.max.y),
            (here.z, velocity_um_per_s.z, w.min.z, w.max.z),
        ] {
            if d > 0.0 {
                t_max = t_max.min((hi - p) / d);
            } else if d < 0.0 {
                t_max = t_max.min((lo - p) / d);
            }
        }
        let t = if t_max.is_finite() { t_max.max(0.0) } else { 0.0 };
        self.move_to(w.clamp(here + velocity_um_per_s * t), speed)
    }

    fn stop(&mut self) -> Result<(), SutterError> {
        self.slow = None;
        self.driver.stop()
    }

    fn limits(&self) -> MotionLimits {
        self.driver.limits()
    }

    fn status(&mut self) -> Result<ManipulatorStatus, SutterError> {
        self.advance()?;
        let mut status = self.driver.status()?;
        status.moving |= self.slow.is_some();
        Ok(status)
    }
}
