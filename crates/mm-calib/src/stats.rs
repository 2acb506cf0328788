//! Calibration errors per point (the paper's eq. 15) and their summary statistics (Fig. 9's
//! box plots, Table II's means).

use mm_core::{Point2, Point3, Space};

use crate::check::{finite2, finite3};
use crate::error::CalibError;
use crate::space::{PointTransform2, PointTransform3};

/// Summary of a set of non-negative errors (µm when they come from [`point_errors2`] with the
/// robot frame as destination).
///
/// Quartiles and median interpolate linearly between order statistics at rank `(n − 1)·p`
/// (Hyndman & Fan type 7, NumPy's default), so `q1 = min` and `q3 = max` for one error.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ErrorStats {
    /// Number of errors summarised.
    pub count: usize,
    /// Arithmetic mean (the paper's Table II figure).
    pub mean: f64,
    /// Median (50 %).
    pub median: f64,
    /// First quartile (25 %).
    pub q1: f64,
    /// Third quartile (75 %).
    pub q3: f64,
    /// Smallest error.
    pub min: f64,
    /// Largest error.
    pub max: f64,
    /// Root mean square.
    pub rms: f64,
}

impl ErrorStats {
    /// Summarises `errors`, which must be finite and non-negative.
    ///
    /// # Errors
    /// [`CalibError::NoErrors`] for an empty slice, [`CalibError::InvalidErrorValue`] naming the
    /// first NaN, infinite or negative value.
    pub fn from_errors(errors: &[f64]) -> Result<Self, CalibError> {
        if errors.is_empty() {
            return Err(CalibError::NoErrors);
        }
        if let Some((index, &value)) = errors
            .iter()
            .enumerate()
            .find(|(_, e)| !(e.is_finite() && **e >= 0.0))
        {
            return Err(CalibError::InvalidErrorValue { index, value });
        }
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len() as f64;
        let quantile = |p: f64| {
            let rank = p * (n - 1.0);
            let low = rank.floor() as usize;
            let high = rank.ceil() as usize;
            sorted[low] + (rank - low as f64) * (sorted[high] - sorted[low])
        };
        Ok(Self {
            count: sorted.len(),
            mean: sorted.iter().sum::<f64>() / n,
            median: quantile(0.5),
            q1: quantile(0.25),
            q3: quantile(0.75),
            min: sorted[0],
            max: sorted[sorted.len() - 1],
            rms: (sorted.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
        })
    }

    /// The interquartile range `q3 − q1` (Fig. 9's box height; its whiskers reach 1.0 × this).
    pub fn iqr(&self) -> f64 {
        self.q3 - self.q1
    }
}

/// The paper's eq. 15 per point, `eᵢ = ‖toᵢ − T·fromᵢ‖`: with `T = robot_from_image`, the
/// distance in the robot frame between where the robot was and where the camera, through the
/// calibration, says the tip was.
///
/// # Errors
/// [`CalibError::LengthMismatch`], [`CalibError::NonFinitePoint`].
pub fn point_errors2<To: Space, Src: Space>(
    to_from_from: &impl PointTransform2<To, Src>,
    to: &[Point2<To>],
    from: &[Point2<Src>],
) -> Result<Vec<f64>, CalibError> {
    if to.len() != from.len() {
        return Err(CalibError::LengthMismatch {
            what: "from points",
            expected: to.len(),
            actual: from.len(),
        });
    }
    finite2("to", to)?;
    finite2("from", from)?;
    Ok(to
        .iter()
        .zip(from)
        .map(|(t, f)| t.distance(&to_from_from.apply(*f)))
        .collect())
}

/// Eq. 15 in 3-D, `eᵢ = ‖toᵢ − T·fromᵢ‖` with all three coordinates.
///
/// # Errors
/// As [`point_errors2`].
pub fn point_errors3<To: Space, Src: Space>(
    to_from_from: &impl PointTransform3<To, Src>,
    to: &[Point3<To>],
    from: &[Point3<Src>],
) -> Result<Vec<f64>, CalibError> {
    if to.len() != from.len() {
        return Err(CalibError::LengthMismatch {
            what: "from points",
            expected: to.len(),
            actual: from.len(),
        });
    }
    finite3("to", to)?;
    finite3("from", from)?;
    Ok(to
        .iter()
        .zip(from)
        .map(|(t, f)| t.distance(&to_from_from.apply(*f)))
        .collect())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use mm_core::{Px, Rigid2, Um, Vector2};

    #[test]
    fn statistics_of_a_known_set() {
        let s = ErrorStats::from_errors(&[4.0, 1.0, 3.0, 2.0, 5.0]).unwrap();
        assert_eq!(s.count, 5);
        assert_eq!((s.min, s.q1, s.median, s.q3, s.max), (1.0, 2.0, 3.0, 4.0, 5.0));
        assert_eq!(s.mean, 3.0);
        assert!((s.rms - 11.0f64.sqrt()).abs() < 1e-12);
        assert_eq!(s.iqr(), 2.0);
        // Even count: interpolated median and quartiles (NumPy: 1.75, 2.5, 3.25).
        let e = ErrorStats::from_errors(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!((e.q1, e.median, e.q3), (1.75, 2.5, 3.25));
        let one = ErrorStats::from_errors(&[0.5]).unwrap();
        assert_eq!((one.q1, one.median, one.q3, one.rms), (0.5, 0.5, 0.5, 0.5));
    }

    #[test]
    fn bad_errors_are_refused() {
        assert!(matches!(ErrorStats::from_errors(&[]), Err(CalibError::NoErrors)));
        assert!(matches!(
            ErrorStats::from_errors(&[1.0, f64::NAN]),
            Err(CalibError::InvalidErrorValue { index: 1, .. })
        ));
        assert!(matches!(
            ErrorStats::from_errors(&[-1.0]),
            Err(CalibError::InvalidErrorValue { index: 0, value }) if value == -1.0
        ));
    }

    #[test]
    fn eq15_is_the_robot_frame_distance() {
        let robot_from_image = Rigid2::<Um, Px>::new(0.0, Vector2::new(10.0, 0.0));
        let robot = [Point2::<Um>::new(10.0, 0.0), Point2::new(13.0, 4.0)];
        let image = [Point2::<Px>::new(0.0, 0.0), Point2::new(0.0, 0.0)];
        let e = point_errors2(&robot_from_image, &robot, &image).unwrap();
        assert_eq!(e, vec![0.0, 5.0]);
        assert!(matches!(
            point_errors2(&robot_from_image, &robot, &image[..1]),
            Err(CalibError::LengthMismatch {
                expected: 2,
                actual: 1,
                ..
            })
        ));
    }
}
