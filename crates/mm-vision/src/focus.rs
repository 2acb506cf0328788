//! Focus measures: how sharp a region of interest looks, as one number that is largest (or, for
//! a transparent glass pipette, smallest — see below) when the object in it is in focus.
//!
//! DFTS (§III-C) self-focuses the tool tip on the "statistical variance σ_hist of the histogram
//! H_ROI associated with the ROI". We read this as the variance of the ROI's grey levels,
//! computed from its histogram ([`HistogramVariance`]): the histogram-based family of passive
//! measures the paper cites (its references 16 and 18) is defined on the grey-level
//! distribution, and the alternative reading — the variance of the 256 bin counts — measures
//! how peaked the histogram is: it is largest for a uniform ROI (every pixel in one bin), so
//! maximising it would favour blur. The others are the classic
//! measures of the autofocus surveys (Sun, Duthaler & Nelson 2004; Pertuz et al. 2013):
//! [`NormalizedVariance`], [`Tenengrad`], [`Brenner`] and [`LaplacianVariance`].
//!
//! Every measure is an average over the ROI (per pixel, or per interior pixel for the 3×3
//! kernels), so ROIs of different sizes give comparable numbers. Nothing allocates: each
//! measure streams the ROI's rows once (the histogram lives on the stack).
//!
//! ## Phase objects
//! An opaque steel needle is a dark silhouette whose edges are sharpest at focus: every measure
//! peaks there. A glass pipette is a phase object: in focus it is almost invisible, and defocus
//! adds bright or dark refraction halos on either side (the transport-of-intensity equation:
//! `I ≈ I₀(1 − Δn·dz·∇²t)`). On an ROI around its tip all these measures then have a *dip* at
//! focus between two peaks (measured on the holypipette stack, `mm-control`'s
//! `tests/focus_holypipette.rs`). Picking the dip is the search's job (`mm-control`), not the
//! measure's.
//!
//! ## The ROI of a tilted needle
//! A needle rises away from its tip, so the shank inside an ROI centred on the tip is in focus
//! higher up and pulls every measure's maximum below the apex; an ROI placed ahead of the tip
//! (along the detected tip direction) keeps the maximum at the apex
//! (`tests/focus_measures_sim.rs`).

use mm_core::ImageView;

use crate::error::VisionError;

/// Grey levels of an 8-bit image.
const GREY_LEVELS: usize = 256;

/// One focus measure on an 8-bit grey region of interest.
pub trait FocusMeasure {
    /// A short, stable name (`"histogram_variance"`, `"tenengrad"`, …) for logs and reports.
    fn name(&self) -> &'static str;

    /// The score of `roi`: larger is sharper. Fails when the view is not single-channel or is
    /// smaller than the measure's kernel.
    fn score(&mut self, roi: ImageView<'_, u8>) -> Result<f64, VisionError>;
}

fn check_roi(roi: &ImageView<'_, u8>, measure: &'static str, min_side_px: u32) -> Result<(), VisionError> {
    if roi.channels() != 1 {
        return Err(VisionError::InvalidParameter {
            name: "focus roi channels",
            value: f64::from(roi.channels()),
            reason: "expected a single-channel (grey) region of interest",
        });
    }
    if roi.width() < min_side_px || roi.height() < min_side_px {
        return Err(VisionError::RoiTooSmall {
            measure,
            width: roi.width(),
            height: roi.height(),
            min_side_px,
        });
    }
    Ok(())
}

/// The grey-level histogram of a region, and the mean and (population) variance computed
/// from it: `μ = Σ g·H(g) / N`, `σ² = Σ (g − μ)²·H(g) / N`.
#[derive(Clone, Debug, PartialEq)]
pub struct GreyHistogram {
    /// Pixels per grey level.
    pub counts: [u32; GREY_LEVELS],
    /// Pixels counted.
    pub total: u64,
}

impl GreyHistogram {
    /// The histogram of `roi` (single-channel; any size of at least one pixel).
    pub fn of(roi: ImageView<'_, u8>) -> Result<Self, VisionError> {
        check_roi(&roi, "grey histogram", 1)?;
        let mut counts = [0u32; GREY_LEVELS];
        for row in roi.rows() {
            for &g in row {
                counts[usize::from(g)] += 1;
            }
        }
        Ok(Self {
            counts,
            total: u64::from(roi.width()) * u64::from(roi.height()),
        })
    }

