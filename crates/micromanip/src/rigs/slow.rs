//! Slow moves on a Sutter MPC, whose slowest straight-line speed is 81.25 µm/s.
//!
//! Dissection cuts at about 10 µm/s and lowers the needle by a few µm; an MPC cannot move that
//! slowly, and ignores moves shorter than 1 µm (16 µsteps) on every axis without answering.
//! [`SlowSutter`] keeps a *set point* that moves along the commanded path at the commanded
//! speed on the driver's clock; the controller runs straight moves at its slowest speed
//! (81.25 µm/s) that keep the tool near the set point, and a slow move counts as moving until
//! the set point has arrived, so it takes the commanded time. Two ways, by command:
//!
//! - **Far targets** (a velocity, [`Manipulator::move_velocity`], or the move towards the end
//!   of the box the guard turns a velocity into: the cut's controller, a new one every frame):
//!   the tool *follows* the set point in hops of about a micrometre, one whenever the set point
//!   is at least [`HOP_UM`] from where the last hop ended on some axis. A new command continues
//!   from the set point, so a controller that sends a new velocity every frame still moves,
//!   and the tool is never more than a hop from where the controller wants it.
//! - **Near targets** (a [`Manipulator::move_to`] at most [`RUN_UM`] away: seeking, lowering,
//!   calibration points): the tool goes there in *one straight run* at the slowest speed, ahead
//!   of the set point, and waits for it. Hops move the tool for under one camera frame in
//!   four, and the motion-cue detector, which needs the tool moving in 5 frames in a row, never
//!   found a seeking tool moved so; a run of a seek square's side (8 µm at 0.2 µm/px) moves it
//!   for 6 frames at 60 frames/s.
//!
//! The last remainder of a slow move, shorter than a hop, is reached by backing off
//! [`BACK_OFF_UM`] behind the target along its largest axis and approaching it from behind (no
//! overshoot past the target: a needle lowered into a section never goes deeper than asked).
//! Fast moves go straight to the driver.

use std::sync::Arc;

use mm_core::{Point3, Timestamp, Um, Vector3};
use mm_drivers::sutter::proto::SPEED_STEP_UM_PER_S;
use mm_drivers::sutter::{Sutter, SutterError};
use mm_drivers::time::DriverClock;
use mm_drivers::transport::SerialTransport;
use mm_rig::{DeviceError, Manipulator, ManipulatorStatus, MotionLimits, RigErrorKind};

/// A hop is sent once the set point is this far from the last hop's end on some axis, µm
/// (17 µsteps: the controller ignores moves under 16).
pub const HOP_UM: f64 = 17.0 / 16.0;
/// The last remainder of a slow move is approached from this far behind the target, µm.
pub const BACK_OFF_UM: f64 = 2.0 * HOP_UM;
/// A slow move to a target at most this far away is made in one straight run, µm (module
/// docs): the tool is never further than this ahead of the set point.
pub const RUN_UM: f64 = 12.0;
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
    /// Point to point: runs of up to this lead the set point (module docs); 0 for velocity
    /// moves, whose hops follow it.
    run_um: f64,
    /// Point to point: how far along the path the last run ended, µm.
    sent_along_um: f64,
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

    /// How far along its path the set point of the slow move is now, µm.
    fn along(m: &SlowMove, now: Timestamp) -> f64 {
        let length = (m.to - m.from).norm();
        (m.speed_um_per_s * now.saturating_since(m.started).as_secs_f64()).min(length)
    }

    /// The point `along_um` along the slow move's path.
    fn on_path(m: &SlowMove, along_um: f64) -> Point3<Um> {
        let path = m.to - m.from;
        let length = path.norm();
        if length == 0.0 || along_um >= length {
            return m.to;
        }
        m.from + path * (along_um / length)
    }

    /// Where the set point of the slow move is now.
    fn set_point(m: &SlowMove, now: Timestamp) -> Point3<Um> {
        Self::on_path(m, Self::along(m, now))
    }

    /// Point to point: the next run, when the set point has caught up with the last one.
    fn next_run(m: &mut SlowMove, now: Timestamp) -> Option<Point3<Um>> {
        let length = (m.to - m.from).norm();
        let along = Self::along(m, now);
        if m.sent_along_um >= length || along < m.sent_along_um {
            return None;
        }
        let mut end = (m.sent_along_um.max(along) + m.run_um).min(length);
        if length - end < 0.5 * m.run_um {
            // No short run at the end: the last one is up to one and a half long.
            end = length;
        }
        let target = Self::on_path(m, end);
        m.sent_along_um = end;
        let (_, largest) = max_axis(target - m.sent);
        // Shorter than a hop, the controller would ignore it: the final approach reaches it.
        (largest.abs() >= HOP_UM).then_some(target)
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
        let run = if m.run_um > 0.0 {
            Self::next_run(&mut m, now)
        } else {
            None
        };
        let hop = if run.is_some() {
            run
        } else if m.run_um == 0.0 && largest.abs() >= HOP_UM {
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
        }
        if self.slow.is_some() {
            self.slow = Some(m);
        }
        Ok(())
    }
}

