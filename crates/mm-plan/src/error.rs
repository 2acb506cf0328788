//! The crate's one error type: bad input to the planner (refusals of single cells are
//! [`crate::RefusalReason`]s inside a successful [`crate::Plan`]).

use crate::refusal::RefusalReason;

/// Why planning could not start, or a manual outline could not be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A parameter is NaN, infinite, or outside its range.
    #[error("parameter {name} = {value} is outside {allowed}")]
    InvalidParameter {
        /// Field of [`crate::PlanParams`].
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is allowed, e.g. `"(0, 500]"`.
        allowed: &'static str,
    },
    /// Nothing to plan: no cell selected (an all-background mask with [`crate::Selection::All`]).
    #[error("nothing to plan: the selection is empty ({cells_in_image} cells in the label image)")]
    EmptySelection {
        /// Cells present in the label image.
        cells_in_image: usize,
    },
    /// A selected label does not occur in the label image.
    #[error("label {label} was selected but does not occur in the label image")]
    UnknownLabel {
        /// The label.
        label: u32,
    },
    /// The background label 0 was selected.
    #[error("label 0 is the background and cannot be selected")]
    BackgroundSelected,
    /// A manual outline has too few distinct points.
    #[error("a manual outline needs at least {min} distinct points, got {count}")]
    TooFewPoints {
        /// Distinct points given.
        count: usize,
        /// Points needed.
        min: usize,
    },
    /// A manual outline point is NaN or infinite.
    #[error("manual outline point {index} is not finite: ({x}, {y})")]
    NonFinitePoint {
        /// Index among the clicked points.
        index: usize,
        /// Its x.
        x: f64,
        /// Its y.
        y: f64,
    },
    /// The manual outline encloses (almost) no area: the points are collinear or coincide.
    #[error(
        "the manual outline encloses almost no area ({area_px2:.2} px², less than {min_area_px2} px²): its \
         points lie on one line or coincide"
    )]
    DegenerateOutline {
        /// Area enclosed by the interpolated outline.
        area_px2: f64,
        /// Smallest area accepted.
        min_area_px2: f64,
    },
    /// The clicked outline crosses itself (a figure of eight): it has no inside to cut around.
    #[error(
        "the outline crosses itself (its edge from point {first} to the next crosses the one from point \
         {second}, counting its points from 1); click the points in order around the cell"
    )]
    SelfCrossingOutline {
        /// Position (from 1) of the first point of one crossing edge, among the outline's
        /// distinct points.
        first: usize,
        /// Position (from 1) of the first point of the other.
        second: usize,
    },
    /// A clicked point lies outside the view (clicks are made on the displayed image).
    #[error("manual outline point {index} ({x}, {y}) lies outside the {width}x{height} view")]
    ClickOutsideView {
        /// Index among the clicked points.
        index: usize,
        /// Its x.
        x: f64,
        /// Its y.
        y: f64,
        /// View width.
        width: u32,
        /// View height.
        height: u32,
    },
    /// The view given for a manual outline is empty or too large.
    #[error("view {width}x{height} px is empty or too large")]
    InvalidView {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// A manual outline was understood but cannot be cut safely.
    #[error("manual outline of cell {cell} cannot be cut safely: {reason}")]
    Unplannable {
        /// The id given to the outline.
        cell: u32,
        /// Why.
        reason: RefusalReason,
    },
}
