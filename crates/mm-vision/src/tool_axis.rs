//! The direction of the tool's shank from its tip, measured in the image.
//!
//! A workflow that cuts with a tilted needle needs to know which way the shank runs from the
//! apex (the slot it ploughs lies that way). Around the tracked tip, the shank is the one
//! direction along which the image stays dark (in the darkening image: bright) for a long way;
//! so the shank is the ray, from a little beyond the tip, with the highest mean evidence.

use mm_core::{ImageView, Point2, Px, Vector2};

use crate::error::VisionError;

/// Rays tried, evenly spaced over the full turn.
const RAYS: usize = 360;
/// Sample spacing along a ray, px.
const STEP_PX: f64 = 0.5;

/// The shank direction found by [`shank_direction`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShankDirection {
    /// Unit vector from the tip towards the shank, image frame.
    pub axis: Vector2<Px>,
    /// Mean evidence along the best ray minus the median over all rays (grey levels): how
    /// clearly the shank stands out.
    pub contrast: f64,
}

/// The ray from `tip` with the highest mean of `evidence` (tool bright, e.g. the darkening
/// image) between `from_px` and `to_px` from the tip, refined between neighbouring rays by a
/// parabola. Rays leaving the image are scored on the samples inside it; `None` when fewer
/// than half the rays have samples or the best ray does not stand out from the median by
/// `min_contrast` grey levels.
pub fn shank_direction(
    evidence: &ImageView<'_, u8>,
    tip: Point2<Px>,
    from_px: f64,
    to_px: f64,
    min_contrast: f64,
) -> Result<Option<ShankDirection>, VisionError> {
    if evidence.channels() != 1 {
        return Err(VisionError::InvalidParameter {
            name: "shank evidence channels",
            value: f64::from(evidence.channels()),
            reason: "expected a single-channel image",
        });
    }
    if !(from_px.is_finite() && from_px >= 0.0 && to_px.is_finite() && to_px > from_px + STEP_PX) {
        return Err(VisionError::InvalidParameter {
            name: "shank ray range to_px",
            value: to_px,
            reason: "must exceed from_px (>= 0) by more than half a pixel",
        });
    }
    let samples = ((to_px - from_px) / STEP_PX).floor() as usize + 1;
    let mut means = [f64::NAN; RAYS];
    for (k, mean) in means.iter_mut().enumerate() {
        let angle = k as f64 * std::f64::consts::TAU / RAYS as f64;
        let (dx, dy) = (angle.cos(), angle.sin());
        let (mut sum, mut n) = (0.0, 0usize);
        for s in 0..samples {
            let r = from_px + s as f64 * STEP_PX;
            if let Some(v) = bilinear(evidence, tip.x + r * dx, tip.y + r * dy) {
                sum += v;
                n += 1;
            }
        }
        if n * 2 >= samples {
            *mean = sum / n as f64;
        }
    }
    let mut valid: Vec<f64> = means.iter().copied().filter(|m| m.is_finite()).collect();
    if valid.len() * 2 < RAYS {
        return Ok(None);
    }
    valid.sort_by(f64::total_cmp);
    let median = valid[valid.len() / 2];
    let (best, peak) = means.iter().enumerate().filter(|(_, m)| m.is_finite()).fold(
        (0, f64::NEG_INFINITY),
        |acc, (k, &m)| if m > acc.1 { (k, m) } else { acc },
    );
    let contrast = peak - median;
    if contrast < min_contrast {
        return Ok(None);
    }
    let left = means[(best + RAYS - 1) % RAYS];
    let right = means[(best + 1) % RAYS];
    let shift = if left.is_finite() && right.is_finite() {
        let curvature = left - 2.0 * peak + right;
        if curvature < 0.0 {
            (0.5 * (left - right) / curvature).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    } else {
        0.0
    };
    let angle = (best as f64 + shift) * std::f64::consts::TAU / RAYS as f64;
    Ok(Some(ShankDirection {
        axis: Vector2::new(angle.cos(), angle.sin()),
        contrast,
    }))
}

fn bilinear(image: &ImageView<'_, u8>, x: f64, y: f64) -> Option<f64> {
    let (w, h) = (f64::from(image.width()), f64::from(image.height()));
    if !(x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= h - 1.0) {
        return None;
    }
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(image.width() - 1), (y0 + 1).min(image.height() - 1));
    let (fx, fy) = (x - f64::from(x0), y - f64::from(y0));
    let at = |xx: u32, yy: u32| f64::from(image.row(yy)[xx as usize]);
    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
    let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
    Some(top * (1.0 - fy) + bottom * fy)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A bright line of half-width 1.5 px from the tip along `angle_deg`, over noise-free 10.
    fn needle(w: u32, h: u32, tip: (f64, f64), angle_deg: f64) -> Vec<u8> {
        let (dx, dy) = (angle_deg.to_radians().cos(), angle_deg.to_radians().sin());
        let mut img = vec![10u8; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (f64::from(x) - tip.0, f64::from(y) - tip.1);
                let along = px * dx + py * dy;
                let across = (-px * dy + py * dx).abs();
                if along >= 0.0 && across <= 1.5 {
                    img[(y * w + x) as usize] = 200;
                }
            }
        }
        img
    }

    #[test]
    fn finds_the_shank_to_a_degree() {
        for angle in [0.0, 37.0, 150.0, 212.5, 300.0] {
            let img = needle(120, 100, (60.0, 50.0), angle);
            let view = ImageView::from_slice(&img, 120, 100, 1).unwrap();
            let found = shank_direction(&view, Point2::new(60.0, 50.0), 5.0, 40.0, 20.0)
                .unwrap()
                .unwrap();
            let got = found.axis.y.atan2(found.axis.x).to_degrees().rem_euclid(360.0);
            let diff = (got - angle + 180.0).rem_euclid(360.0) - 180.0;
            assert!(diff.abs() < 1.0, "angle {angle}: got {got}");
            assert!(found.contrast > 100.0);
        }
    }

    #[test]
    fn a_flat_image_has_no_shank() {
        let img = vec![50u8; 80 * 80];
        let view = ImageView::from_slice(&img, 80, 80, 1).unwrap();
        assert!(shank_direction(&view, Point2::new(40.0, 40.0), 5.0, 30.0, 5.0)
            .unwrap()
            .is_none());
        assert!(shank_direction(&view, Point2::new(40.0, 40.0), 5.0, 5.2, 5.0).is_err());
    }
}
