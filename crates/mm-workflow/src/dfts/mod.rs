//! `dfts`: the Detect-Focus-Track-Servo workflow (the DFTS paper §III), driving the tool tip
//! along a user's path.
//!
//! ## Steps
//! 1. **Detect** (§III-B): the tip starts off the focal plane, blurred; the tool makes a small
//!    sideways square while the motion cue localises the tip and the direction towards it
//!    (the geometric detector on the frame at rest when the cue finds no consensus).
//! 2. **Focus** (§III-C): a 24 px region of interest a quarter of its side ahead of the tip;
//!    the self-focus search moves the tool's z (`bracket`: bracket then fitted curve on
//!    tenengrad; `dfts`: the paper's Table I on the histogram variance). The height it ends at
//!    is the working plane.
//! 3. **Calibrate**: a fresh follower (motion cue + NCC tracker) cuts its template on the
//!    focused tip during a small seeking square, then the 4x4 rectangle gives an affine
//!    `robot_from_image` ([`crate::calibrate::affine_calibration`]). The tracker keeps that
//!    in-focus template from then on, so its score measures focus.
//! 4. **Track-servo** (§III-D, [`servo`]): every camera frame the tracked tip goes to robot µm
//!    through the calibration; the servo commands a velocity towards the reference — the
//!    paper's proportional visual servo or eq. 14 MPC — with one frame of latency compensated;
//!    the depth compensator nudges z from the template's NCC score, concurrently. The
//!    reference is a transit from the tip to the path's first vertex, then each segment with a
//!    trapezoidal speed profile that starts and ends at rest, holding at each end.
//!
//! ## Safety
//! During the servo the guard is tightened to a box around the path (±50 µm in x, y; z within
//! the depth compensator's reach, plus the lift, plus 50 µm), so a velocity command that is
//! never renewed ends on the box. A frame whose tracker result is lost ends the servo before
//! any command is sent for it; the run's safe exit then sends Stop and lifts the tool
//! `lift_um`.

pub mod path;
pub mod report;
pub mod servo;

use mm_calib::PixelScale;
use mm_control::{
    BracketFitParams, BracketFitSearch, DftsLoop, DftsParams, DftsSearch, FocusSearch, FocusStep, StopReason,
    ToolOptics, MIN_PEAK_PROMINENCE,
};
use mm_core::{ImageView, Point2, Point3, Px, Vector2, Vector3};
use mm_rig::{Camera, Command, Focus, Manipulator};
use mm_vision::focus::FocusMeasureKind;
use mm_vision::geometric::GeometricDetector;
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector};
use mm_vision::tracker::TrackerParams;
use serde::{Deserialize, Serialize};

pub use path::{DftsPath, Vertices};
pub use report::DftsReport;

use self::report::{CalibrationReport, DetectReport, DetectTruth, FocusReport, FocusTruth, Roi};
use crate::calibrate::{affine_calibration, field_of_view, AffineCalibrationParams};
use crate::config::{positive, within, ConfigError};
use crate::event::{Ending, Phase};
use crate::follow::{DetectorKind, FollowerSpec, ToolKind};
use crate::run::{Abort, Run, SafeExitPlan};
use crate::servo::PathController;

/// Self-focus: side of the region of interest, px, and how far ahead of the tip it sits (in
/// sides), so the rising shank does not pull the focus below the apex.
const ROI_SIDE_PX: u32 = 24;
const ROI_AHEAD_SIDES: f64 = 0.25;
/// The motion cue's sideways square: leg and speed in pixels (300 µm at ≈ 150 µm/s on the 5x
/// rig), at most this many squares: the tip 375 µm off focus is a faint blur, and faster moves
/// or a single square leave some seeds without a consensus.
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
/// Calibration (fewer settling frames than `dissect`: the 5x rig settles within a few).
const CALIBRATION: AffineCalibrationParams = AffineCalibrationParams {
    step_um: 50.0,
    settle_frames: 10,
    average_frames: 5,
    approach_um: 5.0,
};
/// Lifting after an early stop, µm/s.
const LIFT_SPEED_UM_PER_S: f64 = 200.0;

/// The self-focus search.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FocusStrategy {
    /// Coarse bracket, then a fitted focus curve, on tenengrad.
    Bracket,
    /// The DFTS paper's Table I on the histogram variance.
    Dfts,
}

/// Depth compensation from the template's score while moving.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthCompensation {
    /// The paper's rule: step towards the better score.
    Step,
    /// Dither and follow the gradient.
    Dither,
    /// None.
    None,
}

