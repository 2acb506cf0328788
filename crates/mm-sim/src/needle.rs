//! Rendering the tool: a tapered cone tilted against the slide, blurred by its own distance
//! from the focal plane at every point along its length.
//!
//! In the image the needle is the set of pixels within the cone's radius `r(u)` of its axis,
//! where `u` is the distance from the tip along the axis (px). Each point of the axis lies
//! `u · tan(elevation)` higher than the tip, so its defocus, and therefore its Gaussian blur
//! `σ(u)`, grows along the shank. A Gaussian-blurred bar of half-width `r` has the closed-form
//! profile `Φ((r − v)/σ) − Φ((−r − v)/σ)` across the axis (`v` = signed distance from the axis),
//! which we evaluate per pixel with the local `σ(u)`: a space-variant blur at the cost of two
//! table look-ups.
//!
//! A steel needle multiplies the light by `1 − opacity · coverage`. A glass pipette is a phase
//! object: by the transport-of-intensity equation its image is `1 − Δn · dz · ∇²t`, where `t`
//! is the glass thickness and `dz` the defocus, so it is almost invisible in focus and gains
//! bright and dark halos, whose sign flips across focus, when defocused.

use crate::config::{NeedleConfig, NeedleKind};
use crate::optics::Optics;

/// Width of the blur tail rendered on each side, in sigmas (Φ(−3) ≈ 0.13 %: under a third of a
/// grey level at 8 bits).
const TAIL_SIGMAS: f64 = 3.0;
/// A camera pixel integrates light over its area; the analytic needle is sampled at pixel
/// centres, so its profile is widened by the pixel's box (variance 1/12 px²) to match. Without
/// it a sub-pixel tip aliases and does not move smoothly (the specimen is generated per pixel
/// and needs no such term).
const PIXEL_APERTURE_VARIANCE_PX2: f32 = 1.0 / 12.0;
/// Blur is capped here (px): far up the shank the needle is a broad shadow whose exact width
/// no longer matters, and the cap bounds the rendering cost.
const MAX_SIGMA_PX: f64 = 40.0;
/// Samples per sigma of blur between evaluated pixels (linear interpolation between them keeps
/// the error under 0.5 % of the profile).
const INTERPOLATE_PER_SIGMA: f32 = 0.25;
/// Longest interpolated run, px.
const MAX_INTERPOLATION_STEP: usize = 8;
/// Largest relative intensity change the refraction of a glass wall produces.
const GLASS_PHASE_LIMIT: f32 = 0.6;
/// Lowest and highest transmission factors a glass pipette can produce.
const GLASS_FACTOR_RANGE: (f32, f32) = (0.05, 3.0);

/// The normal cumulative distribution Φ as a table over `[-Z_MAX, Z_MAX]`.
#[derive(Debug, Clone)]
pub struct NormalCdfTable {
    values: Vec<f32>,
    z_pdf: Vec<f32>,
}

const Z_MAX: f32 = 6.0;
const CDF_STEPS_PER_UNIT: f32 = 256.0;

impl NormalCdfTable {
    /// Builds the table (about 3000 entries).
    pub fn new() -> Self {
        let n = (2.0 * Z_MAX * CDF_STEPS_PER_UNIT) as usize + 2;
        let values = (0..n)
            .map(|i| {
                let z = i as f64 / CDF_STEPS_PER_UNIT as f64 - Z_MAX as f64;
                (0.5 * erfc(-z / std::f64::consts::SQRT_2)) as f32
            })
            .collect();
        let z_pdf = (0..n)
            .map(|i| {
                let z = i as f64 / CDF_STEPS_PER_UNIT as f64 - Z_MAX as f64;
                (z * (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt()) as f32
            })
            .collect();
        Self { values, z_pdf }
    }

    /// z·φ(z), linearly interpolated (zero beyond the table).
    #[inline]
    pub fn z_pdf(&self, z: f32) -> f32 {
        let t = ((z + Z_MAX) * CDF_STEPS_PER_UNIT).clamp(0.0, (self.z_pdf.len() - 2) as f32);
        let i = t as usize;
        let f = t - i as f32;
        self.z_pdf[i] + f * (self.z_pdf[i + 1] - self.z_pdf[i])
    }

    /// Φ(z), linearly interpolated.
    #[inline]
    pub fn cdf(&self, z: f32) -> f32 {
        let t = ((z + Z_MAX) * CDF_STEPS_PER_UNIT).clamp(0.0, (self.values.len() - 2) as f32);
        let i = t as usize;
        let f = t - i as f32;
        self.values[i] + f * (self.values[i + 1] - self.values[i])
    }
}

impl Default for NormalCdfTable {
    fn default() -> Self {
        Self::new()
    }
}

/// Complementary error function (Numerical Recipes `erfcc`, |error| < 1.2e-7), enough for a
/// table of Φ.
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// tanh by a Padé approximant (error below 0.025 on [-3, 3]): shape, not precision, matters
/// in the soft limit it implements.
#[inline]
fn fast_tanh(x: f32) -> f32 {
    let x = x.clamp(-3.0, 3.0);
    let x2 = x * x;
    x * (27.0 + x2) / (27.0 + 9.0 * x2)
}

/// Where the needle is in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeedlePose {
    /// The apex of the tip, image pixels.
    pub apex_px: (f64, f64),
    /// Height of the apex above the focal plane, µm (positive = above).
    pub apex_focus_offset_um: f64,
}

