//! `focus`: ROI-specific self-focusing (DFTS §III-C) on a rig, and choosing the in-focus plane
//! of a z-stack already taken.
//!
//! On a rig: detect the tip (the motion cue while the tool makes a sideways square, else the
//! geometric detector on the frame at rest), put a small region of interest on it (a quarter
//! of its side ahead of a steel tip, so the rising shank does not pull the focus below the
//! apex; centred on a glass tip), then let the search move the tool's z: `bracket` (coarse
//! bracket, then a fitted focus curve; for glass, the dip between the halos) or `dfts` (the
//! paper's Table I). The report gives every sample, moves, travel, the time the moves would
//! take at the configured speed, and (ground truth) the start and final distance from focus.

use mm_control::{
    choose_plane, BracketFitParams, BracketFitSearch, CurveShape, DftsLoop, DftsParams, DftsSearch,
    FocusOutcome, FocusSearch, FocusStep, StopReason, ToolOptics, MIN_PEAK_PROMINENCE,
};
use mm_core::{Frame, ImageView, Point2, Point3, Px, Vector2, Vector3};
use mm_rig::{Camera, Focus, Manipulator};
use mm_vision::focus::FocusMeasureKind;
use mm_vision::geometric::GeometricDetector;
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector};
use serde::{Deserialize, Serialize};

use crate::config::{positive, ConfigError};
use crate::dfts::FocusStrategy;
use crate::event::{Ending, Phase};
use crate::follow::ToolKind;
use crate::run::{Abort, Run};

/// Side of the region of interest, px.
const ROI_SIDE_PX: u32 = 24;
/// A steel tip's ROI sits this many sides ahead of the tip.
const ROI_AHEAD_SIDES: f64 = 0.25;
/// The motion cue's sideways square: leg, as a share of the view's smaller side.
const CUE_LEG_SHARE_OF_VIEW: f64 = 0.13;
/// Seconds per leg of the sideways square.
const CUE_SECONDS_PER_LEG: f64 = 1.5;
/// The search may range this many depths of field either side of the start.
const RANGE_DOF: f64 = 12.0;
/// Latency and settling charged per move in the reported time, s.
const OVERHEAD_SECS_PER_MOVE: f64 = 0.1;
/// DFTS Table I: step and tolerance (grey levels² of σ_hist) and an iteration cap.
const DFTS_STEP_UM: f64 = 25.0;
const DFTS_TOL: f64 = 3.0;
const DFTS_MAX_ITERATIONS: u32 = 60;
/// Frames allowed for one move.
const MAX_MOVE_FRAMES: u32 = 20_000;
/// The search moves at most this fast, µm/s (the reported time uses the config's speed).
const SEARCH_SPEED_UM_PER_S: f64 = 1000.0;

/// A focus measure, by the name the config uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Measure {
    /// DFTS σ_hist.
    HistogramVariance,
    /// Normalised variance.
    NormalizedVariance,
    /// Tenengrad (Sobel energy).
    Tenengrad,
    /// Brenner's gradient.
    Brenner,
    /// Variance of the Laplacian.
    LaplacianVariance,
}

impl From<Measure> for FocusMeasureKind {
    fn from(m: Measure) -> Self {
        match m {
            Measure::HistogramVariance => FocusMeasureKind::HistogramVariance,
            Measure::NormalizedVariance => FocusMeasureKind::NormalizedVariance,
            Measure::Tenengrad => FocusMeasureKind::Tenengrad,
            Measure::Brenner => FocusMeasureKind::Brenner,
            Measure::LaplacianVariance => FocusMeasureKind::LaplacianVariance,
        }
    }
}

/// `focus`'s configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FocusConfig {
    /// The search (bracket).
    pub strategy: FocusStrategy,
    /// The focus measure (tenengrad).
    pub measure: Measure,
    /// The tool (default: the rig's).
    pub tool: Option<ToolKind>,
    /// Speed the reported time is computed at, µm/s (the DFTS paper: 125).
    pub speed_um_per_s: f64,
}

impl Default for FocusConfig {
    fn default() -> Self {
        Self {
            strategy: FocusStrategy::Bracket,
            measure: Measure::Tenengrad,
            tool: None,
            speed_um_per_s: 125.0,
        }
    }
}

/// One sample of the search.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Sample {
    /// Tool height, µm.
    pub z_um: f64,
    /// Focus score.
    pub score: f64,
}

