//! What `dissect` reports: per cell the simulator's verdict, the path error, the time; the
//! calibration, the plan and how the run ended.

use mm_calib::ErrorStats;
use mm_core::{Frame, LabelImage};
use mm_plan::Plan;
use serde::Serialize;

pub use crate::metrics::LoopTime;

use super::config::DissectConfig;
use crate::event::Ending;
use crate::servo::PathController;

/// Count, mean, min and max of signed values.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SignedStats {
    /// Values.
    pub count: usize,
    /// Mean.
    pub mean: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
}

impl SignedStats {
    /// The statistics of `values`; `None` when empty.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let (min, max) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            });
        Some(Self {
            count: values.len(),
            mean: values.iter().sum::<f64>() / values.len() as f64,
            min,
            max,
        })
    }
}

/// The calibration the cuts used.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationSummary {
    /// The method (affine).
    pub method: String,
    /// Points fitted.
    pub points: usize,
    /// Points lost.
    pub points_lost: usize,
    /// Residual on the points, µm.
    pub residual_um: Option<ErrorStats>,
    /// Frames grabbed up to the end of the calibration.
    pub frames: u64,
}

/// A cell the planner refused or passed over.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Refusal {
    /// The segmented label.
    pub cell: u32,
    /// Why.
    pub reason: String,
}

/// The slot the tilted needle ploughs behind its apex, and how the plan kept it out.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SlotSummary {
    /// Length at the deepest point of the path, µm.
    pub length_um: f64,
    /// The needle's elevation, degrees.
    pub needle_elevation_deg: f64,
    /// The shank's direction from the apex in the image, when measured.
    pub shank_axis_px: Option<[f64; 2]>,
    /// How clearly the shank stood out, grey levels of darkening.
    pub shank_contrast: Option<f64>,
    /// Clearance planned with, µm.
    pub clearance_um: f64,
}

/// One cut.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CellReport {
    /// The segmented label (1 for a trial figure).
    pub cell: u32,
    /// The true cell covering most of it (ground truth).
    pub true_cell: Option<u32>,
    /// Intersection over union of the two masks (ground truth).
    pub mask_iou: Option<f64>,
    /// The simulator's verdict after the cut (intact, damaged, not_freed).
    pub outcome: Option<String>,
    /// The whole lap was followed.
    pub completed: bool,
    /// The planned path's length, µm.
    pub path_length_um: f64,
    /// Steps of the reference lap.
    pub reference_steps: usize,
    /// The section's height at the cut against the calibration start's, µm (the focal sweep).
    pub plane_offset_um: Option<f64>,
    /// How far below the section's top the apex really was (ground truth), µm.
    pub true_depth_um: Option<SignedStats>,
    /// Frames where the manipulator's position replaced the tracked tip.
    pub odometry_gated_frames: u32,
    /// Tracker restarts where the manipulator said the tip was.
    pub tracker_restarts_on_odometry: u32,
    /// The true tip in the image to the planned pixel path times the nominal pixel size, µm.
    pub path_error_um: Option<ErrorStats>,
    /// The true tip in the robot frame to the planned robot-frame path, µm.
    pub robot_frame_path_error_um: Option<ErrorStats>,
    /// Vision, estimation and control per frame of the lap.
    pub loop_time: Option<LoopTime>,
    /// Simulated (rig clock) time from leaving for the cut to the end of the lift, s.
    pub time_s: f64,
}

/// The path error of one cut over its following frames, for the report's plot.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ErrorTrace {
    /// Segmented cell label.
    pub cell: u32,
    /// (seconds since the lap started, µm) per frame.
    pub points: Vec<(f64, f64)>,
}

/// What `dissect` measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DissectReport {
    /// Where the frames came from.
    pub source: String,
    /// The config run.
    pub config: DissectConfig,
    /// Nominal pixel size, µm.
    pub um_per_px_nominal: Option<f64>,
    /// The calibration.
    pub calibration: Option<CalibrationSummary>,
    /// Where the masks came from.
    pub segmentation: &'static str,
    /// Labels in the segmentation.
    pub labels: u32,
    /// Cells selected for cutting.
    pub selected: Vec<u32>,
    /// Cells the planner refused.
    pub refused: Vec<Refusal>,
    /// Automatically chosen cells refused and replaced by the next.
    pub passed_over: Vec<Refusal>,
    /// The cut's depth below the calibration plane, µm.
    pub cut_depth_um_below_plane: Option<f64>,
    /// The slot.
    pub slot: Option<SlotSummary>,
    /// The path follower.
    pub controller: PathController,
    /// The cuts.
    pub cells: Vec<CellReport>,
    /// Cut cells intact (ground truth).
    pub intact: usize,
    /// Cells planned.
    pub attempted: usize,
    /// intact / attempted.
    pub success_rate: f64,
    /// intact / selected (refused cells count as failures).
    pub success_rate_of_selected: f64,
    /// Mean of the per-cell path error means, µm.
    pub mean_of_path_error_means_um: Option<f64>,
    /// The loop time over every cut's frames (trace column `loop_time_us`; per cut in
    /// `cells`).
    pub loop_time: Option<LoopTime>,
    /// Frames grabbed.
    pub frames: u64,
    /// Frames where the tracker had lost the tip.
    pub frames_lost: u64,
    /// Tips lost in transit and found again by the motion cue.
    pub tip_found_again: u32,
    /// Where the apex ended above the section's top (ground truth), µm.
    pub truth_final_tip_above_section_um: Option<f64>,
    /// How the run ended.
    pub ending: Ending,
    /// What the figures mean.
    pub notes: &'static str,
    /// The frame segmented (focused mid-section).
    #[serde(skip)]
    pub section: Option<Frame>,
    /// The labels planned on.
    #[serde(skip)]
    pub label_image: Option<LabelImage>,
    /// The plan (in the image).
    #[serde(skip)]
    pub plan: Option<Plan>,
    /// Per cut, the path error against time.
    #[serde(skip)]
    pub error_traces: Vec<ErrorTrace>,
    /// The grooves cut (ground truth), per pixel in `[0, 1]`.
    #[serde(skip)]
    pub grooves: Option<Vec<f32>>,
    /// The true labels (ground truth).
    #[serde(skip)]
    pub true_labels: Option<LabelImage>,
    /// Every cut's loop times, µs, in order.
    #[serde(skip)]
    pub loop_times_us: Vec<f64>,
}

/// What the report's figures mean.
pub const NOTES: &str = "outcome: simulator ground truth (intact = freed and undamaged) of the true cell covering most of the segmented cell; path_error_um: the true tip in the image (mid-exposure) to the planned pixel polyline times the nominal pixel size, over the following frames (control and calibration error together); robot_frame_path_error_um: the true tip in the robot frame to the planned robot-frame polyline; success_rate: intact / cut, success_rate_of_selected: intact / selected (refused cells count as failures); time_s: simulated time from leaving for the cut to the end of the lift; loop_time: wall-clock time of vision, estimation and control per frame (not the simulator's rendering)";
