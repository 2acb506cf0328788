//! Per-frame rendering: the embryo (interior, dark membrane rim centred on the true contour,
//! faint halo) and the injection pipette over the precomputed static scene, blurred, then shot
//! and read noise and 8-bit quantisation.
//!
//! Transmittances multiply (absorbing layers in bright field); the optical blur is linear, so
//! only the rectangle the moving objects touch is re-blurred each frame and laid into the
//! otherwise precomputed expected image. Anti-aliasing comes from the signed distance to the
//! contour polygon (interior coverage `clamp(0.5 − s)`, smooth rim and halo profiles) and from
//! averaging the pipette cross-section over each pixel row.

use mm_core::{Frame, FrameInfo, PixelFormat, PixelSize, Pixels, Point2, Px};

use super::background::{self, row_average};
use super::config::EmbryoConfig;
use super::shape::Body;
use super::texture;
use crate::optics::{blur, BlurScratch};
use crate::rng::SimRng;
use crate::sensor::NoiseLanes;

/// Transmittance at the membrane's centre line (≈ 57/190 grey) and the outer half-width of the
/// rim's `cos²` profile, px (the inner half is narrower, see [`membrane_transmittance`]).
const RIM_TRANSMITTANCE: f64 = 0.30;
const RIM_OUTER_HALF_WIDTH_PX: f64 = 2.8;
/// Faint bright halo just outside the membrane: gain, distance and half-width, px.
const HALO_GAIN: f64 = 0.05;
const HALO_OFFSET_PX: f64 = 3.5;
const HALO_HALF_WIDTH_PX: f64 = 1.5;
/// Distances are computed exactly within this band of the contour; beyond, only the side.
const BAND_PX: f64 = 6.0;
/// Injection pipette: lumen, wall, and the wall's lighter middle.
const INJECTION_LUMEN: f64 = 0.79;
const INJECTION_WALL: f64 = 0.25;
const INJECTION_WALL_MIDDLE_LIFT: f64 = 0.12;

/// A pixel rectangle `[x0, x1) × [y0, y1)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Rect {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Rect {
    /// The pixels whose centres lie in `[x0, x1] × [y0, y1]`, clipped to a `w × h` image.
    fn covering(x0: f64, y0: f64, x1: f64, y1: f64, w: usize, h: usize) -> Rect {
        let lo = |v: f64, n: usize| (v.ceil().max(0.0) as usize).min(n);
        let hi = |v: f64, n: usize| ((v.floor() + 1.0).max(0.0) as usize).min(n);
        Rect {
            x0: lo(x0, w),
            y0: lo(y0, h),
            x1: hi(x1, w),
            y1: hi(y1, h),
        }
    }

    pub fn width(&self) -> usize {
        self.x1.saturating_sub(self.x0)
    }

    pub fn height(&self) -> usize {
        self.y1.saturating_sub(self.y0)
    }

    fn is_empty(&self) -> bool {
        self.width() == 0 || self.height() == 0
    }

    fn union(&self, other: &Rect) -> Rect {
        if other.is_empty() {
            return *self;
        }
        Rect {
            x0: self.x0.min(other.x0),
            y0: self.y0.min(other.y0),
            x1: self.x1.max(other.x1),
            y1: self.y1.max(other.y1),
        }
    }

    fn expand(&self, margin: usize, w: usize, h: usize) -> Rect {
        Rect {
            x0: self.x0.saturating_sub(margin),
            y0: self.y0.saturating_sub(margin),
            x1: (self.x1 + margin).min(w),
            y1: (self.y1 + margin).min(h),
        }
    }

    /// Row-major index within the rectangle of image pixel `(x, y)`, if inside.
    pub fn index(&self, x: i64, y: i64, stride: usize) -> Option<usize> {
        let inside = x >= self.x0 as i64 && x < self.x1 as i64 && y >= self.y0 as i64 && y < self.y1 as i64;
        inside.then(|| (y as usize - self.y0) * stride + (x as usize - self.x0))
    }
}

