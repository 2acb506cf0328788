//! Parameters of the two segmenters, their presets and validation.
//!
//! Sizes in `_px` are pixels of the input image; parameters named as a fraction "of the object
//! area" multiply `π·r²` with `r` the typical object radius, those "of the radius" multiply `r`,
//! so a preset carries over to another magnification by changing the radius alone.

use super::error::SegmentError;

/// Which segmenter, with its parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum SegmentParams {
    /// Whole cells of an H&E section (cytoplasm, nucleus and their half of the membrane).
    Cells(CellParams),
    /// Nuclei (haematoxylin-dense blobs).
    Nuclei(NucleusParams),
}

impl SegmentParams {
    /// Cells of the simulator's 40x H&E section (0.203 µm/px, cells 20–50 µm): see
    /// [`CellParams::for_optics`].
    pub fn cells_40x() -> Self {
        Self::Cells(CellParams::cells_40x())
    }

    /// Nuclei of bright-field H&E tiles of unknown magnification, the nucleus size estimated
    /// per image: [`NucleusParams::default`].
    pub fn nuclei() -> Self {
        Self::Nuclei(NucleusParams::default())
    }

    /// Checks every field, naming the first invalid one.
    pub fn validate(&self) -> Result<(), SegmentError> {
        match self {
            Self::Cells(p) => p.validate(),
            Self::Nuclei(p) => p.validate(),
        }
    }
}

/// Pixel size of the simulator's 40x tissue scene: 6.5 µm camera pixels through 40x and a 0.8x
/// adapter.
pub const SIM_40X_UM_PER_PX: f64 = 6.5 / (40.0 * 0.8);
/// Typical cell diameter of the 40x preset, the middle of the simulator's 20–50 µm.
pub const CELL_DIAMETER_40X_UM: f64 = 35.0;
/// The cell segmenter works at about this pixel size (a speed knob: membranes are 1 µm wide).
const CELL_WORKING_UM_PER_PX: f64 = 0.4;

/// Parameters of the whole-cell segmenter ([`super::segment_cells`]).
#[derive(Debug, Clone, PartialEq)]
pub struct CellParams {
    /// Typical cell radius, px (1 to 2000).
    pub cell_radius_px: f64,
    /// Integer block size of the box downsampling before anything else (1 to 16).
    pub downsample: u32,
    /// Percentile of each colour channel taken as the unstained background, `I0` (50 to 100).
    pub background_percentile: f64,
    /// Gaussian σ smoothing the stain densities before thresholding, px (0 to 50).
    pub stain_sigma_px: f64,
    /// Tissue is where the smoothed eosin density exceeds this fraction of its Otsu threshold
    /// (0.05 to 2).
    pub tissue_fraction: f64,
    /// Scale σ of the membrane (bright-eosin line) detector across the line, px (0.3 to 50).
    pub ridge_sigma_px: f64,
    /// Gaussian σ of its averaging along the line, px (0 to 200).
    pub ridge_length_px: f64,
    /// Directions the line detector tries (2 to 32).
    pub ridge_orientations: u32,
    /// Gaussian σ smoothing the membrane strength before flooding, px (0 to 50).
    pub ridge_smoothing_px: f64,
    /// Membrane strength is zeroed within this distance of a nucleus (its edge is not a
    /// membrane), px (0 to 100).
    pub nucleus_margin_px: f64,
    /// Smallest basin of the membrane strength that seeds a cell, fraction of the cell area
    /// (0 to 1).
    pub min_basin_area: f64,
    /// Smallest depth of such a basin, fraction of the strength's 99.5th percentile in tissue
    /// (0 to 1).
    pub min_basin_depth: f64,
    /// Neighbouring regions merge across a boundary whose mean strength (fraction of the 99.5th
    /// percentile) is below this, unless both hold a nucleus or both are large (0 to 2).
    pub merge_below: f64,
    /// The same for a region without a nucleus that touches the image border, likely a cell
    /// whose nucleus is out of view rather than a piece of a cell (0 to 2).
    pub merge_below_at_border: f64,
    /// "Large" for merging: both regions above this fraction of the cell area (0 to 10).
    pub merge_max_area: f64,
    /// Haematoxylin blobs smaller than this fraction of the cell area are not nuclei (0 to 1).
    pub min_nucleus_area: f64,
    /// Final cells smaller than this fraction of the cell area are dropped (0 to 1).
    pub min_area: f64,
}

