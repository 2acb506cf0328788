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
//!    frame is `0.6745 σ`, as most pixels are static); only `E > max(zσ, floor)` counts as
//!    motion ([`MotionCueConfig::noise_threshold_sigmas`],
//!    [`MotionCueConfig::min_energy_threshold`]). With
//!    [`MotionCueConfig::grey_noise_test`] a pixel must also change by more than `zσ_g + ½`
//!    grey levels, `σ_g` the noise of the difference in levels: where the image is dark a
//!    one-level change is a large relative change (2 % in a nucleus at 40x), and once most
//!    blurred differences round to 0 the median gives `σ = 0`. `σ_g` comes from a median
//!    interpolated within the integer bins, which does not collapse to 0 (0.65 levels on the
//!    tissue scene, 0.8 on the DFTS scene).
//! 3. **The paper's Harris stage**, on the thresholded energy at half resolution with a border
//!    margin (a shank leaving the image is a false corner there): its strongest corner is a
//!    seed on the moving tool.
//! 4. **The moving blob's extremity.** The connected region of moving pixels around the seed
//!    (grown at half resolution too) is the moving tool; its principal axis is the needle's
//!    axis. Of its two ends, one at the image border is the shank; otherwise the tip is the end
//!    beyond which the current silhouette (stage 5's darkening) stops while it goes on beyond
//!    the other (the shank), when that is clear; failing that, the end the past frames chose
//!    (the needle's orientation does not change), and at the start the narrower end. The
//!    blob's farthest pixel along the axis is the coarse tip; the blob's pixels within 25 px
//!    of it give the local axis.
//! 5. **Sub-pixel apex from the current frame** ([`TipRefinement::Silhouette`]). The difference
//!    shows where the tool moved, but not which end is the apex of the *current* frame (when
//!    the tool retracts, the difference's front is the previous tip). So the apex is measured
//!    on the current frame's silhouette: darkening `D = 1 − Gₜ / B` against a background `B`
//!    that is the brightest value recently seen at each pixel (a leaky maximum: the tool is
//!    darker than what it covers; [`crate::background`] is the same model for tracking).
//!    Across a band along the axis, `W(s) = Σ D` is the needle's width profile (times its
//!    opacity) blurred along the axis: a line `W = a + b·s` behind the apex and 0 ahead of it.
//!    Blurring a profile preserves its area, so the apex `s*` solves
//!    `∫ W ds = ∫^{s*} (a + b·s) ds`, whatever the blur (focus, optics, motion); the lateral
//!    centroid of `D` just behind the apex centres it across the axis (or, with
//!    [`SilhouetteParams::axis_span`], a line through the rows' centroids, which also
//!    re-measures the axis). Two passes re-centre the band on the result. Frames whose profile
//!    does not look like a tip give no estimate rather than a wrong one
//!    ([`MotionCueDiagnostics::rejection`]): no silhouette behind or silhouette ahead (the tip
//!    is hidden in debris, or the blob is a piece of the shank), a width that does not grow
//!    behind the apex, or a background not yet seen behind the tip (a pixel's background
//!    counts once its brightest value exceeds its darkest by
//!    [`SilhouetteParams::seen_contrast`], i.e. the tool has both covered and uncovered it).
//!    The profile's lengths are in pixels of the tool's image ([`SilhouetteParams`]).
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
//! # High magnification
//! At 40x (0.203 µm/px, depth of field ≈ 1 µm, a 0.3 µm tip) the needle is sharp for only a
//! few pixels behind its tip and becomes a wide, faint shadow a few micrometres back, over H&E
//! tissue whose dark nuclei turn sensor noise into 2 % relative changes.
//! [`MotionCueConfig::for_pixel_size`] (or [`MotionCueConfig::high_magnification`]) then
//! turns on the grey-level noise test (without it the blob is 80–100 k px of noise and shank,
//! with it a few hundred pixels around the tip) and takes
//! [`SilhouetteParams::high_magnification`]: a wider band (±8 px, the blurred shank), the line
//! fitted up to 3 px behind the apex, the level measured 6–9 px behind it (the coarse tip
//! leads the apex by ≈ 4.5 px there: the blur and the cut the tip makes ahead of itself), the
//! axis re-measured on the silhouette, a 10 % seen contrast (a thin tip darkens the blurred
//! image little).
//!
//! # Measured
//! `tests/motion_cue_sim.rs`, simulator, 640×512 at 3.5 µm/px, 30 fps: clean DFTS scene, line
//! motion at 100–200 µm/s, 600 frames: mean error 0.20 px, max 1.1 px, 100 % within 5 px, an
//! estimate on 99 % of the pairs in which the tip moved; blurred and cluttered scene: 1.01 px,
//! max 3.3 px, 100 % within 5 px, estimates on 93 % (the paper: 1.78 px and 3.21 px, 98.2 %
//! within 5 px, distance to the path only). The paper's method alone
//! ([`TipRefinement::HarrisCorner`]) on the clean scene: 4.9 px mean, 95 % within 5 px.
//!
//! Tissue at 40x (`survey_tissue_40x` there, 640×512 at 60 fps, a 30 µm square at 20 µm/s,
//! tip within ±0.8 µm of focus, 9 runs of 400 frames): while the tip cuts the section,
//! estimates on 62 % of the pairs, mean 0.87 px (median 0.71, 90 % below 1.5 px), 99.9 %
//! within 5 px, consensus 0.71 px; the error is along the axis, the apex found 0.6–1.2 px
//! behind the true one (see the limitations). With the tip in focus just above the section
//! (not cutting): 0.24 px, consensus 0.24 px.
//!
//! At 1280×1024 one frame costs ≈ 1.5 ms on one core, ≈ 1.6 ms for the high-magnification
//! preset on tissue (`benches/bench_detect.rs`, medians on a shared machine).
//!
//! # Limitations
//! - The silhouette stage needs a tool darker than what it covers (steel needles in
//!   bright field); for a glass pipette use [`TipRefinement::HarrisCorner`].
//! - A tool that starts from rest and moves along its own axis hides the background behind
//!   its tip: until it has travelled ~20 px, estimates are withheld or biased by up to ~2 px
//!   (measured on a synthetic needle, see the tests).
//! - Below ~0.5 px of motion a frame (≈ 50 µm/s at 3.5 µm/px and 30 fps) the cue weakens: in
//!   the cluttered scene only half the pairs then give an estimate.
//! - A tip cutting a section ploughs a slot brighter than the tissue it replaces; the
//!   background under the tip is that tissue until the tip has left, so the darkening
//!   underestimates the tip and the apex is found behind the true one (0.6–1.2 px at 40x,
//!   deeper cuts more). When the tip moves back along its axis, the slot behind it has never
//!   been seen and the pair gives no estimate.

