//! Stages 3–5 of the silhouette refinement: the Harris seed, and the sub-pixel apex from the
//! current frame's darkening profile along the needle's axis.

use mm_core::{Point2, Px, Vector2};

use super::{even_samples, Detection, MotionCueDetector, MotionThreshold, BACKGROUND_ONE, HALF_RES_AREA};
use crate::error::VisionError;
use crate::filters::Plane;
use crate::harris::{strongest_corner, PeakSearch};

/// Sample positions `s` are multiples of the step computed in floating point: span ends are
/// widened by this much so that a sample exactly on an end is included.
const GRID_EPSILON_PX: f64 = 1e-9;
/// Passes of the apex fit, each re-centred on the previous result.
const APEX_PASSES: usize = 2;
/// Half-width, px, of the strip around the axis checked for a seen background.
const SEEN_CHECK_HALF_WIDTH_PX: i32 = 1;

/// Spacing of the profile's samples along the axis, px.
const PROFILE_STEP_PX: f64 = 0.5;

/// A span along the needle's axis, px (`from_px ≤ to_px`, positive towards the tip).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxialSpan {
    /// Start, px.
    pub from_px: f64,
    /// End, px.
    pub to_px: f64,
}

impl AxialSpan {
    fn contains(&self, s: f64) -> bool {
        s >= self.from_px - GRID_EPSILON_PX && s <= self.to_px + GRID_EPSILON_PX
    }
}

/// Geometry and acceptance tests of the silhouette apex fit (stage 5 of the module docs).
/// Positions `s` are px along the needle's axis, positive towards the tip, from the centre of
/// the profile (the coarse tip, then the previous pass's apex); the band across the axis is
/// summed at whole-pixel offsets.
///
/// The defaults suit a needle that stays sharp for tens of pixels behind its tip (the DFTS 5x
/// rig, 3.5 µm/px); [`SilhouetteParams::high_magnification`] suits 40x, where the needle
/// leaves the depth of field a few pixels behind its tip.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SilhouetteParams {
    /// The profile starts this far behind its centre, px; the width line is fitted from here.
    pub behind_px: f64,
    /// The profile ends this far ahead of its centre, px.
    pub ahead_px: f64,
    /// Half-width of the band summed across the axis, px: it must hold the blurred silhouette
    /// over the line-fit span.
    pub half_width_px: u32,
    /// The width line `W = a + b·s` is fitted on `[−behind_px, line_fit_end_px]`: far enough
    /// behind the apex that the blur does not bend it (negative).
    pub line_fit_end_px: f64,
    /// Samples at `s ≥ ahead_px − floor_span_px` measure the floor ahead of the apex.
    pub floor_span_px: f64,
    /// Samples on this span measure the silhouette's level behind the apex.
    pub level_span: AxialSpan,
    /// A floor above this fraction of the level means the silhouette goes on: no apex here.
    pub max_floor_fraction: f64,
    /// The lateral centroid is taken over this span, relative to the apex.
    pub centroid_span: AxialSpan,
    /// When set, the needle's axis is re-measured on the silhouette between passes: a line
    /// through the lateral centroids of the band's rows on this span (relative to the apex),
    /// which also gives the lateral position at the apex. `None` keeps the moving blob's axis
    /// and the centroid over `centroid_span`.
    pub axis_span: Option<AxialSpan>,
    /// Largest distance between the coarse tip and the refined apex, px.
    pub max_apex_shift_px: f64,

    /// A pixel's background counts as seen when its brightest value exceeds its darkest by
    /// this fraction of the brightest: the tool has both covered and uncovered it.
    pub seen_contrast: f64,
    /// Fraction of the axis samples on the line-fit span whose background must have been
    /// seen: where the needle has covered a pixel ever since the start, the background model
    /// holds the needle itself, and the silhouette there is invisible.
    pub min_seen_fraction: f64,
}