/// The region scored.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Roi {
    /// Left column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Side, px.
    pub side: u32,
}

/// Ground truth of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FocusTruth {
    /// Distance from focus before, µm.
    pub start_focus_offset_um: Option<f64>,
    /// After, µm.
    pub final_focus_offset_um: Option<f64>,
    /// Whether it ended within half the depth of field.
    pub within_half_depth_of_field: Option<bool>,
}

/// What `focus` measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FocusReport {
    /// Where the frames came from.
    pub source: String,
    /// The config run.
    pub config: FocusConfig,
    /// The search's name.
    pub strategy: Option<&'static str>,
    /// The measure's name.
    pub measure: Option<&'static str>,
    /// The detector that found the tip.
    pub detector: Option<&'static str>,
    /// The region scored.
    pub roi_px: Option<Roi>,
    /// Depth of field, µm.
    pub depth_of_field_um: Option<f64>,
    /// Moves.
    pub moves: u32,
    /// Travel, µm.
    pub travel_um: f64,
    /// The time the moves take at the configured speed plus an overhead per move, s.
    pub time_s_at_speed: Option<f64>,
    /// Overhead charged per move, s.
    pub overhead_s_per_move: f64,
    /// Where the search ended, µm.
    pub final_z_um: Option<f64>,
    /// Why it ended.
    pub stop_reason: Option<String>,
    /// Every sample.
    pub samples: Vec<Sample>,
    /// Ground truth.
    pub truth: FocusTruth,
    /// How the run ended.
    pub ending: Ending,
    /// What the figures mean.
    pub notes: &'static str,
    /// The frame before the search.
    #[serde(skip)]
    pub start_frame: Option<Frame>,
    /// The frame after.
    #[serde(skip)]
    pub final_frame: Option<Frame>,
}

const NOTES: &str = "time_s_at_speed: travel at the configured speed plus overhead per move (the simulator moves faster to save time); truth: simulator ground truth, evaluation only";

fn optics(tool: ToolKind) -> ToolOptics {
    match tool {
        ToolKind::Steel => ToolOptics::Opaque,
        ToolKind::Glass => ToolOptics::Phase,
    }
}

/// `frame` as 8-bit grey in the reused buffer `luma`.
fn grey_view<'a>(frame: &Frame, luma: &'a mut Vec<u8>) -> Result<ImageView<'a, u8>, Abort> {
    frame.luma8_into(luma);
    Ok(ImageView::from_slice(luma, frame.width(), frame.height(), 1)?)
}

/// The ROI's top-left corner for a tip and the direction towards it.
fn roi_at(tip: Point2<Px>, towards_tip: Vector2<Px>, ahead_px: f64, width: u32, height: u32) -> (u32, u32) {
    let side = f64::from(ROI_SIDE_PX);
    let (w, h) = (f64::from(width), f64::from(height));
    let x = (tip.x + ahead_px * towards_tip.x - side / 2.0)
        .round()
        .clamp(0.0, w - side) as u32;
    let y = (tip.y + ahead_px * towards_tip.y - side / 2.0)
        .round()
        .clamp(0.0, h - side) as u32;
    (x, y)
}

/// Runs `focus` on the rig: brings the tool tip to the focal plane by moving the tool.
pub fn run_focus<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &FocusConfig,
) -> Result<FocusReport, ConfigError> {
    positive("speed_um_per_s", config.speed_um_per_s)?;
    let mut report = FocusReport {
        source: run.rig().info().source.clone(),
        config: config.clone(),
        strategy: None,
        measure: None,
        detector: None,
        roi_px: None,
        depth_of_field_um: run.rig().info().depth_of_field_um,
        moves: 0,
        travel_um: 0.0,
        time_s_at_speed: None,
        overhead_s_per_move: OVERHEAD_SECS_PER_MOVE,
        final_z_um: None,
        stop_reason: None,
        samples: Vec::new(),
        truth: FocusTruth::default(),
        ending: Ending::Completed,
        notes: NOTES,
        start_frame: None,
        final_frame: None,
    };
    let result = body(run, config, &mut report);
    report.ending = run.finish(result);
    Ok(report)
}