/// A row range of pixels the needle touched, to be reset before the next frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RowSpan {
    /// Row.
    pub y: u32,
    /// First column.
    pub x0: u32,
    /// One past the last column.
    pub x1: u32,
}

/// Draws the needle into a per-sample transmission buffer.
#[derive(Debug, Clone)]
pub struct NeedleRenderer {
    config: NeedleConfig,
    optics: Optics,
    cdf: NormalCdfTable,
    spans: Vec<RowSpan>,
}

impl NeedleRenderer {
    /// A renderer for one tool and optics.
    pub fn new(config: NeedleConfig, optics: Optics) -> Self {
        Self {
            config,
            optics,
            cdf: NormalCdfTable::new(),
            spans: Vec::new(),
        }
    }

    /// The spans written by the last [`NeedleRenderer::draw`].
    pub fn spans(&self) -> &[RowSpan] {
        &self.spans
    }

    /// Unit vector, in the image, from the tip towards the shank.
    pub fn axis(&self) -> (f64, f64) {
        let a = self.config.azimuth_deg.to_radians();
        (a.cos(), a.sin())
    }

    /// Resets the samples of the previous frame's needle to 1.
    pub fn clear(&mut self, factor: &mut [f32], width: usize, channels: usize) {
        for s in &self.spans {
            let start = (s.y as usize * width + s.x0 as usize) * channels;
            let end = (s.y as usize * width + s.x1 as usize) * channels;
            factor[start..end].fill(1.0);
        }
        self.spans.clear();
    }

