//! How high the tool's tip is, measured by focusing on it.
//!
//! The manipulator's xy plane is tilted against the slide (its mounting, up to a few degrees),
//! so a tool height set at one place in the view is off by micrometres elsewhere: 3.5 µm over
//! 100 µm at 2°, more than a cut's depth. Before a cut the tool is held well above the section
//! and the focal plane swept down past it: the focal height where the region just ahead of the
//! apex is sharpest (Tenengrad on the frame) is the apex's height. The section below sharpens
//! too as the focal plane nears it, so the highest clear peak is taken.

use anyhow::Result;
use mm_core::{ImageView, Point2, Px, Vector2};
use mm_rig::{Camera, Focus};
use mm_vision::focus::{FocusMeasure, Tenengrad};

use crate::legacy_rig::Rig;

/// Focal step of the sweep, µm.
const STEP_UM: f64 = 0.25;
/// Frames grabbed at each focal height; the last is scored.
const FRAMES_PER_STEP: u32 = 2;
/// Side of the scored region, µm, centred a quarter side ahead of the apex (away from the
/// shank, which rises out of the focal plane).
const ROI_SIDE_UM: f64 = 4.0;
/// A peak counts once the score has fallen below this share of it.
const FALL_SHARE: f64 = 0.7;

/// Sweeps the focal plane from `from_focal_z` down to `to_focal_z` (stage µm) with the tool
/// still, scoring the region ahead of the apex at `tip` (image; `shank` points from the tip to
/// the shank), and returns the focal height of the first clear peak, refined by a parabola, or
/// `None`. Leaves the focal plane where the sweep ended.
pub(crate) fn tip_focal_height<F: Focus>(
    rig: &mut Rig,
    focus: &mut F,
    tip: Point2<Px>,
    shank: Vector2<Px>,
    um_per_px: f64,
    from_focal_z: f64,
    to_focal_z: f64,
) -> Result<Option<f64>>
where
    F::Error: std::error::Error + Send + Sync + 'static,
{
    let side = (ROI_SIDE_UM / um_per_px).round().max(8.0) as u32;
    let centre = tip - shank * (0.25 * f64::from(side));
    let (x0, y0) = (
        (centre.x - 0.5 * f64::from(side)).round(),
        (centre.y - 0.5 * f64::from(side)).round(),
    );
    let (w, h) = (rig.frame.width(), rig.frame.height());
    if x0 < 0.0 || y0 < 0.0 || x0 as u32 + side > w || y0 as u32 + side > h {
        return Ok(None);
    }
    let mut measure = Tenengrad::default();
    let mut luma = Vec::new();
    let mut samples: Vec<(f64, f64)> = Vec::new();
    let steps = ((from_focal_z - to_focal_z) / STEP_UM).floor().max(0.0) as usize;
    for k in 0..=steps {
        let z = from_focal_z - k as f64 * STEP_UM;
        focus.move_z_to(z)?;
        for _ in 0..FRAMES_PER_STEP {
            rig.camera.grab(&mut rig.frame)?;
            rig.frames += 1;
        }
        rig.frame.luma8_into(&mut luma);
        let view = ImageView::from_slice(&luma, w, h, 1)?;
        let score = measure.score(view.sub(x0 as u32, y0 as u32, side, side)?)?;
        samples.push((z, score));
        // The first peak the score has clearly fallen from.
        let (i, best) =
            samples.iter().enumerate().fold(
                (0, f64::NEG_INFINITY),
                |acc, (i, &(_, s))| if s > acc.1 { (i, s) } else { acc },
            );
        if i > 0 && i + 1 < samples.len() && score < FALL_SHARE * best {
            let ((_, s0), (z1, s1), (_, s2)) = (samples[i - 1], samples[i], samples[i + 1]);
            let curvature = s0 - 2.0 * s1 + s2;
            let shift = if curvature < 0.0 {
                (0.5 * (s0 - s2) / curvature).clamp(-1.0, 1.0)
            } else {
                0.0
            };
            return Ok(Some(z1 - shift * STEP_UM));
        }
    }
    Ok(None)
}
