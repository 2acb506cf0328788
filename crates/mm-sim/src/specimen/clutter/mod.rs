//! A dish or slide with debris at low magnification: the DFTS adverse case (5x, ~3.5 µm/px).
//!
//! # Model
//! Everything is a grey absorber summed in optical density over a smooth, uneven background,
//! `T_c = T_bg(x) · exp(-(n + b·tint_c))`: `n` the neutral density of fibres, bubbles and cells,
//! `b` the density of debris, which is slightly brown (absorbs blue a little more).
//! * Debris: irregular blobs (random low-order harmonic outlines), log-uniform sizes so that
//!   small ones dominate, some in clumps, darker towards their refracting edge.
//! * Fibres: thin curved threads (a random walk of headings), partly outside the view.
//! * Bubbles and droplets: a bright centre (they focus light; `T` may reach 1) inside a thick dark
//!   refraction rim, thinner for oil droplets.
//! * Cells: round, translucent, with a slightly darker rim.
//!
//! # Labels
//! The round cells are labelled `1..=n` in placement order (they never overlap each other or a
//! bubble, so each mask is a digital disk, 4-connected); debris, fibres and bubbles are not cells
//! and stay 0. With `cell_count = 0`, `labels` is empty.
//!
//! [`ClutterParams::clean`] is the nearly clean dish of the DFTS clean-background scene.
//!
//! # Code
//! [`generate_clutter`] draws the background, has `objects` paint bubbles, cells, debris and
//! fibres (in that order, from the same random stream) into optical density layers, and composes
//! the transmittance.

mod objects;

use serde::{Deserialize, Serialize};

use self::objects::{paint_bubbles, paint_cells, paint_debris, paint_fibres, Layers};
use super::labels::cell_truths;
use super::noise::{CoarseField, Tile};
use super::validate::{check_order, check_range};
use super::{ParamError, SpecimenImage};
use crate::rng::SimRng;

/// Extra absorption of debris per channel (R, G, B), scaled by `debris_tint`.
const DEBRIS_TINT_RGB: [f64; 3] = [0.0, 0.4, 1.0];
/// Grain of the texture inside debris and cells.
const GRAIN_UM: f64 = 4.0;
/// Plane waves summed for the background unevenness.
const BACKGROUND_WAVES: usize = 6;

/// Parameters of the cluttered dish.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClutterParams {
    /// Mean transmittance of the empty dish (0.05 to 1).
    pub background_transmittance: f64,
    /// Relative amplitude of the smooth background unevenness (0 to 0.5).
    pub background_unevenness: f64,
    /// Wavelength of the background unevenness, µm (10 to 100000).
    pub background_scale_um: f64,
    /// Debris particles per mm² (0 to 1000).
    pub debris_per_mm2: f64,
    /// Smallest debris size (equivalent diameter), µm (0.5 to 2000).
    pub debris_size_min_um: f64,
    /// Largest debris size, µm (0.5 to 2000, at least the minimum).
    pub debris_size_max_um: f64,
    /// Optical density of the darkest debris (0 to 5).
    pub debris_od: f64,
    /// Brownish tint of debris: extra blue (and some green) absorption, relative (0 to 1).
    pub debris_tint: f64,
    /// Number of fibres (0 to 100).
    pub fibre_count: u32,
    /// Shortest fibre, µm (1 to 100000).
    pub fibre_length_min_um: f64,
    /// Longest fibre, µm (1 to 100000, at least the minimum).
    pub fibre_length_max_um: f64,
    /// Mean fibre width, µm (0.1 to 100).
    pub fibre_width_um: f64,
    /// Optical density of a fibre (0 to 5).
    pub fibre_od: f64,
    /// Number of air bubbles and oil droplets (0 to 100).
    pub bubble_count: u32,
    /// Smallest bubble diameter, µm (1 to 10000).
    pub bubble_diameter_min_um: f64,
    /// Largest bubble diameter, µm (1 to 10000, at least the minimum).
    pub bubble_diameter_max_um: f64,
    /// Optical density of a bubble's dark rim (0 to 5).
    pub bubble_rim_od: f64,
    /// Number of round cells (0 to 10000; fewer when the dish is full).
    pub cell_count: u32,
    /// Smallest cell diameter, µm (1 to 500).
    pub cell_diameter_min_um: f64,
    /// Largest cell diameter, µm (1 to 500, at least the minimum).
    pub cell_diameter_max_um: f64,
    /// Optical density of a cell's body (0 to 5).
    pub cell_od: f64,
    /// Extra optical density of a cell's rim (0 to 5).
    pub cell_rim_od: f64,
    /// Scale of every object's optical density: 1 as given, 0 invisible (0 to 10).
    pub contrast: f64,
}

