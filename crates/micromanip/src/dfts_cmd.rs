//! `micromanip dfts`: the DFTS workflow (Detect-Focus-Track-Servo, the DFTS paper §III) on the
//! simulator, driving the tool tip along a user's path.
//!
//! ## Steps
//! 1. **Detect** (§III-B): the tip starts `--start-offset-um` off the focal plane, blurred; the
//!    tool makes a small sideways square while the motion cue localises the tip and the
//!    direction towards it.
//! 2. **Focus** (§III-C): a 24 px region of interest a quarter of its side ahead of the tip;
//!    the self-focus search moves the tool's z (`bracket`: bracket then fitted curve on
//!    tenengrad; `dfts`: the paper's Table I on the histogram variance), as `micromanip focus`
//!    does. The height it ends at is the working plane.
//! 3. **Calibrate**: a fresh follower (motion cue + NCC tracker) cuts its template on the
//!    focused tip during a small seeking square, then the 4x4 rectangle at 50 µm steps gives an
//!    affine `robot_from_image`, as `dissect` does. The tracker keeps that in-focus template
//!    from then on (no refresh), so its score measures focus.
//! 4. **Track-servo** (§III-D): every camera frame the tracked tip (px) goes to robot µm
//!    through the calibration; the servo commands a velocity towards the reference — `pservo`,
//!    the paper's proportional visual servo `u = K·(r − x̂)`, or `mpc`, eq. 14 as in `dissect`
//!    — with one frame of latency compensated (`x̂ = x + Δt·u_pending`); the depth compensator
//!    nudges z from the template's NCC score, concurrently. The reference is a transit from the
//!    tip to the path's first vertex, then each segment with a trapezoidal speed profile that
//!    starts and ends at rest, holding at each end for a dwell (the servo catches up at the
//!    corner before the next segment, as the paper's four linear paths A–D).
//!
//! ## Errors (`report.json`, per segment and overall; px, and µm at the nominal pixel size)
//! - `tracked_to_path`: the tracked tip's orthogonal distance to the segment's line, the
//!   paper's Fig. 11 measure (0.31/0.41/0.23/0.26 px for paths A–D) and all a rig can measure.
//! - `tracking_error` (simulator ground truth): the tracked tip minus the true tip, its part
//!   across the segment; `tracking_error_euclidean` the whole distance.
//! - `path_error` (ground truth): the true tip's orthogonal distance to the segment's line,
//!   i.e. what the tool did.
//!
//! A frame counts to a segment while that segment's reference (moving or dwelling at its end)
//! is in force; transit frames count to none.
//!
//! ## Safety
//! The manipulator is wrapped in `mm_rig::Guarded`: the device's travel and speed while
//! detecting and focusing, and during the servo a box around the path (±50 µm in x, y; z
//! within the depth compensator's reach of the working plane, plus the lift, plus 50 µm) at the
//! servo's speed limit, so a velocity command that is never renewed ends on the box. A frame whose
//! tracker result is `Lost` is answered by `Stop` before anything else; a latched fault or a
//! manipulator that stops answering ends the servo the same way. Then the tool is lifted
//! `--lift-um` (when the device still answers), the report is written with the reason and the
//! command exits non-zero. `trace.csv` is flushed every frame.
//!
//! ## Outputs
//! `report.json`, `report.html` (tables, the plots inline, the overlay), `trace.csv` (one row
//! per frame from the servo's start through the stop and lift), `commands.csv` (every command
//! this workflow sent to the device after the guard, with the last frame grabbed before it;
//! the calibration's moves go through `calibrate`'s rig loop and are not in it), `path.svg`
//! (Fig. 11), `error.svg` (errors against time), `overlay.png` and `overlay_zoom.png` (the last
//! servo frame with the path and the tracked points, whole and magnified around the path).

mod path;
mod plots;
mod record;
mod report;
mod settings;

use std::cell::{Cell, RefCell};
use std::rc::Rc;

use anyhow::{bail, Context, Result};
use mm_calib::TrajectorySpec;
use mm_calib::{calibrate, generate, Calibration, FieldOfView, Method, PixelScale, Shape, Solver};
use mm_control::{
    BracketFitParams, BracketFitSearch, DepthCompensationParams, DepthCompensator, DepthMethod, DftsLoop,
    DftsParams, DftsSearch, FocusSearch, FocusStep, Mpc, MpcParams, PServo, ToolOptics,
};
use mm_core::{
    Clock, Frame, ImageView, PixelFormat, Point2, Point3, Px, RealClock, SimClock, Um, Vector2, Vector3,
};
use mm_rig::{
    Camera, Command, DeviceError, Focus, Guarded, Manipulator, ManipulatorStatus, MotionLimits, RigErrorKind,
    Workspace,
};
use mm_sim::{Scene, SimFocus, SimManipulator, Simulator};
use mm_vision::focus::FocusMeasureKind;
use mm_vision::geometric::GeometricDetector;
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector};
use mm_vision::tracker::{TrackState, TrackerParams};
use serde_json::{json, Value};

use crate::legacy_rig::{Rig, SEEK_SQUARE_SHARE_OF_VIEW};
use crate::cli::{DftsArgs, SceneArgs};
use crate::detect_cmd::{detector_by_name, geometric_params_for};
use crate::follow::{FollowStep, TipFollower};
use crate::output::prepare_dir;
use crate::sim_cmd::load_config;
use path::{across_line, distance_to_line, sample_legs, segment_name, Leg, RefSample, Timing};
use plots::DrawnSegment;
use record::{FrameRecord, Logged, SentCommand, Trace};
use report::{mean, stats_json, write_outputs};
use settings::Settings;

