//! Motion-cue tip detection (DFTS §III-B): find a moving tool's tip from the difference of
//! successive frames, then repeat until the estimates agree with the motion.
//!
//! # The paper's method
//! The user (or the workflow) moves the manipulator. In the difference of two temporally
//! adjacent frames the static background cancels and only the moving tool remains, even when
//! it is out of focus; the strongest Harris corner (eq. 1–3, [`crate::harris`]) of that
//! difference image is taken as the tip. The operation is "executed repeatedly until the
//! estimated position is in consensus with the motion".
//!
//! # What we add, and why
//! The plain method lands on the tip only when the tip dominates the difference image. On the
//! simulator (and on real rigs) it does not always: with a blurred, cluttered view the two
//! long strips the shank's edges leave in the difference are stronger than the faint tip, the
//! strongest corner sits where the strips part, 10–30 px behind the tip, and where the needle
//! passes over dark debris the difference vanishes (a bright-field image is the background
//! *times* the tool's transmission). So each frame pair goes through these stages:
//!
//! 1. **Relative motion energy.** Both frames are blurred (5×5 Gaussian, as OpenCV's) and
//!    `E = |Gₜ − Gₜ₋₁| / max(Gₜ, Gₜ₋₁)`: the relative change, which divides out the
//!    specimen's transmittance and the vignetting, so the tool is as visible over debris as over
//!    clear glass.
//! 2. **Noise threshold.** The noise level `σ` is estimated robustly (the median of `E` over the
//!    frame is `0.6745 σ`, as most pixels are static); only `E > zσ` counts as motion
//!    ([`MotionCueConfig::noise_threshold_sigmas`]).
//! 3. **The paper's Harris stage**, on `max(E − zσ, 0)` at half resolution with a border
//!    margin (a shank leaving the image is a false corner there): its strongest corner is a
//!    seed on the moving tool.
//! 4. **The moving blob's extremity.** The connected region of `E > zσ` around the seed (grown
//!    at half resolution too) is the moving tool; its principal axis is the needle's axis; of
//!    its two ends, one at the image border or the wider one is the shank, the other the tip
//!    (the choice is remembered across frames, as the needle's orientation does not change).
//!    The blob's farthest pixel along the axis is the coarse tip; the blob's pixels within
//!    25 px of it give the local axis.
//! 5. **Sub-pixel apex from the current frame** ([`TipRefinement::Silhouette`]). The difference
//!    shows where the tool moved, but not which end is the apex of the *current* frame (when
//!    the tool retracts, the difference's front is the previous tip). So the apex is measured
//!    on the current frame's silhouette: darkening `D = 1 − Gₜ / B` against a background `B`
//!    that is the brightest value recently seen at each pixel (a leaky maximum: the tool is
//!    darker than what it covers). Across a band along the axis, `W(s) = Σ D` is the needle's
//!    width profile (times its opacity) blurred along the axis: a line `W = a + b·s` behind the
//!    apex and 0 ahead of it. Blurring a profile preserves its area, so the apex `s*` solves
//!    `∫ W ds = ∫^{s*} (a + b·s) ds`, whatever the blur (focus, optics, motion); the lateral
//!    centroid of `D` just behind the apex centres it across the axis. Two passes re-centre
//!    the band on the result. Frames whose profile does not look like a tip give no estimate
//!    rather than a wrong one: no silhouette behind or silhouette ahead (the tip is hidden in
//!    debris, or the blob is a piece of the shank), a width that does not grow behind the
//!    apex, or a background not yet seen behind the tip (a pixel's background counts once its
//!    brightest value exceeds its darkest by 25 %, i.e. the tool has both covered and
//!    uncovered it).
//! 6. **Consensus.** [`MotionCueDetector`] keeps the last estimates; once
//!    [`MotionCueConfig::agreement_frames`] consecutive ones fit constant-velocity motion
//!    within [`MotionCueConfig::agreement_tolerance_px`], it reports the fitted position at the
//!    latest frame with a confidence.
//!
//! [`TipRefinement::HarrisCorner`] keeps the paper's method alone (full-resolution Harris on
//! the thresholded relative difference, sub-pixel peak) for comparison and for tools that are
//! not darker than the background.
//!
//! # Which frame a detection refers to
//! An estimate from the pair `(t − 1, t)` is the tip in frame `t`, the later frame: stage 5
//! measures the current frame's apex.
//!
//! # Measured (`tests/motion_cue_sim.rs`, simulator, 640×512 at 3.5 µm/px, 30 fps)
//! Clean DFTS scene, line motion at 100–200 µm/s, 600 frames: mean error 0.20 px, max 1.1 px,
//! 100 % within 5 px, an estimate on 99 % of the pairs in which the tip moved; blurred and
//! cluttered scene: 1.01 px, max 3.3 px, 100 % within 5 px, estimates on 93 % (the paper:
//! 1.78 px and 3.21 px, 98.2 % within 5 px, distance to the path only). The paper's method
//! alone ([`TipRefinement::HarrisCorner`]) on the clean scene: 4.9 px mean, 95 % within 5 px.
//! At 1280×1024 one frame costs ≈ 1.8 ms on one core (`benches/bench_detect.rs`).
//!
//! # Limitations
//! - The silhouette stage needs a tool darker than what it covers (steel needles in
//!   bright field); for a glass pipette use [`TipRefinement::HarrisCorner`].
//! - A tool that starts from rest and moves along its own axis hides the background behind
//!   its tip: until it has travelled ~20 px, estimates are withheld or biased by up to ~2 px
//!   (measured on a synthetic needle, see the tests).
//! - Below ~0.5 px of motion a frame (≈ 50 µm/s at 3.5 µm/px and 30 fps) the cue weakens: in
//!   the cluttered scene only half the pairs then give an estimate.

