//! Configuration of the tracker: optics and pipette in physical units, every step's
//! parameters derived from them ([`TrackerConfig::for_optics`]) and overridable.

use crate::dimple::DimpleParams;
use crate::enhance::EnhanceParams;
use crate::error::{check_range, DeformError};
use crate::hough::HoughParams;
use crate::pipette::PipetteParams;
use crate::rim::RimParams;
use crate::snake::SnakeParams;

/// The paper's camera: 4 µm per pixel.
pub const PAPER_UM_PER_PX: f64 = 4.0;
/// The paper's injection pipette: 100 µm outer diameter.
pub const PAPER_PIPETTE_OUTER_DIAMETER_UM: f64 = 100.0;
/// Zebrafish embryo radii searched by default, µm (the chorion is about 0.6 mm across).
pub const EMBRYO_RADIUS_RANGE_UM: [f64; 2] = [180.0, 480.0];
/// The opening removing the pipette is this much wider than its outer radius, px.
const OPENING_CLEARANCE_PX: f64 = 2.0;
/// Smallest embryo area accepted, as a share of the smallest circle searched.
const MIN_AREA_SHARE: f64 = 0.3;
/// Largest object accepted as the embryo, as a share of the largest circle searched (the
/// embryo may stay joined to the holding pipette's mouth).
const MAX_AREA_SHARE: f64 = 2.5;
/// The contour is lost when fewer than this share of its points find the rim.
const MIN_ON_RIM_SHARE: f64 = 0.5;

/// Everything the [`crate::DeformTracker`] needs.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackerConfig {
    /// Pixel size, µm per px.
    pub um_per_px: f64,
    /// Margin of the region of interest around the previous contour, px.
    pub roi_margin_px: u32,
    /// Spacing of the contour's control points, px.
    pub point_spacing_px: f64,
    /// 5×5 binomial blurs of the enhanced image before its edge energy.
    pub edge_blur_passes: u32,
    /// Weight of the line (brightness) energy of the enhanced image.
    pub w_line: f64,
    /// Weight of the edge energy of the enhanced image.
    pub w_edge: f64,
    /// The contour is lost when its area falls below this share of the previous frame's.
    pub collapse_area_ratio: f64,
    /// The contour is lost when its perimeter falls below this share of the previous one's.
    pub collapse_perimeter_ratio: f64,
    /// The tip touches the membrane when the contour along the axis is this close, px.
    pub contact_gap_px: f64,
    /// The contour is lost when fewer than this share of its points find the rim (or lie on
    /// the pipette's face).
    pub min_on_rim_share: f64,
    /// Pipette detection.
    pub pipette: PipetteParams,
    /// Enhancement.
    pub enhance: EnhanceParams,
    /// Circle fit.
    pub hough: HoughParams,
    /// Snake.
    pub snake: SnakeParams,
    /// Rim refinement.
    pub rim: RimParams,
    /// Dimple angle.
    pub dimple: DimpleParams,
}

impl Default for TrackerConfig {
    /// The paper's optics: 4 µm/px, a 100 µm pipette, zebrafish embryos.
    fn default() -> Self {
        Self::for_optics(
            PAPER_UM_PER_PX,
            PAPER_PIPETTE_OUTER_DIAMETER_UM,
            EMBRYO_RADIUS_RANGE_UM,
        )
    }
}

impl TrackerConfig {
    /// The configuration for a pixel size, an injection pipette's outer diameter and a range
    /// of embryo radii (µm): the pipette's half-width, the opening that removes it, the Hough
    /// radii and the smallest embryo area follow from them.
    pub fn for_optics(um_per_px: f64, pipette_outer_diameter_um: f64, radius_range_um: [f64; 2]) -> Self {
        let half_width_px = pipette_outer_diameter_um / 2.0 / um_per_px;
        let (r_min, r_max) = (radius_range_um[0] / um_per_px, radius_range_um[1] / um_per_px);
        Self {
            um_per_px,
            roi_margin_px: 24,
            point_spacing_px: 2.0,
            edge_blur_passes: 2,
            w_line: 0.0,
            w_edge: 1.0,
            collapse_area_ratio: 0.7,
            collapse_perimeter_ratio: 0.7,
            contact_gap_px: 1.5,
            min_on_rim_share: MIN_ON_RIM_SHARE,
            pipette: PipetteParams {
                half_width_px,
                template_trim_px: (3.2 * half_width_px).round().max(8.0) as u32,
                template_length_px: (5.0 * half_width_px).round().max(16.0) as u32,
                ..PipetteParams::default()
            },
            enhance: EnhanceParams {
                open_radius_px: (half_width_px + OPENING_CLEARANCE_PX).ceil().max(1.0) as u32,
                min_area_px: (MIN_AREA_SHARE * std::f64::consts::PI * r_min * r_min)
                    .round()
                    .max(1.0) as usize,
                max_area_px: (MAX_AREA_SHARE * std::f64::consts::PI * r_max * r_max)
                    .round()
                    .max(2.0) as usize,
                ..EnhanceParams::default()
            },
            hough: HoughParams {
                min_radius_px: r_min,
                max_radius_px: r_max,
                ..HoughParams::default()
            },
            snake: SnakeParams {
                max_iterations: 200,
                ..SnakeParams::default()
            },
            rim: RimParams::default(),
            dimple: DimpleParams::default(),
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), DeformError> {
        check_range("um_per_px", self.um_per_px, 1e-3, 1e3)?;
        check_range("roi_margin_px", f64::from(self.roi_margin_px), 1.0, 1e4)?;
        check_range("point_spacing_px", self.point_spacing_px, 0.25, 100.0)?;
        check_range("edge_blur_passes", f64::from(self.edge_blur_passes), 0.0, 16.0)?;
        check_range("w_line", self.w_line, -1e3, 1e3)?;
        check_range("w_edge", self.w_edge, -1e3, 1e3)?;
        check_range("collapse_area_ratio", self.collapse_area_ratio, 0.0, 1.0)?;
        check_range(
            "collapse_perimeter_ratio",
            self.collapse_perimeter_ratio,
            0.0,
            1.0,
        )?;
        check_range("contact_gap_px", self.contact_gap_px, 0.0, 1e3)?;
        check_range("min_on_rim_share", self.min_on_rim_share, 0.0, 1.0)?;
        self.pipette.validate()?;
        self.enhance.validate()?;
        self.hough.validate()?;
        self.snake.validate()?;
        self.rim.validate()?;
        self.dimple.validate()
    }
}
