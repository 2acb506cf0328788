//! What `dfts` reports: per step what it found, per segment the orthogonal errors as the DFTS
//! paper's Fig. 11, and how the run ended.

use mm_calib::ErrorStats;
use mm_core::{Frame, Point2, Px, Um};
use mm_rig::{Camera, Focus, Manipulator};
use serde::Serialize;

use super::path::PathSummary;
use super::DftsConfig;
use crate::event::Ending;
use crate::event::TipState;
use crate::metrics::LoopTime;
use crate::run::Run;
use crate::trace::{DftsRow, DftsStage, SegmentId};

/// The paper's Fig. 11: mean orthogonal error of paths A–D, px.
pub const PAPER_FIG11_PX: [(&str, f64); 4] = [("A", 0.31), ("B", 0.41), ("C", 0.23), ("D", 0.26)];

/// What the figures mean.
pub const NOTES: &str = "per segment, over the frames its reference (moving or dwelling at its end) is in force: tracked_to_path = tracked tip to the segment's line (the DFTS paper's Fig. 11 measure); tracking_error = tracked minus true tip across the segment (ground truth); path_error = true tip to the segment's line (ground truth); µm at the nominal pixel size. Ground truth is for evaluation only.; loop_time: wall-clock (monotonic) time per servo frame of the vision and estimation (the follower: NCC tracker, Kalman), the depth compensation and the control (status, MPC or servo command, send), without the grab (the simulator's rendering)";

/// Ground truth at detection.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetectTruth {
    /// Detected tip to the true tip, px.
    pub error_px: Option<f64>,
    /// The tip's distance from focus, µm.
    pub focus_offset_um: Option<f64>,
}

/// Step 1.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetectReport {
    /// The detector that found it.
    pub detector: &'static str,
    /// Where, px.
    pub tip_px: Point2<Px>,
    /// Frames it took.
    pub frames: u64,
    /// Whether the direction towards the tip was measured.
    pub tip_direction_known: bool,
    /// Ground truth.
    pub truth: DetectTruth,
}

/// A square region of interest.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Roi {
    /// Left column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Side, px.
    pub side: u32,
}

/// Ground truth of the focus.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FocusTruth {
    /// Distance from focus before, µm.
    pub start_focus_offset_um: Option<f64>,
    /// After, µm.
    pub final_focus_offset_um: Option<f64>,
    /// Whether it ended within half the depth of field.
    pub within_half_depth_of_field: Option<bool>,
}

/// Step 2.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FocusReport {
    /// The search.
    pub strategy: &'static str,
    /// The measure.
    pub measure: &'static str,
    /// The region scored.
    pub roi_px: Roi,
    /// Moves.
    pub moves: u32,
    /// Travel, µm.
    pub travel_um: f64,
    /// Why it stopped.
    pub stop_reason: String,
    /// The working plane, robot z µm.
    pub working_plane_z_um: f64,
    /// Ground truth.
    pub truth: FocusTruth,
}

/// Step 3.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationReport {
    /// The method.
    pub method: String,
    /// Points fitted.
    pub points: usize,
    /// Points lost.
    pub points_lost: usize,
    /// Residual, µm.
    pub residual_um: Option<ErrorStats>,
    /// The pixel size the map implies.
    pub measured_um_per_px: f64,
    /// Frames the calibration took.
    pub frames: u64,
    /// Frames lost so far.
    pub frames_lost: u64,
}

/// The box the guard held the servo in.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GuardedBox {
    /// Lowest corner, µm.
    pub min: [f64; 3],
    /// Highest corner, µm.
    pub max: [f64; 3],
    /// Top speed, µm/s.
    pub max_speed_um_per_s: f64,
}

/// Step 4's set-up.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ServoSetup {
    /// The tip at rest before the servo, px.
    pub tip_at_start_px: Point2<Px>,
    /// The path's vertices, px.
    pub vertices_px: Vec<Point2<Px>>,
    /// The path's vertices, robot µm.
    pub vertices_robot_um: Vec<Point2<Um>>,
    /// The working plane, µm.
    pub working_plane_z_um: f64,
    /// Frames of reference.
    pub reference_frames: usize,
    /// The box.
    pub guarded_box_um: GuardedBox,
}