mod blob;
mod consensus;
mod silhouette;

use std::collections::VecDeque;

use mm_core::{Frame, ImageView, Point2, Px, Timestamp, Vector2};

use crate::error::VisionError;
use crate::filters::{gaussian_blur_5x5_into, BlurScratch, Plane};
use crate::harris::{strongest_corner, Harris, HarrisParams, PeakSearch};
use silhouette::Profile;
pub use silhouette::{AxialSpan, Rejection, SilhouetteParams};

/// Ratio of the median of `|N(0, σ)|` to `σ`: turns the median of the (mostly static) energy
/// image into the noise level.
const MEDIAN_ABS_NORMAL: f64 = 0.674_489_750_196_081_7;
/// Grey level below which the relative difference is taken against this floor instead: inside
/// the dark shank a one-level change would otherwise be a 20 % "change".
const ENERGY_FLOOR_GREY: f32 = 16.0;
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

/// A grey threshold every difference passes.
const NO_GREY_TEST: f32 = -1.0;
/// Bins of the histogram of grey-level differences (every possible 8-bit difference).
const GREY_DIFFERENCE_BINS: usize = 256;

/// What counts as motion at a pixel pair `(a, b)`: a relative change above `relative` and a
/// difference of more than `grey` levels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct MotionThreshold {
    relative: f32,
    grey: f32,
}

impl MotionThreshold {
    /// The thresholded energy `max(E − relative, 0)`, 0 where the grey test fails.
    #[inline]
    fn excess(&self, a: u8, b: u8) -> f32 {
        let above = MotionCueDetector::relative_change(a, b) - self.relative;
        let grey_moved = f32::from(a.abs_diff(b)) > self.grey;
        if grey_moved && above > 0.0 {
            above
        } else {
            0.0
        }
    }

    /// Whether the pair counts as motion.
    #[inline]
    fn moving(&self, a: u8, b: u8) -> bool {
        self.excess(a, b) > 0.0
    }

    /// Whether the grey-level test can refuse a pair.
    fn has_grey_test(&self) -> bool {
        self.grey >= 0.0
    }

    /// The relative threshold.
    fn relative(&self) -> f32 {
        self.relative
    }
}