impl SlowSutter {
    /// The controller did not answer the position read before a slow move (`error`). Hops need
    /// position reads, so no slow move can be followed; a move *straight up* from the last
    /// position it reported (the safe exit's lift, sent blind to a controller whose replies
    /// may be all that failed) still goes, in one run at the slowest speed, as the tool leaves
    /// the specimen. Any other move is not sent. The read's error is returned either way.
    fn unanswered(&mut self, target: Point3<Um>, error: SutterError) -> Result<(), SutterError> {
        let last = self.driver.last_position();
        let straight_up = (target.x - last.x).abs() <= ARRIVED_UM
            && (target.y - last.y).abs() <= ARRIVED_UM
            && target.z > last.z;
        if straight_up {
            self.slow = None;
            // Its own error (no answer) adds nothing to the read's.
            let _ = self.driver.move_to(target, SPEED_STEP_UM_PER_S);
        }
        Err(error)
    }

    /// Starts a slow move to `target`; `run_um` as [`SlowMove::run_um`].
    fn start_slow(
        &mut self,
        target: Point3<Um>,
        speed_um_per_s: f64,
        run_um: f64,
    ) -> Result<(), SutterError> {
        let now = self.clock.now();
        // Continue from the set point of the move under way, or from where the tool is.
        let (from, sent) = match &self.slow {
            Some(m) => (Self::set_point(m, now), m.sent),
            None => match self.driver.status() {
                Ok(status) => (status.position, status.position),
                Err(e) if e.kind() == RigErrorKind::Timeout => return self.unanswered(target, e),
                Err(e) => return Err(e),
            },
        };
        // A run already under way counts as sent along the new path as far as it reaches, so a
        // command repeated every frame does not send the tool on ahead each time.
        let path = target - from;
        let length = path.norm();
        let sent_along_um = if length > 0.0 {
            ((sent - from).dot(&path) / length).clamp(0.0, length)
        } else {
            0.0
        };
        self.slow = Some(SlowMove {
            from,
            to: target,
            speed_um_per_s,
            started: now,
            sent,
            run_um,
            sent_along_um,
            backed_off: false,
        });
        self.advance()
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
        // A target within a run is reached in one run; a far one (the guard turns a velocity
        // into a move towards the end of the box) is followed in hops.
        let from = match &self.slow {
            Some(m) => Self::set_point(m, self.clock.now()),
            None => match self.driver.status() {
                Ok(status) => status.position,
                Err(e) if e.kind() == RigErrorKind::Timeout => return self.unanswered(target, e),
                Err(e) => return Err(e),
            },
        };
        let run_um = if (target - from).norm() <= RUN_UM {
            RUN_UM
        } else {
            0.0
        };
        self.start_slow(target, speed_um_per_s, run_um)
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
        let target = w.exit_point(here, velocity_um_per_s);
        if !target.is_finite() {
            // The driver names what is wrong.
            return self.driver.move_to(target, speed);
        }
        self.start_slow(target, speed, 0.0)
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
