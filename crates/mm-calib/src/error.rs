//! Errors of the calibration crate; each variant carries the offending values.

use std::path::PathBuf;

/// What can go wrong in `mm-calib`.
///
/// Point sets are named by their role: the low-level solvers call them `"to"` and `"from"` (the
/// order of the transform's name, `to_from_from = fit(to, from)`); [`crate::calibrate`] renames
/// them `"robot"` and `"image"`.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// Two slices that must pair up element by element differ in length.
    #[error("{what}: {actual} values given where {expected} are needed (one per point)")]
    LengthMismatch {
        /// Which slice is off (e.g. `"from points"`, `"weights"`).
        what: &'static str,
        /// Length it must have.
        expected: usize,
        /// Length it has.
        actual: usize,
    },
    /// Fewer (positively weighted) points than the model needs.
    #[error("{method} needs at least {required} points, got {actual}")]
    TooFewPoints {
        /// The model or solver.
        method: &'static str,
        /// The minimum.
        required: usize,
        /// How many were given.
        actual: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{set} point {index} is not finite: {point}")]
    NonFinitePoint {
        /// The point set (`"to"`, `"from"`, `"robot"`, `"image"`).
        set: &'static str,
        /// Index of the point in its slice.
        index: usize,
        /// The point as printed by `Debug` (coordinates, unit, frame).
        point: String,
    },
    /// A weight is negative, NaN or infinite, or all weights are zero.
    #[error("weight {index} is {value}: weights must be finite, non-negative and not all zero")]
    InvalidWeight {
        /// Index of the weight (the number of weights when they sum to zero).
        index: usize,
        /// The value given.
        value: f64,
    },
    /// All points of a set coincide (their RMS distance from the centroid is negligible), so no
    /// rotation or scale can be recovered.
    #[error("{set} points coincide (RMS spread {spread:e} about their centroid)")]
    Coincident {
        /// The point set.
        set: &'static str,
        /// RMS distance of the points from their centroid, in the set's unit.
        spread: f64,
    },
    /// The points of a set lie on a line, which leaves the model undetermined (a 2-D affine map,
    /// or a 3-D rotation about that line).
    #[error("{set} points are collinear (scatter aspect ratio {aspect_ratio:e}); {method} needs them spread in two directions")]
    Collinear {
        /// The point set.
        set: &'static str,
        /// The model.
        method: &'static str,
        /// Ratio of the second to the first principal standard deviation of the points.
        aspect_ratio: f64,
    },
    /// The points of a set lie in a plane, which leaves a 3-D affine map undetermined.
    #[error("{set} points are coplanar (scatter aspect ratio {aspect_ratio:e}); {method} needs them spread in three directions")]
    Coplanar {
        /// The point set.
        set: &'static str,
        /// The model.
        method: &'static str,
        /// Ratio of the third to the first principal standard deviation of the points.
        aspect_ratio: f64,
    },
    /// The fitted transform is not invertible.
    #[error("{method} fit is singular (determinant {determinant:e})")]
    SingularFit {
        /// The model.
        method: &'static str,
        /// Determinant of its linear part.
        determinant: f64,
    },
    /// A decomposition (SVD, symmetric eigen-decomposition) did not produce its factors.
    #[error("{method}: the {decomposition} did not converge")]
    Numerical {
        /// The model.
        method: &'static str,
        /// The decomposition.
        decomposition: &'static str,
    },
    /// A parameter is NaN, infinite or outside its range.
    #[error("parameter {name} = {value} is invalid: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What is allowed.
        reason: &'static str,
    },
    /// RANSAC found no model supported by enough inliers.
    #[error("RANSAC found no model with at least {required} inliers in {iterations} iterations (best had {best_inliers})")]
    RansacFailed {
        /// Iterations run.
        iterations: usize,
        /// Inliers of the best model found (0 when no sample gave a model).
        best_inliers: usize,
        /// Inliers required.
        required: usize,
    },
    /// Statistics of an empty set of errors.
    #[error("no errors to summarise")]
    NoErrors,
    /// An error value is NaN, infinite or negative.
    #[error("error {index} is {value}: errors must be finite and non-negative")]
    InvalidErrorValue {
        /// Index in the slice.
        index: usize,
        /// The value.
        value: f64,
    },
    /// Reading or writing a calibration file failed.
    #[error("cannot {action} calibration file: {source}: {}", .path.display())]
    Io {
        /// `"read"` or `"write"`.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A calibration file is not valid TOML or does not have the expected structure.
    #[error("calibration file is not valid: {message}: {}", .path.display())]
    Parse {
        /// The file (or the name given to a string).
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// A field of a calibration file is missing or has an unusable value.
    #[error("{field} {problem}: {}", .path.display())]
    Field {
        /// The file (or the name given to a string).
        path: PathBuf,
        /// Dotted path of the field, e.g. `image_from_robot.matrix`.
        field: String,
        /// What is wrong with it.
        problem: FieldProblem,
    },
}

/// What is wrong with one field of a calibration file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FieldProblem {
    /// The field is absent.
    #[error("is missing")]
    Missing,
    /// A number is NaN or infinite.
    #[error("is not finite ({value})")]
    NotFinite {
        /// The value read.
        value: f64,
    },
    /// A matrix cannot be inverted.
    #[error("is singular (determinant {determinant:e})")]
    Singular {
        /// Its determinant.
        determinant: f64,
    },
    /// A value is outside its range.
    #[error("is {value}, but {reason}")]
    OutOfRange {
        /// The value read.
        value: f64,
        /// What is allowed.
        reason: &'static str,
    },
    /// An array has the wrong number of entries (e.g. a 3x3 matrix where 2x2 is expected).
    #[error("is {found}, but {expected} is expected")]
    WrongShape {
        /// The shape read, e.g. `3x3`.
        found: String,
        /// The shape required, e.g. `a 2x2 matrix [[a, b], [c, d]]`.
        expected: &'static str,
    },
    /// A field disagrees with another.
    #[error("is inconsistent: {detail}")]
    Inconsistent {
        /// What disagrees, with the values.
        detail: String,
    },
}

impl CalibError {
    /// The same error with the point sets renamed from the solvers' `"to"`/`"from"` to the
    /// caller's names (e.g. `"robot"`, `"image"`).
    pub fn with_set_names(self, to_name: &'static str, from_name: &'static str) -> Self {
        let rename = |set: &'static str| match set {
            "to" => to_name,
            "from" => from_name,
            other => other,
        };
        match self {
            CalibError::NonFinitePoint { set, index, point } => CalibError::NonFinitePoint {
                set: rename(set),
                index,
                point,
            },
            CalibError::Coincident { set, spread } => CalibError::Coincident {
                set: rename(set),
                spread,
            },
            CalibError::Collinear {
                set,
                method,
                aspect_ratio,
            } => CalibError::Collinear {
                set: rename(set),
                method,
                aspect_ratio,
            },
            CalibError::Coplanar {
                set,
                method,
                aspect_ratio,
            } => CalibError::Coplanar {
                set: rename(set),
                method,
                aspect_ratio,
            },
            other => other,
        }
    }
}