fn body<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &FocusConfig,
    report: &mut FocusReport,
) -> Result<(), Abort> {
    let info = run.rig().info().clone();
    let (Some(um_per_px), Some(dof_um)) = (info.um_per_px, info.depth_of_field_um) else {
        return Err(Abort::failed(
            "self-focus needs the rig's pixel size and depth of field",
        ));
    };
    let tool = config.tool.unwrap_or(info.tool);
    let format = run.rig().camera().format();
    let view_um = um_per_px * f64::from(format.width.min(format.height));
    run.speed_um_per_s = run.limits().max_speed_um_per_s.min(SEARCH_SPEED_UM_PER_S);
    run.set_phase(Phase::Detect);
    // The motion cue needs a tool darker than the background.
    let cue = match tool {
        ToolKind::Glass => None,
        ToolKind::Steel => motion_cue(run, CUE_LEG_SHARE_OF_VIEW * view_um, um_per_px)?,
    };
    let (tip, towards_tip, detector) = match cue {
        Some((tip, dir)) => (tip, dir, "motion-cue"),
        None => {
            run.settle(MAX_MOVE_FRAMES)?;
            let mut geometric = GeometricDetector::new(tool.geometric_params())?;
            let Some(d) = geometric.detect(&run.frame)? else {
                return Err(Abort::lost_tip(format!(
                    "neither the motion cue nor the geometric detector found the tip in {}",
                    info.source
                )));
            };
            (d.tip, Vector2::new(-d.axis.x, -d.axis.y), "geometric")
        }
    };
    report.detector = Some(detector);
    let ahead = match tool {
        ToolKind::Glass => 0.0,
        ToolKind::Steel => ROI_AHEAD_SIDES * f64::from(ROI_SIDE_PX),
    };
    let (x0, y0) = roi_at(tip, towards_tip, ahead, run.frame.width(), run.frame.height());
    report.roi_px = Some(Roi {
        x: x0,
        y: y0,
        side: ROI_SIDE_PX,
    });
    report.start_frame = Some(run.frame.clone());
    report.truth.start_focus_offset_um = run.true_tip().and_then(|t| t.focus_offset_um);
    let start = run.position()?;
    run.set_phase(Phase::Focus);
    let mut search: Box<dyn FocusSearch> = match config.strategy {
        FocusStrategy::Bracket => {
            let range = RANGE_DOF * dof_um;
            let params =
                BracketFitParams::for_depth_of_field(dof_um, start.z - range, start.z + range, optics(tool))?;
            Box::new(BracketFitSearch::new(params, start.z)?)
        }
        FocusStrategy::Dfts => Box::new(DftsSearch::new(
            DftsParams {
                step_um: DFTS_STEP_UM,
                tol: DFTS_TOL,
                max_iterations: DFTS_MAX_ITERATIONS,
                loop_test: DftsLoop::ChangeAtLeastTol,
            },
            start.z,
        )?),
    };
    report.strategy = Some(search.name());
    let mut measure = FocusMeasureKind::from(config.measure).build();
    report.measure = Some(measure.name());
    let mut luma = Vec::new();
    let outcome: FocusOutcome = loop {
        let roi = grey_view(&run.frame, &mut luma)?.sub(x0, y0, ROI_SIDE_PX, ROI_SIDE_PX)?;
        match search.tell(measure.score(roi)?)? {
            FocusStep::MoveTo { z_um } => {
                let here = run.position()?;
                run.move_at(Point3::new(here.x, here.y, z_um), run.speed_um_per_s)?;
                run.settle(MAX_MOVE_FRAMES)?;
            }
            FocusStep::Done(outcome) => break outcome,
        }
    };
    report.final_frame = Some(run.frame.clone());
    let final_dz = run.true_tip().and_then(|t| t.focus_offset_um);
    report.truth.final_focus_offset_um = final_dz;
    report.truth.within_half_depth_of_field = final_dz.map(|d| d.abs() <= dof_um / 2.0);
    report.moves = outcome.cost.moves;
    report.travel_um = outcome.cost.travel_um;
    report.time_s_at_speed = Some(
        outcome
            .cost
            .time_secs(config.speed_um_per_s, OVERHEAD_SECS_PER_MOVE)?,
    );
    report.final_z_um = Some(outcome.z_um);
    report.stop_reason = Some(format!("{:?}", outcome.reason));
    report.samples = search
        .samples()
        .iter()
        .map(|s| Sample {
            z_um: s.z_um,
            score: s.score,
        })
        .collect();
    if outcome.reason == StopReason::NoPeak {
        let scores = report.samples.iter().map(|s| s.score);
        let lowest = scores.clone().fold(f64::INFINITY, f64::min);
        let best = scores.fold(f64::NEG_INFINITY, f64::max);
        return Err(Abort::failed(format!(
            "no focus found: over the {} heights searched the best score ({best:.4}) is less \
             than {MIN_PEAK_PROMINENCE} times the lowest ({lowest:.4}): the tool is beyond the \
             range searched, or the region of interest holds no tool",
            report.samples.len()
        )));
    }
    Ok(())
}

