//! Why a selected cell got no path. Every refused cell is listed with one of these, carrying the
//! values that decided it.

use std::fmt;

use serde::{Deserialize, Serialize};

/// A selected cell that was not planned, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refusal {
    /// The cell's label.
    pub cell: u32,
    /// Why.
    pub reason: RefusalReason,
}

/// Why a cell cannot be enclosed safely.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum RefusalReason {
    /// The mask reaches the image border: the cell continues outside the view, where its true
    /// extent is unknown and the needle cannot be tracked, so no cut is proposed (closing the
    /// contour along the border would cut through the unseen part).
    TouchesBorder {
        /// Leftmost column of the mask.
        min_x: u32,
        /// Topmost row.
        min_y: u32,
        /// Rightmost column.
        max_x: u32,
        /// Bottom row.
        max_y: u32,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
    /// Fewer pixels than `min_cell_area_px`: a speck, not a cell.
    TooSmall {
        /// Pixels of the mask.
        area_px: usize,
        /// Smallest area planned.
        min_area_px: usize,
    },
    /// Another selected cell is so close that no path can keep the margin from both and the
    /// separation from that cell's own path.
    NeighbourTooClose {
        /// The neighbour's label.
        neighbour: u32,
        /// Distance between the nearest pixel centres of the two cells.
        gap_px: f64,
        /// Least centre distance needed: `2·(margin + √½ + safety) + separation + 2·safety`.
        required_gap_px: f64,
    },
    /// The path would leave the image, where the tip cannot be seen.
    LeavesView {
        /// Least distance of the path inside the image rectangle (negative: outside).
        inset_px: f64,
    },
    /// The curve is not closed.
    NotClosed {
        /// Distance between its first and last point.
        gap_px: f64,
    },
    /// Some of the cell's pixels lie outside the path.
    NotEnclosed {
        /// Cell pixels outside.
        pixels_outside: usize,
        /// Cell pixels in all.
        cell_pixels: usize,
    },
    /// The path comes closer to its own cell than the margin.
    ClearanceNotMet {
        /// Least distance from the path to the cell's pixels.
        clearance_px: f64,
        /// The margin required.
        margin_px: f64,
    },
    /// The path comes closer to another selected cell than the margin.
    NeighbourClearanceNotMet {
        /// The neighbour's label.
        neighbour: u32,
        /// Least distance from the path to the neighbour's pixels.
        clearance_px: f64,
        /// The margin required.
        margin_px: f64,
    },
    /// The path would cut out another selected cell along with this one.
    EnclosesNeighbour {
        /// The neighbour's label.
        neighbour: u32,
        /// Its pixels inside the path.
        pixels_inside: usize,
    },
    /// The curve turns more tightly than the needle can follow.
    CurvatureNotMet {
        /// Largest curvature on the curve, 1/px.
        max_curvature_per_px: f64,
        /// `1 / min_turn_radius_px`.
        limit_per_px: f64,
    },
    /// The curve crosses itself.
    SelfIntersecting {
        /// Crossings found.
        crossings: usize,
    },
    /// The path comes closer to another cell's path than the separation.
    TooCloseToPath {
        /// The other path's cell.
        other: u32,
        /// Least distance between the two paths.
        distance_px: f64,
        /// The separation required.
        separation_px: f64,
    },
    /// No closed outline could be formed (the offset region vanished); not expected for a
    /// valid mask, reported rather than dropped.
    NoOutline,
    /// The label's pixels form several separate (8-connected) blobs: one path around all of
    /// them would cut through whatever lies between, so the label is refused rather than
    /// bridged (relabel the blobs, or fix the segmentation). Checked by callers that plan a
    /// user's label image ([`crate::mask_parts`]).
    SplitIntoParts {
        /// Separate blobs of the label.
        parts: usize,
    },
}

impl fmt::Display for RefusalReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TouchesBorder {
                min_x,
                min_y,
                max_x,
                max_y,
                width,
                height,
            } => write!(
                f,
                "the mask (x {min_x}..={max_x}, y {min_y}..={max_y}) touches the border of the \
                 {width}x{height} image"
            ),
            Self::TooSmall { area_px, min_area_px } => {
                write!(f, "{area_px} px is smaller than the {min_area_px} px of a cell")
            }
            Self::NeighbourTooClose {
                neighbour,
                gap_px,
                required_gap_px,
            } => write!(
                f,
                "selected cell {neighbour} is {gap_px:.2} px away, less than the {required_gap_px:.2} px \
                 two margins and the separation need"
            ),
            Self::LeavesView { inset_px } => {
                write!(f, "the path would leave the image by {:.2} px", -inset_px)
            }
            Self::NotClosed { gap_px } => write!(f, "the curve does not close (gap {gap_px:.3} px)"),
            Self::NotEnclosed {
                pixels_outside,
                cell_pixels,
            } => write!(
                f,
                "{pixels_outside} of {cell_pixels} cell pixels lie outside the path"
            ),
            Self::ClearanceNotMet {
                clearance_px,
                margin_px,
            } => write!(
                f,
                "the path comes within {clearance_px:.2} px of the cell, less than the {margin_px} px margin"
            ),
            Self::NeighbourClearanceNotMet {
                neighbour,
                clearance_px,
                margin_px,
            } => write!(
                f,
                "the path comes within {clearance_px:.2} px of selected cell {neighbour}, less than the \
                 {margin_px} px margin"
            ),
            Self::EnclosesNeighbour {
                neighbour,
                pixels_inside,
            } => write!(
                f,
                "the path encloses {pixels_inside} px of selected cell {neighbour}"
            ),
            Self::CurvatureNotMet {
                max_curvature_per_px,
                limit_per_px,
            } => write!(
                f,
                "the path curves at {max_curvature_per_px:.3}/px, more than the {limit_per_px:.3}/px the \
                 needle can follow"
            ),
            Self::SelfIntersecting { crossings } => write!(f, "the path crosses itself {crossings} times"),
            Self::TooCloseToPath {
                other,
                distance_px,
                separation_px,
            } => write!(
                f,
                "the path comes within {distance_px:.2} px of the path around cell {other}, less than \
                 the {separation_px} px separation"
            ),
            Self::NoOutline => write!(f, "no closed outline could be formed"),
            Self::SplitIntoParts { parts } => write!(
                f,
                "the mask is split into {parts} parts (separate blobs with one label); relabel \
                 them or fix the segmentation"
            ),
        }
    }
}