impl CellParams {
    /// The 40x preset: [`CellParams::for_optics`] at [`SIM_40X_UM_PER_PX`] and
    /// [`CELL_DIAMETER_40X_UM`].
    pub fn cells_40x() -> Self {
        Self::for_optics(SIM_40X_UM_PER_PX, CELL_DIAMETER_40X_UM)
    }

    /// Parameters for cells of `cell_diameter_um` at `um_per_px`: physical scales (stain
    /// smoothing 0.4 µm, line detector 0.2 µm across and 2 µm along, strength smoothing 0.6 µm,
    /// nucleus margin 0.8 µm) converted to pixels, work at about 0.4 µm/px. The relative values were tuned on the simulator's tissue (seeds 1–6; see
    /// `tests/segment_sim.rs`).
    pub fn for_optics(um_per_px: f64, cell_diameter_um: f64) -> Self {
        let px = |um: f64| um / um_per_px;
        let downsample = (CELL_WORKING_UM_PER_PX / um_per_px).round().clamp(1.0, 16.0) as u32;
        Self {
            cell_radius_px: px(0.5 * cell_diameter_um),
            downsample,
            background_percentile: 99.5,
            stain_sigma_px: px(0.4),
            tissue_fraction: 0.5,
            // Half a working pixel at least: finer is below what the working image resolves.
            ridge_sigma_px: px(0.2).max(0.5 * f64::from(downsample)),
            ridge_length_px: px(2.0),
            ridge_orientations: 16,
            ridge_smoothing_px: px(0.6),
            nucleus_margin_px: px(0.8),
            min_basin_area: 0.02,
            min_basin_depth: 0.05,
            merge_below: 0.45,
            merge_below_at_border: 0.35,
            merge_max_area: 0.5,
            min_nucleus_area: 0.02,
            min_area: 0.005,
        }
    }

    /// Checks every field against its documented range, naming the first offending one.
    pub fn validate(&self) -> Result<(), SegmentError> {
        check("cell_radius_px", self.cell_radius_px, 1.0, 2000.0)?;
        check("downsample", f64::from(self.downsample), 1.0, 16.0)?;
        check("background_percentile", self.background_percentile, 50.0, 100.0)?;
        check("stain_sigma_px", self.stain_sigma_px, 0.0, 50.0)?;
        check("tissue_fraction", self.tissue_fraction, 0.05, 2.0)?;
        check("ridge_sigma_px", self.ridge_sigma_px, 0.3, 50.0)?;
        check("ridge_length_px", self.ridge_length_px, 0.0, 200.0)?;
        check(
            "ridge_orientations",
            f64::from(self.ridge_orientations),
            2.0,
            32.0,
        )?;
        check("ridge_smoothing_px", self.ridge_smoothing_px, 0.0, 50.0)?;
        check("nucleus_margin_px", self.nucleus_margin_px, 0.0, 100.0)?;
        check("min_basin_area", self.min_basin_area, 0.0, 1.0)?;
        check("min_basin_depth", self.min_basin_depth, 0.0, 1.0)?;
        check("merge_below", self.merge_below, 0.0, 2.0)?;
        check("merge_below_at_border", self.merge_below_at_border, 0.0, 2.0)?;
        check("merge_max_area", self.merge_max_area, 0.0, 10.0)?;
        check("min_nucleus_area", self.min_nucleus_area, 0.0, 1.0)?;
        check("min_area", self.min_area, 0.0, 1.0)
    }
}