/// Median of non-negative integer differences from their histogram, interpolated within the
/// bins (a difference `k > 0` spread over `[k − ½, k + ½)`, 0 over `[0, ½)`): unlike the plain
/// median it does not collapse to 0 when just over half the differences are 0, as they are
/// after the blur with sub-level noise.
fn interpolated_median(histogram: &[u32]) -> f64 {
    let total: u64 = histogram.iter().map(|&c| u64::from(c)).sum();
    let half = 0.5 * total as f64;
    let mut below = 0.0;
    for (k, &c) in histogram.iter().enumerate() {
        let c = f64::from(c);
        if c > 0.0 && below + c >= half {
            let fraction = (half - below) / c;
            return if k == 0 {
                0.5 * fraction
            } else {
                k as f64 - 0.5 + fraction
            };
        }
        below += c;
    }
    0.0
}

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
    /// Relative changes below this never count as motion, even in a noise-free image (the
    /// threshold is `max(zσ, min_energy_threshold)`).
    pub min_energy_threshold: f64,
    /// Also require a pixel's grey level to change by more than `zσ_g + ½` levels, `σ_g` the
    /// noise of the blurred frames' difference in grey levels ([`TipRefinement::Silhouette`]
    /// only). The relative threshold alone lets sensor noise through where the image is dark
    /// and one level is a large relative change (nuclei at 40x: 2 %), and its median-based `σ`
    /// is 0 once most differences round to 0.
    pub grey_noise_test: bool,
    /// Corners and tips this close to the image border are ignored, px.
    pub border_margin_px: u32,
    /// Localisation method.
    pub refinement: TipRefinement,
    /// Geometry and tests of the silhouette apex fit ([`TipRefinement::Silhouette`]).
    pub silhouette: SilhouetteParams,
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
            min_energy_threshold: 0.01,
            grey_noise_test: false,
            border_margin_px: 8,
            refinement: TipRefinement::Silhouette,
            silhouette: SilhouetteParams::default(),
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

/// Pixel sizes up to this (µm/px) get [`MotionCueConfig::high_magnification`].
pub const HIGH_MAGNIFICATION_MAX_UM_PER_PX: f64 = 1.0;

impl MotionCueConfig {
    /// For high magnification (40x, ≈ 0.2 µm/px, H&E tissue): the grey-level noise test and
    /// [`SilhouetteParams::high_magnification`].
    pub fn high_magnification() -> Self {
        Self {
            grey_noise_test: true,
            silhouette: SilhouetteParams::high_magnification(),
            ..Self::default()
        }
    }

    /// The preset for a camera of `um_per_px` on the specimen: the default (measured on the
    /// DFTS 5x rig, 3.5 µm/px) above [`HIGH_MAGNIFICATION_MAX_UM_PER_PX`], otherwise
    /// [`MotionCueConfig::high_magnification`] (measured at 0.203 µm/px).
    pub fn for_pixel_size(um_per_px: f64) -> Result<Self, VisionError> {
        positive_finite("um_per_px", um_per_px)?;
        Ok(if um_per_px <= HIGH_MAGNIFICATION_MAX_UM_PER_PX {
            Self::high_magnification()
        } else {
            Self::default()
        })
    }

    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), VisionError> {
        self.harris.validate()?;
        self.silhouette.validate()?;
        positive_finite("noise_threshold_sigmas", self.noise_threshold_sigmas)?;
        let floor = self.min_energy_threshold;
        if !(floor.is_finite() && (0.0..1.0).contains(&floor)) {
            return Err(VisionError::InvalidParameter {
                name: "min_energy_threshold",
                value: floor,
                reason: "must be a relative change in [0, 1)",
            });
        }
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
    /// Motion threshold used, `max(zσ, min_energy_threshold)`.
    pub threshold: f64,
    /// Noise level of the grey-level difference of the blurred frames, levels.
    pub noise_sigma_grey: f64,
    /// The Harris seed, if a positive corner was found.
    pub seed: Option<Point2<Px>>,
    /// Pixels in the moving blob.
    pub blob_px: usize,
    /// Coarse tip (the blob's extremity), if found.
    pub coarse_tip: Option<Point2<Px>>,
    /// Unit vector from the shank towards the tip, if found.
    pub tip_direction: Option<Vector2<Px>>,
    /// Why the silhouette refinement gave no estimate, if it did not.
    pub rejection: Option<Rejection>,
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
    grey_histogram: Vec<u32>,
    visited: Plane<u8>,
    generation: u8,
    visited_full: Plane<u8>,
    generation_full: u8,
    local: Vec<(u32, u32)>,
    stack: Vec<(u32, u32)>,
    blob: Vec<(u32, u32)>,
    orientation_vote: (f64, f64),
    history: VecDeque<(f64, Point2<Px>)>,
    profile: Profile,
    diagnostics: MotionCueDiagnostics,
}

