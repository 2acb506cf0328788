//! Errors of the controllers; each variant carries the offending values.

/// What can go wrong in `mm-control`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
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
    /// A search range is empty or reversed.
    #[error("search range {name} = [{min_um}, {max_um}] µm is empty: min must be below max")]
    EmptyRange {
        /// Which range.
        name: &'static str,
        /// Its lower end, µm.
        min_um: f64,
        /// Its upper end, µm.
        max_um: f64,
    },
    /// The start position lies outside the search range.
    #[error("start z = {z_um} µm lies outside the search range [{min_um}, {max_um}] µm")]
    StartOutsideRange {
        /// The start, µm.
        z_um: f64,
        /// Range lower end, µm.
        min_um: f64,
        /// Range upper end, µm.
        max_um: f64,
    },
    /// A score told to a controller is NaN or infinite.
    #[error("score {score} told to {controller} is not finite")]
    NonFiniteScore {
        /// Which controller.
        controller: &'static str,
        /// The value told.
        score: f64,
    },
    /// A search was told a score after it had declared focus.
    #[error("{controller} has already finished: start a new search")]
    Finished {
        /// Which controller.
        controller: &'static str,
    },
    /// A curve has too few samples for the analysis.
    #[error("{what} needs at least {required} scores, got {actual}")]
    TooFewScores {
        /// The analysis.
        what: &'static str,
        /// The minimum.
        required: usize,
        /// How many were given.
        actual: usize,
    },
}

/// `Ok` when `value` is finite and positive, else [`ControlError::InvalidParameter`].
pub(crate) fn positive(name: &'static str, value: f64) -> Result<(), ControlError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ControlError::InvalidParameter {
            name,
            value,
            reason: "must be a finite number > 0",
        })
    }
}

/// `Ok` when `value` is finite and ≥ 0, else [`ControlError::InvalidParameter`].
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<(), ControlError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ControlError::InvalidParameter {
            name,
            value,
            reason: "must be a finite number ≥ 0",
        })
    }
}

/// `Ok` when `value` is finite, else [`ControlError::InvalidParameter`].
pub(crate) fn finite(name: &'static str, value: f64) -> Result<(), ControlError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ControlError::InvalidParameter {
            name,
            value,
            reason: "must be a finite number",
        })
    }
}
