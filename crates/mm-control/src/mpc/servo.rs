//! The proportional visual-servo baseline the MPC is compared with.

use mm_core::{Point2, Um, Vector2};

use crate::error::{positive, ControlError};

/// `u = clamp(K·(r − x), −u_max, u_max)` per axis: the classic image-based servo law, which
/// lags a moving reference by about `speed / K`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PServo {
    gain_per_s: f64,
    u_max_um_per_s: Vector2<Um>,
}

impl PServo {
    /// A servo with gain `K` (1/s) and per-axis speed limit (µm/s), both finite and > 0.
    pub fn new(gain_per_s: f64, u_max_um_per_s: Vector2<Um>) -> Result<Self, ControlError> {
        positive("gain_per_s", gain_per_s)?;
        positive("u_max_um_per_s.x", u_max_um_per_s.x)?;
        positive("u_max_um_per_s.y", u_max_um_per_s.y)?;
        Ok(Self {
            gain_per_s,
            u_max_um_per_s,
        })
    }

    /// The velocity command, µm/s, from the tip `x` towards the target `r`.
    pub fn command(&self, x: Point2<Um>, r: Point2<Um>) -> Vector2<Um> {
        let e = r - x;
        Vector2::new(
            (self.gain_per_s * e.x).clamp(-self.u_max_um_per_s.x, self.u_max_um_per_s.x),
            (self.gain_per_s * e.y).clamp(-self.u_max_um_per_s.y, self.u_max_um_per_s.y),
        )
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn proportional_then_clamped() {
        let servo = PServo::new(10.0, Vector2::new(20.0, 5.0)).unwrap();
        let u = servo.command(Point2::new(0.0, 0.0), Point2::new(1.0, -2.0));
        assert_eq!(u, Vector2::new(10.0, -5.0));
        assert!(PServo::new(0.0, Vector2::new(1.0, 1.0)).is_err());
        assert!(PServo::new(1.0, Vector2::new(1.0, f64::NAN)).is_err());
    }
}
