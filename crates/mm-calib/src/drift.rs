//! Watching a calibration for drift while the rig works.
//!
//! Each check maps the observed tip through `robot_from_image` and measures eq. 15 against the
//! robot's position: how far, in robot µm, the camera's idea of the tip is from the robot's.
//! One bad detection should not stop a cut, a slipped mounting should: the monitor keeps the
//! last `window` errors and reports drift only when at least `min_exceedances` of them are above
//! the threshold (default 3 of 5: a majority, so once the window is full its median is above the threshold
//! too).

use std::collections::VecDeque;

use mm_core::{Affine2, Point2, Px, Um};

use crate::error::CalibError;
use crate::file::CalibrationFile;

/// Settings of a [`DriftMonitor`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriftParams {
    /// Eq. 15 error above which a check counts against the calibration, µm.
    pub threshold_um: f64,
    /// How many recent checks are kept (1 = judge each check alone).
    pub window: usize,
    /// How many of them must exceed the threshold to report drift (≤ `window`).
    pub min_exceedances: usize,
}

impl DriftParams {
    /// 3 of the last 5 checks above `threshold_um`.
    pub fn new(threshold_um: f64) -> Self {
        Self {
            threshold_um,
            window: 5,
            min_exceedances: 3,
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), CalibError> {
        if !(self.threshold_um.is_finite() && self.threshold_um > 0.0) {
            return Err(CalibError::InvalidParameter {
                name: "threshold_um",
                value: self.threshold_um,
                reason: "must be finite and positive",
            });
        }
        if self.window == 0 {
            return Err(CalibError::InvalidParameter {
                name: "window",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        if self.min_exceedances == 0 || self.min_exceedances > self.window {
            return Err(CalibError::InvalidParameter {
                name: "min_exceedances",
                value: self.min_exceedances as f64,
                reason: "must lie in 1..=window",
            });
        }
        Ok(())
    }
}

/// The verdict of one check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DriftStatus {
    /// This check is within the threshold (earlier exceedances may still be in the window).
    Within {
        /// Eq. 15 error of this check, µm.
        error_um: f64,
    },
    /// This check exceeds the threshold but too few recent ones do: likely a bad detection.
    Outlier {
        /// Eq. 15 error of this check, µm.
        error_um: f64,
        /// Checks in the window above the threshold, this one included.
        exceedances: usize,
    },
    /// Enough recent checks exceed the threshold: recalibrate.
    Drifted {
        /// Eq. 15 error of this check, µm.
        error_um: f64,
        /// Checks in the window above the threshold.
        exceedances: usize,
        /// Median error over the window, µm.
        median_um: f64,
    },
}

impl DriftStatus {
    /// True for [`DriftStatus::Drifted`].
    pub fn is_drifted(&self) -> bool {
        matches!(self, DriftStatus::Drifted { .. })
    }
}

/// Compares where the camera sees the tip with where the robot says it is.
#[derive(Clone, Debug)]
pub struct DriftMonitor {
    robot_from_image: Affine2<Um, Px>,
    params: DriftParams,
    recent_um: VecDeque<f64>,
}

impl DriftMonitor {
    /// A monitor for `robot_from_image`.
    ///
    /// # Errors
    /// [`CalibError::InvalidParameter`] for bad `params`.
    pub fn new(robot_from_image: Affine2<Um, Px>, params: DriftParams) -> Result<Self, CalibError> {
        params.validate()?;
        Ok(Self {
            robot_from_image,
            params,
            recent_um: VecDeque::with_capacity(params.window),
        })
    }

    /// A monitor for a loaded calibration file.
    ///
    /// # Errors
    /// As [`Self::new`].
    pub fn from_file(calibration: &CalibrationFile, params: DriftParams) -> Result<Self, CalibError> {
        Self::new(calibration.robot_from_image(), params)
    }

    /// Where the calibration puts a tip seen at `tip`, in robot µm.
    pub fn predicted_robot(&self, tip: Point2<Px>) -> Point2<Um> {
        self.robot_from_image * tip
    }

    /// Records one check: the robot at `robot` (x, y in the calibration plane), the tip seen at
    /// `observed_tip`.
    ///
    /// Off the calibration plane the check also sees the axes' tilt (a few percent of the height
    /// difference), so keep the threshold above that for the heights in use.
    ///
    /// # Errors
    /// [`CalibError::NonFinitePoint`] for a NaN or infinite position (a lost tip is not drift:
    /// do not feed it); the window is left unchanged.
    pub fn check(&mut self, robot: Point2<Um>, observed_tip: Point2<Px>) -> Result<DriftStatus, CalibError> {
        if !robot.is_finite() {
            return Err(CalibError::NonFinitePoint {
                set: "robot",
                index: 0,
                point: format!("{robot:?}"),
            });
        }
        if !observed_tip.is_finite() {
            return Err(CalibError::NonFinitePoint {
                set: "image",
                index: 0,
                point: format!("{observed_tip:?}"),
            });
        }
        let error_um = robot.distance(&self.predicted_robot(observed_tip));
        if self.recent_um.len() == self.params.window {
            self.recent_um.pop_front();
        }
        self.recent_um.push_back(error_um);
        let threshold = self.params.threshold_um;
        let exceedances = self.recent_um.iter().filter(|&&e| e > threshold).count();
        Ok(if exceedances >= self.params.min_exceedances {
            let mut sorted: Vec<f64> = self.recent_um.iter().copied().collect();
            sorted.sort_by(f64::total_cmp);
            let m = sorted.len() / 2;
            let median_um = if sorted.len().is_multiple_of(2) {
                0.5 * (sorted[m - 1] + sorted[m])
            } else {
                sorted[m]
            };
            DriftStatus::Drifted {
                error_um,
                exceedances,
                median_um,
            }
        } else if error_um > threshold {
            DriftStatus::Outlier {
                error_um,
                exceedances,
            }
        } else {
            DriftStatus::Within { error_um }
        })
    }

    /// Forgets the recent checks (after a recalibration or a deliberate jump).
    pub fn reset(&mut self) {
        self.recent_um.clear();
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use mm_core::Vector2;

    fn monitor() -> DriftMonitor {
        // 0.5 µm/px, robot = image·0.5 + (100, 200).
        let robot_from_image = Affine2::<Um, Px>::new([[0.5, 0.0], [0.0, 0.5]], Vector2::new(100.0, 200.0));
        DriftMonitor::new(robot_from_image, DriftParams::new(1.0)).unwrap()
    }

    #[test]
    fn one_outlier_is_ignored_and_a_shift_is_flagged() {
        let mut m = monitor();
        let robot = Point2::<Um>::new(110.0, 210.0);
        let on = Point2::<Px>::new(20.0, 20.0);
        assert!(matches!(m.check(robot, on).unwrap(), DriftStatus::Within { error_um } if error_um < 1e-12));
        // A detection 10 px (5 µm) off, once.
        let off = Point2::<Px>::new(30.0, 20.0);
        assert!(matches!(
            m.check(robot, off).unwrap(),
            DriftStatus::Outlier { exceedances: 1, .. }
        ));
        assert!(matches!(m.check(robot, on).unwrap(), DriftStatus::Within { .. }));
        // The mounting slips by 4 px (2 µm): the third exceedance in five reports drift.
        let slipped = Point2::<Px>::new(24.0, 20.0);
        assert!(matches!(
            m.check(robot, slipped).unwrap(),
            DriftStatus::Outlier { exceedances: 2, .. }
        ));
        let status = m.check(robot, slipped).unwrap();
        assert!(status.is_drifted(), "{status:?}");
        if let DriftStatus::Drifted {
            exceedances,
            median_um,
            ..
        } = status
        {
            assert_eq!(exceedances, 3);
            assert!((median_um - 2.0).abs() < 1e-12);
        }
        m.reset();
        assert!(matches!(m.check(robot, on).unwrap(), DriftStatus::Within { .. }));
    }

    #[test]
    fn bad_input_and_params_are_errors() {
        let mut m = monitor();
        assert!(matches!(
            m.check(Point2::new(f64::NAN, 0.0), Point2::new(0.0, 0.0)),
            Err(CalibError::NonFinitePoint { set: "robot", .. })
        ));
        assert!(matches!(
            m.check(Point2::new(0.0, 0.0), Point2::new(0.0, f64::INFINITY)),
            Err(CalibError::NonFinitePoint { set: "image", .. })
        ));
        let a = Affine2::<Um, Px>::new([[1.0, 0.0], [0.0, 1.0]], Vector2::zero());
        for params in [
            DriftParams::new(0.0),
            DriftParams::new(f64::NAN),
            DriftParams {
                window: 0,
                ..DriftParams::new(1.0)
            },
            DriftParams {
                min_exceedances: 6,
                ..DriftParams::new(1.0)
            },
        ] {
            assert!(DriftMonitor::new(a, params).is_err(), "{params:?}");
        }
        // window 1: every exceedance is drift.
        let mut strict = DriftMonitor::new(
            a,
            DriftParams {
                window: 1,
                min_exceedances: 1,
                threshold_um: 1.0,
            },
        )
        .unwrap();
        assert!(strict
            .check(Point2::new(0.0, 0.0), Point2::new(2.0, 0.0))
            .unwrap()
            .is_drifted());
    }
}
