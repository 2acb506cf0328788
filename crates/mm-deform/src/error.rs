//! Errors of the deformation analysis; each variant carries the offending values.

/// What can go wrong in `mm-deform`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeformError {
    /// A parameter is NaN, infinite or outside its range.
    #[error("parameter {name} = {value} is invalid: {reason}")]
    InvalidParameter {
        /// Parameter name, as in the config struct.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What is allowed.
        reason: &'static str,
    },
    /// A parameter lies outside its range.
    #[error("parameter {name} = {value} is outside {min}..={max}")]
    OutOfRange {
        /// Parameter name, as in the config struct.
        name: &'static str,
        /// The value given.
        value: f64,
        /// Smallest value allowed.
        min: f64,
        /// Largest value allowed.
        max: f64,
    },
    /// A contour or point set has too few points for the operation.
    #[error("{what} has {count} points, needs at least {min}")]
    TooFewPoints {
        /// What was given (e.g. "snake").
        what: &'static str,
        /// Points given.
        count: usize,
        /// Points needed.
        min: usize,
    },
    /// An image is smaller than the operation needs.
    #[error("{what} needs an image of at least {min_width}x{min_height} px, got {width}x{height}")]
    ImageTooSmall {
        /// The operation.
        what: &'static str,
        /// Given width.
        width: u32,
        /// Given height.
        height: u32,
        /// Smallest width.
        min_width: u32,
        /// Smallest height.
        min_height: u32,
    },
    /// Two inputs that must have the same length do not.
    #[error("{what}: {actual} values, expected {expected}")]
    LengthMismatch {
        /// Which input.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        actual: usize,
    },
    /// The injection pipette is not in the frame (best normalised SSD above the threshold,
    /// or no dark tube reaching the right border).
    #[error("pipette not found: best score {score} (threshold {threshold}): {reason}")]
    PipetteNotFound {
        /// Best normalised SSD found (eq. 1; 0 is perfect), NaN when no match was scored.
        score: f64,
        /// Largest score accepted.
        threshold: f64,
        /// Which test failed.
        reason: &'static str,
    },
    /// No object of embryo size in the enhanced image.
    #[error("no embryo found: largest object {largest_area_px} px, needs at least {min_area_px} px")]
    NoEmbryo {
        /// Area of the largest object found, px.
        largest_area_px: usize,
        /// Smallest area accepted, px.
        min_area_px: usize,
    },
    /// The Hough transform found no circle in the radius range.
    #[error("no circle with radius {min_radius_px}..{max_radius_px} px found ({votes} votes at best)")]
    NoCircle {
        /// Smallest radius searched, px.
        min_radius_px: f64,
        /// Largest radius searched, px.
        max_radius_px: f64,
        /// Votes of the best candidate.
        votes: u32,
    },
    /// The Snake collapsed: its area or perimeter fell far below the previous frame's.
    #[error("snake collapsed: area {area_ratio:.2} and perimeter {perimeter_ratio:.2} of the previous frame's (limits {min_area_ratio}, {min_perimeter_ratio})")]
    SnakeCollapsed {
        /// Area over the previous frame's.
        area_ratio: f64,
        /// Perimeter over the previous frame's.
        perimeter_ratio: f64,
        /// Smallest area ratio accepted.
        min_area_ratio: f64,
        /// Smallest perimeter ratio accepted.
        min_perimeter_ratio: f64,
    },
    /// The Snake is off the membrane: too few of its points found the rim.
    #[error("snake lost the membrane: {on_rim} of {points} points on the rim (needs {min_share} of them)")]
    RimLost {
        /// Points moved onto the rim or the pipette's face.
        on_rim: usize,
        /// Points of the contour.
        points: usize,
        /// Smallest share accepted.
        min_share: f64,
    },
    /// The pipette touches the embryo but the contour does not cross both edge lines
    /// `y = axis ∓ w` with enough free-membrane points beside them.
    #[error("dimple angle undefined: the contour does not cross both pipette edge lines (axis y = {axis_y_px}, w = {half_width_px} px)")]
    DimpleUndefined {
        /// Pipette axis, image y.
        axis_y_px: f64,
        /// Pipette outer radius, px.
        half_width_px: f64,
    },
    /// The regression design is rank deficient (a column is a combination of the others).
    #[error("regression design is singular: column {column} ({name}) is collinear with the others")]
    SingularDesign {
        /// Index of the offending column.
        column: usize,
        /// Its name.
        name: String,
    },
    /// Fewer observations than the regression needs (more than its coefficients).
    #[error("regression needs more than {coefficients} observations, got {observations}")]
    TooFewObservations {
        /// Observations given.
        observations: usize,
        /// Coefficients to estimate.
        coefficients: usize,
    },
    /// A vision primitive refused the input.
    #[error(transparent)]
    Vision(#[from] mm_vision::VisionError),
    /// A core type refused the input (e.g. a region outside the image).
    #[error(transparent)]
    Core(#[from] mm_core::CoreError),
}

/// Checks that `value` is finite and within `[min, max]`.
pub(crate) fn check_range(name: &'static str, value: f64, min: f64, max: f64) -> Result<(), DeformError> {
    if value.is_finite() && value >= min && value <= max {
        Ok(())
    } else {
        Err(DeformError::OutOfRange {
            name,
            value,
            min,
            max,
        })
    }
}