/// The scene's precomputed images and per-frame buffers.
pub(super) struct Renderer {
    width: usize,
    height: usize,
    um_per_px: f64,
    blur_sigma_px: f64,
    read_variance: f32,
    shot_gain: f32,
    injection_inner_px: f64,
    injection_outer_px: f64,
    axis_y_px: f64,
    static_transmittance: Vec<f32>,
    static_grey: Vec<f32>,
    illumination: Vec<f32>,
    /// The current frame's noise-free grey levels: `static_grey` outside `dirty`.
    expected: Vec<f32>,
    dirty: Option<Rect>,
    embryo_box: Rect,
    interior: Vec<f32>,
    transmittance: Vec<f32>,
    blurred: Vec<f32>,
    distance: Vec<f32>,
    crossings: Vec<f64>,
    noise_row: Vec<f32>,
    scratch: BlurScratch,
}

impl std::fmt::Debug for Renderer {
    // The buffers are megabytes of pixels; show their shape only.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("embryo_box", &self.embryo_box)
            .field("dirty", &self.dirty)
            .finish_non_exhaustive()
    }
}

impl Renderer {
    /// Draws the static scene; `texture_rng` and `background_rng` are separate streams so that
    /// changing one layer leaves the other alone.
    pub fn new(
        config: &EmbryoConfig,
        body: &Body,
        texture_rng: &mut SimRng,
        background_rng: &mut SimRng,
    ) -> Self {
        let (w, h) = (config.camera.width_px as usize, config.camera.height_px as usize);
        let upp = config.camera.um_per_px;
        let illumination = background::illumination(config, background_rng);
        let static_transmittance = background::static_transmittance(config, body, background_rng);
        let sigma = config.optics.blur_sigma_px;
        let mut scratch = BlurScratch::default();
        let mut blurred = Vec::new();
        blur(&static_transmittance, &mut blurred, w, h, 1, sigma, &mut scratch);
        let static_grey: Vec<f32> = blurred.iter().zip(&illumination).map(|(t, g)| t * g).collect();
        let reach = body.radius_px + BAND_PX + 2.0;
        let (cx, cy) = (body.centre.x, body.centre.y);
        let embryo_box = Rect::covering(cx - reach, cy - reach, cx + reach, cy + reach, w, h);
        let interior = texture::interior(embryo_box, [cx, cy], body.radius_px, texture_rng);
        Self {
            width: w,
            height: h,
            um_per_px: upp,
            blur_sigma_px: sigma,
            read_variance: (config.noise.read_sigma_grey * config.noise.read_sigma_grey) as f32,
            shot_gain: config.noise.shot_gain_grey_per_electron as f32,
            injection_inner_px: config.pipettes.injection_inner_diameter_um / 2.0 / upp,
            injection_outer_px: body.half_width_px,
            axis_y_px: body.axis_y_px,
            expected: static_grey.clone(),
            static_transmittance,
            static_grey,
            illumination,
            dirty: None,
            embryo_box,
            interior,
            transmittance: Vec::new(),
            blurred,
            distance: Vec::new(),
            crossings: Vec::new(),
            noise_row: vec![0.0; w],
            scratch,
        }
    }

    /// Renders the membrane `contour` and the injection pipette with its tip at `tip` into
    /// `frame` (reshaped to the camera, Gray8) with noise from `noise_rng`.
    pub fn draw(
        &mut self,
        contour: &[Point2<Px>],
        tip: Point2<Px>,
        noise_rng: &mut SimRng,
        frame: &mut Frame,
    ) {
        let (w, h) = (self.width, self.height);
        if let Some(d) = self.dirty.take() {
            for y in d.y0..d.y1 {
                let r = y * w + d.x0..y * w + d.x1;
                self.expected[r.clone()].copy_from_slice(&self.static_grey[r]);
            }
        }
        let pipette = self.injection_box(tip);
        let margin = (3.0 * self.blur_sigma_px).ceil() as usize + 1;
        let changed = self.embryo_box.union(&pipette).expand(margin, w, h);
        let input = changed.expand(margin, w, h);
        let iw = input.width();
        self.transmittance.clear();
        for y in input.y0..input.y1 {
            self.transmittance
                .extend_from_slice(&self.static_transmittance[y * w + input.x0..y * w + input.x1]);
        }
        self.draw_embryo(contour, input);
        self.draw_injection_pipette(tip, pipette, input);
        blur(
            &self.transmittance,
            &mut self.blurred,
            iw,
            input.height(),
            1,
            self.blur_sigma_px,
            &mut self.scratch,
        );
        for y in changed.y0..changed.y1 {
            let src = (y - input.y0) * iw + (changed.x0 - input.x0);
            let blurred = &self.blurred[src..src + changed.width()];
            let r = y * w + changed.x0..y * w + changed.x1;
            for ((e, &g), &t) in self.expected[r.clone()]
                .iter_mut()
                .zip(&self.illumination[r])
                .zip(blurred)
            {
                *e = g * t;
            }
        }
        self.dirty = Some(changed);
        self.digitise(noise_rng, frame);
    }