/// Mean and max of a per-frame error in px and µm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ErrorFigure {
    /// Mean, px.
    pub mean_px: f64,
    /// Max, px.
    pub max_px: f64,
    /// Mean, µm.
    pub mean_um: f64,
    /// Max, µm.
    pub max_um: f64,
}

impl ErrorFigure {
    fn of(values: &[f64], um_per_px: f64) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let m = values.iter().sum::<f64>() / values.len() as f64;
        let max = values.iter().copied().fold(0.0, f64::max);
        Some(Self {
            mean_px: m,
            max_px: max,
            mean_um: m * um_per_px,
            max_um: max * um_per_px,
        })
    }
}

/// The errors over some frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Figures {
    /// Frames counted.
    pub frames: usize,
    /// Frames with a tracked tip.
    pub tracked_frames: usize,
    /// Their duration, s.
    pub time_s: f64,
    /// Tracked tip to the segment's line (the paper's measure).
    pub tracked_to_path: Option<ErrorFigure>,
    /// Tracked minus true tip across the segment (ground truth).
    pub tracking_error: Option<ErrorFigure>,
    /// Tracked to true tip (ground truth).
    pub tracking_error_euclidean: Option<ErrorFigure>,
    /// True tip to the segment's line (ground truth).
    pub path_error: Option<ErrorFigure>,
}

impl Figures {
    fn of(rows: &[&DftsRow], um_per_px: f64, dt_s: f64) -> Self {
        let pick =
            |f: fn(&DftsRow) -> Option<f64>| -> Vec<f64> { rows.iter().filter_map(|r| f(r)).collect() };
        Self {
            frames: rows.len(),
            tracked_frames: rows.iter().filter(|r| r.tracked_x_px.is_some()).count(),
            time_s: rows.len() as f64 * dt_s,
            tracked_to_path: ErrorFigure::of(&pick(|r| r.tracked_to_path_px), um_per_px),
            tracking_error: ErrorFigure::of(&pick(|r| r.tracking_error_px), um_per_px),
            tracking_error_euclidean: ErrorFigure::of(&pick(|r| r.tracking_error_euclidean_px), um_per_px),
            path_error: ErrorFigure::of(&pick(|r| r.path_error_px), um_per_px),
        }
    }
}

/// One segment's figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SegmentFigures {
    /// A, B, …
    pub name: String,
    /// Start, px.
    pub from_px: Point2<Px>,
    /// End, px.
    pub to_px: Point2<Px>,
    /// Length, px.
    pub length_px: f64,
    /// Length at the nominal pixel size, µm.
    pub length_um: f64,
    /// The servo reached its end.
    pub completed: bool,
    /// The errors.
    #[serde(flatten)]
    pub figures: Figures,
}

/// A segment for the plots.
#[derive(Clone, Debug, PartialEq)]
pub struct DrawnSegment {
    /// A, B, …
    pub name: String,
    /// Start, px.
    pub from: Point2<Px>,
    /// End, px.
    pub to: Point2<Px>,
    /// Mean orthogonal distance of the tracked points to the segment's line, px.
    pub mean_px: Option<f64>,
}

/// Frames counted.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FrameCounts {
    /// Grabbed.
    pub total: u64,
    /// In the servo (transit, segments, dwells).
    pub servo: usize,
    /// Lost in the servo.
    pub servo_lost: usize,
    /// Trace rows.
    pub traced: usize,
}

/// Times.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Times {
    /// The rig's clock at the end, s.
    pub simulated: f64,
    /// The servo's frames, s.
    pub servo_simulated: f64,
    /// Wall clock, s.
    pub wall: f64,
}