    /// Mean grey level.
    pub fn mean(&self) -> f64 {
        let sum: u64 = self
            .counts
            .iter()
            .enumerate()
            .map(|(g, &n)| g as u64 * u64::from(n))
            .sum();
        sum as f64 / self.total as f64
    }

    /// Population variance of the grey levels, grey levels².
    pub fn variance(&self) -> f64 {
        let mean = self.mean();
        let sum: f64 = self
            .counts
            .iter()
            .enumerate()
            .map(|(g, &n)| {
                let d = g as f64 - mean;
                d * d * f64::from(n)
            })
            .sum();
        sum / self.total as f64
    }
}

/// DFTS's σ_hist (§III-C, Table I): the variance of the ROI's grey levels computed through its
/// histogram H_ROI, `σ² = Σ_g (g − μ)² H(g) / N` (grey levels²). Insensitive to where in the
/// ROI the contrast is, so it also counts slow shading; the paper notes it "fares badly for
/// moving scene".
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HistogramVariance;

impl FocusMeasure for HistogramVariance {
    fn name(&self) -> &'static str {
        "histogram_variance"
    }
    fn score(&mut self, roi: ImageView<'_, u8>) -> Result<f64, VisionError> {
        check_roi(&roi, self.name(), 1)?;
        Ok(GreyHistogram::of(roi)?.variance())
    }
}

/// Normalised variance `σ² / μ` (grey levels): the histogram variance made insensitive to the
/// illumination level (Groen et al. 1985). Zero for an all-black ROI.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NormalizedVariance;

impl FocusMeasure for NormalizedVariance {
    fn name(&self) -> &'static str {
        "normalized_variance"
    }
    fn score(&mut self, roi: ImageView<'_, u8>) -> Result<f64, VisionError> {
        check_roi(&roi, self.name(), 1)?;
        let histogram = GreyHistogram::of(roi)?;
        let mean = histogram.mean();
        Ok(if mean > 0.0 {
            histogram.variance() / mean
        } else {
            0.0
        })
    }
}

/// Tenengrad: the mean Sobel gradient energy over the ROI's interior pixels,
/// `Σ (Gx² + Gy²)·[Gx² + Gy² ≥ T²] / ((w − 2)(h − 2))`, with the unnormalised 3×3 Sobel kernels
/// (as OpenCV's `Sobel(ksize = 3)`). The threshold `T` (grey levels per pixel, Sobel units)
/// drops the gradients of noise; 0 keeps every pixel.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tenengrad {
    threshold_sq: u64,
    threshold: f64,
}

impl Tenengrad {
    /// With gradient magnitudes below `threshold` ignored; fails on a negative or non-finite
    /// threshold.
    pub fn new(threshold: f64) -> Result<Self, VisionError> {
        if !(threshold.is_finite() && threshold >= 0.0) {
            return Err(VisionError::InvalidParameter {
                name: "tenengrad threshold",
                value: threshold,
                reason: "must be a finite number ≥ 0",
            });
        }
        Ok(Self {
            threshold_sq: (threshold * threshold).ceil() as u64,
            threshold,
        })
    }

    /// The gradient-magnitude threshold.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }
}

impl FocusMeasure for Tenengrad {
    fn name(&self) -> &'static str {
        "tenengrad"
    }
    fn score(&mut self, roi: ImageView<'_, u8>) -> Result<f64, VisionError> {
        check_roi(&roi, self.name(), 3)?;
        let (w, h) = (roi.width() as usize, roi.height());
        let mut sum = 0u64;
        for y in 1..h - 1 {
            let (up, mid, down) = (roi.row(y - 1), roi.row(y), roi.row(y + 1));
            // Three-pixel windows of the three rows: columns x − 1, x, x + 1.
            let windows = up.windows(3).zip(mid.windows(3)).zip(down.windows(3));
            for ((u, m), d) in windows.take(w - 2) {
                let p = |r: &[u8], i: usize| i32::from(r[i]);
                let gx = p(u, 2) - p(u, 0) + 2 * (p(m, 2) - p(m, 0)) + p(d, 2) - p(d, 0);
                let gy = p(d, 0) + 2 * p(d, 1) + p(d, 2) - p(u, 0) - 2 * p(u, 1) - p(u, 2);
                let energy = (gx * gx + gy * gy) as u64;
                if energy >= self.threshold_sq {
                    sum += energy;
                }
            }
        }
        Ok(sum as f64 / ((w - 2) as f64 * f64::from(h - 2)))
    }
}