/// `dfts`'s configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DftsConfig {
    /// The servo (pservo: the paper's proportional visual servo).
    pub controller: PathController,
    /// Path speed along the segments, µm/s (25).
    pub speed_um_per_s: f64,
    /// Gain of the proportional servo, 1/s (10).
    pub gain_per_s: f64,
    /// MPC horizon, control periods (20).
    pub horizon: usize,
    /// The self-focus search (bracket).
    pub focus: FocusStrategy,
    /// Depth compensation while moving (step).
    pub depth_compensation: DepthCompensation,
    /// On an early stop, lift the tool this far, µm (100).
    pub lift_um: f64,
}

impl Default for DftsConfig {
    fn default() -> Self {
        Self {
            controller: PathController::Pservo,
            speed_um_per_s: 25.0,
            gain_per_s: 10.0,
            horizon: 20,
            focus: FocusStrategy::Bracket,
            depth_compensation: DepthCompensation::Step,
            lift_um: 100.0,
        }
    }
}

impl DftsConfig {
    /// Checks every key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("speed_um_per_s", self.speed_um_per_s)?;
        positive("gain_per_s", self.gain_per_s)?;
        within("horizon", self.horizon, 1, mm_control::mpc::MAX_HORIZON)?;
        positive("lift_um", self.lift_um)?;
        Ok(())
    }
}

/// The tracker's template margin: a path vertex must lie this far inside the view, px.
pub fn template_margin_px() -> f64 {
    f64::from(TrackerParams::default().template_size_px) / 2.0
}

/// Runs `dfts` along `path`.
pub fn run_dfts<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &DftsConfig,
    path: &DftsPath,
) -> Result<DftsReport, ConfigError> {
    config.validate()?;
    let info = run.rig().info().clone();
    let Some(um_per_px) = info.um_per_px else {
        return Err(ConfigError::new(
            "um_per_px",
            "the DFTS workflow needs the rig's pixel size",
        ));
    };
    let format = run.rig().camera().format();
    let scale = PixelScale::new(um_per_px).map_err(|e| ConfigError::new("um_per_px", e.to_string()))?;
    path.check_fits_view(format.width, format.height, template_margin_px(), scale)?;
    let wall = mm_core::RealClock::new();
    let started = mm_core::Clock::now(&wall);
    let mut report = DftsReport::new(run, config, path, um_per_px);
    let result = body(run, config, path, um_per_px, &mut report);
    let ending = run.finish_with(result, &mut |run, step, lifting| {
        servo::exit_row(run, &mut report, step, lifting)
    });
    report.ending = ending;
    report.conclude(
        run,
        mm_core::Clock::now(&wall).saturating_since(started).as_secs_f64(),
    );
    Ok(report)
}

fn body<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &DftsConfig,
    path: &DftsPath,
    um_per_px: f64,
    report: &mut DftsReport,
) -> Result<(), Abort> {
    run.set_safe_exit(SafeExitPlan {
        clear_z_um: None,
        min_lift_um: config.lift_um,
        lift_speed_um_per_s: LIFT_SPEED_UM_PER_S,
    });
    run.set_phase(Phase::Detect);
    let (tip, towards_tip) = detect(run, um_per_px, report)?;
    run.set_phase(Phase::Focus);
    let z_work = focus(run, config, tip, towards_tip, report)?;
    run.set_phase(Phase::Calibrate);
    // Keep the first (in-focus) template: its score then measures focus (depth compensation).
    run.start_follower(
        FollowerSpec {
            detector: DetectorKind::MotionCue,
            tool: ToolKind::Steel,
            um_per_px: Some(um_per_px),
            keep_first_template: true,
        },
        None,
    )?;
    let start = run.position()?;
    let first_frame = run.frames();
    let (calibration, visit) = affine_calibration(run, start, CALIBRATION)?;
    run.move_to(start)?;
    report.calibration = Some(CalibrationReport {
        method: calibration.method.clone(),
        points: visit.points.len(),
        points_lost: visit.lost_points,
        residual_um: mm_calib::ErrorStats::from_errors(&calibration.errors_um).ok(),
        measured_um_per_px: calibration.measured_um_per_px(),
        frames: run.frames() - first_frame,
        frames_lost: run.frames_lost(),
    });
    run.info(format!(
        "calibrate: {} points ({} lost), residual mean {:.3} µm, {:.3} µm/px",
        visit.points.len(),
        visit.lost_points,
        calibration.stats.mean,
        calibration.measured_um_per_px()
    ));
    servo::servo(run, config, path, &calibration, z_work, report)
}

