//! The geometric tip detector: find the tool as a whole, then its tip.
//!
//! The dissection paper's point about "global information" is that a tip is easier to find as
//! the end of a needle than as a local feature. So we segment the whole tool and take its far
//! end:
//!
//! 1. **Evidence** at a reduced scale (block means, about 320 px wide): for a grey image, the
//!    absolute difference from the background, a quadratic surface fitted robustly (it models
//!    illumination and vignetting; dark steel and bright or dark glass halos all stand out); for an RGB image of stained tissue, darkness of the brightest
//!    channel relative to clear glass (H&E never absorbs all three channels, an opaque needle
//!    does).
//! 2. **Mask**: evidence above a threshold set from the image's own noise (median absolute
//!    deviation) or, for RGB, a fixed fraction of the clear-glass level; 4-connected
//!    components; the tool is the largest component that enters from the image border.
//! 3. **Axis**: principal axis of the component's pixels, oriented from the tip towards where
//!    it meets the border.
//! 4. **Tip**: the component's extreme point along the axis, refined at full resolution to the
//!    half-way crossing of the evidence profile along the axis, between the tool's plateau and
//!    the background (the edge position of a blurred end), to sub-pixel precision.

use mm_core::{Frame, ImageView, Pixels, Point2, Px, Vector2};

use crate::error::VisionError;

/// Width the evidence image is reduced to (about): the tool is found at this scale.
const WORKING_WIDTH_PX: f64 = 320.0;
/// Robust refits of the background surface.
const BACKGROUND_FIT_PASSES: usize = 3;
/// Robust standard deviation from the median absolute deviation of Gaussian noise.
const MAD_TO_SIGMA: f64 = 1.4826;
/// The tip is where the evidence rises to [`GeometricParams::tip_contrast_fraction`] of the
/// tool's contrast, or this many noise sigmas above the background, whichever is higher.
const TIP_NOISE_SIGMAS: f64 = 3.0;
/// Passes of the centre-line correction across the axis.
const CENTRE_LINE_ITERATIONS: usize = 2;
/// Step of the sub-pixel profile along the axis, px.
const PROFILE_STEP_PX: f64 = 0.25;
/// Perpendicular offsets sampled (maximum taken), so a tip slightly off the axis, or a glass
/// tip whose brightest parts lie either side of it (the opening), is kept.
const PROFILE_PERPENDICULAR_PX: [f64; 11] = [-5.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0];

/// Parameters of the geometric detector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeometricParams {
    /// Grey images: evidence threshold in robust noise sigmas.
    pub threshold_sigmas: f64,
    /// Grey images: smallest evidence counted, in grey levels (8-bit scale), whatever the noise.
    pub min_contrast: f64,
    /// RGB images: a pixel is tool when its brightest channel is below this fraction of clear
    /// glass.
    pub dark_fraction: f64,
    /// Smallest tool component, as a fraction of the working image's pixels.
    pub min_area_fraction: f64,
    /// A component touches the border when it comes this close (working pixels).
    pub border_margin_px: usize,
    /// The apex is where the evidence along the axis, coming in from outside, rises to this
    /// fraction of the tool's contrast. The end of a thin, tapering tool fades out rather than
    /// stopping, so a half-maximum level would land behind the apex: a quarter suits a steel
    /// needle; a glass pipette's apex is fainter still (its contrast is lowest at focus), see
    /// [`GeometricParams::glass_pipette`].
    pub tip_contrast_fraction: f64,
}

impl Default for GeometricParams {
    fn default() -> Self {
        Self {
            threshold_sigmas: 6.0,
            min_contrast: 6.0,
            dark_fraction: 0.4,
            min_area_fraction: 2e-4,
            border_margin_px: 2,
            tip_contrast_fraction: 0.25,
        }
    }
}

