//! Why a run stops early: an [`Abort`] carries the cause (for the report and the UI) and a
//! message naming what failed; every error of the algorithm crates becomes one.

use mm_rig::DeviceError;

use crate::event::{AbortCause, DeviceRole};

/// Why a run's body stopped: the cause and a message naming what failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct Abort {
    /// The kind of cause.
    pub cause: AbortCause,
    /// What happened.
    pub message: String,
}

impl Abort {
    /// A failure of a step (detector, calibration, planner, a check).
    pub fn failed(message: impl Into<String>) -> Self {
        Self {
            cause: AbortCause::Failed,
            message: message.into(),
        }
    }

    /// The tracker lost the tip, or the detector never found it.
    pub fn lost_tip(message: impl Into<String>) -> Self {
        Self {
            cause: AbortCause::LostTip,
            message: message.into(),
        }
    }

    /// The controller could not continue.
    pub fn controller(message: impl Into<String>) -> Self {
        Self {
            cause: AbortCause::Controller,
            message: message.into(),
        }
    }

    /// A device error.
    pub fn device<E: DeviceError>(device: DeviceRole, error: &E) -> Self {
        let what = match device {
            DeviceRole::Camera => "the camera",
            DeviceRole::Manipulator => "the manipulator",
            DeviceRole::Focus => "the focus drive",
        };
        Self {
            cause: AbortCause::DeviceFault {
                device,
                fault: error.kind(),
            },
            message: format!("{what} failed ({}): {error}", error.kind()),
        }
    }

    /// The same cause with context in front of the message.
    pub fn context(mut self, context: impl std::fmt::Display) -> Self {
        self.message = format!("{context}: {}", self.message);
        self
    }
}

macro_rules! failed_from {
    ($($error:ty),+) => {
        $(impl From<$error> for Abort {
            fn from(e: $error) -> Self {
                Abort::failed(e.to_string())
            }
        })+
    };
}
failed_from!(
    mm_vision::error::VisionError,
    mm_calib::CalibError,
    mm_plan::PlanError,
    mm_deform::DeformError,
    mm_core::CoreError
);

impl From<mm_control::ControlError> for Abort {
    fn from(e: mm_control::ControlError) -> Self {
        Abort::controller(e.to_string())
    }
}
