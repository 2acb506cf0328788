//! The `embryo` scene: zebrafish embryo microinjection with deformation ground truth
//! (Karimirad et al., "A vision-based methodology to dynamically track and describe cell
//! deformation during cell micromanipulation").
//!
//! ## Overview
//! A bright-field view (default 1280×1024 Gray8, 4 µm/px, 30 fps) of an embryo held by a
//! holding pipette from the left and indented by an injection pipette from the right along a
//! horizontal axis. The pipette displacement `d` (µm) sets the frame: `d < 0` is the approach
//! (the tip `|d|` µm right of the undeformed membrane), `d ≥ 0` contact with a dimple whose
//! dimple angle follows this embryo's law `ln α = c2·d² + c1·d + c0` (paper eq. 2, its
//! coefficients drawn per embryo about the configured ones: see [`AlphaLawConfig`]). The
//! image model: non-uniform illumination (vignette, gradient, blotches; paper Fig. 2), shot and
//! read noise, debris specks, a granular interior with a lighter blastoderm cap, a dark
//! membrane rim whose centre line is the true contour, a faint halo, dark pipette walls, an
//! optical blur; everything anti-aliased.
//!
//! ## Entry points
//! - [`EmbryoConfig`]: defaults, TOML over them ([`EmbryoConfig::from_toml_str`],
//!   [`EmbryoConfig::load`]), [`EmbryoConfig::validate`].
//! - [`EmbryoScene::new`]: draws this seed's embryo (radius, stiffness, texture, background).
//! - [`EmbryoScene::render`]: the frame at a displacement, with its [`EmbryoTruth`];
//!   [`EmbryoScene::truth`] the truth alone.
//! - [`measure_alpha_deg`]: the reference dimple-angle measurement on a contour polygon.
//! - [`default_displacements_um`]: the paper's indentation run.
//!
//! ## Conventions
//! Image frame (x right, y down, origin at the top-left pixel's centre), pixels, except `d` and
//! radii in µm where named so. Angles in degrees (the paper's unit for α). The contour runs
//! counter-clockwise *as displayed* (y down: its shoelace sum in image coordinates is negative).
//! Deterministic: the same config, seed and `d` give the same bytes, whatever was rendered
//! before.
//!
//! ## The deformation
//! For `d ≥ 0` the membrane is, counter-clockwise from the contact point: the membrane under
//! the pipette's end face between the edge lines `y = axis ∓ w` (flat where pressed, at
//! `d = 0` the untouched circle); a free membrane leaving each edge point along the ray that
//! makes the measured α equal the law (rays at `β₀ ± α/2`, `β₀` the bisector of the undeformed
//! circle's tangents at the edge lines, 0 on a centred axis), a circular arc that meets the
//! circle tangentially from inside; the undeformed arc round the back. The tip sits
//! `δ(d) = limit·r·d / (d + d_half)` inside the undeformed contact point ([`depth_um`];
//! defaults 0.85 and 450 µm: δ(400 µm) = 0.40 r, δ(800 µm) = 0.54 r). Each embryo's law starts
//! at its circle's `180° + 2 asin(w/r)` at `d = 0` (the mean radius's is eq. 2's
//! `exp(5.29055)` = 198.45°), so first contact is continuous with the approach.
//!
//! ## Example
//! ```
//! use mm_core::{Frame, PixelFormat};
//! use mm_sim::embryo::{measure_alpha_deg, EmbryoConfig, EmbryoScene};
//!
//! let mut scene = EmbryoScene::new(EmbryoConfig::default(), 1).unwrap();
//! let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
//! let truth = scene.render(400.0, &mut frame);
//! assert_eq!((frame.width(), frame.height()), (1280, 1024));
//! let alpha = truth.alpha_deg.unwrap();
//! assert!((alpha - scene.law().alpha_deg(400.0)).abs() < 1e-9);
//! let measured = measure_alpha_deg(&truth.contour_px, truth.axis_y_px, truth.half_width_px, truth.tip_px.x);
//! assert!((measured.unwrap() - alpha).abs() < 0.1);
//! ```

mod background;
mod config;
mod measure;
mod render;
mod shape;
mod texture;
mod validate;

use mm_core::{Frame, Point2, Px};

pub use config::{
    AlphaLawConfig, EmbryoBodyConfig, EmbryoCameraConfig, EmbryoConfig, EmbryoOpticsConfig,
    IlluminationConfig, NoiseConfig, PipettesConfig, DRAW_CLAMP_SD, EMBRYO_KEYS,
};
pub use measure::{measure_alpha_deg, FIT_LENGTH_PX};
pub use shape::{
    depth_um, AlphaLaw, ALPHA_MAX_DEG, ALPHA_MIN_DEG, CONTOUR_SPACING_PX, MAX_DISPLACEMENT_UM, MAX_GAP_UM,
};

use crate::config::ConfigError;
use crate::rng::SimRng;
use render::Renderer;
use shape::Body;

/// Random streams of one seed: the embryo's draws, its texture, the background, frame noise.
const STREAM_BODY: u64 = 0xE0;
const STREAM_TEXTURE: u64 = 0xE1;
const STREAM_BACKGROUND: u64 = 0xE2;
const STREAM_FRAME_NOISE: u64 = 0xE3;