/// Self-focus: side of the region of interest, px, and how far ahead of the tip it sits (in
/// sides), so the rising shank does not pull the focus below the apex (as `focus`).
const ROI_SIDE_PX: u32 = 24;
const ROI_AHEAD_SIDES: f64 = 0.25;
/// The motion cue's sideways square: leg and speed in pixels (as `mm-control`'s
/// `self_focus_sim.rs`: 300 µm at ≈ 150 µm/s on the 5x rig), at most this many squares. The
/// tip 375 µm off focus is a faint blur; faster moves or a single square leave some seeds
/// without a consensus (seeds 1–16 at 640x512: 150 µm/s and three squares found all).
const CUE_LEG_PX: f64 = 86.0;
const CUE_PX_PER_FRAME: f64 = 1.4;
const CUE_SQUARES: usize = 3;
/// The bracket search ranges this many depths of field either side of the start.
const RANGE_DOF: f64 = 12.0;
/// DFTS Table I: step (µm), tolerance (grey levels² of σ_hist), iteration cap.
const DFTS_STEP_UM: f64 = 25.0;
const DFTS_TOL: f64 = 3.0;
const DFTS_MAX_ITERATIONS: u32 = 60;
/// z moves of the self-focus, µm/s (at most the device's top speed).
const FOCUS_SPEED_UM_PER_S: f64 = 1000.0;
/// Frames allowed for one move before it counts as stuck.
const MAX_MOVE_FRAMES: u32 = 3000;
/// Calibration (as `dissect`, fewer settling frames: the 5x rig settles within a few).
const CALIBRATION_STEP_UM: f64 = 50.0;
const SETTLE_FRAMES: u32 = 10;
const AVERAGE_FRAMES: u32 = 5;
const APPROACH_UM: f64 = 5.0;
/// Frames averaged for the tip at rest before the servo (the origin of µm paths).
const TIP_AVERAGE_FRAMES: u32 = 5;
/// Reference: acceleration, µm/s²; dwell at each leg's end, frames; transit speed over path
/// speed; legs shorter than this (µm) are skipped.
const REFERENCE_ACCEL_UM_PER_S2: f64 = 200.0;
const DWELL_FRAMES: usize = 15;
const TRANSIT_SPEED_OVER_SPEED: f64 = 4.0;
const MIN_TRANSIT_UM: f64 = 1.0;
/// The servo's speed limit as a multiple of the fastest leg's speed.
const U_MAX_OVER_SPEED: f64 = 2.0;
/// MPC input-increment weight ρ, s² (as `dissect`).
const MPC_RHO: f64 = 0.05;
/// The servo's guarded box: the path's bounding box grown by this, µm.
const SERVO_MARGIN_UM: f64 = 50.0;
/// z follows the depth compensator's target with this gain (1/s) up to this speed (µm/s),
/// ignoring differences below this share of the depth of field (motor steps). Slowly: the
/// robot's z axis is tilted up to 2° against the optical axis, so a z step also moves the tip
/// in the image; at 100 µm/s a 20 µm step shifts it by ≤ 3.5 µm/s, which the servo follows
/// (at 300 µm/s single frames strayed up to 1.1 px from the path, seed 7 under MPC).
const Z_GAIN_PER_S: f64 = 15.0;
const Z_SPEED_UM_PER_S: f64 = 100.0;
const Z_DEADBAND_DOF: f64 = 0.05;
/// Depth compensation on the 5x rig, after `mm-control/tests/depth_compensation_sim.rs`: 0.3 DOF
/// steps (20 µm) judged on means of 8 scores once the step has reached the image (latency and
/// the z move), reach 4.5 DOF; dither ±0.3 DOF. The deadband is 0.004 NCC, not that test's
/// 0.002: with the focal plane still, 0.002 let the compensator step on the score's noise (the
/// path moves the background under the template), and every step shifts and blurs the tracked
/// tip: tracking error 0.09–0.28 px per segment against 0.05–0.18 px at 0.004 (seeds 1, 3, 5,
/// 7). After a 150 µm jump of the focal plane mid-path (2.2 depths of field) the tip ends 43,
/// 46, 45, 81 and 119 µm from focus (seeds 7, 3, 1, 11, 5): the score hardly tells 100 µm of
/// defocus from focus on this rig.
const DEPTH_STEP_DOF: f64 = 0.3;
const DEPTH_DEADBAND: f64 = 0.004;
const DEPTH_AVERAGE: u32 = 8;
const DEPTH_REACH_DOF: f64 = 4.5;
const DEPTH_MIN_SCORE: f64 = 0.5;
/// Lifting after an early stop, µm/s; frames allowed for stopping and for the lift.
const LIFT_SPEED_UM_PER_S: f64 = 200.0;
const STOP_FRAMES: u32 = 60;
const LIFT_FRAMES: u32 = 600;
/// Frames grabbed at rest after the last segment.
const END_FRAMES: u32 = 5;
/// Frames between progress lines during the servo.
const PROGRESS_EVERY: usize = 150;
/// The paper's Fig. 11: mean orthogonal error of paths A–D, px.
const PAPER_FIG11_PX: [(&str, f64); 4] = [("A", 0.31), ("B", 0.41), ("C", 0.23), ("D", 0.26)];

type Arm = Guarded<Logged<SimManipulator>>;

/// The servo law.
enum Servo {
    Proportional(PServo),
    Predictive(Box<Mpc>),
}

/// Why the run stopped early, as the workflow saw it.
#[derive(Clone, Debug)]
enum Cause {
    LostTip { frame: u64, score: f64 },
    DeviceFault { kind: RigErrorKind },
}