impl Default for ClutterParams {
    /// The DFTS adverse case: a dirty dish with debris, fibres, a few bubbles and cells.
    fn default() -> Self {
        Self {
            background_transmittance: 0.85,
            background_unevenness: 0.04,
            background_scale_um: 1500.0,
            debris_per_mm2: 15.0,
            debris_size_min_um: 4.0,
            debris_size_max_um: 150.0,
            debris_od: 1.2,
            debris_tint: 0.15,
            fibre_count: 4,
            fibre_length_min_um: 300.0,
            fibre_length_max_um: 1500.0,
            fibre_width_um: 5.0,
            fibre_od: 0.5,
            bubble_count: 3,
            bubble_diameter_min_um: 60.0,
            bubble_diameter_max_um: 400.0,
            bubble_rim_od: 1.2,
            cell_count: 25,
            cell_diameter_min_um: 12.0,
            cell_diameter_max_um: 30.0,
            cell_od: 0.08,
            cell_rim_od: 0.3,
            contrast: 1.0,
        }
    }
}

impl ClutterParams {
    /// A nearly clean dish: the smooth background and a few small particles.
    pub fn clean() -> Self {
        Self {
            background_unevenness: 0.03,
            debris_per_mm2: 0.5,
            debris_size_max_um: 20.0,
            fibre_count: 0,
            bubble_count: 0,
            cell_count: 0,
            ..Self::default()
        }
    }

