//! The manipulator's mechanics: latency, trapezoidal speed profiles under speed and
//! acceleration limits, step resolution, backlash and vibration.
//!
//! Three positions matter, all in the robot frame (µm):
//! - the *motor* position: where the controller has driven the axes (continuous);
//! - the *reported* position: the motor position rounded to the step resolution, which is all
//!   a real controller knows (it counts steps);
//! - the *output* position: where the tool really is, lagging the motor by up to half the
//!   backlash on each axis, plus vibration. Only the evaluation API sees it.

use std::collections::VecDeque;

use mm_core::{Point3, Timestamp, Um, Vector3};
use mm_rig::{Command, RigErrorKind};
use serde::{Deserialize, Serialize};

use crate::config::ManipulatorConfig;
use crate::rng::SimRng;

/// Physics substep: small against every time constant (latency, acceleration ramps at 60 fps).
pub const SUBSTEP_NS: u64 = 500_000;

/// What the axes are doing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
enum Mode {
    Idle,
    MoveTo { target: [f64; 3], speed: f64 },
    Velocity { velocity: [f64; 3] },
    Stopping,
}

/// Saved state of the mechanics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionState {
    motor: [f64; 3],
    velocity: [f64; 3],
    output: [f64; 3],
    mode: Mode,
    pending: VecDeque<(u64, PendingCommand)>,
    fault: Option<RigErrorKind>,
    rng: SimRng,
    jitter: [f64; 3],
}

/// A command waiting out the latency (serialisable form of [`Command`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
enum PendingCommand {
    MoveTo { target: [f64; 3], speed: f64 },
    Velocity { velocity: [f64; 3] },
    Stop,
}

/// The simulated manipulator mechanics.
#[derive(Clone, Debug)]
pub struct Mechanics {
    config: ManipulatorConfig,
    state: MotionState,
}

fn arr(p: Point3<Um>) -> [f64; 3] {
    [p.x, p.y, p.z]
}
fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

impl Mechanics {
    /// Mechanics at rest at `start` (robot frame), with the backlash taken up.
    pub fn new(config: ManipulatorConfig, start: Point3<Um>, rng: SimRng) -> Self {
        let p = arr(start);
        Self {
            config,
            state: MotionState {
                motor: p,
                velocity: [0.0; 3],
                output: p,
                mode: Mode::Idle,
                pending: VecDeque::new(),
                fault: None,
                rng,
                jitter: [0.0; 3],
            },
        }
    }

    /// Saved state.
    pub fn state(&self) -> &MotionState {
        &self.state
    }

    /// Restores saved state.
    pub fn restore(&mut self, state: MotionState) {
        self.state = state;
    }

    /// Queues a command issued at `now`; it takes effect after the latency.
    pub fn command(&mut self, now: Timestamp, command: Command) {
        let latency_ns = (self.config.latency_ms * 1e6).round() as u64;
        let pending = match command {
            Command::MoveTo {
                target,
                speed_um_per_s,
            } => PendingCommand::MoveTo {
                target: arr(target),
                speed: speed_um_per_s,
            },
            Command::Velocity { velocity_um_per_s: v } => PendingCommand::Velocity {
                velocity: [v.x, v.y, v.z],
            },
            Command::Stop => PendingCommand::Stop,
        };
        self.state
            .pending
            .push_back((now.nanos.saturating_add(latency_ns), pending));
    }

