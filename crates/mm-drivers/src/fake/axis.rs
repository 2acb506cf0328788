//! The axes a fake device moves: the simulator's manipulator mechanics
//! ([`mm_sim::motion::Mechanics`]: trapezoidal profiles under speed and acceleration limits,
//! step resolution, travel limits) wrapped with what device protocols add on top:
//!
//! - a 4th axis (a uMp-4's diagonal axis) driven by a second, one-dimensional mechanics;
//! - moves with per-axis speeds (every axis arrives together, so the path stays straight) or
//!   axis by axis (Sensapex mode 0, Sutter `M`'s "stereotypic" path);
//! - stalled axes (commanded, they do not move) and manual motion (a touch-screen unit or a
//!   joystick moves the axes with no command on the wire);
//! - stepping to a virtual instant in the simulator's own substeps.
//!
//! So driver tests and the closed-loop simulator see the same physics. Backlash, vibration and
//! latency are off here: the fakes test protocol handling, and the true position is what the
//! axes report (to the resolution).

use std::collections::VecDeque;

use mm_core::{Point3, Timestamp, Vector3};
use mm_rig::Command;
use mm_sim::config::ManipulatorConfig;
use mm_sim::motion::{Mechanics, SUBSTEP_NS};
use mm_sim::rng::SimRng;

/// Most axes a fake has (x, y, z and a 4th).
pub const MAX_AXES: usize = 4;

/// Mechanics of a fake device's axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisConfig {
    /// Number of axes, 1 to 4.
    pub n_axes: usize,
    /// Every axis travels from 0 to this, µm.
    pub travel_um: f64,
    /// Step resolution, µm.
    pub resolution_um: f64,
    /// Top speed, µm/s (per axis for the 4th axis, along the path for x, y, z).
    pub max_speed_um_per_s: f64,
    /// Acceleration limit, µm/s².
    pub max_acceleration_um_per_s2: f64,
}