impl GeometricParams {
    /// For a transparent glass pipette in bright field: the apex is taken at a tenth of the
    /// tool's contrast. On the holypipette stacks this moved the in-focus apex 1–4 px closer
    /// to the real tip and took the straight-line RMS of 10 commanded steps from 1.02 to
    /// 0.74 px (`tests/geometric_detector.rs`); on a steel needle it would let noise ahead of
    /// the tip pull the apex forward (DFTS scene mean error 0.32 → 0.58 px).
    pub fn glass_pipette() -> Self {
        Self {
            tip_contrast_fraction: 0.1,
            ..Self::default()
        }
    }
}

impl GeometricParams {
    fn validate(&self) -> Result<(), VisionError> {
        let checks: [(&'static str, f64, bool, &'static str); 5] = [
            (
                "threshold_sigmas",
                self.threshold_sigmas,
                self.threshold_sigmas > 0.0,
                "must be positive",
            ),
            (
                "min_contrast",
                self.min_contrast,
                self.min_contrast >= 0.0,
                "must be zero or positive",
            ),
            (
                "dark_fraction",
                self.dark_fraction,
                self.dark_fraction > 0.0 && self.dark_fraction < 1.0,
                "must be in (0, 1)",
            ),
            (
                "tip_contrast_fraction",
                self.tip_contrast_fraction,
                self.tip_contrast_fraction > 0.0 && self.tip_contrast_fraction < 1.0,
                "must be in (0, 1)",
            ),
            (
                "min_area_fraction",
                self.min_area_fraction,
                (0.0..0.5).contains(&self.min_area_fraction),
                "must be in [0, 0.5)",
            ),
        ];
        for (name, value, ok, reason) in checks {
            if !(value.is_finite() && ok) {
                return Err(VisionError::InvalidParameter { name, value, reason });
            }
        }
        Ok(())
    }
}

/// What the geometric detector found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeometricDetection {
    /// The tip (apex), image frame, sub-pixel.
    pub tip: Point2<Px>,
    /// Unit vector from the tip towards the shank.
    pub axis: Vector2<Px>,
    /// 0 to 1: contrast of the tool against the background and how elongated it is.
    pub confidence: f64,
    /// Pixels of the tool component at full resolution (approximate).
    pub area_px: f64,
}

/// The tool's far end at the working scale, its axis (tip → shank) and elongation.
#[derive(Clone, Copy, Debug)]
struct ToolEnd {
    tip: (f64, f64),
    axis: (f64, f64),
    elongation: f64,
}

/// How the evidence was computed (decides how to sample it at full resolution).
#[derive(Clone, Copy, Debug, PartialEq)]
enum EvidenceKind {
    /// |I − background|, in 8-bit grey levels.
    GreyDifference,
    /// 1 − max(R, G, B) / white.
    RgbDarkness { white: f64 },
}

/// The geometric detector; keeps its buffers between calls.
#[derive(Debug, Clone)]
pub struct GeometricDetector {
    params: GeometricParams,
    reduced: Vec<f32>,
    background: Vec<f32>,
    evidence: Vec<f32>,
    labels: Vec<u32>,
    stack: Vec<usize>,
    sorted: Vec<f32>,
}

impl GeometricDetector {
    /// A detector with the given parameters (validated).
    pub fn new(params: GeometricParams) -> Result<Self, VisionError> {
        params.validate()?;
        Ok(Self {
            params,
            reduced: Vec::new(),
            background: Vec::new(),
            evidence: Vec::new(),
            labels: Vec::new(),
            stack: Vec::new(),
            sorted: Vec::new(),
        })
    }