    fn injection_box(&self, tip: Point2<Px>) -> Rect {
        let reach = self.injection_outer_px + 1.0;
        Rect::covering(
            tip.x - 1.0,
            self.axis_y_px - reach,
            self.width as f64,
            self.axis_y_px + reach,
            self.width,
            self.height,
        )
    }

    /// Multiplies the embryo layer into `self.transmittance` (laid out over `input`).
    fn draw_embryo(&mut self, contour: &[Point2<Px>], input: Rect) {
        let area = self.embryo_box;
        let (bw, bh) = (area.width(), area.height());
        self.distance.clear();
        self.distance.resize(bw * bh, BAND_PX as f32);
        let n = contour.len();
        for i in 0..n {
            let (a, b) = (contour[i], contour[(i + 1) % n]);
            let span = Rect::covering(
                a.x.min(b.x) - BAND_PX,
                a.y.min(b.y) - BAND_PX,
                a.x.max(b.x) + BAND_PX,
                a.y.max(b.y) + BAND_PX,
                self.width,
                self.height,
            );
            for y in span.y0.max(area.y0)..span.y1.min(area.y1) {
                for x in span.x0.max(area.x0)..span.x1.min(area.x1) {
                    let d = mm_core::distance_to_segment(Point2::new(x as f64, y as f64), a, b) as f32;
                    let slot = &mut self.distance[(y - area.y0) * bw + (x - area.x0)];
                    *slot = slot.min(d);
                }
            }
        }
        let iw = input.width();
        for y in area.y0..area.y1 {
            // Even-odd crossings of the row through the pixel centres.
            let yc = y as f64;
            self.crossings.clear();
            for i in 0..n {
                let (a, b) = (contour[i], contour[(i + 1) % n]);
                if (a.y <= yc) != (b.y <= yc) {
                    self.crossings.push(a.x + (yc - a.y) * (b.x - a.x) / (b.y - a.y));
                }
            }
            self.crossings.sort_by(f64::total_cmp);
            let mut next = 0;
            let mut inside = false;
            for x in area.x0..area.x1 {
                while next < self.crossings.len() && self.crossings[next] < x as f64 {
                    inside = !inside;
                    next += 1;
                }
                let distance = f64::from(self.distance[(y - area.y0) * bw + (x - area.x0)]);
                let s = if inside { -distance } else { distance };
                let interior = f64::from(self.interior[(y - area.y0) * bw + (x - area.x0)]);
                let t = membrane_transmittance(s, interior);
                self.transmittance[(y - input.y0) * iw + (x - input.x0)] *= t as f32;
            }
        }
    }

    /// Multiplies the injection pipette (from the tip to the right border) into the layer.
    fn draw_injection_pipette(&mut self, tip: Point2<Px>, area: Rect, input: Rect) {
        let (inner, outer) = (self.injection_inner_px, self.injection_outer_px);
        let iw = input.width();
        for y in area.y0..area.y1 {
            let profile = row_average(|q| injection_profile(q, inner, outer), y as f64 - self.axis_y_px);
            let row = &mut self.transmittance[(y - input.y0) * iw..(y - input.y0 + 1) * iw];
            for x in area.x0..area.x1 {
                let coverage = (x as f64 - tip.x + 0.5).clamp(0.0, 1.0);
                row[x - input.x0] *= (1.0 + coverage * (profile - 1.0)) as f32;
            }
        }
    }