    /// Multiplies the needle's transmission into `factor` (`width × height × channels`
    /// samples, 1 where there is no needle). Call [`NeedleRenderer::clear`] first.
    pub fn draw(
        &mut self,
        pose: NeedlePose,
        factor: &mut [f32],
        width: usize,
        height: usize,
        channels: usize,
    ) {
        let c = &self.config;
        let um_per_px = self.optics.um_per_px;
        let (ax, ay) = self.axis();
        let (nx, ny) = (-ay, ax);
        let tan_elev = c.elevation_deg.to_radians().tan();
        let cos_elev = c.elevation_deg.to_radians().cos();
        // Cone radius grows with length along the needle (u / cos(elevation) in the image).
        let taper = c.taper_half_angle_deg.to_radians().tan() / cos_elev;
        let tip_r_px = c.tip_radius_um / um_per_px;
        // Centre of the tip's rounding, one radius behind the apex.
        let cx = pose.apex_px.0 + tip_r_px * ax;
        let cy = pose.apex_px.1 + tip_r_px * ay;
        let dz_per_px = tan_elev * um_per_px;
        let dz0 = pose.apex_focus_offset_um;
        let sigma_at = |u: f64| {
            (self.optics.blur_sigma_px(dz0 + u.max(0.0) * dz_per_px).powi(2)
                + PIXEL_APERTURE_VARIANCE_PX2 as f64)
                .sqrt()
                .min(MAX_SIGMA_PX)
        };

        // Extent along the axis: from behind the apex to past the farthest image corner.
        let corners = [
            (0.0, 0.0),
            (width as f64, 0.0),
            (0.0, height as f64),
            (width as f64, height as f64),
        ];
        let u_max = corners
            .iter()
            .map(|&(x, y)| (x - cx) * ax + (y - cy) * ay)
            .fold(f64::MIN, f64::max)
            + 2.0;
        let sigma_tip = sigma_at(0.0);
        let u_min = -(tip_r_px + TAIL_SIGMAS * sigma_tip + 1.0);
        if u_max <= u_min {
            return;
        }
        // Conservative half-width bound, linear in u (σ is sublinear in u).
        let sigma_far = sigma_at(u_max);
        let half_width_at = |u: f64| {
            tip_r_px
                + taper * u.max(0.0)
                + TAIL_SIGMAS * sigma_tip.max(sigma_far * (u.max(0.0) / u_max.max(1.0)))
                + 1.5
        };
        let w_min = half_width_at(0.0) + TAIL_SIGMAS * sigma_tip;
        let w_max = half_width_at(u_max).max(tip_r_px + taper * u_max + TAIL_SIGMAS * sigma_far + 1.5);
        let quad = [
            (cx + u_min * ax + w_min * nx, cy + u_min * ay + w_min * ny),
            (cx + u_max * ax + w_max * nx, cy + u_max * ay + w_max * ny),
            (cx + u_max * ax - w_max * nx, cy + u_max * ay - w_max * ny),
            (cx + u_min * ax - w_min * nx, cy + u_min * ay - w_min * ny),
        ];
        let y_lo = quad.iter().map(|p| p.1).fold(f64::MAX, f64::min).floor().max(0.0) as usize;
        let y_hi = (quad.iter().map(|p| p.1).fold(f64::MIN, f64::max).ceil() as i64).min(height as i64 - 1);
        if y_hi < y_lo as i64 {
            return;
        }
        let y_hi = y_hi as usize;

        let glass = c.kind == NeedleKind::Glass;
        let opacity = c.opacity as f32;
        let inner_fraction = c.glass_inner_fraction as f32;
        let absorption = c.glass_absorption as f32;
        // TIE: I/I0 = 1 − Δn · dz · ∇²t, with ∇² in 1/µm² and t in µm.
        let tie_gain = (c.glass_index_contrast / (um_per_px * um_per_px)) as f32;
        let sigma0_um = self.optics.diffraction_sigma_um;
        let blur_per_um = self.optics.blur_per_um;
        let phase_blur_per_um = self.optics.phase_blur_per_um as f32;
        let extra2 = self.optics.extra_blur_px * self.optics.extra_blur_px;
        let inv_px2 = 1.0 / (um_per_px * um_per_px);
        let (cxf, cyf, axf, ayf, nxf, nyf) =
            (cx as f32, cy as f32, ax as f32, ay as f32, nx as f32, ny as f32);
        let (tip_r, taper_f, dz0f, dzppf) = (tip_r_px as f32, taper as f32, dz0 as f32, dz_per_px as f32);
        let max_sigma = MAX_SIGMA_PX as f32;

        for y in y_lo..=y_hi {
            let Some((x0, x1)) = row_interval(&quad, y as f64 + 0.5, width) else {
                continue;
            };
            self.spans.push(RowSpan {
                y: y as u32,
                x0: x0 as u32,
                x1: x1 as u32,
            });
            let dyf = y as f32 - cyf;
            let eval = |x: usize| -> (f32, f32) {
                let dxf = x as f32 - cxf;
                let u = dxf * axf + dyf * ayf;
                let v = dxf * nxf + dyf * nyf;
                let up = u.max(0.0);
                let dz = dz0f + up * dzppf;
                let defocus = blur_per_um as f32 * dz;
                let sigma = ((sigma0_um as f32 * sigma0_um as f32 + defocus * defocus) * inv_px2 as f32
                    + extra2 as f32
                    + PIXEL_APERTURE_VARIANCE_PX2)
                    .sqrt()
                    .min(max_sigma);
                let inv_s = 1.0 / sigma;
                let r = tip_r + taper_f * up;
                // Beyond the rendered tail of the cone the needle leaves no trace: skip the look-ups.
                let reach = TAIL_SIGMAS as f32 * sigma;
                if v.abs() > r + reach || u < -(tip_r + reach) {
                    return (1.0, sigma);
                }
                // Rounded tip: fade the bar out over the tip radius behind the centre.
                let end = self.cdf.cdf((u + tip_r) * inv_s);
                let cov_outer = (self.cdf.cdf((r - v) * inv_s) - self.cdf.cdf((-r - v) * inv_s)) * end;
                let t = if glass {
                    let ri = r * inner_fraction;
                    let cov_inner = (self.cdf.cdf((ri - v) * inv_s) - self.cdf.cdf((-ri - v) * inv_s)) * end;
                    // The refraction pattern spreads with the condenser's aperture, not the
                    // objective's, so it has its own, smaller blur.
                    let phase_defocus = phase_blur_per_um * dz;
                    let sigma_p = ((sigma0_um as f32 * sigma0_um as f32 + phase_defocus * phase_defocus)
                        * inv_px2 as f32
                        + extra2 as f32
                        + PIXEL_APERTURE_VARIANCE_PX2)
                        .sqrt()
                        .min(max_sigma);
                    let inv_p = 1.0 / sigma_p;
                    let end_p = self.cdf.cdf((u + tip_r) * inv_p);
                    // Second derivative across the axis of a blurred bar of half-width q:
                    // (z2·φ(z2) − z1·φ(z1)) / σ², with z1 = (q − v)/σ, z2 = (−q − v)/σ.
                    let d2 = |q: f32| {
                        let z1 = (q - v) * inv_p;
                        let z2 = (-q - v) * inv_p;
                        (self.cdf.z_pdf(z2) - self.cdf.z_pdf(z1)) * inv_p * inv_p
                    };
                    // Glass thickness through the wall ≈ outer rod minus the water core (µm),
                    // so ∇²t ≈ 2·(r·Φ''(r) − rᵢ·Φ''(rᵢ)) in µm/px².
                    let laplacian = 2.0 * um_per_px as f32 * (r * d2(r) - ri * d2(ri)) * end_p;
                    let wall = cov_outer - inner_fraction * cov_inner;
                    // The TIE is linear in dz; real refraction patterns saturate (light is only
                    // redistributed), so compress the phase term softly.
                    let phase = tie_gain * dz * laplacian;
                    let phase = GLASS_PHASE_LIMIT * fast_tanh(phase / GLASS_PHASE_LIMIT);
                    (1.0 - absorption * wall - phase).clamp(GLASS_FACTOR_RANGE.0, GLASS_FACTOR_RANGE.1)
                } else {
                    1.0 - opacity * cov_outer
                };
                (t, sigma)
            };
            // Evaluate every pixel where the needle is sharp, and every few pixels (then
            // interpolate linearly) where its blur is wide: the profile is smooth over σ/4.
            let row = &mut factor[(y * width + x0) * channels..(y * width + x1) * channels];
            let mut apply = |x: usize, t: f32| {
                if t != 1.0 {
                    for s in &mut row[(x - x0) * channels..(x - x0 + 1) * channels] {
                        *s *= t;
                    }
                }
            };
            let (mut x, (mut t_a, mut sigma_a)) = (x0, eval(x0));
            while x + 1 < x1 {
                let step = ((sigma_a * INTERPOLATE_PER_SIGMA) as usize).clamp(1, MAX_INTERPOLATION_STEP);
                let x_b = (x + step).min(x1 - 1);
                let (t_b, sigma_b) = eval(x_b);
                let span = (x_b - x) as f32;
                for j in 0..x_b - x {
                    apply(x + j, t_a + (t_b - t_a) * (j as f32 / span));
                }
                (x, t_a, sigma_a) = (x_b, t_b, sigma_b);
            }
            apply(x, t_a);
        }
    }
}