mod blob;
mod consensus;
mod silhouette;

use std::collections::VecDeque;

use mm_core::{Frame, ImageView, Point2, Px, Timestamp, Vector2};

use crate::error::VisionError;
use crate::filters::{gaussian_blur_5x5_into, BlurScratch, Plane};
use crate::harris::{strongest_corner, Harris, HarrisParams, PeakSearch};

/// Ratio of the median of `|N(0, σ)|` to `σ`: turns the median of the (mostly static) energy
/// image into the noise level.
const MEDIAN_ABS_NORMAL: f64 = 0.674_489_750_196_081_7;
/// Grey level below which the relative difference is taken against this floor instead: inside
/// the dark shank a one-level change would otherwise be a 20 % "change".
const ENERGY_FLOOR_GREY: f32 = 16.0;
/// Relative changes below this never count as motion, even in a noise-free image (1 %).
const MIN_ENERGY_THRESHOLD: f64 = 0.01;
/// Histogram of the energy for the noise median: bins over `[0, HISTOGRAM_RANGE)`.
const HISTOGRAM_BINS: usize = 4096;
const HISTOGRAM_RANGE: f32 = 0.25;
/// Half-resolution rows between those entered in the histogram.
const HISTOGRAM_ROW_STEP: u32 = 2;
/// Full-resolution pixels per half-resolution pixel.
const HALF_RES_AREA: usize = 4;
/// Fixed-point fraction bits of the background model (1/16 grey level).
const BACKGROUND_FRACTION_BITS: u32 = 4;
const BACKGROUND_ONE: f64 = (1u32 << BACKGROUND_FRACTION_BITS) as f64;

/// A tip found by the motion cue.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// Tip position, image frame, in the later frame of the pair.
    pub position: Point2<Px>,
    /// How much to trust it, in `[0, 1]` (see [`MotionCueReport`]).
    pub confidence: f64,
}

/// How the tip is localised once the moving blob is found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TipRefinement {
    /// The paper alone: the strongest Harris corner of the thresholded relative difference at
    /// full resolution, sub-pixel. Works for any tool that moves; biased by the blur and by the
    /// motion (the difference spans both frames' tips).
    HarrisCorner,
    /// Stages 4–5 of the module docs: blob extremity, then the apex of the current frame's
    /// silhouette. Needs a tool darker than the background (bright-field, opaque needle).
    Silhouette,
}