    /// Finds the tool's tip in `frame` (8/16-bit grey or RGB), or `None` when no tool-like
    /// component enters the view.
    pub fn detect(&mut self, frame: &Frame) -> Result<Option<GeometricDetection>, VisionError> {
        let (w, h) = (frame.width() as usize, frame.height() as usize);
        let scale = ((w as f64 / WORKING_WIDTH_PX).round() as usize).max(1);
        let (rw, rh) = (w / scale, h / scale);
        if rw < 8 || rh < 8 {
            return Err(VisionError::InvalidParameter {
                name: "frame size",
                value: w.min(h) as f64,
                reason: "the frame is too small to find a tool in (at least 8 px at the working scale)",
            });
        }
        let kind = self.compute_evidence(frame, scale, rw, rh);
        let Some(threshold) = self.threshold(kind, rw * rh) else {
            return Ok(None);
        };
        let Some(component) = self.tool_component(rw, rh, threshold) else {
            return Ok(None);
        };
        let Some(ToolEnd {
            tip: coarse,
            axis,
            elongation,
        }) = self.axis_and_end(&component, rw, rh)
        else {
            return Ok(None);
        };
        // From working-scale pixel centres to full-resolution pixel centres.
        let to_full = |p: (f64, f64)| ((p.0 + 0.5) * scale as f64 - 0.5, (p.1 + 0.5) * scale as f64 - 0.5);
        let coarse_full = to_full(coarse);
        let (tip, contrast_snr) = self.refine(frame, kind, scale, coarse_full, axis, threshold);
        let confidence = (1.0 - (-contrast_snr / 4.0).exp()) * (elongation / 4.0).min(1.0);
        Ok(Some(GeometricDetection {
            tip: Point2::new(tip.0, tip.1),
            axis: Vector2::new(axis.0, axis.1),
            confidence,
            area_px: component.len() as f64 * (scale * scale) as f64,
        }))
    }

    fn compute_evidence(&mut self, frame: &Frame, scale: usize, rw: usize, rh: usize) -> EvidenceKind {
        self.reduced.clear();
        self.reduced.resize(rw * rh, 0.0);
        let w = frame.width() as usize;
        let inv = 1.0 / (scale * scale) as f32;
        match frame.pixels() {
            Pixels::Gray8(v) => block_mean(v, w, 1, scale, rw, rh, &mut self.reduced, |s| s[0] as f32),
            Pixels::Gray16(v) => {
                let to8 = 255.0 / ((1u32 << frame.info.bit_depth.clamp(1, 16)) - 1) as f32;
                block_mean(v, w, 1, scale, rw, rh, &mut self.reduced, |s| s[0] as f32 * to8)
            }
            Pixels::Rgb8(v) => block_mean(v, w, 3, scale, rw, rh, &mut self.reduced, |s| {
                s[0].max(s[1]).max(s[2]) as f32
            }),
        }
        self.reduced.iter_mut().for_each(|x| *x *= inv);
        match frame.pixels() {
            Pixels::Rgb8(_) => {
                // Clear glass: a high percentile of the brightest channel.
                self.sorted.clear();
                self.sorted.extend_from_slice(&self.reduced);
                let white = percentile(&mut self.sorted, 0.98).max(1.0) as f64;
                self.evidence.clear();
                self.evidence.extend(
                    self.reduced
                        .iter()
                        .map(|&m| (1.0 - m as f64 / white).max(0.0) as f32),
                );
                EvidenceKind::RgbDarkness { white }
            }
            _ => {
                // Background: a quadratic surface (illumination and vignetting are smooth),
                // fitted robustly: refit without the pixels that stand out (the tool itself).
                let mut weights_cut = f32::INFINITY;
                for _ in 0..BACKGROUND_FIT_PASSES {
                    fit_quadratic_surface(&self.reduced, rw, rh, weights_cut, &mut self.background);
                    self.sorted.clear();
                    self.sorted.extend(
                        self.reduced
                            .iter()
                            .zip(&self.background)
                            .map(|(a, b)| (a - b).abs()),
                    );
                    let sigma = MAD_TO_SIGMA as f32 * percentile(&mut self.sorted, 0.5);
                    weights_cut = 3.0 * sigma.max(0.5);
                }
                self.evidence.clear();
                self.evidence.resize(rw * rh, 0.0);
                for ((e, &a), &b) in self.evidence.iter_mut().zip(&self.reduced).zip(&self.background) {
                    *e = (a - b).abs();
                }
                EvidenceKind::GreyDifference
            }
        }
    }