/// The samples at even columns of a row: the half-resolution grid (the last column included
/// when the width is odd).
pub(super) fn even_samples(row: &[u8]) -> impl Iterator<Item = u8> + '_ {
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
            grey_histogram: vec![0; GREY_DIFFERENCE_BINS],
            visited: Plane::default(),
            generation: 0,
            visited_full: Plane::default(),
            generation_full: 0,
            local: Vec::new(),
            stack: Vec::new(),
            blob: Vec::new(),
            orientation_vote: (0.0, 0.0),
            history: VecDeque::with_capacity(config.agreement_frames + 1),
            profile: Profile::for_params(&config.silhouette),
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
        self.grey_histogram.fill(0);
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
                if self.config.grey_noise_test {
                    for (a, b) in even_samples(cur).zip(even_samples(prev)) {
                        self.grey_histogram[usize::from(a.abs_diff(b))] += 1;
                    }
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
        let threshold = (self.config.noise_threshold_sigmas * sigma).max(self.config.min_energy_threshold);
        let sigma_grey = interpolated_median(&self.grey_histogram) / MEDIAN_ABS_NORMAL;
        self.diagnostics.noise_sigma = sigma;
        self.diagnostics.threshold = threshold;
        self.diagnostics.noise_sigma_grey = sigma_grey;
        // A difference k stands for the interval [k − ½, k + ½] of the unrounded ones; the
        // paper's baseline keeps its relative threshold alone.
        let grey = match self.config.refinement {
            TipRefinement::Silhouette if self.config.grey_noise_test => {
                (self.config.noise_threshold_sigmas * sigma_grey + 0.5) as f32
            }
            _ => NO_GREY_TEST,
        };
        let thr = MotionThreshold {
            relative: threshold as f32,
            grey,
        };

        match self.config.refinement {
            TipRefinement::HarrisCorner => self.harris_only(thr),
            TipRefinement::Silhouette => self.silhouette(thr),
        }
    }

    /// The paper's method: full-resolution Harris on the thresholded relative difference.
    fn harris_only(&mut self, thr: MotionThreshold) -> Result<Option<Detection>, VisionError> {
        let (w, h) = (self.current.width(), self.current.height());
        self.energy_full.resize(w, h)?;
        let mut peak = 0.0f32;
        for y in 0..h {
            let (cur, prev) = (self.current.row(y), self.previous.row(y));
            for ((o, &a), &b) in self.energy_full.row_mut(y).iter_mut().zip(cur).zip(prev) {
                let e = Self::relative_change(a, b);
                peak = if e > peak { e } else { peak };
                *o = thr.excess(a, b);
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
            f64::from(1.0 - thr.relative / peak).clamp(0.0, 1.0)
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
        run_synthetic_with(config, start, step, frames)
    }

    fn run_synthetic_with(
        config: MotionCueConfig,
        start: (f64, f64),
        step: (f64, f64),
        frames: u32,
    ) -> (Vec<FrameError>, Option<ConsensusAndTruth>) {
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

    /// The high-magnification preset (grey-level test, short profile, axis from the
    /// silhouette) on the same synthetic needle, which is sharp all along: still sub-pixel.
    #[test]
    fn the_high_magnification_preset_finds_a_sharp_needle_too() {
        let (errors, consensus) = run_synthetic_with(
            MotionCueConfig::high_magnification(),
            (110.0, 60.0),
            (-1.16, -0.31),
            40,
        );
        assert!(errors.len() >= 30, "only {} estimates", errors.len());
        let m = mean(&errors);
        assert!(m < 0.3, "mean error {m} px ({errors:?})");
        assert!(consensus.is_some());
    }

    #[test]
    fn presets_follow_the_pixel_size() {
        assert_eq!(
            MotionCueConfig::for_pixel_size(0.203).unwrap(),
            MotionCueConfig::high_magnification()
        );
        assert_eq!(
            MotionCueConfig::for_pixel_size(3.5).unwrap(),
            MotionCueConfig::default()
        );
        assert!(MotionCueConfig::for_pixel_size(f64::NAN).is_err());
        assert!(MotionCueDetector::new(MotionCueConfig::high_magnification()).is_ok());
        let too_high = MotionCueConfig {
            min_energy_threshold: 1.0,
            ..MotionCueConfig::default()
        };
        assert!(MotionCueDetector::new(too_high).is_err());
    }

    #[test]
    fn the_grey_noise_median_survives_mostly_zero_differences() {
        // 57 % zeros, 41 % ones: the plain median is 0; interpolated, 0.44 levels.
        assert!((interpolated_median(&[57, 41, 2]) - 0.5 * 50.0 / 57.0).abs() < 1e-12);
        assert!((interpolated_median(&[48, 46, 6]) - (0.5 + 2.0 / 46.0)).abs() < 1e-12);
        assert_eq!(interpolated_median(&[0, 0, 0]), 0.0);
        let thr = MotionThreshold {
            relative: 0.01,
            grey: 2.5,
        };
        // 2 levels: refused although 2 % relative; 3 levels: 3 % − 1 %.
        assert_eq!(thr.excess(100, 98), 0.0);
        assert!((thr.excess(100, 97) - 0.02).abs() < 1e-6);
        assert!(thr.moving(97, 100));
        let relative_only = MotionThreshold {
            relative: 0.01,
            grey: NO_GREY_TEST,
        };
        assert!(relative_only.moving(100, 98));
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