/// The workflow's state.
struct Run<'a> {
    settings: &'a Settings,
    sim: Simulator,
    rig: Rig,
    arm: Arm,
    clock: SimClock,
    last_frame: Rc<Cell<Option<u64>>>,
    log: Rc<RefCell<Vec<SentCommand>>>,
    focus_drive: SimFocus,
    um_per_px: f64,
    dof_um: f64,
    dt_s: f64,
    view_um: FieldOfView,
    trace: Trace,
    records: Vec<FrameRecord>,
    report: serde_json::Map<String, Value>,
    phase: &'static str,
    cause: Option<Cause>,
    segments: Vec<DrawnSegment>,
    last_servo_frame: Option<Frame>,
    z_offset_um: f64,
}

fn grey<'a>(frame: &Frame, luma: &'a mut Vec<u8>) -> Result<ImageView<'a, u8>> {
    frame.luma8_into(luma);
    Ok(ImageView::from_slice(luma, frame.width(), frame.height(), 1)?)
}

fn point_json<S: mm_core::Space>(p: Point2<S>) -> Value {
    json!([p.x, p.y])
}

impl Run<'_> {
    fn arm_for(
        sim: &Simulator,
        clock: &SimClock,
        last_frame: &Rc<Cell<Option<u64>>>,
        log: &Rc<RefCell<Vec<SentCommand>>>,
        limits: MotionLimits,
    ) -> Result<Arm> {
        let logged = Logged {
            inner: sim.manipulator(),
            clock: clock.clone(),
            last_frame: last_frame.clone(),
            log: log.clone(),
        };
        Ok(Guarded::new(logged, limits)?)
    }

    /// Grabs a frame without following (detect, focus).
    fn grab(&mut self) -> Result<()> {
        self.rig.camera.grab(&mut self.rig.frame)?;
        self.rig.frames += 1;
        self.last_frame.set(Some(self.rig.frame.info.index));
        Ok(())
    }

    /// Grabs and follows a frame.
    fn step(&mut self) -> Result<FollowStep> {
        let step = self.rig.step()?;
        self.last_frame.set(Some(self.rig.frame.info.index));
        Ok(step)
    }

    /// Fails on a latched fault or a device that does not answer, recording the cause.
    fn status(&mut self) -> Result<ManipulatorStatus> {
        match self.arm.status() {
            Ok(s) => {
                if let Some(kind) = s.fault {
                    self.cause = Some(Cause::DeviceFault { kind });
                    bail!(
                        "the manipulator reported a fault ({kind}) at frame {}",
                        self.rig.frame.info.index
                    );
                }
                Ok(s)
            }
            Err(e) => {
                let kind = e.kind();
                self.cause = Some(Cause::DeviceFault { kind });
                Err(anyhow::Error::new(e).context(format!(
                    "the manipulator does not answer ({kind}) at frame {}",
                    self.rig.frame.info.index
                )))
            }
        }
    }

    fn send(&mut self, command: Command) -> Result<()> {
        if let Err(e) = self.arm.send(command) {
            let kind = e.kind();
            self.cause = Some(Cause::DeviceFault { kind });
            return Err(anyhow::Error::new(e).context(format!("the command {command:?} failed ({kind})")));
        }
        Ok(())
    }

    /// Grabs until the arm has stopped, then one frame at rest.
    fn settle(&mut self) -> Result<()> {
        for _ in 0..MAX_MOVE_FRAMES {
            self.grab()?;
            if !self.status()?.moving {
                return self.grab();
            }
        }
        bail!("a move did not finish in {MAX_MOVE_FRAMES} frames")
    }

    /// Step 1: the motion cue while the tool moves around a small square (repeated until its
    /// estimates agree, as §V-C suggests); when the blurred tip gives no consensus, the
    /// geometric detector on the frame at rest (as `focus`). The tip and the direction to it.
    fn detect(&mut self) -> Result<(Point2<Px>, Vector2<Px>)> {
        let mut cue = MotionCueDetector::new(MotionCueConfig::for_pixel_size(self.um_per_px)?)?;
        let mut luma = Vec::new();
        let first_frame = self.rig.frames;
        self.grab()?;
        cue.push(&grey(&self.rig.frame, &mut luma)?, self.rig.frame.info.timestamp)?;
        let leg_um = CUE_LEG_PX * self.um_per_px;
        let speed = CUE_PX_PER_FRAME * self.um_per_px / self.dt_s;
        let mut found = None;
        let legs = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)];
        'legs: for (x, y) in legs.repeat(CUE_SQUARES) {
            let here = self.arm.position()?;
            self.send(Command::MoveTo {
                target: here + Vector3::new(x * leg_um, y * leg_um, 0.0),
                speed_um_per_s: speed,
            })?;
            for _ in 0..MAX_MOVE_FRAMES {
                self.grab()?;
                let moving = self.status()?.moving;
                let report = cue.push(&grey(&self.rig.frame, &mut luma)?, self.rig.frame.info.timestamp)?;
                if let Some(d) = report.consensus {
                    let truth = self.rig.truth.last_frame_tip().map(|t| t.tip_px);
                    found = Some((d.position, cue.diagnostics().tip_direction, truth));
                    break 'legs;
                }

                if !moving {
                    break;
                }
            }
        }
        self.send(Command::Stop)?;
        self.settle()?;
        let (detector, tip, towards_tip, truth) = match found {
            Some((tip, direction, truth)) => ("motion-cue", tip, direction, truth),
            None => {
                let mut geometric = GeometricDetector::new(geometric_params_for("steel")?)?;
                let Some(d) = geometric.detect(&self.rig.frame)? else {
                    bail!(
                        "neither the motion cue ({CUE_SQUARES} squares of {leg_um:.0} µm) nor the geometric \
                         detector found the tip"
                    );
                };
                let truth = self.rig.truth.last_frame_tip().map(|t| t.tip_px);
                (
                    "geometric",
                    d.tip,
                    Some(Vector2::new(-d.axis.x, -d.axis.y)),
                    truth,
                )
            }
        };
        let error_px = truth.map(|t| t.distance(&tip));
        eprintln!(
            "detect: {detector} found the tip at ({:.1}, {:.1}) px after {} frames{}",
            tip.x,
            tip.y,
            self.rig.frames - first_frame,
            error_px.map_or(String::new(), |e| format!(" ({e:.1} px from the true tip)"))
        );
        self.report.insert(
            "detect".into(),
            json!({
                "detector": detector,
                "tip_px": point_json(tip),
                "frames": self.rig.frames - first_frame,
                "tip_direction_known": towards_tip.is_some(),
                "truth": {
                    "error_px": error_px,
                    "focus_offset_um": self.rig.truth.last_frame_tip().map(|t| t.focus_offset_um),
                },
            }),
        );
        // Without a direction the ROI is centred on the tip.
        Ok((tip, towards_tip.unwrap_or(Vector2::zero())))
    }

    /// Step 2: ROI-specific self-focus; returns the working plane (robot z).
    fn focus(&mut self, tip: Point2<Px>, towards_tip: Vector2<Px>) -> Result<f64> {
        let side = f64::from(ROI_SIDE_PX);
        let (w, h) = (
            f64::from(self.rig.frame.width()),
            f64::from(self.rig.frame.height()),
        );
        let ahead = ROI_AHEAD_SIDES * side;
        let x0 = (tip.x + ahead * towards_tip.x - side / 2.0)
            .round()
            .clamp(0.0, w - side) as u32;
        let y0 = (tip.y + ahead * towards_tip.y - side / 2.0)
            .round()
            .clamp(0.0, h - side) as u32;
        let start = self.arm.position()?;
        let start_offset = self.rig.truth.last_frame_tip().map(|t| t.focus_offset_um);
        let (mut search, measure): (Box<dyn FocusSearch>, FocusMeasureKind) = match self.settings.focus {
            "dfts" => (
                Box::new(DftsSearch::new(
                    DftsParams {
                        step_um: DFTS_STEP_UM,
                        tol: DFTS_TOL,
                        max_iterations: DFTS_MAX_ITERATIONS,
                        loop_test: DftsLoop::ChangeAtLeastTol,
                    },
                    start.z,
                )?),
                FocusMeasureKind::from_name("histogram_variance")
                    .context("the histogram variance measure")?,
            ),
            _ => {
                let range = RANGE_DOF * self.dof_um;
                let params = BracketFitParams::for_depth_of_field(
                    self.dof_um,
                    start.z - range,
                    start.z + range,
                    ToolOptics::Opaque,
                )?;
                (
                    Box::new(BracketFitSearch::new(params, start.z)?),
                    FocusMeasureKind::from_name("tenengrad").context("the tenengrad measure")?,
                )
            }
        };
        let mut measure = measure.build();
        let speed = FOCUS_SPEED_UM_PER_S.min(self.arm.effective_limits().max_speed_um_per_s);
        let mut luma = Vec::new();
        let outcome = loop {
            let score = {
                let roi = grey(&self.rig.frame, &mut luma)?.sub(x0, y0, ROI_SIDE_PX, ROI_SIDE_PX)?;
                measure.score(roi)?
            };
            match search.tell(score)? {
                FocusStep::MoveTo { z_um } => {
                    let here = self.arm.position()?;
                    self.send(Command::MoveTo {
                        target: Point3::new(here.x, here.y, z_um),
                        speed_um_per_s: speed,
                    })?;
                    self.settle()?;
                }
                FocusStep::Done(outcome) => break outcome,
            }
        };
        let final_offset = self.rig.truth.last_frame_tip().map(|t| t.focus_offset_um);
        let z_work = self.arm.position()?.z;
        eprintln!(
            "focus: {} on {}: {} moves, {:.0} µm travel; tip {} → {} µm from focus (depth of field {:.1} µm)",
            search.name(),
            measure.name(),
            outcome.cost.moves,
            outcome.cost.travel_um,
            start_offset.map_or("?".into(), |d| format!("{d:.1}")),
            final_offset.map_or("?".into(), |d| format!("{d:.1}")),
            self.dof_um
        );
        self.report.insert(
            "focus".into(),
            json!({
                "strategy": search.name(),
                "measure": measure.name(),
                "roi_px": { "x": x0, "y": y0, "side": ROI_SIDE_PX },
                "moves": outcome.cost.moves,
                "travel_um": outcome.cost.travel_um,
                "stop_reason": format!("{:?}", outcome.reason),
                "working_plane_z_um": z_work,
                "truth": {
                    "start_focus_offset_um": start_offset,
                    "final_focus_offset_um": final_offset,
                    "within_half_depth_of_field": final_offset.map(|d| d.abs() <= self.dof_um / 2.0),
                },
            }),
        );
        Ok(z_work)
    }

    /// Step 3: find the focused tip again (cutting the template) and calibrate.
    fn calibrate(&mut self) -> Result<Calibration> {
        let start = self.rig.arm.position()?;
        let view_min = self.view_um.width_um.min(self.view_um.height_um);
        self.rig.speed_um_per_s = view_min / 2.0;
        let first_frame = self.rig.frames;
        self.rig.seek(start, SEEK_SQUARE_SHARE_OF_VIEW * view_min)?;
        let spec = TrajectorySpec {
            step_um: CALIBRATION_STEP_UM,
            ..TrajectorySpec::new(Shape::rectangle(), start.xy(), start.z).fitted_to(self.view_um)
        };
        let trajectory = generate(&spec).context("calibration trajectory")?;
        let visit = self
            .rig
            .visit(&trajectory.targets, SETTLE_FRAMES, AVERAGE_FRAMES)?;
        let calibration = calibrate(
            &visit.observations(false),
            &Method::new(Solver::Affine),
            PixelScale::new(self.um_per_px)?,
        )
        .context("affine calibration")?;
        self.rig.move_to(start)?;
        eprintln!(
            "calibrate: {} points ({} lost), residual mean {:.3} µm, {:.3} µm/px",
            visit.points.len(),
            visit.lost_points,
            calibration.stats.mean,
            calibration.measured_um_per_px()
        );
        self.report.insert(
            "calibration".into(),
            json!({
                "method": calibration.method,
                "points": visit.points.len(),
                "points_lost": visit.lost_points,
                "residual_um": stats_json(&calibration.errors_um),
                "measured_um_per_px": calibration.measured_um_per_px(),
                "frames": self.rig.frames - first_frame,
                "frames_lost": self.rig.lost,
            }),
        );
        Ok(calibration)
    }

    /// Step 4: follow the path under the servo.
    fn servo(&mut self, calibration: &Calibration, z_work: f64) -> Result<()> {
        let settings = self.settings;
        // The tip at rest: the origin of a µm path.
        let (mut sum, mut n) = (Vector2::<Px>::zero(), 0u32);
        for i in 0..SETTLE_FRAMES + TIP_AVERAGE_FRAMES {
            if let FollowStep::Tracked(u) = self.step()? {
                if let (Some(m), true) = (u.measured, i >= SETTLE_FRAMES) {
                    sum += m.to_vector();
                    n += 1;
                }
            }
        }
        if n == 0 {
            self.cause = Some(Cause::LostTip {
                frame: self.rig.frame.info.index,
                score: f64::NAN,
            });
            bail!("the tracker lost the tip at rest before the servo started");
        }
        let tip_px0 = (sum / f64::from(n)).to_point();
        let scale = PixelScale::new(self.um_per_px)?;
        let vertices_px = settings.path.to_px(tip_px0, scale);
        let margin = f64::from(TrackerParams::default().template_size_px) / 2.0;
        let (width, height) = (self.rig.frame.width(), self.rig.frame.height());
        settings.path.check_in_view(&vertices_px, width, height, margin)?;
        let robot_from_image = calibration.robot_from_image;
        let image_from_robot = calibration.image_from_robot;
        let vertices_um: Vec<Point2<Um>> = vertices_px.iter().map(|p| robot_from_image * *p).collect();
        let travel = self.arm.effective_limits().workspace;
        for (i, v) in vertices_um.iter().enumerate() {
            if !travel.contains(Point3::new(v.x, v.y, z_work)) {
                bail!(
                    "vertex {} of the path maps to robot ({:.1}, {:.1}, {:.1}) µm, outside the manipulator's \
                     travel {:?}..{:?}: {}",
                    i + 1,
                    v.x,
                    v.y,
                    z_work,
                    travel.min,
                    travel.max,
                    settings.path.source.display()
                );
            }
        }
        let tip_um0 = robot_from_image * tip_px0;
        let mut legs = Vec::new();
        let mut leg_lines_px = Vec::new();
        if tip_um0.distance(&vertices_um[0]) > MIN_TRANSIT_UM {
            legs.push((tip_um0, vertices_um[0], Leg::Transit));
            leg_lines_px.push((tip_px0, vertices_px[0]));
        }
        for (i, w) in vertices_um.windows(2).enumerate() {
            legs.push((w[0], w[1], Leg::Segment(i)));
            leg_lines_px.push((vertices_px[i], vertices_px[i + 1]));
        }
        self.segments = vertices_px
            .windows(2)
            .enumerate()
            .map(|(i, w)| DrawnSegment {
                name: segment_name(i),
                from: w[0],
                to: w[1],
                mean_px: None,
            })
            .collect();
        let transit_speed = TRANSIT_SPEED_OVER_SPEED * settings.speed_um_per_s;
        let timing = Timing {
            speed_um_per_s: settings.speed_um_per_s,
            transit_speed_um_per_s: transit_speed,
            accel_um_per_s2: REFERENCE_ACCEL_UM_PER_S2,
            dt_s: self.dt_s,
            dwell_periods: DWELL_FRAMES,
        };
        let reference: Vec<RefSample> = sample_legs(&legs, &timing);
        let line_of = |leg: Leg| match leg {
            Leg::Transit => leg_lines_px[0],
            Leg::Segment(i) => (vertices_px[i], vertices_px[i + 1]),
        };

        // The guarded box around the path for the servo.
        let (mut lo, mut hi) = (tip_um0, tip_um0);
        for v in &vertices_um {
            lo = Point2::new(lo.x.min(v.x), lo.y.min(v.y));
            hi = Point2::new(hi.x.max(v.x), hi.y.max(v.y));
        }
        let reach = if settings.depth == "none" {
            0.0
        } else {
            DEPTH_REACH_DOF * self.dof_um
        };
        let u_max = U_MAX_OVER_SPEED * transit_speed.max(settings.speed_um_per_s);
        let servo_limits = MotionLimits {
            workspace: Workspace {
                min: Point3::new(
                    lo.x - SERVO_MARGIN_UM,
                    lo.y - SERVO_MARGIN_UM,
                    z_work - reach - SERVO_MARGIN_UM,
                ),
                max: Point3::new(
                    hi.x + SERVO_MARGIN_UM,
                    hi.y + SERVO_MARGIN_UM,
                    z_work + reach + settings.lift_um + SERVO_MARGIN_UM,
                ),
            },
            max_speed_um_per_s: (2.0 * u_max).max(LIFT_SPEED_UM_PER_S).max(Z_SPEED_UM_PER_S),
        };
        self.arm = Self::arm_for(&self.sim, &self.clock, &self.last_frame, &self.log, servo_limits)
            .context("the servo's workspace")?;
        let mut servo = match settings.controller {
            "mpc" => {
                let box_um = servo_limits.workspace;
                Servo::Predictive(Box::new(Mpc::new(MpcParams {
                    horizon: settings.horizon,
                    dt_s: self.dt_s,
                    rho: MPC_RHO,
                    x_min: box_um.min.xy(),
                    x_max: box_um.max.xy(),
                    u_max_um_per_s: Vector2::new(u_max, u_max),
                })?))
            }
            _ => Servo::Proportional(PServo::new(settings.gain_per_s, Vector2::new(u_max, u_max))?),
        };
        let method = match settings.depth {
            "step" => Some(DepthMethod::Step),
            "dither" => Some(DepthMethod::Dither {
                amplitude_um: DEPTH_STEP_DOF * self.dof_um,
            }),
            _ => None,
        };
        let mut compensator = match method {
            None => None,
            Some(method) => Some(DepthCompensator::new(DepthCompensationParams {
                method,
                step_um: DEPTH_STEP_DOF * self.dof_um,
                deadband: DEPTH_DEADBAND,
                // The nudge reaches the image after the latency and the z move itself.
                settle_ticks: 1 + (DEPTH_STEP_DOF * self.dof_um / Z_SPEED_UM_PER_S / self.dt_s).ceil() as u32,
                average_ticks: DEPTH_AVERAGE,
                max_offset_um: DEPTH_REACH_DOF * self.dof_um,
                min_score: DEPTH_MIN_SCORE,
            })?),
        };
        let segments = vertices_px.len() - 1;
        eprintln!(
            "servo ({}): {} segment(s), {} frames of reference{}",
            settings.controller,
            segments,
            reference.len(),
            if legs.first().is_some_and(|l| l.2 == Leg::Transit) {
                format!(
                    ", starting with a {:.1} px transit to the first vertex",
                    tip_px0.distance(&vertices_px[0])
                )
            } else {
                String::new()
            }
        );
        self.report.insert(
            "servo".into(),
            json!({
                "tip_at_start_px": point_json(tip_px0),
                "vertices_px": vertices_px.iter().map(|p| point_json(*p)).collect::<Vec<_>>(),
                "vertices_robot_um": vertices_um.iter().map(|p| point_json(*p)).collect::<Vec<_>>(),
                "working_plane_z_um": z_work,
                "reference_frames": reference.len(),
                "guarded_box_um": {
                    "min": servo_limits.workspace.min.to_array(),
                    "max": servo_limits.workspace.max.to_array(),
                    "max_speed_um_per_s": servo_limits.max_speed_um_per_s,
                },
            }),
        );

        let z_deadband = Z_DEADBAND_DOF * self.dof_um;
        let mut pending = Vector2::<Um>::zero();
        let mut window = vec![Point2::<Um>::zero(); settings.horizon];
        let last = reference.len() - 1;
        let mut current_leg = None;
        for (k, sample) in reference.iter().enumerate() {
            if settings.fault.is_some_and(|(_, at)| at == k) {
                if let Some((kind, _)) = settings.fault {
                    self.rig.truth.inject_manipulator_fault(kind);
                }
            }
            if let Some((dz, _)) = settings.defocus.filter(|&(_, at)| at == k) {
                let z = self.focus_drive.z_um()?;
                self.focus_drive.move_z_to(z + dz)?;
            }
            let step = self.step()?;
            let (from, to) = line_of(sample.leg);
            let mut record = self.record_now(
                if sample.dwell {
                    "dwell"
                } else if sample.leg == Leg::Transit {
                    "transit"
                } else {
                    "segment"
                },
                match sample.leg {
                    Leg::Segment(i) => Some(i),
                    Leg::Transit => None,
                },
            );
            record.ref_um = Some(sample.point);
            record.ref_px = Some(image_from_robot * sample.point);
            if let Some(t) = record.true_px {
                record.path_error_px = Some(distance_to_line(t, from, to));
            }
            if current_leg != Some(sample.leg) {
                self.leg_progress(current_leg);
                current_leg = Some(sample.leg);
            }
            let update = match step {
                FollowStep::Tracked(u) if u.state == TrackState::Tracking => u,
                other => {
                    // Stop before anything else: no further motion on this frame.
                    let sent = self.arm.send(Command::Stop);
                    let score = match other {
                        FollowStep::Tracked(u) => u.score,
                        FollowStep::Seeking => f64::NAN,
                    };
                    record.state = "lost";
                    record.score = Some(score).filter(|s| s.is_finite());
                    self.cause = Some(Cause::LostTip {
                        frame: self.rig.frame.info.index,
                        score,
                    });
                    if let Err(e) = sent {
                        self.cause = Some(Cause::DeviceFault { kind: e.kind() });
                    }
                    self.push_record(record)?;
                    bail!(
                        "the tracker lost the tip at frame {} (NCC score {score:.3} below {})",
                        self.rig.frame.info.index,
                        TrackerParams::default().lost_score
                    );
                }
            };
            let tip_px = update.measured.unwrap_or(update.filtered);
            record.tracked_px = Some(tip_px);
            record.score = Some(update.score);
            record.tracked_to_path_px = Some(distance_to_line(tip_px, from, to));
            if let Some(t) = record.true_px {
                record.tracking_error_px = Some(across_line(tip_px - t, from, to));
                record.tracking_error_euclidean_px = Some(tip_px.distance(&t));
            }
            let status = match self.status() {
                Ok(s) => s,
                Err(e) => {
                    // The device is gone or latched: stop (if it answers) before anything else.
                    let _ = self.arm.send(Command::Stop);
                    self.push_record(record)?;
                    return Err(e);
                }
            };
            if let Some(c) = compensator.as_mut() {
                self.z_offset_um += c.tell(update.score)?;
            }
            let tip_um = robot_from_image * tip_px;
            let predicted = tip_um + pending * self.dt_s;
            let u = match &mut servo {
                Servo::Proportional(p) => p.command(predicted, reference[(k + 1).min(last)].point),
                Servo::Predictive(mpc) => {
                    for (i, w) in window.iter_mut().enumerate() {
                        *w = reference[(k + 2 + i).min(last)].point;
                    }
                    mpc.set_previous_input(pending);
                    mpc.step(predicted, &window)?.u
                }
            };
            let dz = z_work + self.z_offset_um - status.position.z;
            let u_z = if dz.abs() <= z_deadband {
                0.0
            } else {
                (Z_GAIN_PER_S * dz).clamp(-Z_SPEED_UM_PER_S, Z_SPEED_UM_PER_S)
            };
            let command = Vector3::new(u.x, u.y, u_z);
            record.z_offset_um = self.z_offset_um;
            record.command = Some(command);
            let sent = self.send(Command::Velocity {
                velocity_um_per_s: command,
            });
            self.push_record(record)?;
            sent?;
            pending = u;
            if k % PROGRESS_EVERY == PROGRESS_EVERY - 1 {
                eprintln!("servo: frame {} of {}", k + 1, reference.len());
            }
        }
        self.leg_progress(current_leg);
        self.send(Command::Stop)?;
        for _ in 0..END_FRAMES {
            self.step()?;
            let record = self.record_now("end", None);
            self.push_record(record)?;
        }
        self.last_servo_frame = Some(self.rig.frame.clone());
        Ok(())
    }

    /// A progress line when a leg ends.
    fn leg_progress(&self, leg: Option<Leg>) {
        let Some(Leg::Segment(i)) = leg else { return };
        let values: Vec<f64> = self
            .records
            .iter()
            .filter(|r| r.segment == Some(i))
            .filter_map(|r| r.tracked_to_path_px)
            .collect();
        let truth: Vec<f64> = self
            .records
            .iter()
            .filter(|r| r.segment == Some(i))
            .filter_map(|r| r.tracking_error_px)
            .collect();
        eprintln!(
            "segment {}: {} frames, tracked tip to path mean {:.3} px{}",
            segment_name(i),
            values.len(),
            mean(&values).unwrap_or(f64::NAN),
            mean(&truth).map_or(String::new(), |m| format!(
                ", orthogonal tracking error mean {m:.3} px"
            ))
        );
    }

    /// The record of the frame just grabbed, with its ground truth.
    fn record_now(&self, phase: &'static str, segment: Option<usize>) -> FrameRecord {
        let truth = self.rig.truth.last_frame_tip();
        FrameRecord {
            frame: self.rig.frame.info.index,
            time_s: self.rig.frame.info.timestamp.as_secs_f64(),
            phase,
            segment,
            state: "tracking",
            true_px: truth.map(|t| t.tip_px),
            true_focus_offset_um: truth.map(|t| t.focus_offset_um),
            z_offset_um: self.z_offset_um,
            ..FrameRecord::default()
        }
    }

    fn push_record(&mut self, record: FrameRecord) -> Result<()> {
        self.trace.write(&record)?;
        self.records.push(record);
        Ok(())
    }

    /// After an early stop: make sure the tool is stopped, wait for it, lift it. Never fails:
    /// what could not be done is in the returned report.
    fn stop_and_lift(&mut self) -> Value {
        if self.last_servo_frame.is_none() && self.phase == "servo" {
            self.last_servo_frame = Some(self.rig.frame.clone());
        }
        let already = self
            .log
            .borrow()
            .last()
            .is_some_and(|c| c.command == Command::Stop && c.accepted);
        let stop_error = if already {
            None
        } else {
            self.arm.send(Command::Stop).err().map(|e| e.to_string())
        };
        for _ in 0..STOP_FRAMES {
            self.follow_after_stop("stop");
            match self.arm.status() {
                Ok(s) if s.moving => continue,
                _ => break,
            }
        }
        let lift = match self.arm.position() {
            Err(e) => json!({ "done": false, "error": format!("cannot read the position: {e}") }),
            Ok(from) => {
                let target = from + Vector3::new(0.0, 0.0, self.settings.lift_um);
                match self.arm.move_to(target, LIFT_SPEED_UM_PER_S) {
                    Err(e) => json!({ "done": false, "from_um": from.to_array(), "error": e.to_string() }),
                    Ok(()) => {
                        let mut moving = true;
                        for _ in 0..LIFT_FRAMES {
                            self.follow_after_stop("lift");
                            moving = self.arm.status().is_ok_and(|s| s.moving);
                            if !moving {
                                break;
                            }
                        }
                        let to = self.arm.position().ok();
                        let truth = self.rig.truth.last_frame_tip();
                        json!({
                            "done": !moving,
                            "from_um": from.to_array(),
                            "to_um": to.map(|p| p.to_array()),
                            "requested_um": self.settings.lift_um,
                            "true_focus_offset_um_after": truth.map(|t| t.focus_offset_um),
                        })
                    }
                }
            }
        };
        json!({ "stop_error": stop_error, "lift": lift })
    }

    /// One frame while stopping or lifting, traced; never fails.
    fn follow_after_stop(&mut self, phase: &'static str) {
        let tracked = match self.rig.step() {
            Ok(FollowStep::Tracked(u)) if u.state == TrackState::Tracking => u.measured,
            Ok(_) => None,
            Err(_) => {
                // The camera failed: let time pass so the device still moves.
                self.sim
                    .advance(std::time::Duration::from_nanos((self.dt_s * 1e9) as u64));
                None
            }
        };
        self.last_frame.set(Some(self.rig.frame.info.index));
        let mut record = self.record_now(phase, None);
        record.tracked_px = tracked;
        record.state = if tracked.is_some() { "tracking" } else { "lost" };
        // Tracing is best effort here: the stop matters more than the row.
        let _ = self.push_record(record);
    }
}