/// Columns `[x0, x1)` where the horizontal line at height `y` crosses the convex polygon.
fn row_interval(poly: &[(f64, f64); 4], y: f64, width: usize) -> Option<(usize, usize)> {
    let mut lo = f64::MAX;
    let mut hi = f64::MIN;
    for i in 0..4 {
        let (x_a, y_a) = poly[i];
        let (x_b, y_b) = poly[(i + 1) % 4];
        if (y_a <= y && y <= y_b) || (y_b <= y && y <= y_a) {
            let x = if (y_b - y_a).abs() < 1e-12 {
                x_a.min(x_b)
            } else {
                x_a + (y - y_a) * (x_b - x_a) / (y_b - y_a)
            };
            let x_other = if (y_b - y_a).abs() < 1e-12 {
                x_a.max(x_b)
            } else {
                x
            };
            lo = lo.min(x);
            hi = hi.max(x_other.max(x));
        }
    }
    if lo > hi {
        return None;
    }
    let x0 = (lo.floor() - 1.0).max(0.0) as usize;
    let x1 = ((hi.ceil() + 2.0) as i64).clamp(0, width as i64) as usize;
    (x0 < x1).then_some((x0, x1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Scene, SimConfig};

    #[test]
    fn cdf_table_is_accurate() {
        let t = NormalCdfTable::new();
        assert!((t.cdf(0.0) - 0.5).abs() < 1e-6);
        assert!((t.cdf(1.0) - 0.841_344_7).abs() < 1e-5);
        assert!((t.cdf(-2.0) - 0.022_750_1).abs() < 1e-5);
        assert_eq!(t.cdf(-50.0), t.cdf(-Z_MAX));
        assert!(t.cdf(50.0) > 0.999_999);
        assert!((t.z_pdf(1.0) - 0.241_970_7).abs() < 1e-5);
        assert!(t.z_pdf(-40.0).abs() < 1e-6);
        for i in -30..=30 {
            let x = i as f32 / 10.0;
            assert!((fast_tanh(x) - x.tanh()).abs() < 0.025, "{x}");
        }
    }

    fn render(config: &SimConfig, pose: NeedlePose) -> (Vec<f32>, usize, usize) {
        let (w, h) = (200, 160);
        let mut f = vec![1.0f32; w * h];
        let mut r = NeedleRenderer::new(config.needle.clone(), Optics::new(config));
        r.draw(pose, &mut f, w, h, 1);
        (f, w, h)
    }

    #[test]
    fn steel_tip_is_dark_at_focus_and_background_untouched() {
        let mut c = SimConfig::for_scene(Scene::Tissue);
        c.needle.azimuth_deg = 0.0;
        let (f, w, _) = render(
            &c,
            NeedlePose {
                apex_px: (50.0, 80.0),
                apex_focus_offset_um: 0.0,
            },
        );
        // 10 px behind the apex along +x, on the axis: dark.
        assert!(f[80 * w + 60] < 0.3, "{}", f[80 * w + 60]);
        // Ahead of the apex: clear.
        assert!(f[80 * w + 40] > 0.99);
        // Far to the side: clear.
        assert!(f[10 * w + 60] > 0.99);
    }

    #[test]
    fn apex_is_where_coverage_falls_to_half_when_in_focus() {
        let mut c = SimConfig::for_scene(Scene::Dfts);
        c.needle.azimuth_deg = 0.0;
        c.needle.tip_radius_um = 7.0; // 2 px radius: a measurable end
        let (f, w, _) = render(
            &c,
            NeedlePose {
                apex_px: (50.0, 80.0),
                apex_focus_offset_um: 0.0,
            },
        );
        let row: Vec<f32> = (40..60).map(|x| 1.0 - f[80 * w + x] / 1.0).collect();
        // Coverage (scaled by opacity) crosses half near x = 50.
        let half = 0.5 * c.needle.opacity as f32;
        let cross = row
            .windows(2)
            .position(|p| p[0] < half && p[1] >= half)
            .map(|i| 40 + i)
            .unwrap();
        assert!((cross as i64 - 50).abs() <= 1, "crossing at {cross}");
    }

    #[test]
    fn defocus_spreads_the_tip() {
        let mut c = SimConfig::for_scene(Scene::Tissue);
        c.needle.azimuth_deg = 0.0;
        let sharp = render(
            &c,
            NeedlePose {
                apex_px: (50.0, 80.0),
                apex_focus_offset_um: 0.0,
            },
        )
        .0;
        let blurred = render(
            &c,
            NeedlePose {
                apex_px: (50.0, 80.0),
                apex_focus_offset_um: 20.0,
            },
        )
        .0;
        let w = 200;
        // Light reaches the axis more when blurred; the shadow reaches further aside.
        assert!(blurred[80 * w + 56] > sharp[80 * w + 56]);
        assert!(blurred[70 * w + 56] < sharp[70 * w + 56]);
    }

    #[test]
    fn glass_is_faint_in_focus_and_haloed_out_of_focus_with_sign_flip() {
        let mut c = SimConfig::for_scene(Scene::Pipette);
        c.needle.azimuth_deg = 0.0;
        let contrast = |dz: f64| {
            let (f, w, _) = render(
                &c,
                NeedlePose {
                    apex_px: (50.0, 80.0),
                    apex_focus_offset_um: dz,
                },
            );
            // Around the tip only: further up the tilted shank the glass is out of focus anyway.
            (60..100)
                .flat_map(|y| (40..66).map(move |x| (x, y)))
                .map(|(x, y)| (f[y * w + x] - 1.0).abs() as f64)
                .sum::<f64>()
        };
        let at_focus = contrast(0.0);
        let above = contrast(4.0);
        let below = contrast(-4.0);
        assert!(above > 3.0 * at_focus, "focus {at_focus}, defocused {above}");
        assert!(below > 3.0 * at_focus);
        let (fa, w, _) = render(
            &c,
            NeedlePose {
                apex_px: (50.0, 80.0),
                apex_focus_offset_um: 4.0,
            },
        );
        let (fb, _, _) = render(
            &c,
            NeedlePose {
                apex_px: (50.0, 80.0),
                apex_focus_offset_um: -4.0,
            },
        );
        let i = 80 * w + 53; // on the axis just behind the apex
        assert!(
            (fa[i] - 1.0) * (fb[i] - 1.0) < 0.0,
            "halo sign flips across focus: {} vs {}",
            fa[i],
            fb[i]
        );
    }
}