/// A tip and the direction towards it from the shank, px.
type TipAndDirection = (Point2<Px>, Vector2<Px>);

/// The motion cue during a sideways square: the tip and the direction towards it.
fn motion_cue<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    leg_um: f64,
    um_per_px: f64,
) -> Result<Option<TipAndDirection>, Abort> {
    let mut detector = MotionCueDetector::new(MotionCueConfig::for_pixel_size(um_per_px)?)?;
    let mut luma = Vec::new();
    run.grab()?;
    let time = run.frame.info.timestamp;
    detector.push(&grey_view(&run.frame, &mut luma)?, time)?;
    let speed = leg_um / CUE_SECONDS_PER_LEG;
    let mut found = None;
    'legs: for (x, y) in [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)] {
        let here = run.position()?;
        run.move_at(here + Vector3::new(x * leg_um, y * leg_um, 0.0), speed)?;
        for _ in 0..MAX_MOVE_FRAMES {
            run.grab()?;
            let time = run.frame.info.timestamp;
            let estimate = detector.push(&grey_view(&run.frame, &mut luma)?, time)?;
            if let (Some(d), Some(dir)) = (estimate.consensus, detector.diagnostics().tip_direction) {
                found = Some((d.position, dir));
                break 'legs;
            }
            if !run.status()?.moving {
                break;
            }
        }
    }
    run.send(mm_rig::Command::Stop)?;
    run.settle(MAX_MOVE_FRAMES)?;
    Ok(found)
}

/// The in-focus plane of a z-stack.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StackChoice {
    /// The plane chosen, from 0.
    pub plane: usize,
    /// `peak`, `dip (…)` for a phase object, or `flat` when no plane stands out (not a focus).
    pub shape: String,
    /// The measure's name.
    pub measure: &'static str,
    /// The tip the region was centred on, px.
    pub tip_px: Point2<Px>,
    /// The region.
    pub roi_px: Roi,
    /// Each plane's score.
    pub scores: Vec<f64>,
}

/// Chooses the in-focus plane of `planes` (in order of height) for `tool`: the geometric
/// detector finds the tip in the first, a `roi_side_px` region centred on it is scored with
/// `measure` on every plane, and the curve's peak (or a phase object's dip) is taken.
pub fn choose_stack_plane(
    planes: &[Frame],
    tool: ToolKind,
    measure: Measure,
    roi_side_px: u32,
) -> Result<StackChoice, Abort> {
    let Some(first) = planes.first() else {
        return Err(Abort::failed("the stack has no planes"));
    };
    let mut geometric = GeometricDetector::new(tool.geometric_params())?;
    let Some(d) = geometric.detect(first)? else {
        return Err(Abort::lost_tip(
            "the geometric detector found no tip in the first plane",
        ));
    };
    let side = roi_side_px;
    if side < 8 || side > first.width().min(first.height()) {
        return Err(Abort::failed(format!(
            "roi_px must be between 8 and the image's smaller side, not {side}"
        )));
    }
    let half = f64::from(side) / 2.0;
    let x0 = (d.tip.x - half)
        .round()
        .clamp(0.0, f64::from(first.width() - side)) as u32;
    let y0 = (d.tip.y - half)
        .round()
        .clamp(0.0, f64::from(first.height() - side)) as u32;
    let mut measure_fn = FocusMeasureKind::from(measure).build();
    let mut luma = Vec::new();
    let mut scores = Vec::with_capacity(planes.len());
    for frame in planes {
        scores.push(measure_fn.score(grey_view(frame, &mut luma)?.sub(x0, y0, side, side)?)?);
    }
    let choice = choose_plane(&scores, optics(tool))?;
    let shape = match choice.shape {
        CurveShape::Peak => "peak".to_owned(),
        CurveShape::Dip(d) => format!("dip ({d:?})"),
        CurveShape::Flat => "flat".to_owned(),
    };
    Ok(StackChoice {
        plane: choice.index,
        shape,
        measure: measure_fn.name(),
        tip_px: d.tip,
        roi_px: Roi { x: x0, y: y0, side },
        scores,
    })
}
