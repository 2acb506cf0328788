//! The whole-cell segmenter for H&E sections: cells are the basins of the membrane (eosin
//! line) strength, flooded from seeds, then over-split pieces are merged back across weak
//! boundaries with one nucleus per cell as the constraint.

use std::collections::HashMap;

use super::filter::{gaussian_blur, oriented_ridge};
use super::flood::{basin_seeds, merge_weak_boundaries, otsu, percentile, watershed, MergeRule};
use super::morphology::{compact_labels, cross_step, fill_holes, label_components, remove_small_components};
use super::params::CellParams;
use super::stain::deconvolve_he;

/// Percentile of the membrane strength in tissue that depths and merge thresholds refer to.
const STRENGTH_REFERENCE_PERCENTILE: f64 = 99.5;

/// Cell labels (`1..=n`, raster order) at working resolution from the three optical-density
/// planes `od` (R, G, B; `width` wide, already downsampled). `scale` converts input pixels to
/// working pixels.
///
/// 1. Colour deconvolution to haematoxylin `H` and eosin `E` (the needle's grey shadow and
///    vignetting go to the neutral channel).
/// 2. Tissue: smoothed `E` above `tissue_fraction` × its Otsu threshold (paraffin gaps and bare
///    glass are out).
/// 3. Membrane strength: the oriented line detector on `E` (membranes are eosin-dense lines),
///    zeroed near nuclei (haematoxylin above its Otsu threshold in tissue: a nuclear edge is
///    not a membrane), smoothed; outside the tissue it is a wall.
/// 4. Seeds: basins of the strength at least `min_basin_area` of a cell large and
///    `min_basin_depth` deep; marker-controlled watershed in the tissue.
/// 5. Merge across boundaries weaker than `merge_below` unless both sides hold a nucleus or are
///    both large — `merge_below_at_border` when a side without a nucleus touches the image
///    border (a cell cut by the frame, its nucleus out of view); drop cells below `min_area`.
pub(super) fn cells_from_density(od: &[Vec<f32>], width: usize, scale: f64, p: &CellParams) -> Vec<u32> {
    let n = od[0].len();
    let r = p.cell_radius_px * scale;
    let cell_area = std::f64::consts::PI * r * r;
    let (h, e) = deconvolve_he(od);
    let stain_sigma = p.stain_sigma_px * scale;
    let e_smooth = gaussian_blur(&e, width, stain_sigma);
    let t = match otsu(e_smooth.iter().copied()) {
        Some(t) if t > 0.0 => t,
        _ => return vec![0; n],
    };
    let tissue_level = p.tissue_fraction as f32 * t;
    let tissue: Vec<bool> = e_smooth.iter().map(|&v| v > tissue_level).collect();
    if !tissue.iter().any(|&b| b) {
        return vec![0; n];
    }

    let mut ridge = oriented_ridge(
        &e,
        width,
        p.ridge_sigma_px * scale,
        p.ridge_length_px * scale,
        p.ridge_orientations as usize,
    );
    let h_smooth = gaussian_blur(&h, width, stain_sigma);
    let h_level =
        otsu(h_smooth.iter().zip(&tissue).filter(|(_, &t)| t).map(|(&v, _)| v)).unwrap_or(f32::INFINITY);
    let mut nucleus: Vec<bool> = h_smooth.iter().map(|&v| v > h_level).collect();
    fill_holes(&mut nucleus, width);
    let mut near_nucleus = nucleus.clone();
    for _ in 0..(p.nucleus_margin_px * scale).round() as usize {
        near_nucleus = cross_step(&near_nucleus, width, true);
    }
    for (v, &near) in ridge.iter_mut().zip(&near_nucleus) {
        if near {
            *v = 0.0;
        }
    }
    let mut strength = gaussian_blur(&ridge, width, p.ridge_smoothing_px * scale);
    let reference = percentile(
        strength
            .iter()
            .zip(&tissue)
            .filter(|(_, &t)| t)
            .map(|(&v, _)| v)
            .collect(),
        STRENGTH_REFERENCE_PERCENTILE,
    )
    .filter(|&v| v > 0.0)
    .unwrap_or(1.0);
    for v in &mut strength {
        *v /= reference;
    }
    let wall = strength.iter().copied().fold(1.0f32, f32::max);
    for (v, &in_tissue) in strength.iter_mut().zip(&tissue) {
        if !in_tissue {
            *v = wall;
        }
    }

    let seeds = basin_seeds(
        &strength,
        &tissue,
        width,
        (p.min_basin_area * cell_area) as usize,
        p.min_basin_depth as f32,
    );
    let mut labels = vec![0u32; n];
    for (k, &s) in seeds.iter().enumerate() {
        labels[s] = k as u32 + 1;
    }
    watershed(&strength, &mut labels, &tissue, width);

    // Which region holds each nucleus: the one with most of its pixels.
    remove_small_components(&mut nucleus, width, (p.min_nucleus_area * cell_area) as usize);
    let (nuclei, _) = label_components(&nucleus, width);
    let mut votes: HashMap<(u32, u32), usize> = HashMap::new();
    for (&k, &l) in nuclei.iter().zip(&labels) {
        if k != 0 && l != 0 {
            *votes.entry((k, l)).or_insert(0) += 1;
        }
    }
    let mut owner: HashMap<u32, (usize, u32)> = HashMap::new();
    for (&(k, l), &count) in &votes {
        let best = owner.entry(k).or_insert((0, 0));
        if (count, l) > *best {
            *best = (count, l);
        }
    }
    let mut has_nucleus = vec![false; seeds.len() + 1];
    for &(_, l) in owner.values() {
        has_nucleus[l as usize] = true;
    }
    merge_weak_boundaries(
        &mut labels,
        seeds.len() as u32,
        &strength,
        width,
        &has_nucleus,
        MergeRule {
            max_strength: p.merge_below as f32,
            max_strength_at_border: p.merge_below_at_border as f32,
            max_area: (p.merge_max_area * cell_area) as usize,
        },
    );
    compact_labels(&mut labels, (p.min_area * cell_area) as usize);
    labels
}
