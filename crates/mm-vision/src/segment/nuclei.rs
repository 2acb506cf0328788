//! The nucleus segmenter: stain density, a global and a local threshold, distance-transform
//! splitting by marker-controlled watershed, every size relative to the nucleus radius (given
//! or estimated per image).

use super::filter::{gaussian_blur, negative_normalised_log};
use super::flood::{basin_seeds, otsu, watershed};
use super::morphology::{compact_labels, distance_transform, fill_holes, open_disk, remove_small_components};
use super::params::NucleusParams;

/// The scale-selection estimate of the nucleus radius: for each candidate radius `r`
/// (geometric from `radius_min_px` to `radius_max_px`), the mean of the strongest
/// `radius_top_fraction` of the responses `−σ²∇²G_σ * D` at `σ = r/√2` (Lindeberg 1998: the
/// scale-normalised Laplacian peaks at that σ on a disk of radius `r`); the best-scoring `r`.
pub(super) fn estimate_radius(density: &[f32], width: usize, p: &NucleusParams) -> f64 {
    let steps = p.radius_steps.max(2);
    let ratio = (p.radius_max_px / p.radius_min_px).powf(1.0 / f64::from(steps - 1));
    let top = ((p.radius_top_fraction * density.len() as f64).ceil() as usize)
        .max(20)
        .min(density.len());
    let mut best = (f64::NEG_INFINITY, p.radius_min_px);
    let mut scratch: Vec<f32> = Vec::with_capacity(density.len());
    for k in 0..steps {
        let r = p.radius_min_px * ratio.powi(k as i32);
        scratch.clear();
        scratch.extend(negative_normalised_log(
            density,
            width,
            r / std::f64::consts::SQRT_2,
        ));
        let split = scratch.len() - top;
        scratch.select_nth_unstable_by(split, f32::total_cmp);
        let score = scratch[split..].iter().map(|&v| f64::from(v)).sum::<f64>() / top as f64;
        if score > best.0 {
            best = (score, r);
        }
    }
    best.1
}

/// Pixels above both thresholds (`global_fraction·t` and the local mean plus
/// `local_offset·t`), holes filled, opened, components below `min_area` removed.
fn foreground(
    smooth: &[f32],
    local: &[f32],
    width: usize,
    t: f32,
    p: &NucleusParams,
    min_area: usize,
) -> Vec<bool> {
    let global = p.global_fraction as f32 * t;
    let offset = p.local_offset as f32 * t;
    let mut m: Vec<bool> = smooth
        .iter()
        .zip(local)
        .map(|(&v, &l)| v > global && v > l + offset)
        .collect();
    fill_holes(&mut m, width);
    let mut m = open_disk(&m, width, p.opening_radius_px);
    remove_small_components(&mut m, width, min_area);
    m
}

/// Nucleus labels (`1..=n`, raster order) of the stain `density` (`width` wide) for nuclei of
/// radius `radius_px` (`r`).
///
/// 1. Smooth the density; `t` = its Otsu threshold. The foreground is above
///    `global_fraction·t` and above the local mean (σ = `local_sigma·r`) plus `local_offset·t`
///    — two levels: pale nuclei pass the global one, the haze between clustered nuclei fails
///    the local one — holes filled, opened, small parts removed.
/// 2. Seeds: peaks of the foreground's distance transform at least `split_depth·r` deep
///    (distances capped at `distance_cap·r` and blurred by `distance_sigma·r`, so a large
///    nucleus is not split for being large), one per foreground part at least.
/// 3. Marker-controlled watershed of the negated distance in the foreground: touching nuclei
///    split at their waist (Beucher & Meyer, "The morphological approach to segmentation: the
///    watershed transformation", in *Mathematical Morphology in Image Processing*, 1993);
///    results below `min_area` dropped.
pub(super) fn nuclei_from_density(
    density: &[f32],
    width: usize,
    radius_px: f64,
    p: &NucleusParams,
) -> Vec<u32> {
    let n = density.len();
    let r = radius_px;
    let object_area = std::f64::consts::PI * r * r;
    let min_area = (p.min_area * object_area) as usize;
    let smooth = gaussian_blur(density, width, p.smoothing_sigma_px);
    let t = match otsu(smooth.iter().copied()) {
        Some(t) if t > 0.0 => t,
        _ => return vec![0; n],
    };
    let local = gaussian_blur(&smooth, width, p.local_sigma * r);
    let fg = foreground(&smooth, &local, width, t, p, min_area);
    let distance = distance_transform(&fg, width);
    let cap = (p.distance_cap * r) as f32;
    let capped: Vec<f32> = distance.iter().map(|&d| d.min(cap)).collect();
    let peaks: Vec<f32> = gaussian_blur(&capped, width, p.distance_sigma * r)
        .into_iter()
        .map(|d| -d)
        .collect();
    let seeds = basin_seeds(&peaks, &fg, width, 1, (p.split_depth * r) as f32);
    let mut labels = vec![0u32; n];
    for (k, &s) in seeds.iter().enumerate() {
        labels[s] = k as u32 + 1;
    }
    let landscape: Vec<f32> = distance.iter().map(|&d| -d).collect();
    watershed(&landscape, &mut labels, &fg, width);
    compact_labels(&mut labels, min_area);
    labels
}