impl Default for SilhouetteParams {
    fn default() -> Self {
        Self {
            behind_px: 20.0,
            ahead_px: 10.0,
            half_width_px: 5,
            line_fit_end_px: -7.0,
            floor_span_px: 4.0,
            level_span: AxialSpan {
                from_px: -12.0,
                to_px: -8.0,
            },
            max_floor_fraction: 0.3,
            centroid_span: AxialSpan {
                from_px: -8.0,
                to_px: -1.0,
            },
            axis_span: None,
            max_apex_shift_px: 6.0,
            seen_contrast: 0.25,
            min_seen_fraction: 0.8,
        }
    }
}

impl SilhouetteParams {
    /// For high magnification (40x, ≈ 0.2 µm/px, a 0.3 µm tip, depth of field ≈ 1 µm), tuned
    /// on the simulator's tissue scene: the needle is sharp for ~10 px behind its tip, so the
    /// width line is fitted close to the apex (to 3 px behind it) on a ±8 px band that holds
    /// the shank's blur; the coarse tip leads the apex by ≈ 4.5 px, so the level is measured
    /// 6–9 px behind the profile's centre; the axis is re-measured on the silhouette (the
    /// moving blob's is 3–12° off); a thin tip darkens the blurred image little, so 10 % of
    /// contrast counts as seen.
    pub fn high_magnification() -> Self {
        Self {
            behind_px: 20.0,
            ahead_px: 6.0,
            half_width_px: 8,
            line_fit_end_px: -3.0,
            floor_span_px: 3.0,
            level_span: AxialSpan {
                from_px: -9.0,
                to_px: -6.0,
            },
            max_floor_fraction: 0.3,
            centroid_span: AxialSpan {
                from_px: -4.0,
                to_px: -0.5,
            },
            axis_span: Some(AxialSpan {
                from_px: -10.0,
                to_px: -1.0,
            }),
            max_apex_shift_px: 8.0,
            seen_contrast: 0.1,
            min_seen_fraction: 0.5,
        }
    }

    /// Samples along the axis.
    fn samples(&self) -> usize {
        ((self.behind_px + self.ahead_px) / PROFILE_STEP_PX + GRID_EPSILON_PX).floor() as usize + 1
    }

    /// Samples across the axis.
    fn columns(&self) -> usize {
        2 * self.half_width_px as usize + 1
    }

    /// Position of sample `index` along the axis.
    fn s(&self, index: usize) -> f64 {
        -self.behind_px + index as f64 * PROFILE_STEP_PX
    }

    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), VisionError> {
        let lengths = [
            ("silhouette behind_px", self.behind_px),
            ("silhouette ahead_px", self.ahead_px),
            ("silhouette floor_span_px", self.floor_span_px),
            ("silhouette max_apex_shift_px", self.max_apex_shift_px),
        ];
        for (name, value) in lengths {
            if !(value.is_finite() && value > 0.0 && value <= MAX_PROFILE_LENGTH_PX) {
                return Err(VisionError::InvalidParameter {
                    name,
                    value,
                    reason: "must be a positive length of at most 200 px",
                });
            }
        }
        if !(self.line_fit_end_px.is_finite()
            && self.line_fit_end_px > -self.behind_px + MIN_LINE_FIT_PX
            && self.line_fit_end_px < 0.0)
        {
            return Err(VisionError::InvalidParameter {
                name: "silhouette line_fit_end_px",
                value: self.line_fit_end_px,
                reason: "must lie behind the apex (< 0) and at least 2 px ahead of -behind_px",
            });
        }
        if self.half_width_px == 0 || f64::from(self.half_width_px) > MAX_PROFILE_LENGTH_PX {
            return Err(VisionError::InvalidParameter {
                name: "silhouette half_width_px",
                value: f64::from(self.half_width_px),
                reason: "must be within 1..=200 px",
            });
        }
        let spans = [
            ("silhouette level_span", self.level_span),
            ("silhouette centroid_span", self.centroid_span),
            (
                "silhouette axis_span",
                self.axis_span.unwrap_or(self.centroid_span),
            ),
        ];
        for (name, span) in spans {
            let inside = -self.behind_px..=self.ahead_px;
            if !(span.from_px.is_finite()
                && span.to_px.is_finite()
                && span.from_px <= span.to_px
                && inside.contains(&span.from_px)
                && inside.contains(&span.to_px))
            {
                return Err(VisionError::InvalidParameter {
                    name,
                    value: span.from_px,
                    reason: "must be an ordered span within the profile",
                });
            }
        }
        let fractions = [
            ("silhouette max_floor_fraction", self.max_floor_fraction),
            ("silhouette seen_contrast", self.seen_contrast),
            ("silhouette min_seen_fraction", self.min_seen_fraction),
        ];
        for (name, value) in fractions {
            if !(value.is_finite() && (0.0..=1.0).contains(&value)) {
                return Err(VisionError::InvalidParameter {
                    name,
                    value,
                    reason: "must be a fraction in [0, 1]",
                });
            }
        }
        Ok(())
    }
}

