//! The per-frame trace rows of each workflow (`trace.csv` in a run folder, one row a frame).
//!
//! Field names are the CSV column names; a column that is empty in a row is `None`. Columns
//! named `true_*` are the simulator's ground truth (evaluation only, empty on a real rig).

use serde::{Deserialize, Serialize};

use crate::event::TipState;

/// One row of a run's trace.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "workflow", rename_all = "snake_case")]
pub enum TraceRow {
    /// `track`.
    Track(TrackRow),
    /// `dissect`: one row per control frame of a cut.
    Dissect(DissectRow),
    /// `dfts`: one row per frame of the servo, the stop and the lift.
    Dfts(DftsRow),
}

/// A frame of `track`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackRow {
    /// Frame index.
    pub frame: u64,
    /// Exposure start, s.
    pub time_s: f64,
    /// The tracker's measurement, px.
    pub x_px: Option<f64>,
    /// The tracker's measurement, px.
    pub y_px: Option<f64>,
    /// The tracker's NCC score.
    pub score: Option<f64>,
    /// seeking, tracking or lost.
    pub state: TipState,
    /// The Kalman estimate, px.
    pub filtered_x_px: Option<f64>,
    /// The Kalman estimate, px.
    pub filtered_y_px: Option<f64>,
    /// Ground truth, px.
    pub true_x_px: Option<f64>,
    /// Ground truth, px.
    pub true_y_px: Option<f64>,
    /// Time the frame's vision, estimation and control took, µs (wall clock, monotonic; not
    /// the grab: the simulator's rendering).
    pub loop_time_us: f64,
}

/// A control frame of a `dissect` cut.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DissectRow {
    /// Exposure start, s.
    pub time_s: f64,
    /// Frame index.
    pub frame: u64,
    /// The cell (label) being cut; 0 for a trial figure.
    pub cell: u32,
    /// The tracked tip, px.
    pub tip_x_px: f64,
    /// The tracked tip, px.
    pub tip_y_px: f64,
    /// The tip the controller used (tracked, or the manipulator's own when gated), robot µm.
    pub tip_x_um: f64,
    /// The tip the controller used, robot µm.
    pub tip_y_um: f64,
    /// The reference, robot µm.
    pub ref_x_um: f64,
    /// The reference, robot µm.
    pub ref_y_um: f64,
    /// The velocity commanded, µm/s.
    pub u_x_um_per_s: f64,
    /// The velocity commanded, µm/s.
    pub u_y_um_per_s: f64,
    /// Ground truth: the tip, robot µm.
    pub true_x_um: Option<f64>,
    /// Ground truth: the tip, robot µm.
    pub true_y_um: Option<f64>,
    /// Ground truth: the true tip to the planned robot-frame path, µm.
    pub error_um: Option<f64>,
    /// The tracked tip against the manipulator's own position (with the running offset), µm.
    pub odometry_gap_um: f64,
    /// Ground truth: how far below the section's top the apex is, µm.
    pub true_depth_um: Option<f64>,
    /// Ground truth: the tip, px.
    pub true_x_px: Option<f64>,
    /// Ground truth: the tip, px.
    pub true_y_px: Option<f64>,
    /// Tracker restarts so far.
    pub tracker_restarts: u64,
    /// Time the frame's vision, estimation and control took, µs (wall clock, monotonic; not
    /// the grab: the simulator's rendering).
    pub loop_time_us: f64,
}

