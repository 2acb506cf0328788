//! One lap of a cut: the tip in the section follows the planned path under MPC (or the
//! proportional servo), one command per camera frame.
//!
//! Every frame: the tracker's tip (the NCC measurement, else the Kalman estimate), px →
//! `robot_from_image` → µm; one frame of latency is compensated (predict `x + Δt·u_pending`,
//! the reference window shifted by one period); the controller's `u` goes out as a velocity
//! (z velocity 0) through the guard. The tracked tip is checked against the manipulator's own
//! position (mid-exposure, plus their running offset, learnt slowly and bounded): a frame where
//! they differ by more than [`ODOMETRY_GATE_UM`] takes the manipulator's position instead, a
//! few such frames in a row restart the tracker there, and a second of them stops the run. The
//! lap ends when the reference has been run once (two periods past its start, so the groove
//! closes). A lost tip, a device fault or a controller error ends the lap at that frame, before
//! any command is sent for it; the run's safe exit stops and lifts.

use mm_calib::{Calibration, ErrorStats};
use mm_control::{sample_closed_path, MpcParams, ReferenceParams};
use mm_core::{distance_to_polygon, Clock, Point2, Px, RealClock, Um, Vector2, Vector3};
use mm_plan::{CellPath, RobotCut};
use mm_rig::{Camera, Command, Focus, Manipulator};
use mm_vision::tracker::TrackState;

use super::report::{ErrorTrace, LoopTime, SignedStats};
use super::DissectConfig;
use crate::event::{AbortCause, DeviceRole, Event};
use crate::follow::FollowStep;
use crate::run::{Abort, Run};
use crate::servo::Servo;
use crate::trace::{DissectRow, TraceRow};

/// MPC input-increment weight ρ, s².
const MPC_RHO: f64 = 0.05;
/// Reference acceleration limit, µm/s².
const REFERENCE_ACCEL_UM_PER_S2: f64 = 200.0;
/// The reference is resampled this finely, µm.
const REFERENCE_RESAMPLE_UM: f64 = 0.25;
/// The MPC's speed limit as a multiple of the path speed.
const U_MAX_OVER_SPEED: f64 = 3.0;
/// The MPC's workspace box: the path's bounding box grown by this, µm.
const WORKSPACE_MARGIN_UM: f64 = 20.0;
/// The tracked tip and the manipulator's own position (with their running offset) may
/// disagree by this much before the frame is taken from the manipulator instead, µm: twice
/// the backlash across both axes (0.3 µm each), above the usual spread (90 % of frames within
/// 0.25 µm on the trial figures). At 1 µm, with the offset free to learn 0.5 µm of a
/// tracker's slide, the tracked tip reached 1.2 µm off the apex.
pub const ODOMETRY_GATE_UM: f64 = 0.6;
/// Gated frames in a row before the tracker restarts where the manipulator says the tip is.
const GATED_FRAMES_BEFORE_RESTART: u32 = 3;
/// Gated frames in a row (1 s at 60 fps) before the run stops.
const GATED_FRAMES_BEFORE_ABORT: u32 = 60;
/// Weight of each agreeing frame in the running offset: it settles in about 50 frames
/// (0.8 s), slower than a tracker slides off the apex over its own groove (a few tenths of a
/// second), so the slide shows as disagreement instead of being learnt.
const ODOMETRY_BIAS_GAIN: f64 = 0.02;
/// The running offset stays within this, µm: what backlash (0.3 µm) and the calibration's
/// error at the cutting depth can account for. Unbounded, it learnt a tracker sliding off the
/// apex and then refused the detector's correct restarts as disagreeing with the manipulator.
/// Where the calibration itself is off by more, the bound makes the gate refuse a correct
/// tracker, and the manipulator's position, with the calibration's error, steers the cut.
const ODOMETRY_BIAS_MAX_UM: f64 = 0.4;

/// What a lap measured.
#[derive(Debug, Default)]
pub struct Lap {
    /// Why it ended early, if it did.
    pub failure: Option<Abort>,
    /// Reference steps in the lap.
    pub steps: usize,
    /// Frames the gate replaced the tracked tip.
    pub gated_frames: u32,
    /// Tracker restarts at the manipulator's position.
    pub odometry_restarts: u32,
    /// The true tip to the robot-frame path, µm (ground truth).
    pub robot_errors_um: Vec<f64>,
    /// The true tip in the image to the pixel path, times the pixel size, µm (ground truth).
    pub image_errors_um: Vec<f64>,
    /// The apex's depth below the section's top (ground truth), µm.
    pub true_depths_um: Vec<f64>,
    /// Loop time per frame, µs.
    pub loop_times_us: Vec<f64>,
    /// The image error against time.
    pub trace: ErrorTrace,
}

