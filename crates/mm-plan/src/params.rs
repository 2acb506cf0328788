//! Planning parameters, in pixels of the image frame.

use serde::{Deserialize, Serialize};

use crate::error::PlanError;

/// Largest margin or turning radius accepted: bigger ones make the per-cell grids huge (and mean
/// the wrong unit was given).
pub const MAX_LENGTH_PX: f64 = 500.0;
/// Smallest cell (pixels) planned by default: one-pixel and few-pixel specks are segmentation
/// noise, not cells worth dissecting.
pub const DEFAULT_MIN_CELL_AREA_PX: usize = 9;
/// Default distance kept between the paths of two neighbouring selected cells.
pub const DEFAULT_SEPARATION_PX: f64 = 1.0;
/// Default spacing of the points handed to the controller.
pub const DEFAULT_SAMPLE_SPACING_PX: f64 = 1.0;

/// What the planner guarantees and how finely it works. Build with [`PlanParams::new`] or
/// [`PlanParams::for_needle`]; every field is checked by [`PlanParams::validate`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanParams {
    /// Least distance from the path (the needle's centre line) to any pixel of its cell, and to
    /// any pixel of another selected cell: needle width plus clearance. Measured to the pixel's
    /// square, `[c − 0.5, c + 0.5] × [r − 0.5, r + 0.5]`.
    pub margin_px: f64,
    /// Smallest radius of curvature the needle can follow; curvature stays ≤ 1 / this.
    pub min_turn_radius_px: f64,
    /// Least distance between the paths of two selected cells, so cuts never cross.
    pub separation_px: f64,
    /// Spacing of the uniform resampling that gives the spline's control points (Algorithm 1,
    /// `Sample`); at most twice the turning radius.
    pub control_spacing_px: f64,
    /// Arc-length spacing of [`crate::CellPath::points`].
    pub sample_spacing_px: f64,
    /// Cells with fewer pixels are refused ([`crate::RefusalReason::TooSmall`]).
    pub min_cell_area_px: usize,
}

impl PlanParams {
    /// Parameters with the given margin and turning radius and defaults for the rest: 1 px
    /// between paths, control points every `clamp(radius / 2, 1, 4)` px, output points every
    /// 1 px, cells of fewer than 9 pixels refused.
    pub fn new(margin_px: f64, min_turn_radius_px: f64) -> Self {
        Self {
            margin_px,
            min_turn_radius_px,
            separation_px: DEFAULT_SEPARATION_PX,
            control_spacing_px: (0.5 * min_turn_radius_px).clamp(1.0, 4.0),
            sample_spacing_px: DEFAULT_SAMPLE_SPACING_PX,
            min_cell_area_px: DEFAULT_MIN_CELL_AREA_PX,
        }
    }

    /// Parameters for a needle: the margin is its width plus the clearance to keep.
    pub fn for_needle(needle_width_px: f64, clearance_px: f64, min_turn_radius_px: f64) -> Self {
        Self::new(needle_width_px + clearance_px, min_turn_radius_px)
    }

    /// Largest curvature allowed, 1/px.
    pub fn max_curvature_per_px(&self) -> f64 {
        1.0 / self.min_turn_radius_px
    }

    /// Checks every field: finite, positive where a length must be, within [`MAX_LENGTH_PX`].
    pub fn validate(&self) -> Result<(), PlanError> {
        let positive_length = |name: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 && value <= MAX_LENGTH_PX {
                Ok(())
            } else {
                Err(PlanError::InvalidParameter {
                    name,
                    value,
                    allowed: "(0, 500] px",
                })
            }
        };
        positive_length("margin_px", self.margin_px)?;
        positive_length("min_turn_radius_px", self.min_turn_radius_px)?;
        positive_length("sample_spacing_px", self.sample_spacing_px)?;
        if !(self.separation_px.is_finite() && (0.0..=MAX_LENGTH_PX).contains(&self.separation_px)) {
            return Err(PlanError::InvalidParameter {
                name: "separation_px",
                value: self.separation_px,
                allowed: "[0, 500] px",
            });
        }
        let spacing = self.control_spacing_px;
        if !(spacing.is_finite() && spacing > 0.0 && spacing <= 2.0 * self.min_turn_radius_px) {
            return Err(PlanError::InvalidParameter {
                name: "control_spacing_px",
                value: spacing,
                allowed: "(0, 2 × min_turn_radius_px] px",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_bad_values_are_named() {
        assert_eq!(PlanParams::new(3.0, 3.0).validate(), Ok(()));
        assert_eq!(PlanParams::for_needle(2.0, 1.0, 5.0).margin_px, 3.0);
        let mut p = PlanParams::new(3.0, 3.0);
        p.margin_px = f64::NAN;
        assert!(matches!(
            p.validate(),
            Err(PlanError::InvalidParameter {
                name: "margin_px",
                ..
            })
        ));
        let mut p = PlanParams::new(3.0, 3.0);
        p.separation_px = -1.0;
        assert!(matches!(
            p.validate(),
            Err(PlanError::InvalidParameter { name: "separation_px", value, .. }) if value == -1.0
        ));
        let mut p = PlanParams::new(3.0, 3.0);
        p.control_spacing_px = 7.0;
        assert!(matches!(
            p.validate(),
            Err(PlanError::InvalidParameter {
                name: "control_spacing_px",
                ..
            })
        ));
    }
}