/// What `dfts` measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DftsReport {
    /// Where the frames came from.
    pub source: String,
    /// The path.
    pub path: PathSummary,
    /// The config run.
    pub config: DftsConfig,
    /// Nominal pixel size, µm.
    pub um_per_px_nominal: f64,
    /// Depth of field, µm.
    pub depth_of_field_um: Option<f64>,
    /// Camera rate.
    pub fps: f64,
    /// Step 1.
    pub detect: Option<DetectReport>,
    /// Step 2.
    pub focus: Option<FocusReport>,
    /// Step 3.
    pub calibration: Option<CalibrationReport>,
    /// Step 4's set-up.
    pub servo: Option<ServoSetup>,
    /// Per segment.
    pub segments: Vec<SegmentFigures>,
    /// Over every segment.
    pub overall: Option<Figures>,
    /// The paper's Fig. 11, px.
    pub paper_fig11_mean_orthogonal_px: [(&'static str, f64); 4],
    /// Frames.
    pub frames: FrameCounts,
    /// Times.
    pub time_s: Times,
    /// The servo frames' loop time (trace column `loop_time_us`).
    pub loop_time: Option<LoopTime>,
    /// How the run ended.
    pub ending: Ending,
    /// What the figures mean.
    pub notes: &'static str,
    /// Every trace row (servo, stop, lift), for the plots.
    #[serde(skip)]
    pub records: Vec<DftsRow>,
    /// The segments, for the plots.
    #[serde(skip)]
    pub drawn: Vec<DrawnSegment>,
    /// The last servo frame, for the overlay.
    #[serde(skip)]
    pub last_servo_frame: Option<Frame>,
}

impl DftsReport {
    /// Per-segment and overall figures, frame counts and times, once the run has ended.
    pub(super) fn conclude<C: Camera, M: Manipulator, F: Focus>(
        &mut self,
        run: &Run<'_, C, M, F>,
        wall_s: f64,
    ) {
        let upp = self.um_per_px_nominal;
        let dt_s = 1.0 / self.fps;
        let completed = self.ending.is_completed();
        self.segments.clear();
        for (i, segment) in self.drawn.iter_mut().enumerate() {
            let on: Vec<&DftsRow> = self
                .records
                .iter()
                .filter(|r| r.segment == Some(SegmentId(i)))
                .collect();
            let figures = Figures::of(&on, upp, dt_s);
            segment.mean_px = figures.tracked_to_path.map(|f| f.mean_px);
            let reached = self
                .records
                .iter()
                .any(|r| r.segment == Some(SegmentId(i)) && r.phase == DftsStage::Dwell)
                && self
                    .records
                    .iter()
                    .any(|r| r.segment.is_some_and(|s| s.0 > i) || r.phase == DftsStage::End);
            let length_px = segment.from.distance(&segment.to);
            self.segments.push(SegmentFigures {
                name: segment.name.clone(),
                from_px: segment.from,
                to_px: segment.to,
                length_px,
                length_um: length_px * upp,
                completed: reached || completed,
                figures,
            });
        }
        let all: Vec<&DftsRow> = self.records.iter().filter(|r| r.segment.is_some()).collect();
        self.overall = Some(Figures::of(&all, upp, dt_s));
        let servo = self
            .records
            .iter()
            .filter(|r| {
                matches!(
                    r.phase,
                    DftsStage::Transit | DftsStage::Segment | DftsStage::Dwell
                )
            })
            .count();
        self.frames = FrameCounts {
            total: run.frames(),
            servo,
            servo_lost: self
                .records
                .iter()
                .filter(|r| {
                    r.state == TipState::Lost && !matches!(r.phase, DftsStage::Lift | DftsStage::Stop)
                })
                .count(),
            traced: self.records.len(),
        };
        let loop_times_us: Vec<f64> = self.records.iter().filter_map(|r| r.loop_time_us).collect();
        self.loop_time = LoopTime::of(&loop_times_us);
        self.time_s = Times {
            simulated: run.frame.info.timestamp.as_secs_f64(),
            servo_simulated: servo as f64 * dt_s,
            wall: wall_s,
        };
    }
}