/// Runs `dfts`.
pub fn run(args: &DftsArgs) -> Result<()> {
    let wall = RealClock::new();
    let settings = Settings::from_args(args)?;
    let scene_args = SceneArgs {
        scene: args.sim.clone(),
        seed: args.seed,
        config: args.config.clone(),
    };
    let (scene, mut config) = load_config(&scene_args)?;
    if !matches!(scene, Scene::Dfts | Scene::Clutter) {
        bail!(
            "--sim {}: the DFTS workflow runs on the 5x scenes of the DFTS paper's rig, dfts or clutter",
            scene.name()
        );
    }
    config.manipulator.start_focus_offset_um = settings.start_offset_um;
    let um_per_px = config.um_per_px();
    let dof_um = config.depth_of_field_um();
    let (width, height) = (config.camera.width_px, config.camera.height_px);
    let margin = f64::from(TrackerParams::default().template_size_px) / 2.0;
    settings
        .path
        .check_fits_view(width, height, margin, PixelScale::new(um_per_px)?)?;
    let view_um = FieldOfView {
        width_um: um_per_px * f64::from(width),
        height_um: um_per_px * f64::from(height),
    };
    let dt_s = 1.0 / config.camera.fps;
    prepare_dir(&args.out, args.overwrite)?;

    let sim = Simulator::new(config, args.seed)?;
    let clock = sim.clock();
    let device = sim.manipulator();
    let limits = device.limits();
    let detector = detector_by_name("motion-cue", None, "steel", Some(um_per_px))?;
    // Keep the first (in-focus) template: its score then measures focus (depth compensation).
    let defaults = TrackerParams::default();
    let tracker_params = TrackerParams {
        refresh_score: defaults.lost_score,
        ..defaults
    };
    let rig = Rig {
        camera: sim.camera(),
        arm: Guarded::new(device, limits)?,
        truth: sim.ground_truth(),
        follower: TipFollower::new(detector, tracker_params),
        frame: Frame::new(1, 1, PixelFormat::Gray8)?,
        frames: 0,
        lost: 0,
        speed_um_per_s: view_um.width_um.min(view_um.height_um) / 2.0,
        approach_um: APPROACH_UM,
    };
    let last_frame = Rc::new(Cell::new(None));
    let log = Rc::new(RefCell::new(Vec::new()));
    let arm = Run::arm_for(&sim, &clock, &last_frame, &log, limits)?;
    let focus_drive = sim.focus();
    let trace = Trace::create(args.out.join("trace.csv"))?;
    let mut run = Run {
        settings: &settings,
        sim,
        rig,
        arm,
        clock,
        last_frame,
        log,
        focus_drive,
        um_per_px,
        dof_um,
        dt_s,
        view_um,
        trace,
        records: Vec::new(),
        report: serde_json::Map::new(),
        phase: "detect",
        cause: None,
        segments: Vec::new(),
        last_servo_frame: None,
        z_offset_um: 0.0,
    };

    let result = (|| -> Result<()> {
        run.phase = "detect";
        let (tip, towards_tip) = run.detect()?;
        run.phase = "focus";
        let z_work = run.focus(tip, towards_tip)?;
        run.phase = "calibrate";
        let calibration = run.calibrate()?;
        run.phase = "servo";
        run.servo(&calibration, z_work)
    })();
    let stop = match &result {
        Ok(()) => Value::Null,
        Err(e) => {
            let reason = format!("{e:#}");
            eprintln!("stopping during {}: {reason}", run.phase);
            if run.cause.is_none() {
                // An error raised elsewhere (e.g. inside calibration's rig loop) may still be a
                // device fault.
                run.cause = match run.arm.status() {
                    Ok(s) => s.fault.map(|kind| Cause::DeviceFault { kind }),
                    Err(e) => Some(Cause::DeviceFault { kind: e.kind() }),
                };
            }
            let safety = run.stop_and_lift();
            let (kind, detail) = match &run.cause {
                Some(Cause::LostTip { frame, score }) => {
                    ("lost_tip", json!({ "frame": frame, "score": score }))
                }
                Some(Cause::DeviceFault { kind }) => ("device_fault", json!({ "fault": kind })),
                None => ("error", Value::Null),
            };
            json!({
                "phase": run.phase,
                "kind": kind,
                "detail": detail,
                "reason": reason,
                "stop_error": safety["stop_error"],
                "lift": safety["lift"],
            })
        }
    };
    let outcome = if result.is_ok() { "completed" } else { "stopped" };
    write_outputs(&mut run, args, scene, &stop, outcome, wall.now().as_secs_f64())?;
    if result.is_err() {
        let lift = &stop["lift"];
        let safety = match (stop["stop_error"].as_str(), lift["done"] == true) {
            (None, true) => format!("motion stopped, tool lifted {} µm", settings.lift_um),
            (None, false) => format!(
                "motion stopped, but the tool could not be lifted ({})",
                lift["error"].as_str().unwrap_or("the lift did not finish")
            ),
            (Some(e), _) => format!("neither stop nor lift reached the manipulator ({e}): check it by hand"),
        };
        bail!(
            "dfts stopped during {}: {}; {safety}; report written to {}",
            run.phase,
            stop["reason"].as_str().unwrap_or_default(),
            args.out.display()
        );
    }
    Ok(())
}