    /// Latches a fault (for fault-injection tests); motion stops.
    pub fn inject_fault(&mut self, kind: RigErrorKind) {
        self.state.fault = Some(kind);
        self.state.mode = Mode::Idle;
        self.state.velocity = [0.0; 3];
        self.state.pending.clear();
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<RigErrorKind> {
        self.state.fault
    }

    /// Position the controller reports: motor position rounded to the step resolution.
    pub fn reported_position(&self) -> Point3<Um> {
        let r = self.config.resolution_um;
        let q = self.state.motor.map(|m| (m / r).round() * r);
        Point3::new(q[0], q[1], q[2])
    }

    /// Where the tool really is (backlash and vibration included).
    pub fn true_position(&self) -> Point3<Um> {
        let o = self.state.output;
        let j = self.state.jitter;
        Point3::new(o[0] + j[0], o[1] + j[1], o[2] + j[2])
    }

    /// True while any axis moves or a command is pending.
    pub fn is_moving(&self) -> bool {
        !self.state.pending.is_empty() || !matches!(self.state.mode, Mode::Idle)
    }

    /// Current motor velocity, µm/s.
    pub fn velocity(&self) -> Vector3<Um> {
        let v = self.state.velocity;
        Vector3::new(v[0], v[1], v[2])
    }

    /// Draws a new vibration offset (once per frame).
    pub fn resample_jitter(&mut self) {
        let sd = self.config.position_noise_um;
        let rng = &mut self.state.rng;
        self.state.jitter = [
            rng.gaussian(0.0, sd),
            rng.gaussian(0.0, sd),
            rng.gaussian(0.0, sd),
        ];
    }

    /// Advances the mechanics from `now` by one substep of `dt_ns`.
    pub fn step(&mut self, now_ns: u64, dt_ns: u64) {
        let s = &mut self.state;
        while let Some(&(due, cmd)) = s.pending.front() {
            if due > now_ns {
                break;
            }
            s.pending.pop_front();
            if s.fault.is_some() {
                continue;
            }
            s.mode = match cmd {
                PendingCommand::MoveTo { target, speed } => Mode::MoveTo { target, speed },
                PendingCommand::Velocity { velocity } => Mode::Velocity { velocity },
                PendingCommand::Stop => Mode::Stopping,
            };
        }
        let dt = dt_ns as f64 * 1e-9;
        let a_max = self.config.max_acceleration_um_per_s2;
        let v_top = self.config.max_speed_um_per_s;
        let dv_max = a_max * dt;
        let desired: [f64; 3] = match s.mode {
            Mode::Idle => [0.0; 3],
            Mode::Stopping => [0.0; 3],
            Mode::Velocity { velocity } => {
                let n = norm(velocity);
                if n > v_top {
                    velocity.map(|v| v * v_top / n)
                } else {
                    velocity
                }
            }
            Mode::MoveTo { target, speed } => {
                let d = [
                    target[0] - s.motor[0],
                    target[1] - s.motor[1],
                    target[2] - s.motor[2],
                ];
                let dist = norm(d);
                let speed_now = norm(s.velocity);
                if dist <= 1e-9 || (dist <= speed_now * dt + 1e-9 && speed_now <= dv_max * 2.0) {
                    s.motor = target;
                    s.velocity = [0.0; 3];
                    s.mode = Mode::Idle;
                    [0.0; 3]
                } else {
                    // Trapezoidal profile: the fastest speed from which we can still stop in `dist`.
                    let v = speed.min(v_top).min((2.0 * a_max * dist).sqrt());
                    d.map(|c| c / dist * v)
                }
            }
        };
        if !matches!(s.mode, Mode::Idle) || norm(s.velocity) > 0.0 {
            let dv = [
                desired[0] - s.velocity[0],
                desired[1] - s.velocity[1],
                desired[2] - s.velocity[2],
            ];
            let n = norm(dv);
            let scale = if n > dv_max { dv_max / n } else { 1.0 };
            for (v, d) in s.velocity.iter_mut().zip(dv) {
                *v += d * scale;
            }
            let before = s.motor;
            for (m, v) in s.motor.iter_mut().zip(s.velocity) {
                *m += v * dt;
            }
            // Never overshoot a target: clip the step at the target.
            if let Mode::MoveTo { target, .. } = s.mode {
                let to_target = [
                    target[0] - before[0],
                    target[1] - before[1],
                    target[2] - before[2],
                ];
                let step = [
                    s.motor[0] - before[0],
                    s.motor[1] - before[1],
                    s.motor[2] - before[2],
                ];
                let along = (to_target[0] * step[0] + to_target[1] * step[1] + to_target[2] * step[2])
                    / norm(to_target).max(1e-12);
                if along >= norm(to_target) {
                    s.motor = target;
                    s.velocity = [0.0; 3];
                    s.mode = Mode::Idle;
                }
            }
            if matches!(s.mode, Mode::Stopping) && norm(s.velocity) == 0.0 {
                s.mode = Mode::Idle;
            }
        }
        // Travel limits: the axes stop at their ends and the limit switch latches.
        let travel = self.config.travel_um;
        for axis in 0..3 {
            if s.motor[axis] < 0.0 || s.motor[axis] > travel {
                s.motor[axis] = s.motor[axis].clamp(0.0, travel);
                s.velocity = [0.0; 3];
                s.mode = Mode::Idle;
                s.fault = Some(RigErrorKind::LimitSwitch);
            }
        }
        // Backlash: the output follows the (stepped) motor only once the slack is taken up.
        let half_slack = 0.5 * self.config.backlash_um;
        let r = self.config.resolution_um;
        for axis in 0..3 {
            let q = (s.motor[axis] / r).round() * r;
            let o = &mut s.output[axis];
            if q - *o > half_slack {
                *o = q - half_slack;
            } else if *o - q > half_slack {
                *o = q + half_slack;
            }
        }
    }

    /// Clears a latched limit-switch fault (a new command away from the limit).
    pub fn clear_limit_fault(&mut self) {
        if self.state.fault == Some(RigErrorKind::LimitSwitch) {
            self.state.fault = None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Scene, SimConfig};

    fn mech() -> Mechanics {
        let mut c = SimConfig::for_scene(Scene::Tissue).manipulator;
        c.backlash_um = 1.0;
        c.latency_ms = 10.0;
        Mechanics::new(c, Point3::new(1000.0, 1000.0, 1000.0), SimRng::new(1, 2))
    }

    fn run(m: &mut Mechanics, from_ns: u64, to_ns: u64) {
        let mut t = from_ns;
        while t < to_ns {
            m.step(t, SUBSTEP_NS);
            t += SUBSTEP_NS;
        }
    }

    #[test]
    fn latency_delays_motion_and_the_move_arrives_exactly() {
        let mut m = mech();
        m.command(
            Timestamp::ZERO,
            Command::MoveTo {
                target: Point3::new(1100.0, 1000.0, 1000.0),
                speed_um_per_s: 500.0,
            },
        );
        run(&mut m, 0, 9_000_000);
        assert_eq!(m.reported_position(), Point3::new(1000.0, 1000.0, 1000.0));
        run(&mut m, 9_000_000, 400_000_000);
        assert!(!m.is_moving());
        let p = m.reported_position();
        assert!((p.x - 1100.0).abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn speed_and_acceleration_are_limited() {
        let mut m = mech();
        m.command(
            Timestamp::ZERO,
            Command::MoveTo {
                target: Point3::new(5000.0, 1000.0, 1000.0),
                speed_um_per_s: 1e9,
            },
        );
        let mut t = 0;
        let mut last_v = 0.0f64;
        while t < 100_000_000 {
            m.step(t, SUBSTEP_NS);
            let v = m.velocity().norm();
            assert!(v <= 2000.0 + 1e-6);
            assert!((v - last_v).abs() <= 20_000.0 * SUBSTEP_NS as f64 * 1e-9 + 1e-6);
            last_v = v;
            t += SUBSTEP_NS;
        }
    }

    #[test]
    fn backlash_shows_on_reversal_only_in_the_true_position() {
        let mut m = mech();
        m.command(
            Timestamp::ZERO,
            Command::MoveTo {
                target: Point3::new(1010.0, 1000.0, 1000.0),
                speed_um_per_s: 100.0,
            },
        );
        run(&mut m, 0, 300_000_000);
        let forward = m.true_position().x;
        // Output lags by half the slack after moving +x.
        assert!((forward - 1009.5).abs() < 1e-9, "{forward}");
        m.command(
            Timestamp::from_nanos(300_000_000),
            Command::MoveTo {
                target: Point3::new(1000.0, 1000.0, 1000.0),
                speed_um_per_s: 100.0,
            },
        );
        run(&mut m, 300_000_000, 700_000_000);
        assert_eq!(m.reported_position().x, 1000.0);
        assert!((m.true_position().x - 1000.5).abs() < 1e-9);
    }

    #[test]
    fn positions_are_quantised_to_the_resolution() {
        let mut m = mech();
        m.command(
            Timestamp::ZERO,
            Command::MoveTo {
                target: Point3::new(1000.123, 1000.0, 1000.0),
                speed_um_per_s: 100.0,
            },
        );
        run(&mut m, 0, 200_000_000);
        let x = m.reported_position().x;
        assert!((x / 0.05 - (x / 0.05).round()).abs() < 1e-9, "{x}");
    }

    #[test]
    fn stop_decelerates_and_faults_ignore_commands() {
        let mut m = mech();
        m.command(
            Timestamp::ZERO,
            Command::Velocity {
                velocity_um_per_s: Vector3::new(500.0, 0.0, 0.0),
            },
        );
        run(&mut m, 0, 100_000_000);
        m.command(Timestamp::from_nanos(100_000_000), Command::Stop);
        run(&mut m, 100_000_000, 200_000_000);
        assert!(!m.is_moving());
        m.inject_fault(RigErrorKind::Disconnected);
        let here = m.reported_position();
        m.command(
            Timestamp::from_nanos(200_000_000),
            Command::Velocity {
                velocity_um_per_s: Vector3::new(500.0, 0.0, 0.0),
            },
        );
        run(&mut m, 200_000_000, 300_000_000);
        assert_eq!(m.reported_position(), here);
    }
}
