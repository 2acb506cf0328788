//! Checks shared by the parameters' `validate()`: each names the offending key in a
//! [`ParamError`].

use super::ParamError;

/// `Err` naming `key` unless `min ≤ value ≤ max` (NaN is out of range).
pub(super) fn check_range(key: &'static str, value: f64, min: f64, max: f64) -> Result<(), ParamError> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(ParamError {
            key,
            value: value.to_string(),
            allowed: format!("{min} to {max}"),
        })
    }
}

/// `Err` naming the lower key unless `lower ≤ upper`.
pub(super) fn check_order(lower: (&'static str, f64), upper: (&'static str, f64)) -> Result<(), ParamError> {
    if lower.1 <= upper.1 {
        Ok(())
    } else {
        Err(ParamError {
            key: lower.0,
            value: lower.1.to_string(),
            allowed: format!("at most {} ({})", upper.0, upper.1),
        })
    }
}
