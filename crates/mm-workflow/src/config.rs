//! Typed workflow configurations: their shared checks and TOML reading.
//!
//! Every workflow's config is a serde struct with documented defaults, readable from TOML
//! (`[dissect]`-less: the file holds the struct's own keys), and checked before anything moves.
//! Errors name the parameter as the config spells it, not a command-line flag.

use serde::de::DeserializeOwned;

/// A parameter of a workflow's config is missing or outside its range.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{parameter}: {reason}")]
pub struct ConfigError {
    /// The parameter, as the config names it.
    pub parameter: String,
    /// What is wrong, with the value given.
    pub reason: String,
}

impl ConfigError {
    /// `parameter` is wrong for `reason`.
    pub fn new(parameter: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            parameter: parameter.into(),
            reason: reason.into(),
        }
    }
}

/// `value` must be a finite number above zero.
pub fn positive(parameter: &str, value: f64) -> Result<f64, ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ConfigError::new(
            parameter,
            format!("must be a positive number, not {value}"),
        ))
    }
}

/// `value` must be a finite number at or above zero.
pub fn non_negative(parameter: &str, value: f64) -> Result<f64, ConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(ConfigError::new(
            parameter,
            format!("must be zero or a positive number, not {value}"),
        ))
    }
}

/// `value` must be a finite number.
pub fn finite(parameter: &str, value: f64) -> Result<f64, ConfigError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ConfigError::new(
            parameter,
            format!("must be a number, not {value}"),
        ))
    }
}

/// `value` must lie in `min..=max`.
pub fn within<T: PartialOrd + std::fmt::Display + Copy>(
    parameter: &str,
    value: T,
    min: T,
    max: T,
) -> Result<T, ConfigError> {
    if value >= min && value <= max {
        Ok(value)
    } else {
        Err(ConfigError::new(
            parameter,
            format!("must be between {min} and {max}, not {value}"),
        ))
    }
}

/// Reads a config from TOML text; unknown keys and wrong types are errors naming the key.
pub fn from_toml<T: DeserializeOwned>(text: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let message = e.message().to_owned();
        ConfigError::new("config", message)
    })
}