fn grey<'a>(frame: &mm_core::Frame, luma: &'a mut Vec<u8>) -> Result<ImageView<'a, u8>, Abort> {
    frame.luma8_into(luma);
    Ok(ImageView::from_slice(luma, frame.width(), frame.height(), 1)?)
}

/// Step 1: the motion cue while the tool moves around a small square (repeated until its
/// estimates agree, as §V-C suggests); when the blurred tip gives no consensus, the geometric
/// detector on the frame at rest. The tip and the direction to it.
fn detect<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    um_per_px: f64,
    report: &mut DftsReport,
) -> Result<(Point2<Px>, Vector2<Px>), Abort> {
    let dt_s = run.frame_interval_s();
    let mut cue = MotionCueDetector::new(MotionCueConfig::for_pixel_size(um_per_px)?)?;
    let mut luma = Vec::new();
    let first_frame = run.frames();
    run.grab()?;
    let time = run.frame.info.timestamp;
    cue.push(&grey(&run.frame, &mut luma)?, time)?;
    let leg_um = CUE_LEG_PX * um_per_px;
    let speed = CUE_PX_PER_FRAME * um_per_px / dt_s;
    let mut found = None;
    let legs = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)];
    'legs: for (x, y) in legs.repeat(CUE_SQUARES) {
        let here = run.position()?;
        run.move_at(here + Vector3::new(x * leg_um, y * leg_um, 0.0), speed)?;
        for _ in 0..MAX_MOVE_FRAMES {
            run.grab()?;
            let moving = run.status()?.moving;
            let time = run.frame.info.timestamp;
            let estimate = cue.push(&grey(&run.frame, &mut luma)?, time)?;
            if let Some(d) = estimate.consensus {
                let truth = run.true_tip().map(|t| t.image_px);
                found = Some((d.position, cue.diagnostics().tip_direction, truth));
                break 'legs;
            }
            if !moving {
                break;
            }
        }
    }
    run.send(Command::Stop)?;
    run.settle(MAX_MOVE_FRAMES)?;
    let (detector, tip, towards_tip, truth) = match found {
        Some((tip, direction, truth)) => ("motion-cue", tip, direction, truth),
        None => {
            let mut geometric = GeometricDetector::new(ToolKind::Steel.geometric_params())?;
            let Some(d) = geometric.detect(&run.frame)? else {
                return Err(Abort::lost_tip(format!(
                    "neither the motion cue ({CUE_SQUARES} squares of {leg_um:.0} µm) nor the geometric \
                     detector found the tip"
                )));
            };
            let truth = run.true_tip().map(|t| t.image_px);
            (
                "geometric",
                d.tip,
                Some(Vector2::new(-d.axis.x, -d.axis.y)),
                truth,
            )
        }
    };
    let error_px = truth.map(|t| t.distance(&tip));
    let frames = run.frames() - first_frame;
    run.info(format!(
        "detect: {detector} found the tip at ({:.1}, {:.1}) px after {frames} frames{}",
        tip.x,
        tip.y,
        error_px.map_or(String::new(), |e| format!(" ({e:.1} px from the true tip)"))
    ));
    report.detect = Some(DetectReport {
        detector,
        tip_px: tip,
        frames,
        tip_direction_known: towards_tip.is_some(),
        truth: DetectTruth {
            error_px,
            focus_offset_um: run.true_tip().and_then(|t| t.focus_offset_um),
        },
    });
    // Without a direction the ROI is centred on the tip.
    Ok((tip, towards_tip.unwrap_or(Vector2::zero())))
}