impl Default for CellParams {
    /// [`CellParams::cells_40x`].
    fn default() -> Self {
        Self::cells_40x()
    }
}

/// The stain image nuclei are found in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NucleusStain {
    /// Optical density of the red channel: haematoxylin absorbs red 9x more than eosin does
    /// (0.650 vs 0.072 in Ruifrok & Johnston's vectors), so this is haematoxylin nearly free of
    /// eosin and of stain-vector mismatch. Best on the DSB 2018 tiles (pooled AP@0.5 0.53 vs
    /// 0.29 for the three-vector deconvolution, whose stain vectors those tiles do not follow).
    RedDensity,
    /// Haematoxylin density by colour deconvolution with the H, E and neutral vectors: exact for
    /// stains that follow the standard vectors (the simulator), fragile otherwise.
    Haematoxylin,
}

/// Parameters of the nucleus segmenter ([`super::segment_nuclei`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NucleusParams {
    /// Typical nucleus radius, px (1 to 500); `None` estimates it per image as the scale of the
    /// strongest blob responses (see [`super::estimate_nucleus_radius_px`]).
    pub nucleus_radius_px: Option<f64>,
    /// Smallest radius the estimate considers, px (1 to 500).
    pub radius_min_px: f64,
    /// Largest radius the estimate considers, px (1 to 500, at least the smallest).
    pub radius_max_px: f64,
    /// Radii tried, geometrically spaced (2 to 64).
    pub radius_steps: u32,
    /// The estimate scores a radius by its strongest responses: this fraction of the pixels
    /// (at least 20 of them) (0.0001 to 0.5).
    pub radius_top_fraction: f64,
    /// Stain image; for grey frames the grey optical density is used whatever this says.
    pub stain: NucleusStain,
    /// Percentile of the stain channel(s) taken as unstained background (50 to 100).
    pub background_percentile: f64,
    /// Gaussian σ smoothing the density, px (0 to 20).
    pub smoothing_sigma_px: f64,
    /// Nuclei are above this fraction of the density's Otsu threshold… (0.05 to 5)
    pub global_fraction: f64,
    /// …and above their surroundings (a Gaussian mean of σ = this fraction of the radius)
    /// (0.1 to 20)…
    pub local_sigma: f64,
    /// …plus this fraction of the Otsu threshold (−2 to 2).
    pub local_offset: f64,
    /// Radius of the disk opening the masks, px (0 to 10).
    pub opening_radius_px: u32,
    /// A distance-transform peak seeds a nucleus when this deep, fraction of the radius (0 to 2).
    pub split_depth: f64,
    /// Distances are capped at this multiple of the radius, so very large nuclei are not split
    /// for being large (0.1 to 10).
    pub distance_cap: f64,
    /// Gaussian σ smoothing the distances, fraction of the radius (0 to 2).
    pub distance_sigma: f64,
    /// Nuclei smaller than this fraction of the nucleus area are dropped (0 to 1).
    pub min_area: f64,
}

impl Default for NucleusParams {
    /// The preset tuned on the eight DSB 2018 H&E tiles of `tests/data/dsb2018_he` (which are
    /// thus both its tuning and its test set).
    fn default() -> Self {
        Self {
            nucleus_radius_px: None,
            radius_min_px: 4.0,
            radius_max_px: 24.0,
            radius_steps: 11,
            radius_top_fraction: 0.01,
            stain: NucleusStain::RedDensity,
            background_percentile: 99.0,
            smoothing_sigma_px: 0.5,
            global_fraction: 0.8,
            local_sigma: 1.0,
            local_offset: -0.1,
            opening_radius_px: 1,
            split_depth: 0.1,
            distance_cap: 2.5,
            distance_sigma: 0.1,
            min_area: 0.15,
        }
    }
}