/// Parameters of [`MotionCueDetector`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionCueConfig {
    /// Blur both frames with the 5×5 Gaussian before differencing (noise ÷ 3.7).
    pub blur: bool,
    /// Harris parameters of the corner stage.
    pub harris: HarrisParams,
    /// Motion threshold `z` in noise standard deviations.
    pub noise_threshold_sigmas: f64,
    /// Corners and tips this close to the image border are ignored, px.
    pub border_margin_px: u32,
    /// Localisation method.
    pub refinement: TipRefinement,
    /// Leak of the background model, grey levels per frame: how fast a brightness seen once is
    /// forgotten (illumination drift, a tool that has come to rest).
    pub background_leak_grey_per_frame: f64,
    /// Smallest moving blob that counts as the tool, pixels (smaller ones are noise, or a
    /// shank far away trembling while the tip stands still).
    pub min_blob_px: u32,
    /// The blob search stops growing here, pixels (bounds the work on a frame that moves all
    /// over).
    pub max_blob_px: u32,
    /// Consecutive estimates that must agree for a consensus (at least 2).
    pub agreement_frames: usize,
    /// Largest distance, px, of an estimate from the constant-velocity fit through the run.
    pub agreement_tolerance_px: f64,
}

impl Default for MotionCueConfig {
    fn default() -> Self {
        Self {
            blur: true,
            harris: HarrisParams::default(),
            noise_threshold_sigmas: 3.0,
            border_margin_px: 8,
            refinement: TipRefinement::Silhouette,
            background_leak_grey_per_frame: 0.125,
            min_blob_px: 200,
            max_blob_px: 200_000,
            agreement_frames: 5,
            agreement_tolerance_px: 2.0,
        }
    }
}

fn positive_finite(name: &'static str, value: f64) -> Result<(), VisionError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(VisionError::InvalidParameter {
            name,
            value,
            reason: "must be a finite, positive number",
        })
    }
}

impl MotionCueConfig {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), VisionError> {
        self.harris.validate()?;
        positive_finite("noise_threshold_sigmas", self.noise_threshold_sigmas)?;
        positive_finite("agreement_tolerance_px", self.agreement_tolerance_px)?;
        let leak = self.background_leak_grey_per_frame;
        if !(leak.is_finite() && (0.0..=255.0).contains(&leak)) {
            return Err(VisionError::InvalidParameter {
                name: "background_leak_grey_per_frame",
                value: leak,
                reason: "must be within 0..=255 grey levels per frame",
            });
        }
        if self.agreement_frames < 2 {
            return Err(VisionError::InvalidParameter {
                name: "agreement_frames",
                value: self.agreement_frames as f64,
                reason: "must be at least 2",
            });
        }
        if self.min_blob_px == 0 || self.min_blob_px > self.max_blob_px {
            return Err(VisionError::InvalidParameter {
                name: "min_blob_px",
                value: f64::from(self.min_blob_px),
                reason: "must be at least 1 and at most max_blob_px",
            });
        }
        Ok(())
    }
}

/// What one frame gave.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotionCueReport {
    /// This pair's estimate of the tip in the latest frame. Confidence: for
    /// [`TipRefinement::Silhouette`], the goodness of the width-line fit (R²) times how cleanly
    /// the silhouette ends (1 − floor ahead / level behind); for
    /// [`TipRefinement::HarrisCorner`], `1 − threshold / peak energy`. `None` when nothing moved
    /// enough or the tip could not be localised.
    pub estimate: Option<Detection>,
    /// The consensus: `Some` when the last `agreement_frames` estimates (one per frame, none
    /// missing) fit constant-velocity motion within the tolerance. Position: the fit at this
    /// frame; confidence: `1 − rms residual / tolerance`.
    pub consensus: Option<Detection>,
}

/// Intermediate figures of the last frame, for logs and tuning.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotionCueDiagnostics {
    /// Noise level of the relative difference, `σ`.
    pub noise_sigma: f64,
    /// Motion threshold used, `max(zσ, 1 %)`.
    pub threshold: f64,
    /// The Harris seed, if a positive corner was found.
    pub seed: Option<Point2<Px>>,
    /// Pixels in the moving blob.
    pub blob_px: usize,
    /// Coarse tip (the blob's extremity), if found.
    pub coarse_tip: Option<Point2<Px>>,
    /// Unit vector from the shank towards the tip, if found.
    pub tip_direction: Option<Vector2<Px>>,
}