impl Default for AxisConfig {
    fn default() -> Self {
        Self {
            n_axes: 3,
            travel_um: 20_000.0,
            resolution_um: 0.005,
            max_speed_um_per_s: 3000.0,
            max_acceleration_um_per_s2: 50_000.0,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Segment {
    target: [f64; MAX_AXES],
    /// Path speed of x, y, z together, µm/s.
    speed_xyz: f64,
    /// Speed of the 4th axis, µm/s.
    speed_w: f64,
}

/// The axes of one fake device.
#[derive(Clone, Debug)]
pub struct AxisModel {
    config: AxisConfig,
    xyz: Mechanics,
    w: Mechanics,
    now_ns: u64,
    plan: VecDeque<Segment>,
    stalled: [bool; MAX_AXES],
}

fn mechanics(config: &AxisConfig, start: Point3<mm_core::Um>) -> Mechanics {
    let mc = ManipulatorConfig {
        resolution_um: config.resolution_um,
        max_speed_um_per_s: config.max_speed_um_per_s,
        max_acceleration_um_per_s2: config.max_acceleration_um_per_s2,
        backlash_um: 0.0,
        position_noise_um: 0.0,
        latency_ms: 0.0,
        travel_um: config.travel_um,
        rotation_max_deg: 0.0,
        tilt_max_deg: 0.0,
        scale_error_max: 0.0,
        start_in_view: [0.5, 0.5],
        start_focus_offset_um: 0.0,
    };
    Mechanics::new(mc, start, SimRng::new(0, 0))
}

impl AxisModel {
    /// Axes at rest at `start_um` (clamped into the travel).
    pub fn new(config: AxisConfig, start_um: [f64; MAX_AXES]) -> Self {
        let s = start_um.map(|v| v.clamp(0.0, config.travel_um));
        Self {
            xyz: mechanics(&config, Point3::new(s[0], s[1], s[2])),
            w: mechanics(&config, Point3::new(s[3], 0.0, 0.0)),
            config,
            now_ns: 0,
            plan: VecDeque::new(),
            stalled: [false; MAX_AXES],
        }
    }

    /// The configuration.
    pub fn config(&self) -> &AxisConfig {
        &self.config
    }

    /// The instant the model has been stepped to.
    pub fn now(&self) -> Timestamp {
        Timestamp::from_nanos(self.now_ns)
    }

    /// Steps the mechanics up to `now` (no-op if `now` is not later).
    pub fn advance_to(&mut self, now: Timestamp) {
        while self.now_ns + SUBSTEP_NS <= now.nanos {
            if !self.mechanics_moving() {
                self.start_next_segment();
            }
            self.xyz.step(self.now_ns, SUBSTEP_NS);
            self.w.step(self.now_ns, SUBSTEP_NS);
            self.now_ns += SUBSTEP_NS;
        }
    }

    fn mechanics_moving(&self) -> bool {
        self.xyz.is_moving() || self.w.is_moving()
    }

    /// True while any axis moves or a planned segment waits.
    pub fn is_moving(&self) -> bool {
        self.mechanics_moving() || !self.plan.is_empty()
    }

    /// Path speed of x, y, z now, µm/s.
    pub fn speed_um_per_s(&self) -> f64 {
        self.xyz.velocity().norm()
    }

    /// Per-axis "moving" flags (non-zero velocity).
    pub fn axes_moving(&self) -> [bool; MAX_AXES] {
        let v = self.xyz.velocity();
        let vw = self.w.velocity();
        [v.x != 0.0, v.y != 0.0, v.z != 0.0, vw.x != 0.0]
    }

    /// Reported (step-rounded) positions, µm; axes beyond `n_axes` read 0.
    pub fn position_um(&self) -> [f64; MAX_AXES] {
        let mut out = self.raw_position_um();
        for v in out.iter_mut().skip(self.config.n_axes) {
            *v = 0.0;
        }
        out
    }

    /// Positions of all four mechanics, those beyond `n_axes` included (they never move).
    fn raw_position_um(&self) -> [f64; MAX_AXES] {
        let p = self.xyz.reported_position();
        let w = self.w.reported_position();
        [p.x, p.y, p.z, w.x]
    }

    /// Axes at a travel end: `(at low end, at high end)` per axis.
    pub fn at_limits(&self) -> [(bool, bool); MAX_AXES] {
        let p = self.position_um();
        let tol = self.config.resolution_um;
        p.map(|v| (v <= tol, v >= self.config.travel_um - tol))
    }

    /// Marks an axis stalled (it holds still whatever it is told) or frees it.
    pub fn set_stalled(&mut self, axis: usize, stalled: bool) {
        if let Some(s) = self.stalled.get_mut(axis) {
            *s = stalled;
        }
    }

    /// Starts a move. `target[i] = None` holds axis `i`. `speeds_um_per_s[i]` is each axis's
    /// speed; with `simultaneous` every axis arrives together (straight path, each axis at or
    /// below its speed), otherwise the axes move one after another in x, y, z, w order.
    /// Replaces any motion in progress.
    pub fn move_to(
        &mut self,
        target: [Option<f64>; MAX_AXES],
        speeds_um_per_s: [f64; MAX_AXES],
        simultaneous: bool,
    ) {
        self.plan.clear();
        let here = self.raw_position_um();
        let mut goal = here;
        for (axis, t) in target.iter().enumerate().take(self.config.n_axes) {
            if let Some(t) = t {
                if t.is_finite() && !self.stalled[axis] {
                    goal[axis] = *t;
                }
            }
        }
        let speeds = speeds_um_per_s.map(|v| if v.is_finite() && v > 0.0 { v } else { 1.0 });
        if simultaneous {
            self.plan.push_back(segment(here, goal, speeds));
        } else {
            let mut from = here;
            for axis in 0..self.config.n_axes {
                if goal[axis] != from[axis] {
                    let mut to = from;
                    to[axis] = goal[axis];
                    self.plan.push_back(segment(from, to, speeds));
                    from = to;
                }
            }
        }
        // Take the new command now rather than after the current segment.
        self.stop_mechanics_now();
        self.start_next_segment();
    }

    /// Moves at constant per-axis velocities (µm/s) until the next command; stalled axes hold.
    pub fn move_velocity(&mut self, velocity_um_per_s: [f64; MAX_AXES]) {
        self.plan.clear();
        let mut v = velocity_um_per_s;
        for (axis, vel) in v.iter_mut().enumerate() {
            if self.stalled[axis] || axis >= self.config.n_axes || !vel.is_finite() {
                *vel = 0.0;
            }
        }
        self.clear_limits();
        let now = self.now();
        self.xyz.command(
            now,
            Command::Velocity {
                velocity_um_per_s: Vector3::new(v[0], v[1], v[2]),
            },
        );
        self.w.command(
            now,
            Command::Velocity {
                velocity_um_per_s: Vector3::new(v[3], 0.0, 0.0),
            },
        );
    }

    /// Decelerates every axis to a stop and drops planned segments.
    pub fn stop(&mut self) {
        self.plan.clear();
        let now = self.now();
        self.xyz.command(now, Command::Stop);
        self.w.command(now, Command::Stop);
    }

    fn stop_mechanics_now(&mut self) {
        // A new move replaces the old one at once; the mechanics still obey the acceleration
        // limit, since the new target is approached from the current velocity.
        self.clear_limits();
    }

    fn clear_limits(&mut self) {
        self.xyz.clear_limit_fault();
        self.w.clear_limit_fault();
    }

    fn start_next_segment(&mut self) {
        let Some(seg) = self.plan.pop_front() else {
            return;
        };
        let now = self.now();
        self.clear_limits();
        self.xyz.command(
            now,
            Command::MoveTo {
                target: Point3::new(seg.target[0], seg.target[1], seg.target[2]),
                speed_um_per_s: seg.speed_xyz,
            },
        );
        self.w.command(
            now,
            Command::MoveTo {
                target: Point3::new(seg.target[3], 0.0, 0.0),
                speed_um_per_s: seg.speed_w,
            },
        );
    }
}

/// A straight segment on which every axis keeps to its own speed and all arrive together.
fn segment(from: [f64; MAX_AXES], to: [f64; MAX_AXES], speeds: [f64; MAX_AXES]) -> Segment {
    let d: Vec<f64> = (0..MAX_AXES).map(|i| to[i] - from[i]).collect();
    let duration = (0..MAX_AXES)
        .map(|i| d[i].abs() / speeds[i])
        .fold(0.0f64, f64::max)
        .max(1e-9);
    let path_xyz = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    Segment {
        target: to,
        speed_xyz: (path_xyz / duration).max(1e-6),
        speed_w: (d[3].abs() / duration).max(1e-6),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(n_axes: usize) -> AxisModel {
        AxisModel::new(
            AxisConfig {
                n_axes,
                ..AxisConfig::default()
            },
            [1000.0; MAX_AXES],
        )
    }

    #[test]
    fn simultaneous_moves_arrive_together_on_a_straight_path() {
        let mut m = model(4);
        m.move_to([Some(1100.0), Some(1050.0), None, Some(900.0)], [100.0; 4], true);
        // Longest axis: 100 µm at 100 µm/s = 1 s (plus acceleration ramps).
        m.advance_to(Timestamp::from_nanos(500_000_000));
        let mid = m.position_um();
        assert!(m.is_moving());
        // Straight line: y has moved half as far as x, w as far as x (backwards).
        let fx = (mid[0] - 1000.0) / 100.0;
        assert!(((mid[1] - 1000.0) / 50.0 - fx).abs() < 0.02, "{mid:?}");
        assert!(((1000.0 - mid[3]) / 100.0 - fx).abs() < 0.02, "{mid:?}");
        assert_eq!(mid[2], 1000.0);
        m.advance_to(Timestamp::from_nanos(1_200_000_000));
        assert!(!m.is_moving());
        let p = m.position_um();
        assert!(
            (p[0] - 1100.0).abs() < 0.006 && (p[1] - 1050.0).abs() < 0.006 && (p[3] - 900.0).abs() < 0.006
        );
    }

    #[test]
    fn sequenced_moves_go_axis_by_axis() {
        let mut m = model(3);
        m.move_to(
            [Some(1010.0), Some(1010.0), Some(1010.0), None],
            [100.0; 4],
            false,
        );
        m.advance_to(Timestamp::from_nanos(60_000_000));
        let p = m.position_um();
        assert!(p[0] > 1000.0 && p[1] == 1000.0 && p[2] == 1000.0, "{p:?}");
        m.advance_to(Timestamp::from_nanos(1_000_000_000));
        assert_eq!(m.position_um()[..3], [1010.0, 1010.0, 1010.0]);
        assert_eq!(m.position_um()[3], 0.0, "a 3-axis model reads 0 on its 4th axis");
    }

    #[test]
    fn stalled_axes_hold_and_travel_ends_stop_the_axes() {
        let mut m = model(3);
        m.set_stalled(1, true);
        m.move_to(
            [Some(1010.0), Some(1010.0), Some(30_000.0), None],
            [2000.0; 4],
            true,
        );
        m.advance_to(Timestamp::from_nanos(20_000_000_000));
        let p = m.position_um();
        assert_eq!(p[1], 1000.0);
        assert_eq!(p[2], 20_000.0);
        assert!(m.at_limits()[2].1);
        // A new command away from the limit is obeyed.
        m.move_to([None, None, Some(19_000.0), None], [2000.0; 4], true);
        m.advance_to(Timestamp::from_nanos(22_000_000_000));
        assert_eq!(m.position_um()[2], 19_000.0);
    }

    #[test]
    fn stop_decelerates_and_velocity_moves_run() {
        let mut m = model(3);
        m.move_velocity([100.0, 0.0, 0.0, 0.0]);
        m.advance_to(Timestamp::from_nanos(1_000_000_000));
        let x = m.position_um()[0];
        assert!((x - 1100.0).abs() < 1.0, "{x}");
        m.stop();
        m.advance_to(Timestamp::from_nanos(1_100_000_000));
        assert!(!m.is_moving());
    }
}