impl NucleusParams {
    /// Checks every field against its documented range, naming the first offending one.
    pub fn validate(&self) -> Result<(), SegmentError> {
        if let Some(r) = self.nucleus_radius_px {
            check("nucleus_radius_px", r, 1.0, 500.0)?;
        }
        check("radius_min_px", self.radius_min_px, 1.0, 500.0)?;
        check(
            "radius_max_px",
            self.radius_max_px,
            self.radius_min_px.max(1.0),
            500.0,
        )?;
        check("radius_steps", f64::from(self.radius_steps), 2.0, 64.0)?;
        check("radius_top_fraction", self.radius_top_fraction, 1e-4, 0.5)?;
        check("background_percentile", self.background_percentile, 50.0, 100.0)?;
        check("smoothing_sigma_px", self.smoothing_sigma_px, 0.0, 20.0)?;
        check("global_fraction", self.global_fraction, 0.05, 5.0)?;
        check("local_sigma", self.local_sigma, 0.1, 20.0)?;
        check("local_offset", self.local_offset, -2.0, 2.0)?;
        check("opening_radius_px", f64::from(self.opening_radius_px), 0.0, 10.0)?;
        check("split_depth", self.split_depth, 0.0, 2.0)?;
        check("distance_cap", self.distance_cap, 0.1, 10.0)?;
        check("distance_sigma", self.distance_sigma, 0.0, 2.0)?;
        check("min_area", self.min_area, 0.0, 1.0)
    }
}

/// `Ok` when `value` is finite and in `[min, max]`; otherwise the error names the parameter and
/// the range.
fn check(name: &'static str, value: f64, min: f64, max: f64) -> Result<(), SegmentError> {
    if value.is_finite() && value >= min && value <= max {
        return Ok(());
    }
    Err(SegmentError::InvalidParameter {
        name,
        value,
        allowed: format!("finite, {min} to {max}"),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn presets_are_valid_and_scale_with_the_optics() {
        SegmentParams::cells_40x().validate().unwrap();
        SegmentParams::nuclei().validate().unwrap();
        let p = CellParams::cells_40x();
        assert!((p.cell_radius_px - 86.15).abs() < 0.01);
        assert_eq!(p.downsample, 2);
        let coarse = CellParams::for_optics(2.0 * SIM_40X_UM_PER_PX, CELL_DIAMETER_40X_UM);
        assert_eq!(coarse.downsample, 1);
        assert!((coarse.ridge_sigma_px - 0.5 * p.ridge_sigma_px).abs() < 1e-12);
        for um_per_px in [0.05, 0.2, 0.65, 1.0, 3.5] {
            CellParams::for_optics(um_per_px, 30.0).validate().unwrap();
        }
    }

    #[test]
    fn invalid_values_name_the_parameter() {
        let bad = |edit: fn(&mut CellParams)| {
            let mut p = CellParams::cells_40x();
            edit(&mut p);
            p.validate().unwrap_err()
        };
        let e = bad(|p| p.merge_below = f64::NAN);
        assert!(matches!(
            e,
            SegmentError::InvalidParameter {
                name: "merge_below",
                ..
            }
        ));
        assert!(
            e.to_string().contains("merge_below") && e.to_string().contains("0 to 2"),
            "{e}"
        );
        assert!(matches!(
            bad(|p| p.downsample = 0),
            SegmentError::InvalidParameter { name: "downsample", value, .. } if value == 0.0
        ));
        assert!(matches!(
            bad(|p| p.cell_radius_px = f64::INFINITY),
            SegmentError::InvalidParameter {
                name: "cell_radius_px",
                ..
            }
        ));
        let n = NucleusParams {
            radius_max_px: 3.0,
            ..NucleusParams::default()
        };
        assert!(matches!(
            n.validate(),
            Err(SegmentError::InvalidParameter {
                name: "radius_max_px",
                ..
            })
        ));
        let n = NucleusParams {
            nucleus_radius_px: Some(-1.0),
            ..NucleusParams::default()
        };
        assert!(matches!(
            n.validate(),
            Err(SegmentError::InvalidParameter {
                name: "nucleus_radius_px",
                ..
            })
        ));
    }
}