/// Upper bound of every profile length, px (keeps the buffers small).
const MAX_PROFILE_LENGTH_PX: f64 = 200.0;
/// Fewest rows with darkening for a centre line.
const MIN_AXIS_ROWS: usize = 4;
/// Shortest line-fit span, px.
const MIN_LINE_FIT_PX: f64 = 2.0;

/// Why a frame pair gave no estimate (for tuning; see [`super::MotionCueDiagnostics`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// No positive Harris corner in the thresholded energy.
    NoCorner,
    /// The moving blob is smaller than `min_blob_px` (or no moving pixel near the seed).
    SmallBlob,
    /// Both ends of the blob touch the image border.
    NoExtremity,
    /// Too little of the background behind the tip has been seen.
    BackgroundNotSeen,
    /// No silhouette behind the apex, or the silhouette goes on ahead of it.
    NoSilhouetteEnd,
    /// The silhouette does not widen behind the apex.
    NotWidening,
    /// The area equation has no apex within the profile.
    NoApex,
    /// The apex lies too far from the coarse tip.
    ApexTooFar,
}

/// The darkening sampled along the axis for the apex fit, reused from frame to frame.
#[derive(Debug, Default)]
pub(super) struct Profile {
    /// `samples × columns` darkening values, row per sample along the axis.
    darkening: Vec<f64>,
    /// Width profile `W(s)`.
    width: Vec<f64>,
    /// Scratch for medians.
    scratch: Vec<f64>,
    /// Fraction of the samples near the axis on the line-fit span with a seen background.
    seen_fraction: f64,
}

impl Profile {
    /// Buffers sized for `params` (the only allocation of the apex fit).
    pub(super) fn for_params(params: &SilhouetteParams) -> Self {
        let (n, c) = (params.samples(), params.columns());
        Self {
            darkening: vec![0.0; n * c],
            width: vec![0.0; n],
            scratch: Vec::with_capacity(n),
            seen_fraction: 0.0,
        }
    }
}