    fn threshold(&mut self, kind: EvidenceKind, n: usize) -> Option<f32> {
        match kind {
            EvidenceKind::RgbDarkness { .. } => Some((1.0 - self.params.dark_fraction) as f32),
            EvidenceKind::GreyDifference => {
                self.sorted.clear();
                self.sorted.extend_from_slice(&self.evidence);
                let sigma = MAD_TO_SIGMA as f32 * percentile(&mut self.sorted, 0.5);
                (n > 0).then(|| {
                    (self.params.threshold_sigmas as f32 * sigma).max(self.params.min_contrast as f32)
                })
            }
        }
    }

    /// Pixels (working scale) of the largest above-threshold component touching the border.
    fn tool_component(&mut self, rw: usize, rh: usize, threshold: f32) -> Option<Vec<usize>> {
        let n = rw * rh;
        self.labels.clear();
        self.labels.resize(n, 0);
        let margin = self.params.border_margin_px;
        let near_border = |i: usize| {
            let (x, y) = (i % rw, i / rw);
            x < margin || y < margin || x + margin >= rw || y + margin >= rh
        };
        let mut best: Option<(usize, bool, u32)> = None; // (area, touches, label)
        let mut next = 0u32;
        for start in 0..n {
            if self.labels[start] != 0 || self.evidence[start] <= threshold {
                continue;
            }
            next += 1;
            let (mut area, mut touches) = (0usize, false);
            self.labels[start] = next;
            self.stack.push(start);
            while let Some(i) = self.stack.pop() {
                area += 1;
                touches |= near_border(i);
                let (x, y) = (i % rw, i / rw);
                let neighbours = [
                    (x > 0).then(|| i - 1),
                    (x + 1 < rw).then(|| i + 1),
                    (y > 0).then(|| i - rw),
                    (y + 1 < rh).then(|| i + rw),
                ];
                for j in neighbours.into_iter().flatten() {
                    if self.labels[j] == 0 && self.evidence[j] > threshold {
                        self.labels[j] = next;
                        self.stack.push(j);
                    }
                }
            }
            let better = match best {
                None => true,
                Some((a, t, _)) => (touches, area) > (t, a),
            };
            if better {
                best = Some((area, touches, next));
            }
        }
        let (area, _, label) = best?;
        if (area as f64) < self.params.min_area_fraction * n as f64 || area < 3 {
            return None;
        }
        Some((0..n).filter(|&i| self.labels[i] == label).collect())
    }

