//! Background suppression for tracking a dark tool over a textured, static specimen (H&E
//! tissue at 40x): a leaky-maximum background and the darkening image.
//!
//! In bright field a frame is the specimen's transmittance times the tool's, `G = B · T`. The
//! specimen does not move, the tool does, and the tool only ever darkens what it covers, so
//! the brightest value recently seen at a pixel is its background `B` (where the tool has
//! moved on). The darkening `D = 1 − G / B = 1 − T` is then the tool alone: the tissue's
//! texture, which holds more contrast in a 48 px template than a thin tip does, divides out.
//! Feeding [`Darkening::push`]'s 8-bit `D` to [`crate::tracker::Tracker`] instead of the frame
//! is what keeps the tracker on the needle.
//!
//! - **Leaky maximum.** `B ← max(G, (1 − leak)·B)`: the leak lets a background forget a
//!   brightness that has gone (illumination drift). It is relative: a leak of grey levels
//!   forgot the tool's darkening 4–5 times faster over a dark nucleus than over the tissue
//!   around it, and a shank sliding along its own axis over a nucleus (its pixels covered for
//!   seconds) vanished from `D` there (the circle trial, seed 7).
//! - **Grooves.** A cutting tip leaves a groove brighter than the tissue was; the maximum
//!   takes the new brightness at once, so the groove does not show in `D`.
//! - **Not yet seen.** Where the tool has covered a pixel since the first frame, `B` is the
//!   tool itself and `D ≈ 0` there until the tool uncovers it. [`Darkening::seen`] tells
//!   whether a pixel's brightest and darkest values differ by a given contrast (it has been
//!   both covered and uncovered); the motion cue uses the same test.
//! - **Noise.** The maximum of a noisy pixel sits above its mean: blurring first (the 5×5
//!   Gaussian, noise ÷ 3.7) keeps that bias near one grey level.
//!
//! Every buffer is owned and reused: [`Darkening::push`] does not allocate once it has seen a
//! frame of the size.

use mm_core::ImageView;

use crate::error::VisionError;
use crate::filters::{gaussian_blur_5x5_into, BlurScratch, Plane};

/// The largest 8-bit darkening.
const FULL_SCALE: f32 = 255.0;

/// Parameters of [`Darkening`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DarkeningParams {
    /// Blur frames with the 5×5 Gaussian before anything else.
    pub blur: bool,
    /// How fast a brightness seen once is forgotten: the share of the background lost per
    /// frame (1/1024: 6 % a second at 60 fps).
    pub leak_per_frame: f64,
    /// The 8-bit output is `min(255, gain · 255 · D)`.
    pub gain: f64,
}

impl Default for DarkeningParams {
    fn default() -> Self {
        Self {
            blur: true,
            leak_per_frame: 1.0 / 1024.0,
            gain: 1.0,
        }
    }
}

impl DarkeningParams {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), VisionError> {
        let leak = self.leak_per_frame;
        if !(leak.is_finite() && (0.0..1.0).contains(&leak)) {
            return Err(VisionError::InvalidParameter {
                name: "leak_per_frame",
                value: leak,
                reason: "must be a share of the background within 0..1 per frame",
            });
        }
        if !(self.gain.is_finite() && self.gain > 0.0) {
            return Err(VisionError::InvalidParameter {
                name: "darkening gain",
                value: self.gain,
                reason: "must be a finite, positive number",
            });
        }
        Ok(())
    }
}

/// The leaky-maximum background and the darkening image of the latest frame.
#[derive(Debug)]
pub struct Darkening {
    params: DarkeningParams,
    blurred: Plane<u8>,
    blur_scratch: BlurScratch,
    model: Model,
}

/// What a frame updates: the background and the darkening against it.
#[derive(Debug)]
struct Model {
    /// `1 − leak_per_frame`.
    keep: f32,
    /// `gain · 255`.
    scale: f32,
    /// Brightest value recently seen, grey levels.
    background: Plane<f32>,
    /// Darkest value seen since the start.
    darkest: Plane<u8>,
    darkening: Plane<u8>,
    primed: bool,
}