fn median_of(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

/// Bilinear sample of a plane at `(x, y)`, clamped to the image.
fn bilinear<T: Copy + Default + Into<f64>>(plane: &Plane<T>, x: f64, y: f64) -> f64 {
    let (w, h) = (plane.width() as usize, plane.height() as usize);
    let xc = x.clamp(0.0, (w - 1) as f64);
    let yc = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (xc.floor() as usize, yc.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (xc - x0 as f64, yc - y0 as f64);
    let d = plane.as_slice();
    let at = |xx: usize, yy: usize| -> f64 { d[yy * w + xx].into() };
    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
    let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
    top * (1.0 - fy) + bottom * fy
}

impl MotionCueDetector {
    /// Stages 3–5.
    pub(super) fn silhouette(&mut self, thr: MotionThreshold) -> Result<Option<Detection>, VisionError> {
        // Stage 3: Harris on the thresholded half-resolution energy, in place.
        if thr.has_grey_test() {
            for yh in 0..self.energy_half.height() {
                let (cur, prev) = (self.current.row(2 * yh), self.previous.row(2 * yh));
                let pairs = even_samples(cur).zip(even_samples(prev));
                for (e, (a, b)) in self.energy_half.row_mut(yh).iter_mut().zip(pairs) {
                    *e = thr.excess(a, b);
                }
            }
        } else {
            let relative = thr.relative();
            for e in self.energy_half.as_mut_slice() {
                let above = *e - relative;
                *e = if above > 0.0 { above } else { 0.0 };
            }
        }
        self.harris
            .response_f32_into(&self.energy_half.view(), &mut self.response)?;
        let search = PeakSearch::for_params(&self.config.harris, self.config.border_margin_px / 2);
        let Some(corner) = strongest_corner(&self.response, &search) else {
            return Ok(self.reject(Rejection::NoCorner));
        };
        // The blob is grown at half resolution too: it only needs to be good to a pixel or
        // two (the apex fit refines it), and it costs a quarter.
        let seed = (
            corner.position.x.round().max(0.0) as i64,
            corner.position.y.round().max(0.0) as i64,
        );
        self.diagnostics.seed = Some(Point2::new(2.0 * seed.0 as f64, 2.0 * seed.1 as f64));
        // Stage 4: the blob around the seed.
        let Some(start) = self.nearest_moving_pixel(seed) else {
            return Ok(self.reject(Rejection::SmallBlob));
        };
        self.grow_blob(start)?;
        let blob_px = self.blob.len() * HALF_RES_AREA;
        self.diagnostics.blob_px = blob_px;
        if blob_px < self.config.min_blob_px as usize {
            return Ok(self.reject(Rejection::SmallBlob));
        }
        let Some((coarse, direction)) = self.blob_extremity() else {
            return Ok(self.reject(Rejection::NoExtremity));
        };
        let (coarse, direction) = self.refine_extremity(coarse, direction, thr)?;
        self.diagnostics.coarse_tip = Some(coarse);
        self.diagnostics.tip_direction = Some(Vector2::new(direction.0, direction.1));
        // Stage 5.
        match self.apex(coarse, direction) {
            Ok(detection) => Ok(Some(detection)),
            Err(rejection) => Ok(self.reject(rejection)),
        }
    }

    /// The darkening `D = 1 − G / B` of the current frame at `(x, y)` (clamped to the image).
    pub(super) fn darkening_at(&self, x: f64, y: f64) -> f64 {
        let g = bilinear(&self.current, x, y);
        let b = bilinear(&self.background, x, y) / BACKGROUND_ONE;
        (1.0 - g / b.max(1.0)).max(0.0)
    }

    fn reject(&mut self, rejection: Rejection) -> Option<Detection> {
        self.diagnostics.rejection = Some(rejection);
        None
    }

    /// Samples the darkening `D = 1 − G / B` on the grid around `centre` along `u` into
    /// `profile`.
    fn sample_profile(&self, profile: &mut Profile, centre: Point2<Px>, u: (f64, f64)) {
        let p = &self.config.silhouette;
        let n = (-u.1, u.0);
        let columns = p.columns();
        let half = p.half_width_px as i32;
        let (mut checked, mut seen) = (0u32, 0u32);
        let (wh, hh) = (self.darkest_half.width(), self.darkest_half.height());
        for (i, row) in profile.darkening.chunks_exact_mut(columns).enumerate() {
            let s = p.s(i);
            for (j, d) in row.iter_mut().enumerate() {
                let offset = j as i32 - half;
                let q = f64::from(offset);
                let x = centre.x + s * u.0 + q * n.0;
                let y = centre.y + s * u.1 + q * n.1;
                let g = bilinear(&self.current, x, y);
                let b = bilinear(&self.background, x, y) / BACKGROUND_ONE;
                *d = (1.0 - g / b.max(1.0)).max(0.0);
                if s <= p.line_fit_end_px + GRID_EPSILON_PX && offset.abs() <= SEEN_CHECK_HALF_WIDTH_PX {
                    checked += 1;
                    let xh = ((x * 0.5).round().max(0.0) as u32).min(wh.saturating_sub(1));
                    let yh = ((y * 0.5).round().max(0.0) as u32).min(hh.saturating_sub(1));
                    let darkest = f64::from(self.darkest_half.get(xh, yh).unwrap_or(0));
                    seen += u32::from(b - darkest > p.seen_contrast * b);
                }
            }
        }
        profile.seen_fraction = if checked > 0 {
            f64::from(seen) / f64::from(checked)
        } else {
            0.0
        };
    }

    /// Stage 5: the apex from the area of the silhouette's width profile.
    fn apex(&mut self, coarse: Point2<Px>, u: (f64, f64)) -> Result<Detection, Rejection> {
        let mut u = u;
        let mut centre = coarse;
        let mut confidence = 0.0;
        let mut profile = std::mem::take(&mut self.profile);
        let mut outcome = Ok(());
        for _ in 0..APEX_PASSES {
            self.sample_profile(&mut profile, centre, u);
            match fit_apex(&self.config.silhouette, &mut profile) {
                Ok(fit) => {
                    let n = (-u.1, u.0);
                    confidence = fit.quality;
                    centre = Point2::new(
                        centre.x + fit.apex_s * u.0 + fit.lateral_q * n.0,
                        centre.y + fit.apex_s * u.1 + fit.lateral_q * n.1,
                    );
                    // The centre line (1, slope) in (s, q) is u + slope·n in the image.
                    let (x, y) = (u.0 + fit.axis_slope * n.0, u.1 + fit.axis_slope * n.1);
                    let norm = x.hypot(y);
                    u = (x / norm, y / norm);
                }
                Err(rejection) => {
                    outcome = Err(rejection);
                    break;
                }
            }
        }
        self.profile = profile;
        outcome?;
        if centre.distance(&coarse) > self.config.silhouette.max_apex_shift_px {
            return Err(Rejection::ApexTooFar);
        }

        Ok(Detection {
            position: centre,
            confidence,
        })
    }
}

/// One apex fit: position along the axis (`s*`, px from the profile centre), lateral offset
/// of the silhouette's centre (px) and quality in `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct ApexFit {
    apex_s: f64,
    lateral_q: f64,
    /// Slope `dq/ds` of the silhouette's centre line (0 unless `axis_span` is set).
    axis_slope: f64,
    quality: f64,
}

/// The area-preserving apex fit on one profile, or why the profile is not a tip.
fn fit_apex(p: &SilhouetteParams, profile: &mut Profile) -> Result<ApexFit, Rejection> {
    if profile.seen_fraction < p.min_seen_fraction {
        return Err(Rejection::BackgroundNotSeen);
    }
    let columns = p.columns();
    let width = &mut profile.width;
    for (w, row) in width.iter_mut().zip(profile.darkening.chunks_exact(columns)) {
        *w = row.iter().sum();
    }
    let scratch = &mut profile.scratch;
    scratch.clear();
    let floor_from = p.ahead_px - p.floor_span_px - GRID_EPSILON_PX;
    scratch.extend(
        width
            .iter()
            .enumerate()
            .filter(|(i, _)| p.s(*i) >= floor_from)
            .map(|(_, &w)| w),
    );
    let floor = median_of(scratch);
    scratch.clear();
    scratch.extend(
        width
            .iter()
            .enumerate()
            .filter(|(i, _)| p.level_span.contains(p.s(*i)))
            .map(|(_, &w)| w),
    );
    let level = median_of(scratch);
    if level.is_nan() || level <= 0.0 || floor > p.max_floor_fraction * level {
        return Err(Rejection::NoSilhouetteEnd);
    }
    for w in width.iter_mut() {
        *w -= floor;
    }
    let on_fit = |i: usize| p.s(i) <= p.line_fit_end_px + GRID_EPSILON_PX;
    // Least-squares line W = a + b·s on the fit span.
    let (mut n, mut ss, mut sss, mut sw, mut ssw, mut sww) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (i, &w) in width.iter().enumerate().filter(|(i, _)| on_fit(*i)) {
        let s = p.s(i);
        n += 1.0;
        ss += s;
        sss += s * s;
        sw += w;
        ssw += s * w;
        sww += w * w;
    }
    let det = n * sss - ss * ss;
    if det <= 0.0 {
        return Err(Rejection::NotWidening);
    }
    let b = (n * ssw - ss * sw) / det;
    let a = (sw - b * ss) / n;
    // The silhouette must widen behind the apex (b < 0 as s grows towards the tip).
    if b.is_nan() || b >= 0.0 {
        return Err(Rejection::NotWidening);
    }
    let var_w = sww - sw * sw / n;
    let residual: f64 = width
        .iter()
        .enumerate()
        .filter(|(i, _)| on_fit(*i))
        .map(|(i, &w)| (w - (a + b * p.s(i))).powi(2))
        .sum();
    let r_squared = if var_w > 0.0 { 1.0 - residual / var_w } else { 0.0 };
    // Area under the profile from the start of the fit span (trapezoid, open at the far end
    // where the profile is at the floor).
    let s_lo = -p.behind_px;
    let area = PROFILE_STEP_PX * (width.iter().sum::<f64>() - 0.5 * width[0]);
    // ∫_{s_lo}^{s*} (a + b s) ds = area  ⇔  (b/2) s*² + a s* − (a s_lo + (b/2) s_lo² + area) = 0.
    let qa = 0.5 * b;
    let qb = a;
    let qc = -(a * s_lo + 0.5 * b * s_lo * s_lo) - area;
    let disc = qb * qb - 4.0 * qa * qc;
    if disc < 0.0 {
        return Err(Rejection::NoApex);
    }
    let root = disc.sqrt();
    // The physical root is the one before the line reaches zero: the smaller one.
    let apex_s = ((-qb + root) / (2.0 * qa)).min((-qb - root) / (2.0 * qa));
    if !(apex_s > s_lo && apex_s < p.ahead_px) || a + b * apex_s <= 0.0 {
        return Err(Rejection::NoApex);
    }
    let (lateral_q, axis_slope) = match p.axis_span {
        None => (centroid_q(p, &profile.darkening, apex_s), 0.0),
        Some(span) => centre_line(p, &profile.darkening, apex_s, span)
            .unwrap_or_else(|| (centroid_q(p, &profile.darkening, apex_s), 0.0)),
    };
    let quality = r_squared.clamp(0.0, 1.0) * (1.0 - floor / level).clamp(0.0, 1.0);
    Ok(ApexFit {
        apex_s,
        lateral_q,
        axis_slope,
        quality,
    })
}

/// Lateral centre: centroid of the darkening over `centroid_span` behind the apex.
fn centroid_q(p: &SilhouetteParams, darkening: &[f64], apex_s: f64) -> f64 {
    let half = p.half_width_px as i32;
    let (mut mass, mut moment) = (0.0, 0.0);
    for (i, row) in darkening.chunks_exact(p.columns()).enumerate() {
        let s = p.s(i);
        if s >= apex_s + p.centroid_span.from_px && s <= apex_s + p.centroid_span.to_px {
            for (j, &d) in row.iter().enumerate() {
                mass += d;
                moment += d * f64::from(j as i32 - half);
            }
        }
    }
    if mass > 0.0 {
        moment / mass
    } else {
        0.0
    }
}

/// The silhouette's centre line on `span` behind the apex: least squares through the rows'
/// lateral centroids, weighted by their mass. Returns the lateral position at the apex and the
/// slope `dq/ds`, or `None` with too few rows.
fn centre_line(p: &SilhouetteParams, darkening: &[f64], apex_s: f64, span: AxialSpan) -> Option<(f64, f64)> {
    let half = p.half_width_px as i32;
    let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let mut rows = 0;
    for (i, row) in darkening.chunks_exact(p.columns()).enumerate() {
        let s = p.s(i) - apex_s;
        if !span.contains(s) {
            continue;
        }
        let (mut mass, mut moment) = (0.0, 0.0);
        for (j, &d) in row.iter().enumerate() {
            mass += d;
            moment += d * f64::from(j as i32 - half);
        }
        if mass <= 0.0 {
            continue;
        }
        let q = moment / mass;
        rows += 1;
        sw += mass;
        sx += mass * s;
        sy += mass * q;
        sxx += mass * s * s;
        sxy += mass * s * q;
    }
    let det = sw * sxx - sx * sx;
    if rows < MIN_AXIS_ROWS || det <= 0.0 {
        return None;
    }
    let slope = (sw * sxy - sx * sy) / det;
    let at_apex = (sy - slope * sx) / sw;
    Some((at_apex, slope))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apex_fit_of_an_ideal_wedge_profile() {
        // Width 1 + 0.2·(apex − s) behind an apex at s = 1.5, zero ahead: exact area answer.
        let p = SilhouetteParams::default();
        let mut profile = Profile::for_params(&p);
        let columns = p.columns();
        for (i, row) in profile.darkening.chunks_exact_mut(columns).enumerate() {
            let s = p.s(i);
            row[p.half_width_px as usize + 1] = if s <= 1.5 { 1.0 + 0.2 * (1.5 - s) } else { 0.0 };
        }
        profile.seen_fraction = 1.0;
        let fit = fit_apex(&p, &mut profile).unwrap();
        // The trapezoid rule puts half a sample's area at the step: within a quarter step.
        assert!((fit.apex_s - 1.5).abs() < 0.3, "apex at {}", fit.apex_s);
        assert!((fit.lateral_q - 1.0).abs() < 1e-9);
        assert!(fit.quality > 0.99);
        profile.seen_fraction = 0.5;
        assert_eq!(fit_apex(&p, &mut profile), Err(Rejection::BackgroundNotSeen));
    }

    #[test]
    fn the_centre_line_gives_the_lateral_position_at_the_apex_and_the_slope() {
        // A silhouette whose centre runs along q = 0.5 + 0.1·(s − apex), apex at s = 0.
        let p = SilhouetteParams::high_magnification();
        let mut darkening = vec![0.0; p.samples() * p.columns()];
        let half = p.half_width_px as f64;
        for (i, row) in darkening.chunks_exact_mut(p.columns()).enumerate() {
            let s = p.s(i);
            if s > 0.0 {
                continue;
            }
            let centre = 0.5 + 0.1 * s;
            for (j, d) in row.iter_mut().enumerate() {
                let q = j as f64 - half;
                *d = (-(q - centre).powi(2) / 2.0).exp();
            }
        }
        let span = p.axis_span.unwrap();
        let (at_apex, slope) = centre_line(&p, &darkening, 0.0, span).unwrap();
        assert!((at_apex - 0.5).abs() < 0.02, "{at_apex}");
        assert!((slope - 0.1).abs() < 0.01, "{slope}");
        // Nothing there: no line.
        let empty = vec![0.0; p.samples() * p.columns()];
        assert_eq!(centre_line(&p, &empty, 0.0, span), None);
    }

    #[test]
    fn defaults_and_presets_are_valid_and_bad_geometry_is_refused() {
        assert_eq!(SilhouetteParams::default().validate(), Ok(()));
        assert_eq!(SilhouetteParams::high_magnification().validate(), Ok(()));
        let bad = SilhouetteParams {
            line_fit_end_px: 1.0,
            ..SilhouetteParams::default()
        };
        assert!(bad.validate().is_err());
        let bad = SilhouetteParams {
            centroid_span: AxialSpan {
                from_px: -1.0,
                to_px: -8.0,
            },
            ..SilhouetteParams::default()
        };
        assert!(bad.validate().is_err());
        let bad = SilhouetteParams {
            seen_contrast: f64::NAN,
            ..SilhouetteParams::default()
        };
        assert!(bad.validate().is_err());
    }
}
