//! Folds: bands where the section lies doubled.
//!
//! A fold is a pleat across the field along a gently bent line: within the band the section
//! carries a second layer, its own tissue mirrored across the crease line, so the optical
//! density about doubles (it adds the mirrored pixel's stains and tissue); where the section
//! bends over at the band's two edges it stands steeply and shows as a dark crease line.
//!
//! A cell a fold touches is not cuttable as one cell (the needle would cut two layers, and what
//! the camera shows there is two cells overlaid): such cells lose their labels, and the band is
//! [`Matter::Fold`] in the ground truth.
//!
//! [`Matter::Fold`]: crate::specimen::Matter::Fold

use super::stain::Canvas;
use super::TissueParams;
use crate::rng::SimRng;

/// A fold's width varies this much around `fold_width_um`.
const WIDTH_VARIATION: (f64, f64) = (0.8, 1.2);
/// The crease line: width (sd of its profile) and its densities per layer of tissue.
const CREASE_SIGMA_UM: f64 = 0.6;
const CREASE_EOSIN_OD: f64 = 0.5;
const CREASE_HAEMATOXYLIN_OD: f64 = 0.1;
const CREASE_LAYERS: f64 = 0.6;
/// The fold line bends with this wavelength and up to this share of the band's half width.
const BEND_WAVELENGTH_UM: (f64, f64) = (150.0, 500.0);
const BEND_SHARE_MAX: f64 = 0.6;

/// Folds `p.fold_count` bands of `canvas` (`width × height` at `um_per_px`) over themselves and
/// removes the labels of every cell they touch.
pub(super) fn fold(
    p: &TissueParams,
    canvas: &mut Canvas,
    width: usize,
    height: usize,
    um_per_px: f64,
    rng: &mut SimRng,
) {
    let px = |um: f64| um / um_per_px;
    let (w, h) = (width as f64, height as f64);
    let crease_sigma = px(CREASE_SIGMA_UM).max(0.5);
    for _ in 0..p.fold_count {
        let angle = rng.range(0.0, std::f64::consts::PI);
        let (nx, ny) = (angle.cos(), angle.sin());
        let (cx, cy) = (rng.range(0.15 * w, 0.85 * w), rng.range(0.15 * h, 0.85 * h));
        let half = 0.5 * px(p.fold_width_um) * rng.range(WIDTH_VARIATION.0, WIDTH_VARIATION.1);
        let bend = rng.range(0.0, BEND_SHARE_MAX) * half;
        let wavenumber = std::f64::consts::TAU / px(rng.range(BEND_WAVELENGTH_UM.0, BEND_WAVELENGTH_UM.1));
        let phase = rng.range(0.0, std::f64::consts::TAU);
        let (eosin, haematoxylin, haemoglobin, tissue) = (
            canvas.eosin.clone(),
            canvas.haematoxylin.clone(),
            canvas.haemoglobin.clone(),
            canvas.tissue.clone(),
        );
        let reach = half + 4.0 * crease_sigma;
        for idx in 0..width * height {
            let (x, y) = ((idx % width) as f64 - cx, (idx / width) as f64 - cy);
            let d = x * nx + y * ny + bend * (wavenumber * (y * nx - x * ny) + phase).sin();
            if d.abs() >= reach {
                continue;
            }
            if d.abs() < half {
                canvas.fold[idx] = true;
                // The second layer: this band mirrored across the crease line.
                let (mx, my) = ((x - 2.0 * d * nx + cx).round(), (y - 2.0 * d * ny + cy).round());
                if (0.0..w).contains(&mx) && (0.0..h).contains(&my) {
                    let m = my as usize * width + mx as usize;
                    canvas.eosin[idx] += eosin[m];
                    canvas.haematoxylin[idx] += haematoxylin[m];
                    canvas.haemoglobin[idx] += haemoglobin[m];
                    canvas.tissue[idx] += tissue[m];
                }
            }
            let layers = f64::from(tissue[idx]);
            if layers > 0.0 {
                let crease = (-((d.abs() - half) / crease_sigma).powi(2)).exp() * layers;
                canvas.eosin[idx] += (CREASE_EOSIN_OD * crease) as f32;
                canvas.haematoxylin[idx] += (CREASE_HAEMATOXYLIN_OD * crease) as f32;
                canvas.tissue[idx] += (CREASE_LAYERS * crease) as f32;
            }
        }
    }
    let count = canvas.labels.iter().copied().max().unwrap_or(0) as usize;
    let mut touched = vec![false; count + 1];
    for (label, &folded) in canvas.labels.iter().zip(&canvas.fold) {
        if folded {
            touched[*label as usize] = true;
        }
    }
    touched[0] = false;
    for label in canvas.labels.iter_mut().filter(|l| touched[**l as usize]) {
        *label = 0;
    }
}