impl Darkening {
    /// A model with validated `params`; the first frame pushed becomes the background.
    pub fn new(params: DarkeningParams) -> Result<Self, VisionError> {
        params.validate()?;
        Ok(Self {
            model: Model {
                keep: (1.0 - params.leak_per_frame) as f32,
                scale: (params.gain as f32) * FULL_SCALE,
                background: Plane::default(),
                darkest: Plane::default(),
                darkening: Plane::default(),
                primed: false,
            },
            params,
            blurred: Plane::default(),
            blur_scratch: BlurScratch::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &DarkeningParams {
        &self.params
    }

    /// Forgets the background (the next frame becomes it).
    pub fn reset(&mut self) {
        self.model.primed = false;
    }

    /// Takes the next frame (8-bit grey, the same size every time), updates the background
    /// with it and returns its 8-bit darkening `min(255, gain · 255 · (1 − G / B))`. The
    /// first frame (or the first after [`Darkening::reset`]) is its own background: all 0.
    pub fn push(&mut self, frame: &ImageView<'_, u8>) -> Result<ImageView<'_, u8>, VisionError> {
        if frame.channels() != 1 {
            return Err(VisionError::InvalidParameter {
                name: "darkening channels",
                value: f64::from(frame.channels()),
                reason: "expected a single-channel (grey) frame",
            });
        }
        let (w, h) = (frame.width(), frame.height());
        self.model.check_size(w, h)?;
        if self.params.blur {
            gaussian_blur_5x5_into(frame, &mut self.blurred, &mut self.blur_scratch)?;
        } else {
            self.blurred.resize(w, h)?;
            for y in 0..h {
                self.blurred.row_mut(y).copy_from_slice(frame.row(y));
            }
        }
        self.model.absorb(&self.blurred)?;
        Ok(self.model.darkening.view())
    }

    /// Takes the frame `lead` took last, without filtering it again: for a second model of
    /// the same frames (another background, the same blur). An error when the two blur
    /// differently or `lead` has taken no frame.
    pub fn push_as(&mut self, lead: &Darkening) -> Result<ImageView<'_, u8>, VisionError> {
        if lead.params.blur != self.params.blur {
            return Err(VisionError::InvalidParameter {
                name: "darkening blur",
                value: f64::from(u8::from(lead.params.blur)),
                reason: "the lead model filters its frames differently",
            });
        }
        if !lead.model.primed {
            return Err(VisionError::InvalidParameter {
                name: "darkening lead",
                value: 0.0,
                reason: "the lead model has taken no frame yet",
            });
        }
        self.model
            .check_size(lead.blurred.width(), lead.blurred.height())?;
        self.model.absorb(&lead.blurred)?;
        Ok(self.model.darkening.view())
    }

    /// The darkening of the latest frame (empty before the first).
    pub fn darkening(&self) -> ImageView<'_, u8> {
        self.model.darkening.view()
    }

    /// The background at `(x, y)`, grey levels, if inside and primed.
    pub fn background_at(&self, x: u32, y: u32) -> Option<f64> {
        if !self.model.primed {
            return None;
        }
        self.model.background.get(x, y).map(f64::from)
    }

    /// Whether the background at `(x, y)` has been seen: its brightest value exceeds its
    /// darkest by `contrast` of the brightest (the tool has both covered and uncovered it).
    pub fn seen(&self, x: u32, y: u32, contrast: f64) -> bool {
        match (self.background_at(x, y), self.model.darkest.get(x, y)) {
            (Some(b), Some(d)) => b - f64::from(d) > contrast * b,
            _ => false,
        }
    }
}

impl Model {
    fn check_size(&self, w: u32, h: u32) -> Result<(), VisionError> {
        if self.primed && (w, h) != (self.background.width(), self.background.height()) {
            return Err(VisionError::SizeMismatch {
                what: "the darkening background",
                width: w,
                height: h,
                expected_width: self.background.width(),
                expected_height: self.background.height(),
            });
        }
        Ok(())
    }

    /// Updates the background with the filtered frame `blurred` and its darkening.
    fn absorb(&mut self, blurred: &Plane<u8>) -> Result<(), VisionError> {
        if !self.primed {
            let (w, h) = (blurred.width(), blurred.height());
            self.background.resize(w, h)?;
            self.darkest.resize(w, h)?;
            self.darkening.resize(w, h)?;
            for ((b, d), &g) in self
                .background
                .as_mut_slice()
                .iter_mut()
                .zip(self.darkest.as_mut_slice())
                .zip(blurred.as_slice())
            {
                *b = f32::from(g);
                *d = g;
            }
            self.darkening.as_mut_slice().fill(0);
            self.primed = true;
            return Ok(());
        }
        let (keep, scale) = (self.keep, self.scale);
        for (((b, dark), out), &g) in self
            .background
            .as_mut_slice()
            .iter_mut()
            .zip(self.darkest.as_mut_slice())
            .zip(self.darkening.as_mut_slice())
            .zip(blurred.as_slice())
        {
            let gf = f32::from(g);
            let leaked = *b * keep;
            let bf = if gf > leaked { gf } else { leaked };
            *b = bf;
            *dark = (*dark).min(g);
            // The background is at least the frame, so the ratio is within [0, 1]; the
            // comparisons (rather than f32::max/min) keep the loop vectorised.
            let d = if bf > 0.0 { scale * (bf - gf) / bf } else { 0.0 };
            let d = if d < FULL_SCALE { d } else { FULL_SCALE };
            *out = (d + 0.5) as u8;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: u32 = 40;
    const H: u32 = 30;

    /// A textured background (a ramp and stripes) times a dark bar of transmission 0.2 over
    /// columns `[x0, x0 + 4)`.
    fn frame(x0: Option<u32>) -> Vec<u8> {
        (0..W * H)
            .map(|i| {
                let (x, y) = (i % W, i / W);
                let texture = 80.0 + 2.0 * f64::from(y) + if x % 6 < 3 { 40.0 } else { 0.0 };
                let t = match x0 {
                    Some(x0) if (x0..x0 + 4).contains(&x) => 0.2,
                    _ => 1.0,
                };
                (texture * t).round() as u8
            })
            .collect()
    }

    fn view(data: &[u8]) -> ImageView<'_, u8> {
        ImageView::from_slice(data, W, H, 1).unwrap()
    }

    fn unblurred() -> DarkeningParams {
        DarkeningParams {
            blur: false,
            leak_per_frame: 0.0,
            ..DarkeningParams::default()
        }
    }

    #[test]
    fn the_texture_divides_out_and_the_tool_remains() {
        let mut model = Darkening::new(unblurred()).unwrap();
        let first = frame(None);
        assert!(model
            .push(&view(&first))
            .unwrap()
            .rows()
            .flatten()
            .all(|&d| d == 0));
        let later = frame(Some(10));
        let d = model.push(&view(&later)).unwrap();
        for y in 0..H {
            for x in 0..W {
                // 1 − 0.2, up to the rounding of the 8-bit frames.
                let expected = if (10..14).contains(&x) { 204 } else { 0 };
                assert!(d.row(y)[x as usize].abs_diff(expected) <= 3, "({x}, {y})");
            }
        }
        assert!(model.seen(11, 5, 0.5));
        assert!(!model.seen(30, 5, 0.5));
    }

    #[test]
    fn an_unseen_background_shows_nothing_until_uncovered_and_brightening_is_absorbed() {
        let mut model = Darkening::new(unblurred()).unwrap();
        // The tool is there from the start: its pixels are their own background.
        let covered = frame(Some(10));
        model.push(&view(&covered)).unwrap();
        assert!(model
            .push(&view(&covered))
            .unwrap()
            .rows()
            .flatten()
            .all(|&d| d == 0));
        // It moves away: the background is seen; it comes back: it shows.
        model.push(&view(&frame(Some(20)))).unwrap();
        let back = frame(Some(10));
        assert!(model.push(&view(&back)).unwrap().row(3)[11].abs_diff(204) <= 3);
        // A brightening (a groove) is taken at once.
        let mut bright = frame(None);
        bright.iter_mut().for_each(|g| *g = g.saturating_add(30));
        assert!(model
            .push(&view(&bright))
            .unwrap()
            .rows()
            .flatten()
            .all(|&d| d == 0));
    }

    #[test]
    fn a_tool_at_rest_fades_at_the_same_rate_over_dark_and_bright_backgrounds() {
        // Left half dark (a nucleus, 40 levels), right half bright (200); a tool of
        // transmission 0.5 covers x 8..12 and 28..32 after the background has been seen.
        let scene = |covered: bool| -> Vec<u8> {
            (0..W * H)
                .map(|i| {
                    let x = i % W;
                    let b: f64 = if x < W / 2 { 40.0 } else { 200.0 };
                    let t = if covered && ((8..12).contains(&x) || (28..32).contains(&x)) {
                        0.5
                    } else {
                        1.0
                    };
                    (b * t).round() as u8
                })
                .collect()
        };
        let params = DarkeningParams {
            blur: false,
            ..DarkeningParams::default()
        };
        let mut model = Darkening::new(params).unwrap();
        model.push(&view(&scene(false))).unwrap();
        let covered = scene(true);
        let first = model.push(&view(&covered)).unwrap().row(5).to_vec();
        assert!(
            first[10].abs_diff(128) <= 1 && first[30].abs_diff(128) <= 1,
            "{first:?}"
        );
        let mut last = first;
        for _ in 0..300 {
            last = model.push(&view(&covered)).unwrap().row(5).to_vec();
        }
        // 5 s at 60 fps: both have faded by the same share (a leak in grey levels would have
        // emptied the dark one 5 times sooner).
        let (dark, bright) = (f64::from(last[10]), f64::from(last[30]));
        assert!(dark < 120.0 && dark > 60.0, "dark {dark}");
        assert!((dark - bright).abs() <= 3.0, "dark {dark}, bright {bright}");
    }

    #[test]
    fn a_second_model_on_the_leads_filtered_frame_matches_one_that_filters_it_itself() {
        let params = DarkeningParams::default();
        let (mut lead, mut own, mut second) = (
            Darkening::new(params).unwrap(),
            Darkening::new(params).unwrap(),
            Darkening::new(params).unwrap(),
        );
        assert!(second.push_as(&lead).is_err(), "no frame taken yet");
        for x0 in [None, Some(10), Some(20), Some(12)] {
            let f = frame(x0);
            lead.push(&view(&f)).unwrap();
            let a = own
                .push(&view(&f))
                .unwrap()
                .rows()
                .flatten()
                .copied()
                .collect::<Vec<u8>>();
            let b = second
                .push_as(&lead)
                .unwrap()
                .rows()
                .flatten()
                .copied()
                .collect::<Vec<u8>>();
            assert_eq!(a, b);
        }
        let mut unblurred = Darkening::new(unblurred()).unwrap();
        assert!(unblurred.push_as(&lead).is_err(), "filtered differently");
    }

    #[test]
    fn bad_input_is_refused() {
        assert!(Darkening::new(DarkeningParams {
            gain: 0.0,
            ..DarkeningParams::default()
        })
        .is_err());
        assert!(Darkening::new(DarkeningParams {
            leak_per_frame: f64::NAN,
            ..DarkeningParams::default()
        })
        .is_err());
        let mut model = Darkening::new(DarkeningParams::default()).unwrap();
        model.push(&view(&frame(None))).unwrap();
        let small = vec![0u8; 100];
        let v = ImageView::from_slice(&small, 10, 10, 1).unwrap();
        assert!(matches!(
            model.push(&v),
            Err(VisionError::SizeMismatch { width: 10, .. })
        ));
        model.reset();
        assert!(model.push(&v).is_ok());
    }
}