/// A frame of the `dfts` servo (and of the stop and lift after it).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DftsRow {
    /// Frame index.
    pub frame: u64,
    /// Exposure start, s.
    pub time_s: f64,
    /// What the reference is doing.
    pub phase: DftsStage,
    /// The path segment (A, B, …) whose reference is in force.
    pub segment: Option<SegmentId>,
    /// tracking or lost.
    pub state: TipState,
    /// The tracker's NCC score.
    pub score: Option<f64>,
    /// The tracked tip, px.
    pub tracked_x_px: Option<f64>,
    /// The tracked tip, px.
    pub tracked_y_px: Option<f64>,
    /// Ground truth: the tip, px.
    pub true_x_px: Option<f64>,
    /// Ground truth: the tip, px.
    pub true_y_px: Option<f64>,
    /// The reference, px.
    pub ref_x_px: Option<f64>,
    /// The reference, px.
    pub ref_y_px: Option<f64>,
    /// The reference, robot µm.
    pub ref_x_um: Option<f64>,
    /// The reference, robot µm.
    pub ref_y_um: Option<f64>,
    /// The tracked tip's orthogonal distance to the segment's line, px (the paper's Fig. 11).
    pub tracked_to_path_px: Option<f64>,
    /// Ground truth: tracked minus true tip across the segment, px.
    pub tracking_error_px: Option<f64>,
    /// Ground truth: the whole distance from the tracked to the true tip, px.
    pub tracking_error_euclidean_px: Option<f64>,
    /// Ground truth: the true tip's orthogonal distance to the segment's line, px.
    pub path_error_px: Option<f64>,
    /// Ground truth: the tip's distance from the focal plane, µm.
    pub true_focus_offset_um: Option<f64>,
    /// The depth compensator's z offset from the working plane, µm.
    pub z_offset_um: f64,
    /// The velocity commanded, µm/s.
    pub u_x_um_per_s: Option<f64>,
    /// The velocity commanded, µm/s.
    pub u_y_um_per_s: Option<f64>,
    /// The velocity commanded, µm/s.
    pub u_z_um_per_s: Option<f64>,
    /// Time the servo frame's vision, estimation and control took, µs (wall clock, monotonic;
    /// not the grab: the simulator's rendering); empty on the rows after the servo.
    pub loop_time_us: Option<f64>,
}

/// What the DFTS reference is doing in a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DftsStage {
    /// From the tip to the path's first vertex.
    Transit,
    /// Along a segment.
    Segment,
    /// Holding at a segment's end.
    Dwell,
    /// At rest after the last segment.
    End,
    /// Stopping after an early end.
    Stop,
    /// Lifting after an early end.
    Lift,
}

impl DftsRow {
    /// A row for `frame` with nothing measured yet.
    pub fn new(frame: u64, time_s: f64, phase: DftsStage) -> Self {
        Self {
            frame,
            time_s,
            phase,
            segment: None,
            state: TipState::Tracking,
            score: None,
            tracked_x_px: None,
            tracked_y_px: None,
            true_x_px: None,
            true_y_px: None,
            ref_x_px: None,
            ref_y_px: None,
            ref_x_um: None,
            ref_y_um: None,
            tracked_to_path_px: None,
            tracking_error_px: None,
            tracking_error_euclidean_px: None,
            path_error_px: None,
            true_focus_offset_um: None,
            z_offset_um: 0.0,
            u_x_um_per_s: None,
            u_y_um_per_s: None,
            u_z_um_per_s: None,
            loop_time_us: None,
        }
    }
}

/// A path segment, 0 = A; written as its letters (A … Z, AA, AB, …), as the DFTS paper names
/// its paths.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct SegmentId(pub usize);

impl SegmentId {
    /// Its letters.
    pub fn name(self) -> String {
        let mut n = self.0 + 1;
        let mut name = Vec::new();
        while n > 0 {
            let rem = (n - 1) % 26;
            name.push(b'A' + rem as u8);
            n = (n - 1) / 26;
        }
        name.reverse();
        String::from_utf8_lossy(&name).into_owned()
    }

    /// Parses letters (A = 0).
    pub fn from_name(name: &str) -> Option<Self> {
        if name.is_empty() || !name.bytes().all(|b| b.is_ascii_uppercase()) {
            return None;
        }
        let n = name.bytes().try_fold(0usize, |n, b| {
            n.checked_mul(26)?.checked_add(usize::from(b - b'A') + 1)
        })?;
        Some(Self(n - 1))
    }
}

impl Serialize for SegmentId {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.name())
    }
}

impl<'de> Deserialize<'de> for SegmentId {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = String::deserialize(deserializer)?;
        SegmentId::from_name(&name)
            .ok_or_else(|| serde::de::Error::custom(format!("{name:?} is not a segment name")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_names_round_trip() {
        for (i, name) in [
            (0, "A"),
            (25, "Z"),
            (26, "AA"),
            (27, "AB"),
            (701, "ZZ"),
            (702, "AAA"),
        ] {
            assert_eq!(SegmentId(i).name(), name);
            assert_eq!(SegmentId::from_name(name), Some(SegmentId(i)));
        }
        assert_eq!(SegmentId::from_name("a"), None);
        assert_eq!(SegmentId::from_name(""), None);
    }
}