    /// Principal axis (oriented tip → shank), the extreme end and the elongation (ratio of
    /// the axes' standard deviations).
    fn axis_and_end(&self, component: &[usize], rw: usize, rh: usize) -> Option<ToolEnd> {
        let n = component.len() as f64;
        let (mut mx, mut my) = (0.0, 0.0);
        for &i in component {
            mx += (i % rw) as f64;
            my += (i / rw) as f64;
        }
        mx /= n;
        my /= n;
        let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
        for &i in component {
            let (dx, dy) = ((i % rw) as f64 - mx, (i / rw) as f64 - my);
            sxx += dx * dx;
            syy += dy * dy;
            sxy += dx * dy;
        }
        let (sxx, syy, sxy) = (sxx / n, syy / n, sxy / n);
        // Eigen-decomposition of the 2x2 covariance.
        let half_trace = 0.5 * (sxx + syy);
        let disc = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
        let (l1, l2) = (half_trace + disc, (half_trace - disc).max(1e-9));
        let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        let mut axis = (angle.cos(), angle.sin());
        // Orient towards the border contact: the shank leaves the view there.
        let margin = self.params.border_margin_px;
        let (mut bx, mut by, mut bn) = (0.0, 0.0, 0.0);
        for &i in component {
            let (x, y) = (i % rw, i / rw);
            if x < margin || y < margin || x + margin >= rw || y + margin >= rh {
                bx += x as f64;
                by += y as f64;
                bn += 1.0;
            }
        }
        if bn > 0.0 {
            let (dx, dy) = (bx / bn - mx, by / bn - my);
            if dx * axis.0 + dy * axis.1 < 0.0 {
                axis = (-axis.0, -axis.1);
            }
        }
        // The tip: the least projection along the axis; average the pixels within one pixel of
        // it across the axis for a stable start.
        let proj = |i: usize| ((i % rw) as f64 - mx) * axis.0 + ((i / rw) as f64 - my) * axis.1;
        let min_proj = component.iter().map(|&i| proj(i)).fold(f64::INFINITY, f64::min);
        let (mut tx, mut ty, mut tn) = (0.0, 0.0, 0.0);
        for &i in component {
            if proj(i) <= min_proj + 1.0 {
                tx += (i % rw) as f64;
                ty += (i / rw) as f64;
                tn += 1.0;
            }
        }
        (tn > 0.0).then(|| ToolEnd {
            tip: (tx / tn, ty / tn),
            axis,
            elongation: (l1 / l2).sqrt(),
        })
    }

    /// Refines the tip at full resolution along the axis; returns it and the tool's contrast in
    /// threshold units.
    fn refine(
        &self,
        frame: &Frame,
        kind: EvidenceKind,
        scale: usize,
        coarse: (f64, f64),
        axis: (f64, f64),
        threshold: f32,
    ) -> ((f64, f64), f64) {
        // Far enough out that the background is measured beyond even a faint apex that the
        // working scale missed.
        let reach = 6.0 * scale as f64 + 12.0;
        // Twice as far ahead: a faint apex the working scale cut off from the tool (a glass
        // tip near focus) lies ahead of the coarse end, and the background must be measured
        // beyond it.
        let ahead = 2.0 * reach;
        let steps = ((ahead + reach) / PROFILE_STEP_PX) as usize + 1;
        let normal = (-axis.1, axis.0);
        let sample = |t: f64| -> f64 {
            PROFILE_PERPENDICULAR_PX
                .iter()
                .map(|&s| {
                    let (x, y) = (
                        coarse.0 + t * axis.0 + s * normal.0,
                        coarse.1 + t * axis.1 + s * normal.1,
                    );
                    self.evidence_at(frame, kind, scale, x, y)
                })
                .fold(0.0, f64::max)
        };
        let profile: Vec<(f64, f64)> = (0..steps)
            .map(|k| -ahead + k as f64 * PROFILE_STEP_PX)
            .map(|t| (t, sample(t)))
            .collect();
        let median_of = |lo: f64, hi: f64| {
            let mut v: Vec<f64> = profile
                .iter()
                .filter(|(t, _)| *t >= lo && *t <= hi)
                .map(|p| p.1)
                .collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(0.0)
        };
        let inside = median_of(scale as f64 + 1.0, reach);
        let outside = median_of(-ahead, -reach);
        // Noise of the evidence beyond the tip (robust), so the crossing level sits above it.
        let mut beyond: Vec<f64> = profile
            .iter()
            .filter(|(t, _)| *t <= -(scale as f64) - 2.0)
            .map(|p| (p.1 - outside).abs())
            .collect();
        beyond.sort_by(f64::total_cmp);
        let noise = MAD_TO_SIGMA * beyond.get(beyond.len() / 2).copied().unwrap_or(0.0);
        // Cross at a fraction of the contrast (or just above the noise), coming in from outside.
        let fraction = self.params.tip_contrast_fraction;
        let level = outside + (fraction * (inside - outside)).max(TIP_NOISE_SIGMAS * noise);
        let run = (1.0 / PROFILE_STEP_PX) as usize;
        let mut tip_t = 0.0;
        for k in 1..profile.len().saturating_sub(run) {
            if profile[k..=k + run].iter().all(|p| p.1 >= level) && profile[k - 1].1 < level {
                let ((t0, v0), (t1, v1)) = (profile[k - 1], profile[k]);
                tip_t = t0 + (t1 - t0) * (level - v0) / (v1 - v0);
                break;
            }
        }
        let snr = ((inside - outside) / threshold.max(1e-6) as f64).max(0.0);
        // Across the axis, the tip lies on the tool's centre line: midway between the tool's
        // two outer edges (where the evidence crosses the tip level) over a short stretch
        // behind the tip. Edges are symmetric where halo strengths are not.
        let across = 2.0 * scale as f64 + 6.0;
        let mut shift = 0.0;
        for _ in 0..CENTRE_LINE_ITERATIONS {
            let (mut sum, mut count) = (0.0, 0.0);
            let mut t = tip_t + 1.0;
            while t <= tip_t + 1.0 + 2.0 * scale as f64 + 4.0 {
                let at = |s: f64| {
                    let (x, y) = (
                        coarse.0 + t * axis.0 + s * normal.0,
                        coarse.1 + t * axis.1 + s * normal.1,
                    );
                    self.evidence_at(frame, kind, scale, x, y)
                };
                let offsets: Vec<f64> = (0..=((2.0 * across / PROFILE_STEP_PX) as usize))
                    .map(|k| shift - across + k as f64 * PROFILE_STEP_PX)
                    .collect();
                let first = offsets.iter().position(|&s| at(s) >= level);
                let last = offsets.iter().rposition(|&s| at(s) >= level);
                if let (Some(a), Some(b)) = (first, last) {
                    if b > a {
                        sum += 0.5 * (offsets[a] + offsets[b]);
                        count += 1.0;
                    }
                }
                t += 1.0;
            }
            if count > 0.0 {
                shift = sum / count;
            }
        }
        let tip = (
            coarse.0 + tip_t * axis.0 + shift * normal.0,
            coarse.1 + tip_t * axis.1 + shift * normal.1,
        );
        (tip, snr)
    }