/// Brenner's gradient, both directions: `Σ (I(x+2, y) − I(x, y))² + Σ (I(x, y+2) − I(x, y))²`
/// over the ROI, divided by its pixel count (grey levels²). Brenner et al. (1976) differenced
/// along rows only; the column term makes the score independent of the tool's direction.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Brenner;

/// The distance of Brenner's difference, px.
const BRENNER_SHIFT: u32 = 2;

/// `Σ (b − a)²` over paired samples.
fn squared_differences(a: &[u8], b: &[u8]) -> u64 {
    a.iter()
        .zip(b)
        .map(|(&a, &b)| {
            let d = i32::from(b) - i32::from(a);
            (d * d) as u64
        })
        .sum()
}

impl FocusMeasure for Brenner {
    fn name(&self) -> &'static str {
        "brenner"
    }
    fn score(&mut self, roi: ImageView<'_, u8>) -> Result<f64, VisionError> {
        check_roi(&roi, self.name(), BRENNER_SHIFT + 1)?;
        let (w, h) = (roi.width(), roi.height());
        let mut sum = 0u64;
        for y in 0..h {
            let row = roi.row(y);
            sum += squared_differences(row, &row[BRENNER_SHIFT as usize..]);
            if y + BRENNER_SHIFT < h {
                sum += squared_differences(row, roi.row(y + BRENNER_SHIFT));
            }
        }
        Ok(sum as f64 / (f64::from(w) * f64::from(h)))
    }
}

/// Variance of the Laplacian (Pech-Pacheco et al. 2000): the population variance over the
/// ROI's interior of `∇²I = I(x−1,y) + I(x+1,y) + I(x,y−1) + I(x,y+1) − 4 I(x,y)` (OpenCV's
/// `Laplacian(ksize = 1)`), grey levels².
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LaplacianVariance;

impl FocusMeasure for LaplacianVariance {
    fn name(&self) -> &'static str {
        "laplacian_variance"
    }
    fn score(&mut self, roi: ImageView<'_, u8>) -> Result<f64, VisionError> {
        check_roi(&roi, self.name(), 3)?;
        let (w, h) = (roi.width() as usize, roi.height());
        let (mut sum, mut sum_sq) = (0i64, 0u64);
        for y in 1..h - 1 {
            let (up, mid, down) = (roi.row(y - 1), roi.row(y), roi.row(y + 1));
            let columns = up[1..w - 1].iter().zip(&down[1..w - 1]).zip(mid.windows(3));
            for ((&u, &d), m) in columns {
                let l = i32::from(u) + i32::from(d) + i32::from(m[0]) + i32::from(m[2]) - 4 * i32::from(m[1]);
                sum += i64::from(l);
                sum_sq += (l * l) as u64;
            }
        }
        let n = (w - 2) as f64 * f64::from(h - 2);
        let mean = sum as f64 / n;
        Ok((sum_sq as f64 / n - mean * mean).max(0.0))
    }
}

/// The measures by name, for command lines and reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FocusMeasureKind {
    /// [`HistogramVariance`] (DFTS σ_hist).
    HistogramVariance,
    /// [`NormalizedVariance`].
    NormalizedVariance,
    /// [`Tenengrad`] without a threshold.
    Tenengrad,
    /// [`Brenner`].
    Brenner,
    /// [`LaplacianVariance`].
    LaplacianVariance,
}

impl FocusMeasureKind {
    /// Every measure, in a fixed order.
    pub const ALL: [FocusMeasureKind; 5] = [
        FocusMeasureKind::HistogramVariance,
        FocusMeasureKind::NormalizedVariance,
        FocusMeasureKind::Tenengrad,
        FocusMeasureKind::Brenner,
        FocusMeasureKind::LaplacianVariance,
    ];