impl Lap {
    /// The image path error's statistics.
    pub fn path_error(&self) -> Option<ErrorStats> {
        ErrorStats::from_errors(&self.image_errors_um).ok()
    }

    /// The robot-frame path error's statistics.
    pub fn robot_frame_path_error(&self) -> Option<ErrorStats> {
        ErrorStats::from_errors(&self.robot_errors_um).ok()
    }

    /// The true depth's statistics.
    pub fn true_depth(&self) -> Option<SignedStats> {
        SignedStats::of(&self.true_depths_um)
    }

    /// The loop time's distribution.
    pub fn loop_time(&self) -> Option<LoopTime> {
        LoopTime::of(&self.loop_times_us)
    }
}

/// `v` shortened to `max` when longer.
fn clamp_norm(v: Vector2<Um>, max: f64) -> Vector2<Um> {
    let n = v.norm();
    if n > max {
        v * (max / n)
    } else {
        v
    }
}

/// Follows one cut's path once round (module docs). `odometry_bias` is the running offset
/// between the tracked tip and the manipulator, kept from cut to cut. Errors before the lap
/// starts (a reference that cannot be sampled) are returned; what ends the lap itself is in
/// the returned [`Lap`]'s `failure`.
#[allow(clippy::too_many_arguments)]
pub fn follow_lap<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &DissectConfig,
    cut: &RobotCut,
    cut_px: &CellPath,
    calibration: &Calibration,
    odometry_bias: &mut Vector2<Um>,
    um_per_px: f64,
) -> Result<Lap, Abort> {
    let dt_s = run.frame_interval_s();
    let reference = sample_closed_path(
        &cut.points,
        &ReferenceParams {
            speed_um_per_s: config.speed_um_per_s,
            accel_um_per_s2: REFERENCE_ACCEL_UM_PER_S2,
            dt_s,
            resample_um: REFERENCE_RESAMPLE_UM,
        },
    )?;
    let (mut lo, mut hi) = (cut.points[0], cut.points[0]);
    for p in &cut.points {
        lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    let u_max = U_MAX_OVER_SPEED * config.speed_um_per_s;
    let mut servo = Servo::new(
        config.controller,
        config.gain_per_s,
        MpcParams {
            horizon: config.horizon,
            dt_s,
            rho: MPC_RHO,
            x_min: Point2::new(lo.x - WORKSPACE_MARGIN_UM, lo.y - WORKSPACE_MARGIN_UM),
            x_max: Point2::new(hi.x + WORKSPACE_MARGIN_UM, hi.y + WORKSPACE_MARGIN_UM),
            u_max_um_per_s: Vector2::new(u_max, u_max),
        },
    )?;
    let mut window = vec![Point2::<Um>::zero(); config.horizon];
    let robot_from_image = calibration.robot_from_image;
    let wall = RealClock::new();
    let mut pending = Vector2::<Um>::zero();
    let mut gated_in_a_row = 0u32;
    let lap = reference.points.len();
    let mut out = Lap {
        steps: lap,
        trace: ErrorTrace {
            cell: cut.cell,
            points: Vec::new(),
        },
        ..Lap::default()
    };
    for k in 0..=lap {
        if let Err(e) = run.grab() {
            out.failure = Some(e);
            break;
        }
        let started = wall.now();
        let step = match run.follow_latest() {
            Ok(step) => step,
            Err(e) => {
                out.failure = Some(e.context("the tracker failed"));
                break;
            }
        };
        let status = match run.status() {
            Ok(status) => status,
            Err(e) => {
                out.failure = Some(e);
                break;
            }
        };
        if let Some(fault) = status.fault {
            out.failure = Some(Abort {
                cause: AbortCause::DeviceFault {
                    device: DeviceRole::Manipulator,
                    fault,
                },
                message: format!("the manipulator reported a fault ({fault:?})"),
            });
            break;
        }
        let update = match step {
            FollowStep::Tracked(u) if u.state != TrackState::Lost => u,
            _ => {
                out.failure = Some(Abort::lost_tip(format!(
                    "the tracker lost the tip at frame {}",
                    run.frame.info.index
                )));
                break;
            }
        };
        let tip_px: Point2<Px> = update.measured.unwrap_or(update.filtered);
        let tracked_um: Point2<Um> = robot_from_image * tip_px;
        // The controller's own position at mid-exposure, plus its running offset from the
        // camera's view of the tip (backlash, calibration): where the tip should be seen.
        let reported = match run.position() {
            Ok(p) => p.xy(),
            Err(e) => {
                out.failure = Some(e);
                break;
            }
        };
        let raw_odometry = reported - pending * (0.5 * dt_s);
        let odometry_um = raw_odometry + *odometry_bias;
        let odometry_gap = tracked_um.distance(&odometry_um);
        let tip_um = if odometry_gap > ODOMETRY_GATE_UM {
            out.gated_frames += 1;
            gated_in_a_row += 1;
            if gated_in_a_row > GATED_FRAMES_BEFORE_ABORT {
                out.failure = Some(Abort::lost_tip(format!(
                    "the tracked tip disagreed with the manipulator's position by more than \
                     {ODOMETRY_GATE_UM} µm for {GATED_FRAMES_BEFORE_ABORT} frames"
                )));
                break;
            }
            if gated_in_a_row.is_multiple_of(GATED_FRAMES_BEFORE_RESTART) {
                let at = calibration.image_from_robot * odometry_um;
                let time = run.frame.info.timestamp;
                if run.restart_tracker_at(at, time) {
                    out.odometry_restarts += 1;
                }
            }
            odometry_um
        } else {
            gated_in_a_row = 0;
            *odometry_bias = clamp_norm(
                *odometry_bias + (tracked_um - odometry_um) * ODOMETRY_BIAS_GAIN,
                ODOMETRY_BIAS_MAX_UM,
            );
            tracked_um
        };
        let x_next = tip_um + pending * dt_s;
        // The command takes effect one period from now: the reference from k + 2 on.
        if servo.needs_window() {
            reference.window_into(k + 2, &mut window);
        }
        let u = match servo.command(x_next, pending, reference.at(k + 2), &window) {
            Ok(u) => u,
            Err(e) => {
                out.failure = Some(Abort::controller(format!(
                    "the controller could not continue: {e}"
                )));
                break;
            }
        };
        if let Err(e) = run.send(Command::Velocity {
            velocity_um_per_s: Vector3::new(u.x, u.y, 0.0),
        }) {
            out.failure = Some(e.context("the velocity command failed"));
            break;
        }
        pending = u;
        let loop_time_us = wall.now().saturating_since(started).as_secs_f64() * 1e6;
        out.loop_times_us.push(loop_time_us);
        let truth = run.true_tip();
        // Evaluation only: how far below the section's top the apex really is, and how far the
        // true tip is from the planned path.
        let true_depth = truth.and_then(|t| t.above_specimen_um).map(|above| -above);
        if let Some(d) = true_depth {
            out.true_depths_um.push(d);
        }
        if let Some(t) = truth {
            let image_error = um_per_px * distance_to_polygon(t.image_px, &cut_px.points);
            out.image_errors_um.push(image_error);
            out.trace.points.push((k as f64 * dt_s, image_error));
        }
        let true_um = truth.and_then(|t| t.robot_um).map(|p| p.xy());
        let error = true_um.map(|p| distance_to_polygon(p, &cut.points));
        if let Some(e) = error {
            out.robot_errors_um.push(e);
        }
        let r = reference.at(k);
        let restarts = run.follower().map_or(0, |f| f.restarts());
        run.emit(Event::Trace(TraceRow::Dissect(DissectRow {
            time_s: run.frame.info.timestamp.as_secs_f64(),
            frame: run.frame.info.index,
            cell: cut.cell,
            tip_x_px: tip_px.x,
            tip_y_px: tip_px.y,
            tip_x_um: tip_um.x,
            tip_y_um: tip_um.y,
            ref_x_um: r.x,
            ref_y_um: r.y,
            u_x_um_per_s: u.x,
            u_y_um_per_s: u.y,
            true_x_um: true_um.map(|p| p.x),
            true_y_um: true_um.map(|p| p.y),
            error_um: error,
            odometry_gap_um: odometry_gap,
            true_depth_um: true_depth,
            true_x_px: truth.map(|t| t.image_px.x),
            true_y_px: truth.map(|t| t.image_px.y),
            tracker_restarts: restarts,
            loop_time_us,
        })));
    }
    Ok(out)
}