    /// Evidence at a full-resolution point (bilinear), on the same scale as the reduced image.
    fn evidence_at(&self, frame: &Frame, kind: EvidenceKind, scale: usize, x: f64, y: f64) -> f64 {
        let (w, h) = (frame.width() as usize, frame.height() as usize);
        let value = |xi: usize, yi: usize| -> f64 {
            match frame.pixels() {
                Pixels::Gray8(v) => v[yi * w + xi] as f64,
                Pixels::Gray16(v) => {
                    v[yi * w + xi] as f64 * 255.0 / ((1u32 << frame.info.bit_depth.clamp(1, 16)) - 1) as f64
                }
                Pixels::Rgb8(v) => {
                    let p = &v[(yi * w + xi) * 3..(yi * w + xi) * 3 + 3];
                    p[0].max(p[1]).max(p[2]) as f64
                }
            }
        };
        let v = bilinear(w, h, x, y, value);
        match kind {
            EvidenceKind::RgbDarkness { white } => (1.0 - v / white).max(0.0),
            EvidenceKind::GreyDifference => {
                let (rw, rh) = (w / scale, h / scale);
                let bg = bilinear(
                    rw,
                    rh,
                    (x + 0.5) / scale as f64 - 0.5,
                    (y + 0.5) / scale as f64 - 0.5,
                    |xi, yi| self.background[yi * rw + xi] as f64,
                );
                (v - bg).abs()
            }
        }
    }
}

