//! What the simulator (or a test) plugs into a run from outside the loop: ground truth for
//! evaluation, disturbances for the safety tests, and how time passes while waiting.
//!
//! A run on a real rig has no evaluator and no disturbance, and works unchanged: every use of
//! the evaluator is for the report's `true_*` figures, never for a decision of the workflow.

use std::time::Duration;

use mm_core::{LabelImage, Point2, Point3, Px, Um};
use serde::{Deserialize, Serialize};

use crate::event::Phase;

/// Where the tip really was at the last frame's mid-exposure (ground truth).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrueTip {
    /// In the image, px.
    pub image_px: Point2<Px>,
    /// In the robot frame (backlash and vibration included), µm, when known.
    pub robot_um: Option<Point3<Um>>,
    /// Height above (+) or below (−) the focal plane, µm, when known.
    pub focus_offset_um: Option<f64>,
    /// Height of the apex above the specimen's top (negative: inside it), µm, when known.
    pub above_specimen_um: Option<f64>,
    /// Whether the tip is in the field of view.
    pub in_view: bool,
}

/// The simulator's verdict on a cell after the cuts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CellOutcome {
    /// Freed and undamaged.
    Intact,
    /// Freed, but a groove crossed it.
    Damaged,
    /// Not freed: the groove did not close around it.
    NotFreed,
}

impl CellOutcome {
    /// The name used in reports.
    pub fn name(self) -> &'static str {
        match self {
            CellOutcome::Intact => "intact",
            CellOutcome::Damaged => "damaged",
            CellOutcome::NotFreed => "not_freed",
        }
    }
}

/// Ground truth for evaluation code only. Workflows pass what it says to their reports and
/// never to an algorithm or a decision.
pub trait Evaluator: Send {
    /// Where the frames come from, for reports ("simulator scene tissue seed 7").
    fn source(&self) -> String;

    /// The tip at frame `frame_index`'s mid-exposure (the simulator knows the last grabbed
    /// frame only, a recording every frame).
    fn tip(&self, frame_index: u64) -> Option<TrueTip>;

    /// True cell labels at camera resolution (specimens with cells).
    fn labels(&self) -> Option<LabelImage> {
        None
    }

    /// The verdict on the true cell `id` after the cuts so far.
    fn cell_outcome(&self, _id: u32) -> Option<CellOutcome> {
        None
    }

    /// Groove coverage per pixel in `[0, 1]` (specimens that can be cut).
    fn groove_coverage(&self) -> Option<Vec<f32>> {
        None
    }

    /// The true membrane and dimple angle at frame `frame_index` (an injected embryo).
    fn dimple(&self, _frame_index: u64) -> Option<DimpleTruth> {
        None
    }
}

/// The true membrane and dimple angle of an injected embryo.
#[derive(Clone, Debug, PartialEq)]
pub struct DimpleTruth {
    /// The dimple angle, degrees (none before contact).
    pub alpha_deg: Option<f64>,
    /// The membrane's contour, px.
    pub contour_px: Vec<Point2<Px>>,
}

/// Disturbs a run from outside (fault injection and bumps, for the safety tests). Called before
/// every frame is grabbed, with the phase and the frames grabbed in that phase so far (counted
/// over every visit of the phase, from 0).
pub trait Disturbance: Send {
    /// Acts, when it is time.
    fn before_frame(&mut self, phase: Phase, frames_in_phase: u64);
}

/// How time passes while a run waits without grabbing a frame (the camera failed during the
/// safe exit, but the manipulator must still be given time to stop and lift).
pub trait Pace: Send {
    /// Lets `duration` pass.
    fn wait(&mut self, duration: Duration);

    /// True when time only passes through the run (the simulator): observers are then waited
    /// for instead of failing when behind.
    fn is_simulated(&self) -> bool;
}

/// Wall-clock time: sleeps.
#[derive(Clone, Copy, Debug, Default)]
pub struct RealTime;

impl Pace for RealTime {
    fn wait(&mut self, duration: Duration) {
        std::thread::sleep(duration);
    }

    fn is_simulated(&self) -> bool {
        false
    }
}

/// Ground truth recorded beside a sequence of frames (`truth.csv` of `sim record`): the true
/// tip per frame, by the frame's index in the sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedTruth {
    source: String,
    tips: Vec<Point2<Px>>,
}

impl RecordedTruth {
    /// The true tips of frames 0, 1, … of `source`.
    pub fn new(source: impl Into<String>, tips: Vec<Point2<Px>>) -> Self {
        Self {
            source: source.into(),
            tips,
        }
    }
}

impl Evaluator for RecordedTruth {
    fn source(&self) -> String {
        self.source.clone()
    }

    fn tip(&self, frame_index: u64) -> Option<TrueTip> {
        let index = usize::try_from(frame_index).ok()?;
        self.tips.get(index).map(|&image_px| TrueTip {
            image_px,
            robot_um: None,
            focus_offset_um: None,
            above_specimen_um: None,
            in_view: true,
        })
    }
}