/// Ground truth of one frame.
///
/// The contour is the membrane's centre line: the undeformed circle for `d < 0`; for `d ≥ 0`
/// the flat contact face `x = tip_px.x` between the edge lines `y = axis ∓ w`, the two free
/// membranes (cubic Béziers leaving the edges along the rays of the law's α and rejoining the
/// circle tangentially beyond where the walls leave it) and the undeformed arc. The dimple
/// depth is `δ(d) = limit·r·d / (d + d_half)` ([`depth_um`]).
#[derive(Clone, Debug, PartialEq)]
pub struct EmbryoTruth {
    /// The displacement drawn, µm: the one asked for, clamped to
    /// `[-MAX_GAP_UM, MAX_DISPLACEMENT_UM]` (NaN drawn as `-MAX_GAP_UM`).
    pub d_um: f64,
    /// Closed polygon (last vertex joins the first), ≤ [`CONTOUR_SPACING_PX`] between
    /// vertices, counter-clockwise as displayed; first vertex the contact point (`d ≥ 0`) or the
    /// circle's point on the axis (`d < 0`).
    pub contour_px: Vec<Point2<Px>>,
    /// The law's dimple angle, degrees; `None` before contact (`d < 0`).
    pub alpha_deg: Option<f64>,
    /// Injection pipette tip centre (on the axis; on the dimple bottom once in contact).
    pub tip_px: Point2<Px>,
    /// The injection axis, image y.
    pub axis_y_px: f64,
    /// Undeformed embryo centre.
    pub centre_px: Point2<Px>,
    /// Undeformed radius, px.
    pub radius_px: f64,
    /// Half the injection pipette's outer diameter (`w` of the dimple angle), px.
    pub half_width_px: f64,
    /// Dimple depth `δ(d)`, px (0 before contact).
    pub depth_px: f64,
}

/// One embryo (one seed) ready to render any displacement.
#[derive(Debug)]
pub struct EmbryoScene {
    config: EmbryoConfig,
    body: Body,
    seed: u64,
    renderer: Renderer,
}

impl EmbryoScene {
    /// Validates `config` and draws this seed's embryo: radius from N(mean, sd·mean), the
    /// stiffness factor `1 + ε` with ε from N(0, stiffness_sd_fraction), both clamped to
    /// ±[`DRAW_CLAMP_SD`] sd, and its law from them ([`AlphaLawConfig`]); then its texture and
    /// the static background.
    pub fn new(config: EmbryoConfig, seed: u64) -> Result<Self, ConfigError> {
        config.validate()?;
        let mut rng = SimRng::new(seed, STREAM_BODY);
        let e = &config.embryo;
        let radius_um =
            e.radius_um * (1.0 + e.radius_sd_fraction * rng.normal().clamp(-DRAW_CLAMP_SD, DRAW_CLAMP_SD));
        let stiffness =
            1.0 + config.law.stiffness_sd_fraction * rng.normal().clamp(-DRAW_CLAMP_SD, DRAW_CLAMP_SD);
        let upp = config.camera.um_per_px;
        let half_width_px = config.pipettes.injection_outer_diameter_um / 2.0 / upp;
        let v_axis = -config.pipettes.axis_offset_px;
        let circle_ratio = shape::circle_alpha_deg(radius_um / upp, v_axis, half_width_px)
            / shape::circle_alpha_deg(e.radius_um / upp, v_axis, half_width_px);
        let body = Body {
            centre: Point2::new(e.centre_px[0], e.centre_px[1]),
            radius_px: radius_um / upp,
            axis_y_px: e.centre_px[1] + config.pipettes.axis_offset_px,
            half_width_px,
            um_per_px: upp,
            body_config: e.clone(),
            law: shape::embryo_law(&config.law.mean_law(), circle_ratio, stiffness),
        };
        let renderer = Renderer::new(
            &config,
            &body,
            &mut SimRng::new(seed, STREAM_TEXTURE),
            &mut SimRng::new(seed, STREAM_BACKGROUND),
        );
        Ok(Self {
            config,
            body,
            seed,
            renderer,
        })
    }

    /// The configuration the scene was built from.
    pub fn config(&self) -> &EmbryoConfig {
        &self.config
    }

    /// The seed the scene was built from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Renders the frame at displacement `d_um` into `frame` (reshaped to the camera, Gray8;
    /// its index and timestamp are left to the caller) and returns the truth.
    pub fn render(&mut self, d_um: f64, frame: &mut Frame) -> EmbryoTruth {
        let truth = self.truth(d_um);
        // Noise depends on (seed, d) only, so any frame can be rendered alone; `+ 0.0` folds −0.
        let stream = STREAM_FRAME_NOISE ^ (truth.d_um + 0.0).to_bits();
        self.renderer.draw(
            &truth.contour_px,
            truth.tip_px,
            &mut SimRng::new(self.seed, stream),
            frame,
        );
        truth
    }

    /// The truth at displacement `d_um`, without rendering.
    pub fn truth(&self, d_um: f64) -> EmbryoTruth {
        let d = Body::drawn_displacement_um(d_um);
        let membrane = self.body.membrane(d);
        EmbryoTruth {
            d_um: d,
            contour_px: membrane.contour,
            alpha_deg: membrane.alpha_deg,
            tip_px: membrane.tip,
            axis_y_px: self.body.axis_y_px,
            centre_px: self.body.centre,
            radius_px: self.body.radius_px,
            half_width_px: self.body.half_width_px,
            depth_px: self.body.depth_px(d),
        }
    }

    /// This embryo's true law (its offset ε included in `c0`).
    pub fn law(&self) -> AlphaLaw {
        self.body.law
    }

    /// This embryo's true undeformed radius, µm.
    pub fn radius_um(&self) -> f64 {
        self.body.radius_px * self.body.um_per_px
    }
}

/// The paper's standard indentation run: d = 0, 10, …, 800 µm (prepend negative values for
/// pre-contact frames).
pub fn default_displacements_um() -> Vec<f64> {
    (0..=80).map(|i| f64::from(i) * 10.0).collect()
}