/// Step 2: ROI-specific self-focus; returns the working plane (robot z).
fn focus<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &DftsConfig,
    tip: Point2<Px>,
    towards_tip: Vector2<Px>,
    report: &mut DftsReport,
) -> Result<f64, Abort> {
    let Some(dof_um) = run.rig().info().depth_of_field_um else {
        return Err(Abort::failed("the rig's depth of field is unknown"));
    };
    let side = f64::from(ROI_SIDE_PX);
    let (w, h) = (f64::from(run.frame.width()), f64::from(run.frame.height()));
    let ahead = ROI_AHEAD_SIDES * side;
    let x0 = (tip.x + ahead * towards_tip.x - side / 2.0)
        .round()
        .clamp(0.0, w - side) as u32;
    let y0 = (tip.y + ahead * towards_tip.y - side / 2.0)
        .round()
        .clamp(0.0, h - side) as u32;
    let start = run.position()?;
    let start_offset = run.true_tip().and_then(|t| t.focus_offset_um);
    let (mut search, measure): (Box<dyn FocusSearch>, FocusMeasureKind) = match config.focus {
        FocusStrategy::Dfts => (
            Box::new(DftsSearch::new(
                DftsParams {
                    step_um: DFTS_STEP_UM,
                    tol: DFTS_TOL,
                    max_iterations: DFTS_MAX_ITERATIONS,
                    loop_test: DftsLoop::ChangeAtLeastTol,
                },
                start.z,
            )?),
            FocusMeasureKind::HistogramVariance,
        ),
        FocusStrategy::Bracket => {
            let range = RANGE_DOF * dof_um;
            let params = BracketFitParams::for_depth_of_field(
                dof_um,
                start.z - range,
                start.z + range,
                ToolOptics::Opaque,
            )?;
            (
                Box::new(BracketFitSearch::new(params, start.z)?),
                FocusMeasureKind::Tenengrad,
            )
        }
    };
    let mut measure = measure.build();
    let speed = FOCUS_SPEED_UM_PER_S.min(run.limits().max_speed_um_per_s);
    let mut luma = Vec::new();
    let outcome = loop {
        let score = {
            let roi = grey(&run.frame, &mut luma)?.sub(x0, y0, ROI_SIDE_PX, ROI_SIDE_PX)?;
            measure.score(roi)?
        };
        match search.tell(score)? {
            FocusStep::MoveTo { z_um } => {
                let here = run.position()?;
                run.move_at(Point3::new(here.x, here.y, z_um), speed)?;
                run.settle(MAX_MOVE_FRAMES)?;
            }
            FocusStep::Done(outcome) => break outcome,
        }
    };
    let final_offset = run.true_tip().and_then(|t| t.focus_offset_um);
    let z_work = run.position()?.z;
    run.info(format!(
        "focus: {} on {}: {} moves, {:.0} µm travel; tip {} → {} µm from focus (depth of field {dof_um:.1} µm)",
        search.name(),
        measure.name(),
        outcome.cost.moves,
        outcome.cost.travel_um,
        start_offset.map_or("?".into(), |d| format!("{d:.1}")),
        final_offset.map_or("?".into(), |d| format!("{d:.1}")),
    ));
    report.focus = Some(FocusReport {
        strategy: search.name(),
        measure: measure.name(),
        roi_px: Roi {
            x: x0,
            y: y0,
            side: ROI_SIDE_PX,
        },
        moves: outcome.cost.moves,
        travel_um: outcome.cost.travel_um,
        stop_reason: format!("{:?}", outcome.reason),
        working_plane_z_um: z_work,
        truth: FocusTruth {
            start_focus_offset_um: start_offset,
            final_focus_offset_um: final_offset,
            within_half_depth_of_field: final_offset.map(|d| d.abs() <= dof_um / 2.0),
        },
    });
    if outcome.reason == StopReason::NoPeak {
        return Err(Abort::failed(format!(
            "self-focus found no focus: the best score is less than {MIN_PEAK_PROMINENCE} times \
             the lowest over the heights searched (the tool beyond the range, or not in the \
             region of interest)"
        )));
    }
    Ok(z_work)
}

impl DftsReport {
    fn new<C: Camera, M: Manipulator, F: Focus>(
        run: &Run<'_, C, M, F>,
        config: &DftsConfig,
        path: &DftsPath,
        um_per_px: f64,
    ) -> Self {
        let info = run.rig().info();
        Self {
            source: info.source.clone(),
            path: path.summary(),
            config: config.clone(),
            um_per_px_nominal: um_per_px,
            depth_of_field_um: info.depth_of_field_um,
            fps: 1.0 / run.frame_interval_s(),
            detect: None,
            focus: None,
            calibration: None,
            servo: None,
            segments: Vec::new(),
            overall: None,
            paper_fig11_mean_orthogonal_px: report::PAPER_FIG11_PX,
            frames: report::FrameCounts::default(),
            time_s: report::Times::default(),
            loop_time: None,
            ending: Ending::Completed,
            notes: report::NOTES,
            records: Vec::new(),
            drawn: Vec::new(),
            last_servo_frame: None,
        }
    }
}

/// The field of view, for callers that check a path before the run.
pub fn view_um<C: Camera, M: Manipulator, F: Focus>(
    run: &Run<'_, C, M, F>,
) -> Result<mm_calib::FieldOfView, Abort> {
    Ok(field_of_view(run)?.0)
}