/// The DFTS motion-cue detector: feed it every frame; it compares each with the previous one.
#[derive(Debug)]
pub struct MotionCueDetector {
    config: MotionCueConfig,
    harris: Harris,
    blur_scratch: BlurScratch,
    current: Plane<u8>,
    previous: Plane<u8>,
    has_previous: bool,
    background: Plane<u16>,
    energy_half: Plane<f32>,
    /// Darkest blurred value seen at each half-resolution pixel since the start.
    darkest_half: Plane<u8>,
    energy_full: Plane<f32>,
    response: Plane<f32>,
    histogram: Vec<u32>,
    visited: Plane<u8>,
    generation: u8,
    visited_full: Plane<u8>,
    generation_full: u8,
    local: Vec<(u32, u32)>,
    stack: Vec<(u32, u32)>,
    blob: Vec<(u32, u32)>,
    orientation_vote: (f64, f64),
    history: VecDeque<(f64, Point2<Px>)>,
    diagnostics: MotionCueDiagnostics,
}

/// The samples at even columns of a row: the half-resolution grid (the last column included
/// when the width is odd).
fn even_samples(row: &[u8]) -> impl Iterator<Item = u8> + '_ {
    row.chunks(2).map(|pair| pair[0])
}

impl MotionCueDetector {
    /// A detector with validated `config`.
    pub fn new(config: MotionCueConfig) -> Result<Self, VisionError> {
        config.validate()?;
        Ok(Self {
            harris: Harris::new(config.harris)?,
            config,
            blur_scratch: BlurScratch::default(),
            current: Plane::default(),
            previous: Plane::default(),
            has_previous: false,
            background: Plane::default(),
            energy_half: Plane::default(),
            darkest_half: Plane::default(),
            energy_full: Plane::default(),
            response: Plane::default(),
            histogram: vec![0; HISTOGRAM_BINS],
            visited: Plane::default(),
            generation: 0,
            visited_full: Plane::default(),
            generation_full: 0,
            local: Vec::new(),
            stack: Vec::new(),
            blob: Vec::new(),
            orientation_vote: (0.0, 0.0),
            history: VecDeque::with_capacity(config.agreement_frames + 1),
            diagnostics: MotionCueDiagnostics::default(),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &MotionCueConfig {
        &self.config
    }

    /// Intermediate figures of the last frame.
    pub fn diagnostics(&self) -> MotionCueDiagnostics {
        self.diagnostics
    }

    /// Forgets the previous frame, the background, the orientation and the estimates.
    pub fn reset(&mut self) {
        self.has_previous = false;
        self.orientation_vote = (0.0, 0.0);
        self.history.clear();
        self.diagnostics = MotionCueDiagnostics::default();
    }

    /// [`MotionCueDetector::push`] for an 8-bit grey [`Frame`], at its own timestamp.
    pub fn push_frame(&mut self, frame: &Frame) -> Result<MotionCueReport, VisionError> {
        let view = frame.gray8()?;
        self.push(&view, frame.info.timestamp)
    }

    /// Takes the next frame (8-bit grey, the same size every time) taken at `time`, compares it
    /// with the previous one, and reports this pair's estimate and the consensus so far. The
    /// first frame (or the first after [`MotionCueDetector::reset`]) only primes the detector.
    pub fn push(
        &mut self,
        frame: &ImageView<'_, u8>,
        time: Timestamp,
    ) -> Result<MotionCueReport, VisionError> {
        if frame.channels() != 1 {
            return Err(VisionError::InvalidParameter {
                name: "motion cue channels",
                value: f64::from(frame.channels()),
                reason: "expected a single-channel (grey) frame",
            });
        }
        let (w, h) = (frame.width(), frame.height());
        // `current` still holds the last frame: it becomes `previous` below.
        if self.has_previous && (w, h) != (self.current.width(), self.current.height()) {
            return Err(VisionError::SizeMismatch {
                what: "the motion-cue detector",
                width: w,
                height: h,
                expected_width: self.current.width(),
                expected_height: self.current.height(),
            });
        }
        std::mem::swap(&mut self.current, &mut self.previous);
        if self.config.blur {
            gaussian_blur_5x5_into(frame, &mut self.current, &mut self.blur_scratch)?;
        } else {
            self.current.resize(w, h)?;
            for y in 0..h {
                self.current.row_mut(y).copy_from_slice(frame.row(y));
            }
        }
        let primed = self.has_previous;
        self.update_background(primed)?;
        self.has_previous = true;
        self.diagnostics = MotionCueDiagnostics::default();
        if !primed {
            return Ok(MotionCueReport::default());
        }
        let estimate = self.estimate()?;
        let consensus = self.update_consensus(time, estimate);
        Ok(MotionCueReport { estimate, consensus })
    }

    /// Leaky maximum of the blurred frames, in 1/16 grey levels.
    fn update_background(&mut self, primed: bool) -> Result<(), VisionError> {
        let (w, h) = (self.current.width(), self.current.height());
        let leak = (self.config.background_leak_grey_per_frame * BACKGROUND_ONE).round() as u16;
        let (wh, hh) = (w.div_ceil(2), h.div_ceil(2));
        if !primed || (self.background.width(), self.background.height()) != (w, h) {
            self.background.resize(w, h)?;
            for (b, &g) in self
                .background
                .as_mut_slice()
                .iter_mut()
                .zip(self.current.as_slice())
            {
                *b = u16::from(g) << BACKGROUND_FRACTION_BITS;
            }
            self.darkest_half.resize(wh, hh)?;
            for yh in 0..hh {
                let row = self.current.row(2 * yh);
                for (d, g) in self.darkest_half.row_mut(yh).iter_mut().zip(even_samples(row)) {
                    *d = g;
                }
            }
            return Ok(());
        }
        for (b, &g) in self
            .background
            .as_mut_slice()
            .iter_mut()
            .zip(self.current.as_slice())
        {
            *b = (u16::from(g) << BACKGROUND_FRACTION_BITS).max(b.saturating_sub(leak));
        }
        for yh in 0..hh {
            let row = self.current.row(2 * yh);
            for (d, g) in self.darkest_half.row_mut(yh).iter_mut().zip(even_samples(row)) {
                *d = (*d).min(g);
            }
        }
        Ok(())
    }

    /// Relative change at one pixel, `|a − b| / max(a, b, floor)`.
    #[inline]
    fn relative_change(a: u8, b: u8) -> f32 {
        let (fa, fb) = (f32::from(a), f32::from(b));
        // Comparisons rather than `f32::max`, whose NaN rule (impossible here) keeps the
        // loops scalar.
        let brighter = if fa > fb { fa } else { fb };
        let reference = if brighter > ENERGY_FLOOR_GREY {
            brighter
        } else {
            ENERGY_FLOOR_GREY
        };
        (fa - fb).abs() / reference
    }

    /// Stages 1–5 for the current pair.
    fn estimate(&mut self) -> Result<Option<Detection>, VisionError> {
        let (w, h) = (self.current.width(), self.current.height());
        let (wh, hh) = (w.div_ceil(2), h.div_ceil(2));
        // Stage 1 at half resolution: the 5×5 blur is the low-pass that makes taking every
        // other sample safe (as in a Gaussian pyramid).
        self.energy_half.resize(wh, hh)?;
        self.histogram.fill(0);
        for yh in 0..hh {
            let (cur, prev) = (self.current.row(2 * yh), self.previous.row(2 * yh));
            let out = self.energy_half.row_mut(yh);
            for (o, (a, b)) in out.iter_mut().zip(even_samples(cur).zip(even_samples(prev))) {
                *o = Self::relative_change(a, b);
            }
            // Every other row is plenty for a median of a whole frame.
            if yh % HISTOGRAM_ROW_STEP == 0 {
                for &e in out.iter() {
                    let bin = ((e / HISTOGRAM_RANGE) * HISTOGRAM_BINS as f32) as usize;
                    self.histogram[bin.min(HISTOGRAM_BINS - 1)] += 1;
                }
            }
        }
        // Stage 2: the median bin gives σ.
        let total: u64 = self.histogram.iter().map(|&c| u64::from(c)).sum();
        let mut seen = 0u64;
        let mut median_bin = 0;
        for (i, &c) in self.histogram.iter().enumerate() {
            seen += u64::from(c);
            if 2 * seen >= total {
                median_bin = i;
                break;
            }
        }
        let median = (median_bin as f64 + 0.5) * f64::from(HISTOGRAM_RANGE) / HISTOGRAM_BINS as f64;
        let sigma = median / MEDIAN_ABS_NORMAL;
        let threshold = (self.config.noise_threshold_sigmas * sigma).max(MIN_ENERGY_THRESHOLD);
        self.diagnostics.noise_sigma = sigma;
        self.diagnostics.threshold = threshold;
        let thr = threshold as f32;
        match self.config.refinement {
            TipRefinement::HarrisCorner => self.harris_only(thr),
            TipRefinement::Silhouette => self.silhouette(thr),
        }
    }

    /// The paper's method: full-resolution Harris on the thresholded relative difference.
    fn harris_only(&mut self, thr: f32) -> Result<Option<Detection>, VisionError> {
        let (w, h) = (self.current.width(), self.current.height());
        self.energy_full.resize(w, h)?;
        let mut peak = 0.0f32;
        for y in 0..h {
            let (cur, prev) = (self.current.row(y), self.previous.row(y));
            for ((o, &a), &b) in self.energy_full.row_mut(y).iter_mut().zip(cur).zip(prev) {
                let e = Self::relative_change(a, b);
                peak = if e > peak { e } else { peak };
                let above = e - thr;
                *o = if above > 0.0 { above } else { 0.0 };
            }
        }
        self.harris
            .response_f32_into(&self.energy_full.view(), &mut self.response)?;
        let search = PeakSearch::for_params(&self.config.harris, self.config.border_margin_px);
        let Some(corner) = strongest_corner(&self.response, &search) else {
            return Ok(None);
        };
        self.diagnostics.seed = Some(corner.position);
        let confidence = if peak > 0.0 {
            f64::from(1.0 - thr / peak).clamp(0.0, 1.0)
        } else {
            0.0
        };
        Ok(Some(Detection {
            position: corner.position,
            confidence,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: u32 = 160;
    const H: u32 = 120;

    /// A synthetic bright-field frame: background 180 with a dark needle (cone from the apex
    /// towards the upper right, opacity 0.9) whose coverage is antialiased by 4×4 supersampling.
    fn needle_frame(apex: (f64, f64)) -> Vec<u8> {
        let axis = (30f64.to_radians().cos(), -30f64.to_radians().sin());
        let (tip_radius, taper) = (0.8, 0.12);
        let mut img = vec![0u8; (W * H) as usize];
        for y in 0..H {
            for x in 0..W {
                let mut covered = 0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let px = f64::from(x) + (f64::from(sx) + 0.5) / 4.0 - 0.5;
                        let py = f64::from(y) + (f64::from(sy) + 0.5) / 4.0 - 0.5;
                        let (dx, dy) = (px - apex.0, py - apex.1);
                        let along = dx * axis.0 + dy * axis.1;
                        let across = (-dx * axis.1 + dy * axis.0).abs();
                        let inside = if along < tip_radius {
                            (along - tip_radius).hypot(across) <= tip_radius
                        } else {
                            across <= tip_radius + taper * (along - tip_radius)
                        };
                        covered += i32::from(inside);
                    }
                }
                let t = 1.0 - 0.9 * f64::from(covered) / 16.0;
                img[(y * W + x) as usize] = (180.0 * t).round() as u8;
            }
        }
        img
    }

    fn view(data: &[u8]) -> ImageView<'_, u8> {
        ImageView::from_slice(data, W, H, 1).unwrap()
    }

    #[test]
    fn config_is_validated() {
        let mut c = MotionCueConfig::default();
        assert!(MotionCueDetector::new(c).is_ok());
        c.noise_threshold_sigmas = f64::NAN;
        assert!(MotionCueDetector::new(c).is_err());
        c = MotionCueConfig::default();
        c.agreement_frames = 1;
        assert!(MotionCueDetector::new(c).is_err());
        c = MotionCueConfig::default();
        c.harris.k = -1.0;
        assert!(matches!(
            MotionCueDetector::new(c),
            Err(VisionError::InvalidParameter { name: "harris k", .. })
        ));
        c = MotionCueConfig::default();
        c.agreement_tolerance_px = 0.0;
        assert!(MotionCueDetector::new(c).is_err());
        c = MotionCueConfig::default();
        c.min_blob_px = 0;
        assert!(MotionCueDetector::new(c).is_err());
    }

    #[test]
    fn static_frames_give_no_detection_and_sizes_must_match() {
        let mut det = MotionCueDetector::new(MotionCueConfig::default()).unwrap();
        let img = needle_frame((60.0, 70.0));
        for i in 0..3 {
            let r = det.push(&view(&img), Timestamp::from_nanos(i)).unwrap();
            assert_eq!(r, MotionCueReport::default());
        }
        let small = vec![0u8; 100];
        let v = ImageView::from_slice(&small, 10, 10, 1).unwrap();
        assert!(matches!(
            det.push(&v, Timestamp::ZERO),
            Err(VisionError::SizeMismatch { width: 10, .. })
        ));
    }

    /// (frame index, error px).
    type FrameError = (u32, f64);
    /// The last consensus and the true apex at its frame.
    type ConsensusAndTruth = (Detection, (f64, f64));

    /// Runs the detector over a needle whose apex moves by `step` px a frame from `start`;
    /// returns the errors of the estimates (frame, px) and the last consensus with its truth.
    fn run_synthetic(
        refinement: TipRefinement,
        start: (f64, f64),
        step: (f64, f64),
        frames: u32,
    ) -> (Vec<FrameError>, Option<ConsensusAndTruth>) {
        let config = MotionCueConfig {
            refinement,
            ..MotionCueConfig::default()
        };
        let mut det = MotionCueDetector::new(config).unwrap();
        let mut consensus = None;
        let mut errors = Vec::new();
        for frame in 0..frames {
            let k = f64::from(frame);
            let apex = (start.0 + step.0 * k, start.1 + step.1 * k);
            let img = needle_frame(apex);
            let r = det
                .push(&view(&img), Timestamp::from_nanos(u64::from(frame) * 33_333_333))
                .unwrap();
            if let Some(e) = r.estimate {
                errors.push((frame, e.position.distance(&Point2::new(apex.0, apex.1))));
                assert!((0.0..=1.0).contains(&e.confidence));
            }
            if let Some(c) = r.consensus {
                consensus = Some((c, apex));
            }
        }
        (errors, consensus)
    }

    fn mean(errors: &[FrameError]) -> f64 {
        errors.iter().map(|e| e.1).sum::<f64>() / errors.len().max(1) as f64
    }

    /// The needle's axis points to the upper right; the tip direction is (−0.87, 0.5).
    #[test]
    fn finds_the_apex_of_an_obliquely_moving_needle_and_reaches_consensus() {
        // 1.2 px a frame at 45° to the axis (advancing and sideways).
        for refinement in [TipRefinement::Silhouette, TipRefinement::HarrisCorner] {
            let (errors, consensus) = run_synthetic(refinement, (110.0, 60.0), (-1.16, -0.31), 40);
            assert!(
                errors.len() >= 30,
                "{refinement:?}: only {} estimates",
                errors.len()
            );
            let bound = match refinement {
                TipRefinement::Silhouette => 0.3,
                TipRefinement::HarrisCorner => 3.0,
            };
            let m = mean(&errors);
            assert!(m < bound, "{refinement:?}: mean error {m} px ({errors:?})");
            let (c, apex) = consensus.expect("a consensus");
            assert!(c.position.distance(&Point2::new(apex.0, apex.1)) < bound);
            assert!(c.confidence > 0.5);
        }
    }

    /// Along its own axis, from rest, the background behind the tip is only partly known until
    /// the tip has travelled ~20 px: the start-up estimates are biased (measured: up to 2.3 px),
    /// then the error falls to ~0.1 px.
    #[test]
    fn axial_motion_from_rest_has_a_bounded_start_up_bias() {
        let (errors, _) = run_synthetic(TipRefinement::Silhouette, (90.0, 50.0), (-0.9, 0.8), 40);
        assert!(errors.len() >= 30, "only {} estimates", errors.len());
        let (early, late): (Vec<FrameError>, Vec<FrameError>) =
            errors.iter().partition(|(frame, _)| *frame < 20);
        assert!(early.iter().all(|e| e.1 < 3.0), "{early:?}");
        assert!(mean(&late) < 0.2, "{late:?}");
    }

    #[test]
    fn reset_forgets_the_previous_frame() {
        let mut det = MotionCueDetector::new(MotionCueConfig::default()).unwrap();
        let a = needle_frame((60.0, 70.0));
        let b = needle_frame((62.0, 69.0));
        det.push(&view(&a), Timestamp::ZERO).unwrap();
        det.reset();
        let r = det.push(&view(&b), Timestamp::from_nanos(1)).unwrap();
        assert_eq!(r.estimate, None);
    }
}