fn bilinear(w: usize, h: usize, x: f64, y: f64, value: impl Fn(usize, usize) -> f64) -> f64 {
    let x = x.clamp(0.0, (w - 1) as f64);
    let y = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let top = value(x0, y0) * (1.0 - fx) + value(x1, y0) * fx;
    let bottom = value(x0, y1) * (1.0 - fx) + value(x1, y1) * fx;
    top * (1.0 - fy) + bottom * fy
}

/// Sums `scale × scale` blocks of `f(sample)` into `out` (`rw × rh`).
#[allow(clippy::too_many_arguments)]
fn block_mean<T: Copy>(
    src: &[T],
    width: usize,
    channels: usize,
    scale: usize,
    rw: usize,
    rh: usize,
    out: &mut [f32],
    f: impl Fn(&[T]) -> f32,
) {
    for by in 0..rh {
        for y in by * scale..(by + 1) * scale {
            let row = &src[y * width * channels..(y + 1) * width * channels];
            for (bx, o) in out[by * rw..(by + 1) * rw].iter_mut().enumerate() {
                let start = bx * scale * channels;
                *o += row[start..start + scale * channels]
                    .chunks_exact(channels)
                    .map(&f)
                    .sum::<f32>();
            }
        }
    }
}

/// Least-squares fit of `a + bx + cy + dx² + exy + fy²` to `src`, ignoring samples farther than
/// `cut` from the previous fit in `out` (all samples when `cut` is infinite); writes the surface
/// into `out`.
fn fit_quadratic_surface(src: &[f32], w: usize, h: usize, cut: f32, out: &mut Vec<f32>) {
    let (sx, sy) = (2.0 / w as f64, 2.0 / h as f64);
    let basis = |x: usize, y: usize| {
        let (u, v) = (x as f64 * sx - 1.0, y as f64 * sy - 1.0);
        [1.0, u, v, u * u, u * v, v * v]
    };
    let mut ata = [[0.0f64; 6]; 6];
    let mut atb = [0.0f64; 6];
    let use_all = !cut.is_finite() || out.len() != src.len();
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if !use_all && (src[i] - out[i]).abs() > cut {
                continue;
            }
            let b = basis(x, y);
            for r in 0..6 {
                atb[r] += b[r] * src[i] as f64;
                for c in 0..6 {
                    ata[r][c] += b[r] * b[c];
                }
            }
        }
    }
    let coef = solve6(ata, atb).unwrap_or([0.0; 6]);
    out.clear();
    out.resize(w * h, 0.0);
    for y in 0..h {
        for x in 0..w {
            let b = basis(x, y);
            out[y * w + x] = (0..6).map(|k| coef[k] * b[k]).sum::<f64>() as f32;
        }
    }
}

/// Solves a 6x6 system by Gaussian elimination with partial pivoting; `None` if singular.
fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> Option<[f64; 6]> {
    for col in 0..6 {
        let pivot = (col..6).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..6 {
            let f = a[row][col] / a[col][col];
            let pivot_row = a[col];
            for (x, p) in a[row][col..].iter_mut().zip(&pivot_row[col..]) {
                *x -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 6];
    for row in (0..6).rev() {
        let s: f64 = (row + 1..6).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

/// The `q`-quantile of `values` (reordered in place); 0 for an empty slice.
fn percentile(values: &mut [f32], q: f64) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    let k = ((values.len() - 1) as f64 * q).round() as usize;
    let (_, v, _) = values.select_nth_unstable_by(k, f32::total_cmp);
    *v
}

/// Finds the tip in a grey view (a convenience for callers holding a view, not a frame).
pub fn detect_in_view(
    view: &ImageView<'_, u8>,
    params: GeometricParams,
) -> Result<Option<GeometricDetection>, VisionError> {
    let mut data = Vec::with_capacity((view.width() * view.height()) as usize);
    for row in view.rows() {
        data.extend_from_slice(row);
    }
    let frame = Frame::from_pixels(view.width(), view.height(), Pixels::Gray8(data))?;
    GeometricDetector::new(params)?.detect(&frame)
}