    /// The measure's [`FocusMeasure::name`].
    pub fn name(self) -> &'static str {
        match self {
            FocusMeasureKind::HistogramVariance => "histogram_variance",
            FocusMeasureKind::NormalizedVariance => "normalized_variance",
            FocusMeasureKind::Tenengrad => "tenengrad",
            FocusMeasureKind::Brenner => "brenner",
            FocusMeasureKind::LaplacianVariance => "laplacian_variance",
        }
    }

    /// The kind whose [`FocusMeasureKind::name`] is `name`, if any.
    pub fn from_name(name: &str) -> Option<Self> {
        FocusMeasureKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// A measure of this kind with default parameters.
    pub fn build(self) -> Box<dyn FocusMeasure + Send> {
        match self {
            FocusMeasureKind::HistogramVariance => Box::new(HistogramVariance),
            FocusMeasureKind::NormalizedVariance => Box::new(NormalizedVariance),
            FocusMeasureKind::Tenengrad => Box::new(Tenengrad::default()),
            FocusMeasureKind::Brenner => Box::new(Brenner),
            FocusMeasureKind::LaplacianVariance => Box::new(LaplacianVariance),
        }
    }
}

impl std::fmt::Display for FocusMeasureKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    fn view(data: &[u8], w: u32, h: u32) -> ImageView<'_, u8> {
        ImageView::from_slice(data, w, h, 1).unwrap()
    }

    /// A vertical step edge 0 | 100 at column `w / 2`, ramped over `blur` px.
    fn edge(w: u32, h: u32, blur: u32) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let x = i % w;
                if blur == 0 {
                    return if x >= w / 2 { 100 } else { 0 };
                }
                let lo = (w / 2).saturating_sub(blur / 2);
                let t = (f64::from(x) - f64::from(lo)) / f64::from(blur);
                (100.0 * t.clamp(0.0, 1.0)).round() as u8
            })
            .collect()
    }

    fn all() -> Vec<Box<dyn FocusMeasure + Send>> {
        FocusMeasureKind::ALL
            .into_iter()
            .map(FocusMeasureKind::build)
            .collect()
    }

    /// The textbook formulas, pixel by pixel: the oracle for the streaming versions.
    fn reference(name: &str, data: &[u8], w: usize, h: usize) -> f64 {
        let at = |x: usize, y: usize| f64::from(data[y * w + x]);
        match name {
            "histogram_variance" | "normalized_variance" => {
                let n = (w * h) as f64;
                let mean = data.iter().map(|&g| f64::from(g)).sum::<f64>() / n;
                let var = data.iter().map(|&g| (f64::from(g) - mean).powi(2)).sum::<f64>() / n;
                if name == "histogram_variance" {
                    var
                } else if mean > 0.0 {
                    var / mean
                } else {
                    0.0
                }
            }
            "tenengrad" => {
                let mut sum = 0.0;
                for y in 1..h - 1 {
                    for x in 1..w - 1 {
                        let gx = at(x + 1, y - 1) + 2.0 * at(x + 1, y) + at(x + 1, y + 1)
                            - at(x - 1, y - 1)
                            - 2.0 * at(x - 1, y)
                            - at(x - 1, y + 1);
                        let gy = at(x - 1, y + 1) + 2.0 * at(x, y + 1) + at(x + 1, y + 1)
                            - at(x - 1, y - 1)
                            - 2.0 * at(x, y - 1)
                            - at(x + 1, y - 1);
                        sum += gx * gx + gy * gy;
                    }
                }
                sum / ((w - 2) * (h - 2)) as f64
            }
            "brenner" => {
                let mut sum = 0.0;
                for y in 0..h {
                    for x in 0..w {
                        if x + 2 < w {
                            sum += (at(x + 2, y) - at(x, y)).powi(2);
                        }
                        if y + 2 < h {
                            sum += (at(x, y + 2) - at(x, y)).powi(2);
                        }
                    }
                }
                sum / (w * h) as f64
            }
            _ => {
                let mut v = Vec::new();
                for y in 1..h - 1 {
                    for x in 1..w - 1 {
                        v.push(at(x - 1, y) + at(x + 1, y) + at(x, y - 1) + at(x, y + 1) - 4.0 * at(x, y));
                    }
                }
                let mean = v.iter().sum::<f64>() / v.len() as f64;
                v.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / v.len() as f64
            }
        }
    }

    #[test]
    fn histogram_variance_is_the_grey_level_variance() {
        // Half 0, half 100: mean 50, variance 2500; normalised 50.
        let data = edge(8, 4, 0);
        assert_eq!(HistogramVariance.score(view(&data, 8, 4)).unwrap(), 2500.0);
        assert_eq!(NormalizedVariance.score(view(&data, 8, 4)).unwrap(), 50.0);
        let h = GreyHistogram::of(view(&data, 8, 4)).unwrap();
        assert_eq!((h.counts[0], h.counts[100], h.total), (16, 16, 32));
    }

    #[test]
    fn tenengrad_brenner_laplacian_on_a_step() {
        // 0 | 100 step, 6 wide, 5 high: interior 4×3; the two interior columns beside the step
        // have Gx = 4·100, Gy = 0 → energy 160 000 each, 6 of 12 pixels.
        let data = edge(6, 5, 0);
        let v = view(&data, 6, 5);
        assert_eq!(Tenengrad::default().score(v).unwrap(), 6.0 * 160_000.0 / 12.0);
        // Above the threshold 400 the step stays; above 401 nothing does.
        assert_eq!(Tenengrad::new(400.0).unwrap().score(v).unwrap(), 80_000.0);
        assert_eq!(Tenengrad::new(401.0).unwrap().score(v).unwrap(), 0.0);
        // Brenner: per row, columns 1 and 2 differ from 3 and 4 by 100 → 2·10⁴ a row.
        assert_eq!(Brenner.score(v).unwrap(), 5.0 * 20_000.0 / 30.0);
        // Laplacian: +100 left of the step, −100 right, 0 elsewhere: mean 0, variance 5000.
        assert_eq!(LaplacianVariance.score(v).unwrap(), 5000.0);
    }

    #[test]
    fn streaming_measures_match_the_textbook_formulas_on_noise() {
        // A deterministic pseudo-random 23×17 image.
        let (w, h) = (23usize, 17usize);
        let mut state = 0x2545_f491_u32;
        let data: Vec<u8> = (0..w * h)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                (state >> 24) as u8
            })
            .collect();
        for mut m in all() {
            let got = m.score(view(&data, w as u32, h as u32)).unwrap();
            let want = reference(m.name(), &data, w, h);
            assert!(
                (got - want).abs() <= 1e-9 * want.abs().max(1.0),
                "{}: {got} vs {want}",
                m.name()
            );
        }
    }

    #[test]
    fn every_measure_prefers_the_sharp_edge() {
        let (w, h) = (32, 16);
        let sharp = edge(w, h, 0);
        let blurred = edge(w, h, 6);
        for mut m in all() {
            let (s, b) = (
                m.score(view(&sharp, w, h)).unwrap(),
                m.score(view(&blurred, w, h)).unwrap(),
            );
            if m.name().ends_with("ized_variance") || m.name() == "histogram_variance" {
                // Grey-level variance barely notices a short ramp.
                assert!(s >= b, "{}: sharp {s} < blurred {b}", m.name());
            } else {
                assert!(s > 1.5 * b, "{}: sharp {s}, blurred {b}", m.name());
            }
        }
    }

    #[test]
    fn flat_roi_scores_zero_and_strided_views_work() {
        let flat = vec![77u8; 100];
        for mut m in all() {
            assert_eq!(m.score(view(&flat, 10, 10)).unwrap(), 0.0, "{}", m.name());
        }
        // A sub-view scores like the same pixels copied out.
        let data = edge(20, 12, 3);
        let full = view(&data, 20, 12);
        let sub = full.sub(4, 2, 12, 8).unwrap();
        let copied: Vec<u8> = sub.rows().flatten().copied().collect();
        for mut m in all() {
            let a = m.score(sub).unwrap();
            let b = m.score(view(&copied, 12, 8)).unwrap();
            assert_eq!(a, b, "{}", m.name());
        }
    }

    #[test]
    fn rejects_colour_small_rois_and_bad_thresholds() {
        let rgb = vec![0u8; 3 * 16];
        let colour = ImageView::from_slice(&rgb, 4, 4, 3).unwrap();
        let tiny = vec![0u8; 4];
        for mut m in all() {
            assert!(m.score(colour).is_err(), "{}", m.name());
        }
        assert!(matches!(
            Tenengrad::default().score(view(&tiny, 2, 2)),
            Err(VisionError::RoiTooSmall { min_side_px: 3, .. })
        ));
        assert!(Tenengrad::new(f64::NAN).is_err());
        assert!(Tenengrad::new(-1.0).is_err());
    }

    #[test]
    fn kinds_round_trip_through_their_names() {
        for kind in FocusMeasureKind::ALL {
            assert_eq!(FocusMeasureKind::from_name(kind.name()), Some(kind));
            assert_eq!(kind.build().name(), kind.name());
        }
        assert_eq!(FocusMeasureKind::from_name("sharpness"), None);
    }
}