    /// Checks every field against its documented range, naming the first offending key.
    pub fn validate(&self) -> Result<(), ParamError> {
        let ranges: [(&'static str, f64, f64, f64); 22] = [
            (
                "background_transmittance",
                self.background_transmittance,
                0.05,
                1.0,
            ),
            ("background_unevenness", self.background_unevenness, 0.0, 0.5),
            ("background_scale_um", self.background_scale_um, 10.0, 100_000.0),
            ("debris_per_mm2", self.debris_per_mm2, 0.0, 1000.0),
            ("debris_size_min_um", self.debris_size_min_um, 0.5, 2000.0),
            ("debris_size_max_um", self.debris_size_max_um, 0.5, 2000.0),
            ("debris_od", self.debris_od, 0.0, 5.0),
            ("debris_tint", self.debris_tint, 0.0, 1.0),
            ("fibre_count", f64::from(self.fibre_count), 0.0, 100.0),
            ("fibre_length_min_um", self.fibre_length_min_um, 1.0, 100_000.0),
            ("fibre_length_max_um", self.fibre_length_max_um, 1.0, 100_000.0),
            ("fibre_width_um", self.fibre_width_um, 0.1, 100.0),
            ("fibre_od", self.fibre_od, 0.0, 5.0),
            ("bubble_count", f64::from(self.bubble_count), 0.0, 100.0),
            (
                "bubble_diameter_min_um",
                self.bubble_diameter_min_um,
                1.0,
                10_000.0,
            ),
            (
                "bubble_diameter_max_um",
                self.bubble_diameter_max_um,
                1.0,
                10_000.0,
            ),
            ("bubble_rim_od", self.bubble_rim_od, 0.0, 5.0),
            ("cell_count", f64::from(self.cell_count), 0.0, 10_000.0),
            ("cell_diameter_min_um", self.cell_diameter_min_um, 1.0, 500.0),
            ("cell_diameter_max_um", self.cell_diameter_max_um, 1.0, 500.0),
            ("cell_od", self.cell_od, 0.0, 5.0),
            ("cell_rim_od", self.cell_rim_od, 0.0, 5.0),
        ];
        for (key, value, min, max) in ranges {
            check_range(key, value, min, max)?;
        }
        check_range("contrast", self.contrast, 0.0, 10.0)?;
        let pairs = [
            (
                ("debris_size_min_um", self.debris_size_min_um),
                ("debris_size_max_um", self.debris_size_max_um),
            ),
            (
                ("fibre_length_min_um", self.fibre_length_min_um),
                ("fibre_length_max_um", self.fibre_length_max_um),
            ),
            (
                ("bubble_diameter_min_um", self.bubble_diameter_min_um),
                ("bubble_diameter_max_um", self.bubble_diameter_max_um),
            ),
            (
                ("cell_diameter_min_um", self.cell_diameter_min_um),
                ("cell_diameter_max_um", self.cell_diameter_max_um),
            ),
        ];
        pairs
            .into_iter()
            .try_for_each(|(lower, upper)| check_order(lower, upper))
    }
}

/// Generates a `width × height` cluttered dish at `um_per_px`, consuming `rng` deterministically.
///
/// About 40 ms for 1280×1024 at 3.5 µm/px with the defaults.
///
/// # Panics
/// If `um_per_px` is not finite and positive. `params` must pass [`ClutterParams::validate`]:
/// that is checked only in debug builds (which panic otherwise); with invalid params a release
/// build may panic, never finish or give a meaningless scene.
pub fn generate_clutter(
    params: &ClutterParams,
    width: usize,
    height: usize,
    um_per_px: f64,
    rng: &mut SimRng,
) -> SpecimenImage {
    assert!(
        um_per_px.is_finite() && um_per_px > 0.0,
        "um_per_px must be positive, got {um_per_px}"
    );
    debug_assert_eq!(params.validate(), Ok(()));
    let n = width * height;
    if n == 0 {
        return super::blank(width, height, params.background_transmittance as f32);
    }
    let p = params;
    let px = |um: f64| um / um_per_px;
    let (w, h) = (width as f64, height as f64);
    let mut layers = Layers::new(width, height);
    let grain = Tile::new(rng, px(GRAIN_UM), 2);

    // Unevenness as a few random plane waves: smooth and isotropic (value noise shows its grid on
    // an empty background), bounded by `background_unevenness` after normalising.
    let waves: Vec<(f64, f64, f64, f64)> = (0..BACKGROUND_WAVES)
        .map(|_| {
            let k = std::f64::consts::TAU / (px(p.background_scale_um) * rng.range(0.6, 1.4));
            let a = rng.range(0.0, std::f64::consts::TAU);
            (
                k * a.cos(),
                k * a.sin(),
                rng.range(0.0, std::f64::consts::TAU),
                rng.range(0.5, 1.0),
            )
        })
        .collect();
    let norm: f64 = waves.iter().map(|w| w.3).sum();
    let background = CoarseField::new(w, h, (0.05 * px(p.background_scale_um)).max(1.0), |x, y| {
        let wave: f64 = waves
            .iter()
            .map(|&(kx, ky, phase, a)| a * (kx * x + ky * y + phase).cos())
            .sum();
        p.background_transmittance * (1.0 + p.background_unevenness * wave / norm)
    });

    // Bubbles first: cells are kept out of them.
    let bubbles = paint_bubbles(&mut layers, p, um_per_px, rng);
    let placed = paint_cells(&mut layers, &grain, &bubbles, p, um_per_px, rng);
    paint_debris(&mut layers, &grain, p, um_per_px, rng);
    paint_fibres(&mut layers, p, um_per_px, rng);

    let tint: [f32; 3] = DEBRIS_TINT_RGB.map(|t| (1.0 + p.debris_tint * t) as f32);
    let background = background.upsample(width, height);
    let mut transmittance_rgb = vec![0.0f32; 3 * n];
    for idx in 0..n {
        let (neutral, debris) = (layers.neutral[idx], layers.debris[idx]);
        for c in 0..3 {
            let t = background[idx] * (-(neutral + debris * tint[c])).exp();
            transmittance_rgb[3 * idx + c] = t.clamp(f32::MIN_POSITIVE, 1.0);
        }
    }
    let labels = placed.labels;
    let cells = if labels.is_empty() {
        Vec::new()
    } else {
        cell_truths(&labels, width, height, placed.count, um_per_px)
    };
    SpecimenImage {
        width,
        height,
        transmittance_rgb,
        labels,
        cells,
        matter: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(super) fn scene(params: &ClutterParams, seed: u64) -> SpecimenImage {
        generate_clutter(params, 640, 512, 3.5, &mut SimRng::new(seed, 0))
    }

    fn grey(image: &SpecimenImage) -> Vec<f32> {
        image
            .transmittance_rgb
            .chunks(3)
            .map(|t| (t[0] + t[1] + t[2]) / 3.0)
            .collect()
    }

    #[test]
    fn same_seed_same_image_different_seed_different() {
        let p = ClutterParams::default();
        let (a, b, c) = (scene(&p, 3), scene(&p, 3), scene(&p, 4));
        assert_eq!(a.transmittance_rgb, b.transmittance_rgb);
        assert_eq!((&a.labels, &a.cells), (&b.labels, &b.cells));
        assert_ne!(a.transmittance_rgb, c.transmittance_rgb);
    }

    #[test]
    fn default_dish_has_dark_debris_and_is_grey() {
        let p = ClutterParams::default();
        let image = scene(&p, 1);
        let g = grey(&image);
        assert!(image.transmittance_rgb.iter().all(|t| *t > 0.0 && *t <= 1.0));
        let dark = g
            .iter()
            .filter(|&&t| f64::from(t) < 0.5 * p.background_transmittance)
            .count();
        assert!(dark > 200, "{dark} dark pixels");
        // Grey-ish: channels differ by a few per cent at most, on average.
        let tint: f32 = image
            .transmittance_rgb
            .chunks(3)
            .map(|t| (t[0] - t[2]).abs())
            .sum::<f32>()
            / g.len() as f32;
        assert!(tint < 0.03, "mean |R - B| = {tint}");
    }

    #[test]
    fn no_objects_leave_the_smooth_background() {
        let p = ClutterParams {
            debris_per_mm2: 0.0,
            fibre_count: 0,
            bubble_count: 0,
            cell_count: 0,
            ..ClutterParams::default()
        };
        let image = scene(&p, 1);
        assert!(image.labels.is_empty() && image.cells.is_empty());
        let g = grey(&image);
        let (lo, hi) = g
            .iter()
            .fold((f32::MAX, f32::MIN), |(lo, hi), &t| (lo.min(t), hi.max(t)));
        let spread = f64::from(hi - lo) / p.background_transmittance;
        assert!(spread <= 2.0 * p.background_unevenness + 1e-3, "spread {spread}");
        // Smooth: neighbouring pixels differ by far less than the total unevenness.
        let step = g
            .chunks(image.width)
            .flat_map(|row| row.windows(2).map(|w| (w[1] - w[0]).abs()))
            .fold(0.0f32, f32::max);
        assert!(step < 0.002, "largest step {step}");
    }

    #[test]
    fn clean_dish_is_nearly_uniform() {
        let p = ClutterParams::clean();
        let g = grey(&scene(&p, 1));
        let clear = g
            .iter()
            .filter(|&&t| (f64::from(t) / p.background_transmittance - 1.0).abs() <= 0.05)
            .count();
        assert!(
            clear as f64 > 0.995 * g.len() as f64,
            "{clear} of {} pixels are background",
            g.len()
        );
    }

    #[test]
    fn validate_names_the_bad_key() {
        assert_eq!(ClutterParams::default().validate(), Ok(()));
        assert_eq!(ClutterParams::clean().validate(), Ok(()));
        let bad = |edit: fn(&mut ClutterParams)| {
            let mut p = ClutterParams::default();
            edit(&mut p);
            p.validate().unwrap_err().key
        };
        assert_eq!(bad(|p| p.debris_size_min_um = 500.0), "debris_size_min_um");
        assert_eq!(bad(|p| p.debris_per_mm2 = -1.0), "debris_per_mm2");
        assert_eq!(
            bad(|p| p.background_transmittance = 1.5),
            "background_transmittance"
        );
        assert_eq!(bad(|p| p.contrast = f64::NAN), "contrast");
    }

    #[test]
    #[ignore = "writes /tmp/clutter_preview.ppm for viewing"]
    fn preview() {
        use crate::specimen::preview::write_ppm;
        let large = |p: &ClutterParams| generate_clutter(p, 1280, 1024, 3.5, &mut SimRng::new(1, 0));
        write_ppm("/tmp/clutter_preview.ppm", &large(&ClutterParams::default()));
        write_ppm("/tmp/clutter_clean_preview.ppm", &large(&ClutterParams::clean()));
    }
}