    /// Shot and read noise, then rounding to 8 bits, for every pixel.
    fn digitise(&mut self, noise_rng: &mut SimRng, frame: &mut Frame) {
        let (w, h) = (self.width, self.height);
        // The size comes from a validated config, so reshaping cannot fail.
        if frame.reshape(w as u32, h as u32, PixelFormat::Gray8).is_err() {
            unreachable!("validated camera size {w}x{h}");
        }
        frame.info = FrameInfo {
            pixel_size: Some(PixelSize {
                um_per_px: self.um_per_px,
            }),
            bit_depth: 8,
            ..frame.info
        };
        let Pixels::Gray8(out) = frame.pixels_mut() else {
            unreachable!("reshaped to Gray8");
        };
        let mut lanes = NoiseLanes::new(noise_rng);
        let (read_variance, gain) = (self.read_variance, self.shot_gain);
        for (row_out, row_in) in out.chunks_exact_mut(w).zip(self.expected.chunks_exact(w)) {
            lanes.fill_normal(&mut self.noise_row);
            for ((o, &e), &n) in row_out.iter_mut().zip(row_in).zip(&self.noise_row) {
                let sd = (read_variance + gain * e.max(0.0)).sqrt();
                *o = (e + sd * n).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// The embryo layer at signed distance `s` from the membrane (negative inside): interior by
/// coverage, then the rim pulled to its transmittance with a `cos²` weight peaking exactly on
/// the contour, then the halo. The inner half-width shrinks with the square root of the smaller
/// rise to the darker interior, so both sides curve alike at the minimum and the blur leaves the
/// darkest point on the centre line instead of pulling it inwards.
fn membrane_transmittance(s: f64, interior: f64) -> f64 {
    let coverage = (0.5 - s).clamp(0.0, 1.0);
    let body = 1.0 + coverage * (interior - 1.0);
    let half_width = if s >= 0.0 {
        RIM_OUTER_HALF_WIDTH_PX
    } else {
        RIM_OUTER_HALF_WIDTH_PX
            * ((interior - RIM_TRANSMITTANCE).max(0.05) / (1.0 - RIM_TRANSMITTANCE)).sqrt()
    };
    let rim = if s.abs() < half_width {
        let c = (std::f64::consts::FRAC_PI_2 * s / half_width).cos();
        c * c
    } else {
        0.0
    };
    let halo_x = (s - HALO_OFFSET_PX) / HALO_HALF_WIDTH_PX;
    let halo = if halo_x.abs() < 1.0 {
        HALO_GAIN * (0.5 + 0.5 * (std::f64::consts::PI * halo_x).cos())
    } else {
        0.0
    };
    (body + (RIM_TRANSMITTANCE - body) * rim) * (1.0 + halo)
}

/// Injection pipette cross-section at distance `q` (px) from its axis.
fn injection_profile(q: f64, inner: f64, outer: f64) -> f64 {
    if q > outer {
        1.0
    } else if q < inner {
        INJECTION_LUMEN
    } else {
        INJECTION_WALL
            + INJECTION_WALL_MIDDLE_LIFT * ((q - inner) / (outer - inner) * std::f64::consts::PI).sin()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rim_is_darkest_on_the_contour_and_symmetric() {
        let interior = 0.65;
        let at = |s: f64| membrane_transmittance(s, interior);
        assert!((at(0.0) - RIM_TRANSMITTANCE).abs() < 1e-12);
        for s in [0.3, 0.8, 1.5, 1.9] {
            assert!(at(s) > at(0.0) && at(-s) > at(0.0), "{s}");
        }
        assert!((at(-BAND_PX) - interior).abs() < 1e-12);
        assert!((at(BAND_PX) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn rectangles_clip_and_index() {
        let r = Rect::covering(-3.2, 2.5, 10.0, 4.0, 8, 8);
        assert_eq!(
            r,
            Rect {
                x0: 0,
                y0: 3,
                x1: 8,
                y1: 5
            }
        );
        assert_eq!(r.index(2, 4, r.width()), Some(10));
        assert_eq!(r.index(2, 5, r.width()), None);
    }
}
