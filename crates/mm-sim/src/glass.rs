//! Rendering a glass pipette as a phase object: a tapered glass tube whose complex
//! transmission is propagated, by the angular spectrum, to the focal plane.
//!
//! # Model
//! **Geometry.** A pulled pipette is a tube tapering to an open tip. At 3-D distance `s` from the
//! apex along its axis it has outer radius `R(s) = R₀ + s·tan α + κ·s²` (`needle.tip_radius_um`,
//! `needle.taper_half_angle_deg`, `needle.taper_curvature_per_um`) and inner radius
//! `r(s) = f·R(s)` (`needle.glass_inner_fraction`; pulling keeps the capillary's
//! inner/outer ratio). The axis rises at the elevation `θ` out of the slide, so an image point at
//! distance `u` behind the apex (along the axis in the image) and `v` across it lies under
//! `s = u / cos θ`, and the vertical path through the tilted tube is
//! `T(u, v) = 2·(√(R² − v²)₊ − √(r² − v²)₊) / cos θ`: the glass crossed by light travelling along
//! the optical axis.
//!
//! **Thin element.** The glass delays the light by its optical path difference:
//! `t(u, v) = exp(i·φ)`, `φ = (2π/λ)·(n_glass − n_medium)·T(u, v)` (Goodman, *Introduction to
//! Fourier Optics*, 3rd ed., §5.1: the thin lens's `exp[jk(n − 1)Δ(x, y)]`, in a medium rather
//! than in air). Near the glass's edges the phase turns faster than any grid can sample it: each
//! grid cell takes the mean transmission over sub-samples an eighth of a pixel apart (the grid's
//! anti-aliasing filter), and where the phase changes by more than ~1.5 pupil cut-off
//! frequencies per µm the sub-samples fade out smoothly: by stationary phase a region of local
//! frequency `|∇φ|/2π` sends its light there, beyond the objective's aperture, so it is dark
//! anyway, and sampled it would alias back into the pupil.
//!
//! **Propagation.** The field in the focal plane, a distance `Δ` downstream of the glass, is
//! `E = F⁻¹{ F{t} · H }` with the angular spectrum transfer function of the medium (Goodman
//! §3.10, eq. 3-74) and the objective's pupil as the coherent transfer function (§6.2):
//! `H(f) = P(f)·exp(i·2π·Δ·(√((n_medium/λ)² − |f|²) − n_medium/λ))`, `P(f) = 1` for
//! `|f| ≤ NA/λ` (the constant `n_medium/λ` only removes a uniform phase). The image is `|E|²`.
//! Light deflected past the aperture is what makes the shank's broad dark cone; light passing the
//! lumen straight through is the bright central line; the interference of the two is the fringes,
//! and all of them change with `Δ` by themselves.
//!
//! **Partial coherence.** Köhler illumination fills the condenser aperture (`optics.condenser_na`):
//! each source point is a plane wave tilted by up to `ψ_c = asin(NA_c / n_medium)`, whose defocused
//! pattern is the same one shifted by `Δ·tan ψ`. Their sum is modelled as a Gaussian blur of the
//! intensity with `σ = ½·|Δ|·tan ψ_c` (the disc of radius `|Δ|·tan ψ_c` as a Gaussian of half that
//! radius, as [`crate::optics`] does), and the pupil's edge is softened over `±NA_c/λ`, the range
//! over which the source's shifted pupils overlap (Hopkins' transfer function rolls off there).
//! A decentred condenser (`optics.illumination_tilt_deg`) shifts the whole defocused pattern by
//! `Δ·tan(tilt)`. The camera pixel's area is a box filter (a sinc in frequency).
//!
//! **Tilt: space-variant defocus.** Each part of the tilted shank has its own distance from
//! focus: `Δ(u) = ±(z_apex − z_focus + u·tan θ)`, `+` when the light travels down (inverted
//! microscope), `−` when it travels up (`optics.upright`). Behind the tip the tube varies slowly
//! along its axis over the distance its light spreads (`|Δ|·NA/n`), so each column across the
//! shank is propagated on its own, in 1-D, at its own `Δ(u)` (slabs one column wide). Around the
//! apex, where that does not hold, the tube is propagated in 2-D: a window around the tip is
//! transformed once and brought to focus at a ladder of `Δ` values (slabs along the shank), each
//! column taking the two slabs that bracket its own `Δ(u)`; the 2-D result is blended into the
//! 1-D one over [`TIP_ZONE_UM`]–[`TIP_ZONE_UM`]` + `[`TIP_BLEND_UM`] behind the apex.
//!
//! # Cost
//! The image of the pipette relative to its apex depends only on the apex's distance from focus,
//! so it is computed per focus offset, quantised to [`FOCUS_STEP_UM`], as a [`GlassPlane`] in the
//! pipette's own frame, kept in a small cache; each frame blends the two planes that bracket the
//! offset and resamples them bilinearly at the apex's sub-pixel position. A plane holds its
//! pattern at the resolution it needs: one pixel along the axis and half a pixel across it near
//! the tip, coarser levels up the shank where the condenser has blurred the fringes (a stretch of
//! level `L` samples 2^L times coarser), so what a frame reads stays in cache. When the axis is
//! nearer the image's x than its y, the grid is stored sheared, across the axis in
//! `w = v − shear·u` with `w` constant along an image row, so a row reads the grid in memory
//! order. A row of the image samples the pattern only every few pixels where it is smooth on
//! that scale, linearly in between. The object spectra of the columns do not depend on focus and
//! are kept too. A new plane costs tens to a hundred milliseconds; a frame from cached planes
//! costs the resampling
//! (`benches/bench_render.rs`, `docs/pipette.md`).
//!
//! # Ground truth
//! The glass starts at `u = 0`: the apex the simulator reports is the apex rendered.

use std::collections::HashMap;
use std::sync::Arc;

use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

use crate::config::SimConfig;
use crate::needle::{NeedlePose, RowSpan};

/// Focus offsets are quantised to this step (µm) and the two bracketing planes blended: well
/// under the depth of field of any objective the scenes use (0.9 µm at NA 0.65), so the blend
/// is indistinguishable from the exact plane, and a slow focus drift reuses planes.
pub const FOCUS_STEP_UM: f64 = 0.2;
/// Length (µm behind the apex) rendered in 2-D; the 1-D column model takes over after the blend.
pub const TIP_ZONE_UM: f64 = 4.0;
/// Length over which the 2-D tip is blended into the 1-D shank, µm.
pub const TIP_BLEND_UM: f64 = 4.0;
/// Planes kept (least recently used goes first): a focus search revisits a handful.
const PLANE_CACHE_CAPACITY: usize = 8;
/// Sample spacing across the shank, px: the intensity's band limit is 2·NA/λ ≈ 2.3 cycles/µm at
/// NA 0.65, above the 2.7 cycles/µm Nyquist rate of a 0.19 µm pixel only by the phase's own
/// steepness, so half a pixel keeps the fringes free of aliasing.
const V_STEP_PX: f64 = 0.5;
/// Sub-sample pitch of the object's cell averages, px (see [`GlassOptics::cell_transmission`]).
const SUB_SAMPLE_PX: f64 = 0.125;
/// Fade-out of steep phase (see the module docs), in units of the pupil cut-off frequency ...
const DAMP_FROM_CUTOFFS: f64 = 1.5;
/// ... up to this fraction of the sub-samples' Nyquist frequency, where the light is gone.
const DAMP_TO_NYQUIST: f64 = 0.9;
/// Deviations from the background below this are not drawn: two thirds of a grey level on a
/// background at 162 of 255, a third of the shot noise there.
const DEVIATION_FLOOR: f32 = 1.0 / 256.0;
/// Spacing of the ladder of defocus values in the 2-D tip zone, µm (a fraction of the depth of
/// field, so linear interpolation between neighbours is close to the exact defocus).
const SLAB_STEP_UM: f64 = 0.4;
/// Largest 2-D tip window side (samples); beyond, the tip is so far from focus
/// (|Δ| ≳ 80 µm at NA 0.65) that the 1-D shank with a blurred end stands in for it.
const MAX_TIP_WINDOW: usize = 512;
/// Smallest FFT length of a 1-D column.
const MIN_COLUMN_FFT: usize = 256;
/// Largest FFT length of a 1-D column (a column this wide is hundreds of µm out of focus).
const MAX_COLUMN_FFT: usize = 16384;
/// Margin added to the predicted spread of a pattern when sizing windows, µm.
const GUARD_UM: f64 = 3.0;
/// Gaussian tails kept when sizing windows, in sigmas.
const TAIL_SIGMAS: f64 = 3.0;

/// The optical and geometric constants of one glass pipette under one objective (from a
/// validated configuration).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GlassOptics {
    /// Micrometres per image pixel.
    pub um_per_px: f64,
    /// Vacuum wavelength, µm.
    pub wavelength_um: f64,
    /// Objective numerical aperture.
    pub numerical_aperture: f64,
    /// Condenser numerical aperture.
    pub condenser_na: f64,
    /// Refractive index of the medium around and inside the pipette.
    pub medium_index: f64,
    /// Refractive index of the glass.
    pub glass_index: f64,
    /// Outer radius at the apex, µm.
    pub tip_outer_radius_um: f64,
    /// tan of the taper half-angle (radius growth per µm along the axis, at the apex).
    pub taper_tan: f64,
    /// Quadratic term of the radius, 1/µm.
    pub taper_curvature_per_um: f64,
    /// Inner radius / outer radius.
    pub inner_fraction: f64,
    /// cos and tan of the elevation of the axis out of the slide.
    pub elevation_cos: f64,
    /// See [`GlassOptics::elevation_cos`].
    pub elevation_tan: f64,
    /// True when the light travels up (+z, upright microscope).
    pub upright: bool,
    /// tan of the illumination tilt along image x and y.
    pub illumination_tilt_tan: (f64, f64),
    /// Unit vector in the image from the tip towards the shank.
    pub axis: (f64, f64),
}

impl GlassOptics {
    /// From a validated configuration.
    pub fn new(config: &SimConfig) -> Self {
        let n = &config.needle;
        let o = &config.optics;
        let azimuth = n.azimuth_deg.to_radians();
        let [tilt_x, tilt_y] = o.illumination_tilt_deg;
        Self {
            um_per_px: config.um_per_px(),
            wavelength_um: o.wavelength_um,
            numerical_aperture: o.numerical_aperture,
            condenser_na: o.condenser_na,
            medium_index: o.medium_refractive_index,
            glass_index: n.glass_refractive_index,
            tip_outer_radius_um: n.tip_radius_um,
            taper_tan: n.taper_half_angle_deg.to_radians().tan(),
            taper_curvature_per_um: n.taper_curvature_per_um,
            inner_fraction: n.glass_inner_fraction,
            elevation_cos: n.elevation_deg.to_radians().cos(),
            elevation_tan: n.elevation_deg.to_radians().tan(),
            upright: o.upright,
            illumination_tilt_tan: (tilt_x.to_radians().tan(), tilt_y.to_radians().tan()),
            axis: (azimuth.cos(), azimuth.sin()),
        }
    }

    /// Outer radius (µm) at 3-D distance `s_um` from the apex along the axis.
    pub fn outer_radius_um(&self, s_um: f64) -> f64 {
        let s = s_um.max(0.0);
        self.tip_outer_radius_um + s * self.taper_tan + self.taper_curvature_per_um * s * s
    }

    /// Glass crossed along the optical axis (µm) at image distance `u_um` behind the apex and
    /// `v_um` across the axis (zero ahead of the apex), and its derivative across the axis.
    pub fn thickness_um(&self, u_um: f64, v_um: f64) -> (f64, f64) {
        if u_um < 0.0 {
            return (0.0, 0.0);
        }
        let outer = self.outer_radius_um(u_um / self.elevation_cos);
        let inner = self.inner_fraction * outer;
        let (t, slope) = tube_chord(outer, inner, v_um);
        (t / self.elevation_cos, slope / self.elevation_cos)
    }

    /// Signed distance (µm) from the glass at image distance `u_um` behind the apex to the focal
    /// plane, downstream along the light: the `Δ` of the angular spectrum, for an apex
    /// `apex_offset_um` above the focal plane.
    pub fn defocus_um(&self, apex_offset_um: f64, u_um: f64) -> f64 {
        let height_above_focus = apex_offset_um + u_um.max(0.0) * self.elevation_tan;
        if self.upright {
            -height_above_focus
        } else {
            height_above_focus
        }
    }

    /// Pupil cut-off frequency NA/λ, cycles/µm.
    fn cutoff(&self) -> f64 {
        self.numerical_aperture / self.wavelength_um
    }

    /// How far (µm) the pattern of a point `delta_um` out of focus reaches sideways: the
    /// aperture's cone, the condenser blur's tails and the illumination tilt.
    fn spread_um(&self, delta_um: f64) -> f64 {
        let n = self.medium_index;
        let sin_cone = ((self.numerical_aperture + self.condenser_na) / n).min(0.99);
        let cone = delta_um.abs() * sin_cone / (1.0 - sin_cone * sin_cone).sqrt();
        let tilt = delta_um.abs() * self.illumination_tilt_tan.0.hypot(self.illumination_tilt_tan.1);
        cone + TAIL_SIGMAS * self.blur_sigma_um(delta_um) + tilt
    }

    /// Gaussian sigma (µm) of the condenser's blur at `delta_um` out of focus.
    fn blur_sigma_um(&self, delta_um: f64) -> f64 {
        let sin_c = (self.condenser_na / self.medium_index).min(0.99);
        0.5 * delta_um.abs() * sin_c / (1.0 - sin_c * sin_c).sqrt()
    }

    /// Shift (µm along image x, y) of a pattern `delta_um` downstream of its object.
    fn tilt_shift_um(&self, delta_um: f64) -> (f64, f64) {
        (
            delta_um * self.illumination_tilt_tan.0,
            delta_um * self.illumination_tilt_tan.1,
        )
    }

    /// Pitch of the sub-samples a grid cell's transmission is averaged over, µm.
    fn sub_pitch_um(&self) -> f64 {
        SUB_SAMPLE_PX * self.um_per_px
    }

    /// Amplitude kept at a sub-sample whose phase has local frequency `local_freq` (cycles/µm):
    /// the same fade for every grid, ending below the sub-samples' Nyquist frequency, so the
    /// 1-D and 2-D models see the same glass (see the module docs).
    fn steep_phase_amplitude(&self, local_freq: f64) -> f32 {
        let from = DAMP_FROM_CUTOFFS * self.cutoff();
        let to = (DAMP_TO_NYQUIST * 0.5 / self.sub_pitch_um()).max(from * 1.01);
        let x = ((local_freq - from) / (to - from)).clamp(0.0, 1.0);
        (1.0 - x * x * (3.0 - 2.0 * x)) as f32
    }

    /// The transmission `exp(i·φ)` (faded where the phase is steep) at `(u_um, v_um)`.
    fn transmission(&self, u_um: f64, v_um: f64) -> Complex32 {
        let (t, slope) = self.thickness_um(u_um, v_um);
        if t == 0.0 && slope == 0.0 {
            return Complex32::new(1.0, 0.0);
        }
        let dn = self.glass_index - self.medium_index;
        let phase = std::f64::consts::TAU / self.wavelength_um * dn * t;
        let local_freq = (dn * slope).abs() / self.wavelength_um;
        Complex32::from_polar(self.steep_phase_amplitude(local_freq), phase as f32)
    }

    /// The transmission averaged over a grid cell `cell_u_um × cell_v_um` centred on
    /// `(u_um, v_um)` (a zero cell size: a line), on sub-samples [`SUB_SAMPLE_PX`] apart. The
    /// average is the grid's anti-aliasing filter: near the glass's edges the phase turns faster
    /// than any grid samples it, and point samples there would alias light that the pupil
    /// rejects back into it, differently for each column as the edge moves between samples.
    fn cell_transmission(&self, u_um: f64, v_um: f64, cell_u_um: f64, cell_v_um: f64) -> Complex32 {
        let sub = self.sub_pitch_um();
        let (nu, nv) = (
            (cell_u_um / sub).ceil().max(1.0) as usize,
            (cell_v_um / sub).ceil().max(1.0) as usize,
        );
        let mut sum = Complex32::new(0.0, 0.0);
        for i in 0..nu {
            let uu = u_um + ((i as f64 + 0.5) / nu as f64 - 0.5) * cell_u_um;
            for j in 0..nv {
                let vv = v_um + ((j as f64 + 0.5) / nv as f64 - 0.5) * cell_v_um;
                sum += self.transmission(uu, vv);
            }
        }
        sum / (nu * nv) as f32
    }

    /// `kz − n/λ` (cycles/µm) at `|f|² = f2` and the pupil amplitude there (0 outside).
    fn axial_frequency_and_pupil(&self, f2: f64) -> (f32, f32) {
        let pupil = soft_pupil(f2.sqrt(), self.cutoff(), self.condenser_na / self.wavelength_um);
        let n_over_lambda = self.medium_index / self.wavelength_um;
        let kz = (n_over_lambda * n_over_lambda - f2).max(0.0).sqrt() - n_over_lambda;
        (kz as f32, pupil as f32)
    }
}

/// Chord through a tube of radii `outer` > `inner` at distance `v` from its axis, and its
/// derivative in `v`.
fn tube_chord(outer: f64, inner: f64, v: f64) -> (f64, f64) {
    let half_chord = |r: f64| {
        let q = r * r - v * v;
        if q > 0.0 {
            let root = q.sqrt();
            (root, -v / root)
        } else {
            (0.0, 0.0)
        }
    };
    let (co, so) = half_chord(outer);
    let (ci, si) = half_chord(inner);
    (2.0 * (co - ci), 2.0 * (so - si))
}

/// Pupil amplitude at frequency `f`: 1 inside `cutoff − roll`, 0 beyond `cutoff + roll`, a raised
/// cosine between (a hard edge when `roll` is 0).
fn soft_pupil(f: f64, cutoff: f64, roll: f64) -> f64 {
    if roll <= 0.0 {
        return if f <= cutoff { 1.0 } else { 0.0 };
    }
    let x = ((f - (cutoff - roll)) / (2.0 * roll)).clamp(0.0, 1.0);
    0.5 * (1.0 + (std::f64::consts::PI * x).cos())
}

/// Signed frequency of FFT bin `i` of `n` at sample spacing `pitch`.
fn frequency(i: usize, n: usize, pitch: f64) -> f64 {
    let k = if i <= n / 2 { i as f64 } else { i as f64 - n as f64 };
    k / (n as f64 * pitch)
}

/// sin(πx)/(πx): the transfer function of a box one sample wide.
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-9 {
        1.0
    } else {
        (std::f64::consts::PI * x).sin() / (std::f64::consts::PI * x)
    }
}

/// Smallest even FFT-friendly length (2^a·3^b·5^c, which rustfft transforms at full speed)
/// holding `n` samples, within the bounds (even, so a spectrum has a Nyquist bin to split).
fn fft_len(n: f64, min: usize, max: usize) -> usize {
    let mut m = (n.max(1.0).ceil() as usize).max(min);
    while !m.is_multiple_of(2) || !is_5_smooth(m) {
        m += 1;
    }
    m.min(max)
}

fn is_5_smooth(mut m: usize) -> bool {
    for p in [2, 3, 5] {
        while m.is_multiple_of(p) && m > 1 {
            m /= p;
        }
    }
    m == 1
}

/// Forward and inverse complex FFTs of one length.
#[derive(Clone)]
struct FftPair {
    forward: Arc<dyn Fft<f32>>,
    inverse: Arc<dyn Fft<f32>>,
}

/// FFT plans, one per length, and their scratch space.
#[derive(Clone, Default)]
struct FftPlans {
    plans: HashMap<usize, FftPair>,
    scratch: Vec<Complex32>,
    transposed: Vec<Complex32>,
}

impl FftPlans {
    fn get(&mut self, n: usize) -> FftPair {
        self.plans
            .entry(n)
            .or_insert_with(|| {
                let mut planner = FftPlanner::new();
                FftPair {
                    forward: planner.plan_fft_forward(n),
                    inverse: planner.plan_fft_inverse(n),
                }
            })
            .clone()
    }

    /// In-place FFTs (unnormalised) of every length-`n` row of `data`.
    fn rows(&mut self, data: &mut [Complex32], n: usize, forward: bool) {
        let pair = self.get(n);
        let fft = if forward { pair.forward } else { pair.inverse };
        let need = fft.get_inplace_scratch_len();
        if self.scratch.len() < need {
            self.scratch.resize(need, Complex32::new(0.0, 0.0));
        }
        fft.process_with_scratch(data, &mut self.scratch[..need]);
    }

    /// In-place 2-D FFT (unnormalised) of a row-major grid of `nv` rows of `nu` samples.
    fn grid(&mut self, data: &mut [Complex32], nu: usize, nv: usize, forward: bool) {
        self.rows(data, nu, forward);
        let mut t = std::mem::take(&mut self.transposed);
        t.resize(nu * nv, Complex32::new(0.0, 0.0));
        transpose(data, &mut t, nu, nv);
        self.rows(&mut t, nv, forward);
        transpose(&t, data, nv, nu);
        self.transposed = t;
    }
}

impl std::fmt::Debug for FftPlans {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut lengths: Vec<usize> = self.plans.keys().copied().collect();
        lengths.sort_unstable();
        f.debug_struct("FftPlans").field("lengths", &lengths).finish()
    }
}

/// `dst[x·h + y] = src[y·w + x]`, in cache-sized blocks.
fn transpose(src: &[Complex32], dst: &mut [Complex32], w: usize, h: usize) {
    const BLOCK: usize = 16;
    for y0 in (0..h).step_by(BLOCK) {
        for x0 in (0..w).step_by(BLOCK) {
            for y in y0..(y0 + BLOCK).min(h) {
                for x in x0..(x0 + BLOCK).min(w) {
                    dst[x * h + y] = src[y * w + x];
                }
            }
        }
    }
}

/// Per-bin constants of a propagation grid: the axial frequency and the pupil, and the bins
/// the pupil passes.
#[derive(Debug)]
struct SpectralTable {
    kz: Vec<f32>,
    pupil: Vec<f32>,
    active: Vec<u32>,
    /// The pixel's box along the grid's axis (1-D grids) or along each axis (2-D: u then v).
    box_u: Vec<f32>,
    box_v: Vec<f32>,
}

impl SpectralTable {
    fn new(optics: &GlassOptics, f2: impl Iterator<Item = f64>, box_u: Vec<f32>, box_v: Vec<f32>) -> Self {
        let (kz, pupil): (Vec<f32>, Vec<f32>) = f2.map(|f2| optics.axial_frequency_and_pupil(f2)).unzip();
        let active = (0..pupil.len() as u32)
            .filter(|&i| pupil[i as usize] > 0.0)
            .collect();
        Self {
            kz,
            pupil,
            active,
            box_u,
            box_v,
        }
    }
}

/// The post-intensity filter of one axis: the condenser's Gaussian blur, the pixel's box and
/// the illumination tilt's shift, for `n` bins (even) at `pitch_um`, scaled by `scale`, times the
/// precomputed box (`sinc`). The Gaussian and the shift are built by recurrence along the bins:
/// this runs once per column and plane, and transcendental functions per bin would dominate.
fn intensity_filter(
    n: usize,
    pitch_um: f64,
    sigma_um: f64,
    shift_um: f64,
    scale: f32,
    sinc: &[f32],
    out: &mut Vec<Complex32>,
) {
    let df = 1.0 / (n as f64 * pitch_um);
    // exp(−2π²σ²f²) at f = k·df: g_k = g_{k−1}·r_{k−1}, r_k = r_{k−1}·exp(−2a).
    let a = 2.0 * (std::f64::consts::PI * sigma_um * df).powi(2);
    let (mut g, mut r, q) = (1.0f64, (-a).exp(), (-2.0 * a).exp());
    let turn = Complex32::from_polar(1.0, (-std::f64::consts::TAU * df * shift_um) as f32);
    let mut phase = Complex32::new(1.0, 0.0);
    out.clear();
    out.resize(n, Complex32::new(0.0, 0.0));
    for k in 0..=n / 2 {
        let value = phase * (scale * g as f32);
        out[k] = value * sinc[k];
        if k > 0 && k < n / 2 {
            out[n - k] = value.conj() * sinc[n - k];
        }
        g *= r;
        r *= q;
        phase *= turn;
    }
    // The Nyquist bin stands for both signs: real part only.
    out[n / 2].im = 0.0;
}

/// The transfer function of a box one pixel (`pixel_um`) wide, at the bins of an `n`-bin grid.
fn box_filter(n: usize, pitch_um: f64, pixel_um: f64) -> Vec<f32> {
    (0..n)
        .map(|i| sinc(frequency(i, n, pitch_um) * pixel_um) as f32)
        .collect()
}

/// Columns computed one pixel apart behind the apex before the spacing doubles (each run
/// twice as long as the last: 512 px at 1 px, 1024 at 2 px, then 4 px). Interpolating between
/// columns 2 px apart where the fringes are still fine shows as stripes across the shank; out
/// there the condenser has blurred them (σ ≥ 10 px at 96 µm behind a tip in focus).
const SPARSE_FIRST_RUN: usize = 512;

/// Position (px behind the apex) of sparse column `index` of the 1-D model.
fn sparse_column_u_px(index: usize) -> f64 {
    let mut u = 0.0;
    let mut i = index;
    let (mut spacing, mut run) = (1usize, SPARSE_FIRST_RUN);
    while spacing < 4 {
        if i < run {
            return u + (i * spacing) as f64;
        }
        u += (run * spacing) as f64;
        i -= run;
        spacing *= 2;
        run = SPARSE_FIRST_RUN;
    }
    u + (i * spacing) as f64
}

/// Index of the last sparse column at or before `u_px` (≥ 0).
fn sparse_column_before(u_px: f64) -> usize {
    let (mut lo, mut hi) = (0usize, 1usize);
    while sparse_column_u_px(hi) <= u_px {
        lo = hi;
        hi *= 2;
    }
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if sparse_column_u_px(mid) <= u_px {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// `a + t·(b − a)` of two profiles centred on the axis, of possibly different lengths (the
/// shorter is 1 beyond its ends).
fn lerp_profiles(a: &[f32], b: &[f32], t: f32) -> Vec<f32> {
    let half = a.len().max(b.len()) / 2;
    let at = |p: &[f32], j: usize| {
        let h = p.len() / 2;
        (j + h)
            .checked_sub(half)
            .and_then(|k| p.get(k))
            .copied()
            .unwrap_or(1.0)
    };
    (0..=2 * half)
        .map(|j| at(a, j) + t * (at(b, j) - at(a, j)))
        .collect()
}

/// How a grid is laid out: in rows along the axis (for a pipette that lies closer to the image
/// rows, so a row of pixels reads memory in order) or across it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Layout {
    /// Grid rows of constant `v`, samples along `u`.
    AlongAxis,
    /// Grid rows of constant `u`, samples along `v`.
    AcrossAxis,
}

/// Resolution levels of a plane: level `L` samples every `2^L` px along the axis and every
/// `V_STEP_PX·2^L` across it, and serves where the pattern's blur sigma is at least
/// `2^L·V_STEP_PX / STEP_PER_SIGMA` (bilinear interpolation over a third of a Gaussian's sigma
/// is within about 1 % of it). Far up the shank, far from focus, the coarse levels hold a
/// pattern of thousands of pixels in a grid that stays in cache.
const LEVELS: usize = 4;
/// The grid spacing is at most this fraction of the local blur sigma.
const STEP_PER_SIGMA: f64 = 1.0 / 3.0;
/// A row of the image samples the grids at most this fraction of the local blur sigma apart
/// (linear in between: within about 3 % of a blurred feature's height, a grey level or two),
/// coarser than the grids themselves because the rows' cost is paid every frame.
const ROW_STEP_PER_SIGMA: f64 = 0.5;
/// A stretch of one level is at least this long (px): shorter ones join the finer neighbour.
const MIN_STRETCH_PX: usize = 32;

/// A stretch of a plane along the axis, sampled on one grid of one level.
#[derive(Clone, Debug)]
struct Stretch {
    /// u (px) of grid column 0.
    u0_px: f64,
    level: usize,
    n_columns: usize,
    n_across: usize,
    layout: Layout,
    /// The across coordinate stored is `v − shear·u` (see [`GlassRenderer::shear`]).
    shear: f64,
    grid: Vec<f32>,
}

impl Stretch {
    /// Grid columns per pixel along the axis.
    fn columns_per_px(&self) -> f64 {
        1.0 / (1usize << self.level) as f64
    }

    /// Grid samples per pixel across it.
    fn samples_per_px(&self) -> f64 {
        1.0 / (V_STEP_PX * (1usize << self.level) as f64)
    }

    /// (rows, samples per row) of the grid.
    fn grid_shape(&self) -> (usize, usize) {
        match self.layout {
            Layout::AlongAxis => (self.n_across, self.n_columns),
            Layout::AcrossAxis => (self.n_columns, self.n_across),
        }
    }

    /// Intensity at `(u_px, v_px)`, bilinear; 1 outside the grid.
    #[inline(always)]
    fn sample(&self, u_px: f64, v_px: f64) -> f32 {
        let column = ((u_px - self.u0_px) * self.columns_per_px()) as f32;
        let across = ((v_px - self.shear * u_px) * self.samples_per_px()) as f32 + (self.n_across / 2) as f32;
        let (slow, fast) = match self.layout {
            Layout::AlongAxis => (across, column),
            Layout::AcrossAxis => (column, across),
        };
        let (rows, stride) = self.grid_shape();
        if !(slow >= 0.0 && fast >= 0.0 && slow < (rows - 1) as f32 && fast < (stride - 1) as f32) {
            return 1.0;
        }
        // Both are non-negative here, so truncation is the floor (and f32 → i32 is one
        // instruction, where f64 → usize is a dozen).
        let (si, fi) = (slow as i32, fast as i32);
        let (ts, tf) = (slow - si as f32, fast - fi as f32);
        let base = si as usize * stride + fi as usize;
        let (a, b) = (self.grid[base], self.grid[base + 1]);
        let (c, d) = (self.grid[base + stride], self.grid[base + stride + 1]);
        let near = a + tf * (b - a);
        let far = c + tf * (d - c);
        near + ts * (far - near)
    }
}

/// The pipette's intensity (background = 1) for one apex focus offset, in the pipette's frame
/// relative to the apex: `u` px along the axis towards the shank, `v` px across it; stretches
/// of grids along the axis, finer where the pattern is sharp.
#[derive(Clone, Debug)]
pub struct GlassPlane {
    /// The (quantised) apex focus offset, µm.
    pub apex_offset_um: f64,
    /// How far behind the apex it was asked to reach, px (it reaches a little further).
    pub extent_px: f64,
    u0_px: f64,
    n_columns: usize,
    stretches: Vec<Stretch>,
    /// For each pixel column from `u0_px`, the stretch serving it.
    stretch_of_column: Vec<u16>,
    /// Half-width (px) of the widest column in each block of [`ENVELOPE_BLOCK`] columns.
    envelope: Vec<f32>,
    /// Per block of columns, the smallest blur sigma (px) of its pattern, which sets how far
    /// apart a row of the image may sample it (see [`GlassRenderer::draw`]).
    block_sigma_px: Vec<f32>,
}

/// The steepest a pattern line runs against the axis (tan): the outer fringes fan out at the
/// taper plus their own spread, under 20°. A row of the image crosses the pattern's detail at
/// most this much plus its own slope across the axis per pixel.
const PATTERN_SLOPE: f64 = 0.4;

/// Largest sampling step along a row of the image, px.
const MAX_STEP_PX: usize = 16;
/// Columns per block of a plane's envelope (used to find each row's span).
const ENVELOPE_BLOCK: usize = 32;

/// The coarsest level whose sampling is fine enough for a blur of `sigma_px`.
fn level_for(sigma_px: f64) -> usize {
    (0..LEVELS)
        .rev()
        .find(|&l| V_STEP_PX * (1usize << l) as f64 <= STEP_PER_SIGMA * sigma_px)
        .unwrap_or(0)
}

impl GlassPlane {
    /// Builds the plane from columns one pixel apart from `u0_px`, each a profile centred on the
    /// axis at `V_STEP_PX` (odd length; empty = no pattern; 1 beyond its ends), whose finest
    /// detail has a blur of `sigma_px[c]`.
    fn from_columns(
        apex_offset_um: f64,
        u0_px: f64,
        columns: &[Vec<f32>],
        sigma_px: &[f64],
        layout: Layout,
        shear: f64,
    ) -> Self {
        let half = |c: &Vec<f32>| c.len() / 2;
        let envelope = columns
            .chunks(ENVELOPE_BLOCK)
            .map(|chunk| {
                chunk
                    .iter()
                    .map(|c| (half(c) as f64 * V_STEP_PX) as f32)
                    .fold(0.0, f32::max)
            })
            .collect();
        let block_sigma_px = sigma_px
            .chunks(ENVELOPE_BLOCK)
            .map(|chunk| chunk.iter().copied().fold(f64::MAX, f64::min) as f32)
            .collect();
        // Runs of columns by level (the finest of each block of MIN_STRETCH_PX, so no run is
        // shorter than that).
        let mut runs: Vec<(usize, usize, usize)> = Vec::new(); // (first column, end, level)
        for (b, chunk) in sigma_px.chunks(MIN_STRETCH_PX).enumerate() {
            let level = level_for(chunk.iter().copied().fold(f64::MAX, f64::min));
            let (first, end) = (b * MIN_STRETCH_PX, b * MIN_STRETCH_PX + chunk.len());
            match runs.last_mut() {
                Some(last) if last.2 == level => last.1 = end,
                _ => runs.push((first, end, level)),
            }
        }
        let mut stretch_of_column = vec![0u16; columns.len()];
        let stretches = runs
            .iter()
            .enumerate()
            .map(|(index, &(first, end, level))| {
                stretch_of_column[first..end].fill(index as u16);
                let step = 1usize << level;
                // Grid columns every `step` px from `first`, one past `end` for the bilinear.
                let grid_columns: Vec<usize> = (first..)
                    .step_by(step)
                    .take_while(|&c| c < end + step)
                    .map(|c| c.min(columns.len() - 1))
                    .collect();
                let sub = 1usize << level; // profile samples per grid sample across
                let max_half = grid_columns
                    .iter()
                    .map(|&c| half(&columns[c]) / sub)
                    .max()
                    .unwrap_or(0);
                let (n_columns, n_across) = (grid_columns.len(), 2 * max_half + 1);
                let mut grid = vec![1.0f32; n_columns * n_across];
                for (gc, &c) in grid_columns.iter().enumerate() {
                    let column = &columns[c];
                    if column.is_empty() {
                        continue;
                    }
                    let h = half(column);
                    for m in 0..=2 * (h / sub) {
                        let offset = m as i64 - (h / sub) as i64;
                        let value = column[(h as i64 + offset * sub as i64) as usize];
                        let j = (max_half as i64 + offset) as usize;
                        match layout {
                            Layout::AlongAxis => grid[j * n_columns + gc] = value,
                            Layout::AcrossAxis => grid[gc * n_across + j] = value,
                        }
                    }
                }
                Stretch {
                    u0_px: u0_px + first as f64,
                    level,
                    n_columns,
                    n_across,
                    layout,
                    shear,
                    grid,
                }
            })
            .collect();
        Self {
            apex_offset_um,
            extent_px: columns.len() as f64 + u0_px,
            u0_px,
            n_columns: columns.len(),
            stretches,
            stretch_of_column,
            envelope,
            block_sigma_px,
        }
    }

    /// u range covered, px: first and last column.
    pub fn u_range_px(&self) -> (f64, f64) {
        (self.u0_px, self.u0_px + self.n_columns as f64 - 1.0)
    }

    /// Samples held, over every level.
    pub fn sample_count(&self) -> usize {
        self.stretches.iter().map(|s| s.grid.len()).sum()
    }

    /// Half-width (px) of the widest column.
    pub fn max_half_width_px(&self) -> f32 {
        self.envelope.iter().copied().fold(0.0, f32::max)
    }

    /// Intensity at `u_px` behind the apex and `v_px` across the axis (1 outside the pattern),
    /// bilinear on the level serving `u_px`.
    #[inline(always)]
    pub fn sample(&self, u_px: f64, v_px: f64) -> f32 {
        let column = u_px - self.u0_px;
        if !(column >= 0.0 && column < self.n_columns as f64) {
            return 1.0;
        }
        self.stretches[usize::from(self.stretch_of_column[column as usize])].sample(u_px, v_px)
    }

    /// How many pixels apart (a power of two, 1 to [`MAX_STEP_PX`]) a row of the image that
    /// crosses `across_per_px` px of `v` per pixel may sample the pattern around `u_px` and
    /// interpolate linearly in between: half the blur sigma, in the row's units.
    fn step_near(&self, u_px: f64, across_per_px: f64) -> usize {
        let block = ((u_px - self.u0_px).max(0.0) as usize / ENVELOPE_BLOCK)
            .min(self.block_sigma_px.len().saturating_sub(1));
        let sigma = f64::from(self.block_sigma_px.get(block).copied().unwrap_or(0.0));
        let reach = ROW_STEP_PER_SIGMA * sigma / (across_per_px.abs() + PATTERN_SLOPE);
        let mut step = 1usize;
        while 2 * step <= MAX_STEP_PX && (2 * step) as f64 <= reach {
            step *= 2;
        }
        step
    }

    /// [`GlassPlane::step_near`] for blocks of [`ENVELOPE_BLOCK`] px from `u_from_px`, `blocks`
    /// of them (a row's steps looked up, not recomputed, per sample).
    fn steps_from(&self, u_from_px: f64, blocks: usize, across_per_px: f64) -> Vec<u8> {
        (0..blocks)
            .map(|b| {
                let u = u_from_px + (b * ENVELOPE_BLOCK) as f64;
                let end = u + (ENVELOPE_BLOCK - 1) as f64;
                self.step_near(u, across_per_px)
                    .min(self.step_near(end, across_per_px)) as u8
            })
            .collect()
    }

    /// Half-width (px) of the drawn pattern around `u_px` (the widest column of its block).
    fn half_width_near(&self, u_px: f64) -> f32 {
        let block = ((u_px - self.u0_px).max(0.0) as usize / ENVELOPE_BLOCK)
            .min(self.envelope.len().saturating_sub(1));
        self.envelope.get(block).copied().unwrap_or(0.0)
    }
}

/// A 2-D intensity patch around the apex: columns one pixel apart along the axis from `u0_px`,
/// rows `V_STEP_PX` apart across it with `v = 0` at row `nv/2`.
#[derive(Clone, Debug)]
struct TipPatch {
    /// Row-major, `nu` samples per row.
    data: Vec<f32>,
    nu: usize,
    nv: usize,
    u0_px: i64,
}

impl TipPatch {
    /// Column `u_px` (an integer), rows `nv/2 − half ..= nv/2 + half`, or None outside.
    fn column(&self, u_px: i64, half: usize) -> Option<impl Iterator<Item = f32> + '_> {
        let i = usize::try_from(u_px - self.u0_px).ok().filter(|&i| i < self.nu)?;
        let centre = self.nv / 2;
        Some((0..=2 * half).map(move |j| {
            (j + centre)
                .checked_sub(half)
                .filter(|&r| r < self.nv)
                .map_or(1.0, |r| self.data[r * self.nu + i])
        }))
    }
}

/// The shape of a 2-D tip window: `nu` columns 1 px apart with the apex at column `front`,
/// glass for `glass` columns then fading out over `fade`; `nv` rows half a pixel apart with the
/// axis at row `nv/2`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct TipWindow {
    nu: usize,
    nv: usize,
    front: usize,
    glass: usize,
    fade: usize,
}

/// Complex samples of column object spectra kept (8 bytes each: 64 MB).
const COLUMN_SPECTRA_BUDGET: usize = 8 << 20;
/// Tip window lengths are whole multiples of this, px.
const TIP_WINDOW_BLOCK_PX: usize = 16;
/// Tip window spectra kept.
const TIP_SPECTRA_CAPACITY: usize = 16;

/// Draws a glass pipette into a per-sample transmission buffer, as
/// [`crate::needle::NeedleRenderer`] does a steel needle.
#[derive(Clone, Debug)]
pub struct GlassRenderer {
    optics: GlassOptics,
    layout: Layout,
    /// For [`Layout::AlongAxis`], px of `v` per px of `u` along a row of the image: planes are
    /// stored in `w = v − shear·u`, constant along an image row, so a row reads its grid in
    /// order (0 for [`Layout::AcrossAxis`]).
    shear: f64,
    plans: FftPlans,
    /// Object spectra of the sparse 1-D columns, by (column index, FFT length, coarse grid).
    column_spectra: HashMap<(usize, usize, bool), Arc<Vec<Complex32>>>,
    /// Samples held in `column_spectra`.
    column_spectra_samples: usize,
    /// Per-bin tables of 1-D grids, by (FFT length, coarse grid).
    column_tables: HashMap<(usize, bool), Arc<SpectralTable>>,
    /// 2-D object spectra of tip windows.
    tip_spectra: HashMap<TipWindow, Arc<Vec<Complex32>>>,
    /// Per-bin tables of tip windows, by (nu, nv).
    tip_tables: HashMap<(usize, usize), Arc<SpectralTable>>,
    /// Most recently used last.
    planes: Vec<Arc<GlassPlane>>,
    /// Planes reach this far behind the apex (the image's diagonal), or a power of two times it.
    reach_px: f64,
    spans: Vec<RowSpan>,
    work: Vec<Complex32>,
    filter_u: Vec<Complex32>,
}

/// The quantised offsets bracketing `offset_um` (in steps of [`FOCUS_STEP_UM`]) and the weight
/// of the upper one.
fn bracket(offset_um: f64) -> (i64, f32) {
    let x = offset_um / FOCUS_STEP_UM;
    let lo = x.floor();
    (lo as i64, (x - lo) as f32)
}

/// Weights this close to 0 or 1 use one plane only.
const SINGLE_PLANE_WEIGHT: f32 = 1e-3;

impl GlassRenderer {
    /// A renderer for the glass pipette of a validated `config`.
    pub fn new(config: &SimConfig) -> Self {
        let diagonal = f64::from(config.camera.width_px).hypot(f64::from(config.camera.height_px));
        Self::from_optics(GlassOptics::new(config), diagonal.ceil())
    }

    /// A renderer for given constants, its planes reaching `reach_px` behind the apex (or a power
    /// of two times that when the image reaches further).
    pub fn from_optics(optics: GlassOptics, reach_px: f64) -> Self {
        let (ax, ay) = optics.axis;
        let along = ax.abs() >= ay.abs();
        Self {
            optics,
            layout: if along {
                Layout::AlongAxis
            } else {
                Layout::AcrossAxis
            },
            // An image row steps (ax, −ay) in (u, v).
            shear: if along { -ay / ax } else { 0.0 },
            plans: FftPlans::default(),
            column_spectra: HashMap::new(),
            column_spectra_samples: 0,
            column_tables: HashMap::new(),
            tip_spectra: HashMap::new(),
            tip_tables: HashMap::new(),
            planes: Vec::new(),
            reach_px: reach_px.max(1.0),
            spans: Vec::new(),
            work: Vec::new(),
            filter_u: Vec::new(),
        }
    }

    /// The constants.
    pub fn optics(&self) -> &GlassOptics {
        &self.optics
    }

    /// The spans written by the last [`GlassRenderer::draw`].
    pub fn spans(&self) -> &[RowSpan] {
        &self.spans
    }

    /// Resets the samples of the previous frame's pipette to 1.
    pub fn clear(&mut self, factor: &mut [f32], width: usize, channels: usize) {
        for s in &self.spans {
            let start = (s.y as usize * width + s.x0 as usize) * channels;
            let end = (s.y as usize * width + s.x1 as usize) * channels;
            factor[start..end].fill(1.0);
        }
        self.spans.clear();
    }

    /// The plane of an apex `step · FOCUS_STEP_UM` above focus covering at least `u_max_px`
    /// behind the apex, from the cache or computed. Planes reach `reach_px · 2^k` px behind the
    /// apex for the smallest such `k`: a plane is a function of `(step, k)` alone, whatever was
    /// drawn before, so a restored simulator draws the same bytes.
    pub fn plane(&mut self, step: i64, u_max_px: f64) -> Arc<GlassPlane> {
        let mut extent = self.reach_px;
        while extent < u_max_px {
            extent *= 2.0;
        }
        let offset = step as f64 * FOCUS_STEP_UM;
        let key = |p: &GlassPlane| p.apex_offset_um == offset && p.extent_px == extent;
        if let Some(i) = self.planes.iter().position(|p| key(p)) {
            let plane = self.planes.remove(i);
            self.planes.push(plane.clone());
            return plane;
        }
        let plane = Arc::new(self.compute_plane(offset, extent));
        if self.planes.len() >= PLANE_CACHE_CAPACITY {
            self.planes.remove(0);
        }
        self.planes.push(plane.clone());
        plane
    }

    /// Multiplies the pipette's intensity into `factor` (`width × height × channels` samples, 1
    /// where there is no pipette). Call [`GlassRenderer::clear`] first.
    pub fn draw(
        &mut self,
        pose: NeedlePose,
        factor: &mut [f32],
        width: usize,
        height: usize,
        channels: usize,
    ) {
        let (ax, ay) = self.optics.axis;
        let (nx, ny) = (-ay, ax);
        let (px, py) = pose.apex_px;
        // Farthest image point along the axis from the apex.
        let corners = [
            (0.0, 0.0),
            (width as f64, 0.0),
            (0.0, height as f64),
            (width as f64, height as f64),
        ];
        let u_max = corners
            .iter()
            .map(|&(x, y)| (x - px) * ax + (y - py) * ay)
            .fold(f64::MIN, f64::max)
            + 2.0;
        let (step, w) = bracket(pose.apex_focus_offset_um);
        let mut planes: Vec<(Arc<GlassPlane>, f32)> = Vec::with_capacity(2);
        if w < 1.0 - SINGLE_PLANE_WEIGHT {
            planes.push((self.plane(step, u_max), 1.0 - w));
        }
        if w > SINGLE_PLANE_WEIGHT {
            planes.push((self.plane(step + 1, u_max), w));
        }
        if let [(_, weight)] = planes.as_mut_slice() {
            *weight = 1.0;
        }
        // Rows: the union of the rotated rectangles of the envelope's blocks.
        let (u_lo, u_hi) = planes
            .iter()
            .map(|(p, _)| p.u_range_px())
            .fold((f64::MAX, f64::MIN), |(a, b), (c, d)| (a.min(c), b.max(d)));
        let u_hi = u_hi.min(u_max);
        let mut rects = Vec::new();
        let mut u = u_lo;
        while u < u_hi {
            let u_end = (u + ENVELOPE_BLOCK as f64).min(u_hi);
            let half = planes
                .iter()
                .map(|(p, _)| p.half_width_near(u).max(p.half_width_near(u_end - 1.0)))
                .fold(0.0f32, f32::max) as f64;
            if half > 0.0 {
                let half = half + 1.0;
                let (u_a, u_b) = (u - 1.0, u_end + 1.0);
                rects.push([
                    (px + u_a * ax + half * nx, py + u_a * ay + half * ny),
                    (px + u_b * ax + half * nx, py + u_b * ay + half * ny),
                    (px + u_b * ax - half * nx, py + u_b * ay - half * ny),
                    (px + u_a * ax - half * nx, py + u_a * ay - half * ny),
                ]);
            }
            u = u_end;
        }
        // The sampling step along a row, per block of the axis, for this frame's rows (their
        // slope across the axis is the same for all).
        let blocks = ((u_hi - u_lo) as usize / ENVELOPE_BLOCK) + 2;
        let steps: Vec<u8> = planes
            .iter()
            .map(|(plane, _)| plane.steps_from(u_lo, blocks, nx))
            .fold(vec![MAX_STEP_PX as u8; blocks], |acc, s| {
                acc.iter().zip(&s).map(|(a, b)| *a.min(b)).collect()
            });
        let ys = rects.iter().flat_map(|r| r.iter().map(|p| p.1));
        let y_lo = ys.clone().fold(f64::MAX, f64::min).floor().max(0.0);
        let y_hi = ys.fold(f64::MIN, f64::max).ceil().min(height as f64 - 1.0);
        if rects.is_empty() || y_hi < y_lo {
            return;
        }
        for y in y_lo as usize..=y_hi as usize {
            let yc = y as f64;
            let (mut x0, mut x1) = (usize::MAX, 0usize);
            for r in &rects {
                if let Some((a, b)) = crate::needle::row_interval(r, yc, width) {
                    x0 = x0.min(a);
                    x1 = x1.max(b);
                }
            }
            if x0 >= x1 {
                continue;
            }
            self.spans.push(RowSpan {
                y: y as u32,
                x0: x0 as u32,
                x1: x1 as u32,
            });
            let row = &mut factor[(y * width + x0) * channels..(y * width + x1) * channels];
            let (dx, dy) = (x0 as f64 - px, yc - py);
            let (u0, v0) = (dx * ax + dy * ay, dx * nx + dy * ny);
            let n = x1 - x0;
            // The blend of the planes at pixel k of the row.
            let at = |k: usize| -> f32 {
                let (u, v) = (u0 + k as f64 * ax, v0 + k as f64 * nx);
                planes
                    .iter()
                    .map(|(plane, weight)| weight * plane.sample(u, v))
                    .sum()
            };
            // Sampled every `step` pixels where the pattern is smooth on that scale, linear in
            // between (see `GlassPlane::step_near`).
            let (mut k, mut value_k) = (0usize, at(0));
            while k + 1 < n {
                let u = u0 + k as f64 * ax;
                let block = ((u - u_lo).max(0.0) as usize / ENVELOPE_BLOCK).min(steps.len() - 1);
                let step = usize::from(steps[block]).min(n - 1 - k);
                let value_next = at(k + step);
                let slope = (value_next - value_k) / step as f32;
                let run = &mut row[k * channels..(k + step) * channels];
                if channels == 1 {
                    for (j, s) in run.iter_mut().enumerate() {
                        *s *= value_k + slope * j as f32;
                    }
                } else {
                    for (j, pixel) in run.chunks_exact_mut(channels).enumerate() {
                        let t = value_k + slope * j as f32;
                        pixel.iter_mut().for_each(|s| *s *= t);
                    }
                }
                (k, value_k) = (k + step, value_next);
            }
            row[(n - 1) * channels..].iter_mut().for_each(|s| *s *= value_k);
        }
    }

    /// Computes the plane of an apex `offset_um` above focus, out to `u_max_px` behind it.
    fn compute_plane(&mut self, offset_um: f64, extent_px: f64) -> GlassPlane {
        let (u0_px, columns, sigma_px) = self.compute_columns(offset_um, extent_px);
        let mut plane =
            GlassPlane::from_columns(offset_um, u0_px, &columns, &sigma_px, self.layout, self.shear);
        plane.extent_px = extent_px;
        plane
    }

    /// The columns of a plane one pixel apart from the first (returned), each a profile across
    /// the axis, and the blur sigma (px) of each.
    fn compute_columns(&mut self, offset_um: f64, u_max_px: f64) -> (f64, Vec<Vec<f32>>, Vec<f64>) {
        let o = self.optics;
        let upp = o.um_per_px;
        let delta_tip = o.defocus_um(offset_um, 0.0);
        let tip_end_um = TIP_ZONE_UM + TIP_BLEND_UM;
        let patch = self.tip_patch(offset_um);
        // Ahead of the apex the pattern reaches the tip's own spread.
        let front_px = ((o.spread_um(delta_tip) + GUARD_UM) / upp).ceil();
        let u0_px = -front_px;
        // Past the extent by the coarsest level's step twice, so the last grid column of every
        // stretch serving up to the extent is a real one.
        let u_end_px = u_max_px.max(tip_end_um / upp + 2.0).ceil() + (2usize << (LEVELS - 1)) as f64;
        let n_columns = (u_end_px - u0_px) as usize + 2;
        // Without a 2-D tip (far from focus) the 1-D shank would end abruptly at the apex:
        // soften it over the blur the tip's own spread gives.
        let fade_sigma_px = 0.5 * o.spread_um(delta_tip) / upp;
        let mut columns = Vec::with_capacity(n_columns);
        let mut sigma_px = Vec::with_capacity(n_columns);
        // The 1-D profiles of the sparse columns bracketing the current one.
        let mut sparse: Option<(usize, Vec<f32>, Vec<f32>)> = None;
        for c in 0..n_columns {
            let u_px = u0_px + c as f64;
            let u_um = u_px * upp;
            // The 2-D weight: 1 up to the tip zone's end, fading to 0 over the blend.
            let w2 = if patch.is_some() {
                (1.0 - (u_um - TIP_ZONE_UM) / TIP_BLEND_UM).clamp(0.0, 1.0) as f32
            } else {
                0.0
            };
            let profile_1d = if w2 < 1.0 && u_px >= 0.0 {
                let k = sparse_column_before(u_px);
                sparse = match sparse.take() {
                    Some(s) if s.0 == k => Some(s),
                    Some((k_old, _, b)) if k_old + 1 == k => Some((k, b, self.column_1d(k + 1, offset_um))),
                    _ => Some((k, self.column_1d(k, offset_um), self.column_1d(k + 1, offset_um))),
                };
                sparse.as_ref().map(|(k, a, b)| {
                    let (ua, ub) = (sparse_column_u_px(*k), sparse_column_u_px(*k + 1));
                    lerp_profiles(a, b, ((u_px - ua) / (ub - ua)) as f32)
                })
            } else {
                None
            };
            let mut samples: Vec<f32> = match (&patch, profile_1d) {
                (Some(t), one_d) if w2 > 0.0 => {
                    let half = one_d.as_ref().map_or(t.nv / 2, |p| (p.len() / 2).max(t.nv / 2));
                    let two_d = t.column(u_px as i64, half);
                    match (two_d, one_d) {
                        (Some(two_d), Some(p)) => {
                            let ones = std::iter::repeat(1.0f32);
                            let pad = half - p.len() / 2;
                            let one_d = ones
                                .clone()
                                .take(pad)
                                .chain(p.iter().copied())
                                .chain(ones.take(pad));
                            two_d.zip(one_d).map(|(a, b)| w2 * a + (1.0 - w2) * b).collect()
                        }
                        (Some(two_d), None) => two_d.collect(),
                        (None, Some(p)) => p,
                        (None, None) => Vec::new(),
                    }
                }
                (_, Some(p)) => p,
                (_, None) => Vec::new(),
            };
            if patch.is_none() && u_px >= 0.0 && !samples.is_empty() {
                let fade =
                    (0.5 * (1.0 + erf(u_px / (fade_sigma_px * std::f64::consts::SQRT_2).max(1e-6)))) as f32;
                for s in &mut samples {
                    *s = 1.0 + fade * (*s - 1.0);
                }
            }
            columns.push(trim(samples));
            // The finest detail: the condenser's blur with the pixel's box; in the 2-D zone and
            // ahead of the apex none is assumed (the tip's rings are as sharp as the optics).
            sigma_px.push(if w2 > 0.0 || u_px < 0.0 {
                0.0
            } else {
                o.blur_sigma_um(o.defocus_um(offset_um, u_um)) / upp
            });
        }
        (u0_px, columns, sigma_px)
    }

    /// Intensity across the shank at sparse column `k` for an apex `offset_um` above focus:
    /// samples `V_STEP_PX` apart centred on the axis (odd count).
    fn column_1d(&mut self, k: usize, offset_um: f64) -> Vec<f32> {
        let o = self.optics;
        let upp = o.um_per_px;
        let u_um = sparse_column_u_px(k) * upp;
        let delta = o.defocus_um(offset_um, u_um);
        let outer = o.outer_radius_um(u_um / o.elevation_cos);
        let sigma = o.blur_sigma_um(delta);
        let fine_um = V_STEP_PX * upp;
        let u_px = sparse_column_u_px(k);
        let shear_um = self.shear * u_px * upp;
        let width_um = 2.0 * (outer + o.spread_um(delta) + GUARD_UM + shear_um.abs());
        // Once the condenser has blurred away what a pixel would resolve, the field is computed
        // on a one-pixel grid and the intensity brought back to half a pixel exactly, by
        // zero-padding its spectrum.
        let coarse = sigma >= upp;
        // Powers of two: few lengths, so the object spectra cached per column are reused
        // across focus offsets.
        let pow2 = |samples: f64, min: usize, max: usize| {
            (samples.ceil() as usize).next_power_of_two().clamp(min, max)
        };
        let (n, pitch_um, n_out) = if coarse {
            let n = pow2(width_um / upp, MIN_COLUMN_FFT / 2, MAX_COLUMN_FFT / 2);
            (n, upp, 2 * n)
        } else {
            let n = pow2(width_um / fine_um, MIN_COLUMN_FFT, MAX_COLUMN_FFT);
            (n, fine_um, n)
        };
        let spectrum = self.column_spectrum(k, n, coarse);
        let table = self.column_table(n, coarse);
        let scale = 1.0 / n as f32;
        let phase_per_kz = (std::f64::consts::TAU * delta) as f32;
        self.work.clear();
        self.work.resize(n, Complex32::new(0.0, 0.0));
        for &i in &table.active {
            let i = i as usize;
            let (sin, cos) = (phase_per_kz * table.kz[i]).sin_cos();
            self.work[i] = spectrum[i] * Complex32::new(cos, sin) * (scale * table.pupil[i]);
        }
        self.plans.rows(&mut self.work, n, false);
        for c in self.work.iter_mut() {
            *c = Complex32::new(c.norm_sqr(), 0.0);
        }
        self.plans.rows(&mut self.work, n, true);
        let (ax, ay) = o.axis;
        let (shift_x, shift_y) = o.tilt_shift_um(delta);
        // Only the tilt across the shank moves a pattern that is uniform along it.
        // The sheared coordinate w = v − shear·u moves the pattern by −shear·u in it.
        let shift_v = -shift_x * ay + shift_y * ax - shear_um;
        // Zero-padding keeps the 1/n of the inverse transform of the unpadded length.
        let mut filter = std::mem::take(&mut self.filter_u);
        intensity_filter(
            n,
            pitch_um,
            sigma,
            shift_v,
            1.0 / n as f32,
            &table.box_u,
            &mut filter,
        );
        for (c, g) in self.work.iter_mut().zip(&filter) {
            *c *= g;
        }
        self.filter_u = filter;
        if coarse {
            // Zero-pad: positive frequencies stay at the start, negative ones move to the end,
            // the Nyquist bin is split between the two.
            let mut padded = vec![Complex32::new(0.0, 0.0); n_out];
            let half = n / 2;
            padded[..half].copy_from_slice(&self.work[..half]);
            padded[n_out - half + 1..].copy_from_slice(&self.work[half + 1..]);
            padded[half] = self.work[half] * 0.5;
            padded[n_out - half] = self.work[half] * 0.5;
            self.work = padded;
        }
        self.plans.rows(&mut self.work, n_out, false);
        // Sample n_out/2 is v = 0 (the object was laid out that way).
        let half = n_out / 2 - 1;
        (n_out / 2 - half..=n_out / 2 + half)
            .map(|j| self.work[j].re)
            .collect()
    }

    /// The object spectrum of sparse column `k` on an `n`-bin grid (cached: it does not depend
    /// on focus).
    fn column_spectrum(&mut self, k: usize, n: usize, coarse: bool) -> Arc<Vec<Complex32>> {
        if let Some(s) = self.column_spectra.get(&(k, n, coarse)) {
            return s.clone();
        }
        let o = self.optics;
        let pitch_um = o.um_per_px * if coarse { 1.0 } else { V_STEP_PX };
        let u_um = sparse_column_u_px(k) * o.um_per_px;
        let mut field: Vec<Complex32> = (0..n)
            .map(|j| o.cell_transmission(u_um, (j as f64 - (n / 2) as f64) * pitch_um, 0.0, pitch_um))
            .collect();
        self.plans.rows(&mut field, n, true);
        let field = Arc::new(field);
        self.column_spectra_samples += n;
        if self.column_spectra_samples > COLUMN_SPECTRA_BUDGET {
            // Any entry can go: they are recomputed identically when needed again.
            self.column_spectra.clear();
            self.column_spectra_samples = n;
        }
        self.column_spectra.insert((k, n, coarse), field.clone());
        field
    }

    /// Axial frequencies and pupil of an `n`-bin 1-D grid.
    fn column_table(&mut self, n: usize, coarse: bool) -> Arc<SpectralTable> {
        let o = self.optics;
        self.column_tables
            .entry((n, coarse))
            .or_insert_with(|| {
                let pitch_um = o.um_per_px * if coarse { 1.0 } else { V_STEP_PX };
                Arc::new(SpectralTable::new(
                    &o,
                    (0..n).map(|i| frequency(i, n, pitch_um).powi(2)),
                    box_filter(n, pitch_um, o.um_per_px),
                    Vec::new(),
                ))
            })
            .clone()
    }

    /// The 2-D intensity around the apex (see the module docs), or None when the tip is too far
    /// from focus for the largest window.
    fn tip_patch(&mut self, offset_um: f64) -> Option<TipPatch> {
        let o = self.optics;
        let upp = o.um_per_px;
        let fine_um = V_STEP_PX * upp;
        let tip_end_um = TIP_ZONE_UM + TIP_BLEND_UM;
        // One pixel past the zone, so the last column used is bracketed too.
        let delta_a = o.defocus_um(offset_um, 0.0);
        let delta_b = o.defocus_um(offset_um, tip_end_um + 2.0 * upp);
        let spread_a = o.spread_um(delta_a) + GUARD_UM;
        let spread_b = o.spread_um(delta_a).max(o.spread_um(delta_b)) + GUARD_UM;
        // Window along the axis: the tip's spread ahead of the apex; the zone and glass behind it
        // for the zone's own spread; the glass fading out (a cut end would diffract like a second
        // tip); clear space for that fade's own spread, so it reaches neither back into the zone
        // nor, wrapping round, into the front. Lengths are rounded up to whole blocks so that
        // nearby focus offsets share the window (and its cached spectrum).
        let block = |px: f64| (px / TIP_WINDOW_BLOCK_PX as f64).ceil() as usize * TIP_WINDOW_BLOCK_PX;
        let front = block(spread_a / upp);
        let glass = block((tip_end_um + spread_b) / upp);
        let fade = block(0.5 * spread_b / upp);
        let clear = block(spread_b / upp);
        let nu = fft_len((front + glass + fade + clear) as f64, 64, usize::MAX);
        let outer_end = o.outer_radius_um((glass + fade) as f64 * upp / o.elevation_cos);
        let shear_um = self.shear.abs() * nu as f64 * upp;
        let nv = fft_len(
            2.0 * block((outer_end + spread_b + shear_um) / fine_um) as f64,
            128,
            usize::MAX,
        );
        if nu > MAX_TIP_WINDOW || nv > 2 * MAX_TIP_WINDOW {
            return None;
        }
        let window = TipWindow {
            nu,
            nv,
            front,
            glass,
            fade,
        };
        let (spectrum, table) = self.tip_spectrum(window);
        let u0_px = -(front as i64);
        // The ladder of defocus values spanning the tip zone.
        let (d_lo, d_hi) = (delta_a.min(delta_b), delta_a.max(delta_b));
        let steps = ((d_hi - d_lo) / SLAB_STEP_UM).ceil().max(1.0) as usize;
        let d_step = (d_hi - d_lo) / steps as f64;
        // Each column's weight per slab, linear in Δ (columns ahead of the apex share the apex's;
        // those past the zone, used only through the blur below, the last slab's).
        let column_delta: Vec<f64> = (0..nu)
            .map(|i| {
                o.defocus_um(offset_um, (u0_px + i as i64) as f64 * upp)
                    .clamp(d_lo, d_hi)
            })
            .collect();
        let weight = |slab: usize, i: usize| {
            if d_step <= 0.0 {
                return if slab == 0 { 1.0f32 } else { 0.0 };
            }
            let x = (column_delta[i] - (d_lo + slab as f64 * d_step)).abs() / d_step;
            (1.0 - x).max(0.0) as f32
        };
        // H for the first slab, and the factor from one slab to the next (a recurrence: no
        // transcendental per bin and slab).
        let tau = std::f64::consts::TAU as f32;
        let mut transfer: Vec<Complex32> = table
            .active
            .iter()
            .map(|&i| {
                Complex32::from_polar(table.pupil[i as usize], tau * d_lo as f32 * table.kz[i as usize])
            })
            .collect();
        let step_factor: Vec<Complex32> = table
            .active
            .iter()
            .map(|&i| Complex32::from_polar(1.0, tau * d_step as f32 * table.kz[i as usize]))
            .collect();
        let scale = 1.0 / (nu * nv) as f32;
        let mut intensity = vec![Complex32::new(0.0, 0.0); nu * nv];
        for slab in 0..=steps {
            if slab > 0 {
                for (h, s) in transfer.iter_mut().zip(&step_factor) {
                    *h *= s;
                }
            }
            let weights: Vec<f32> = (0..nu).map(|i| weight(slab, i)).collect();
            if weights.iter().all(|&w| w == 0.0) {
                continue;
            }
            self.work.clear();
            self.work.resize(nu * nv, Complex32::new(0.0, 0.0));
            for (&i, h) in table.active.iter().zip(&transfer) {
                self.work[i as usize] = spectrum[i as usize] * h * scale;
            }
            self.plans.grid(&mut self.work, nu, nv, false);
            for (row_out, row_in) in intensity.chunks_exact_mut(nu).zip(self.work.chunks_exact(nu)) {
                for ((acc, e), &w) in row_out.iter_mut().zip(row_in).zip(&weights) {
                    acc.re += w * e.norm_sqr();
                }
            }
        }
        // The condenser's blur, the illumination tilt's shift and the pixel's box, once for the
        // zone at its mean defocus: across the zone they vary by a fraction of a pixel.
        let d_mean = 0.5 * (d_lo + d_hi);
        let sigma = o.blur_sigma_um(d_mean);
        let (sx, sy) = o.tilt_shift_um(d_mean);
        let (ax, ay) = o.axis;
        let (su, sv) = (sx * ax + sy * ay, -sx * ay + sy * ax);
        self.plans.grid(&mut intensity, nu, nv, true);
        let (mut filter_u, mut filter_v) = (Vec::new(), Vec::new());
        intensity_filter(nu, upp, sigma, su, scale, &table.box_u, &mut filter_u);
        intensity_filter(nv, fine_um, sigma, sv, 1.0, &table.box_v, &mut filter_v);
        for (row, gv) in intensity.chunks_exact_mut(nu).zip(&filter_v) {
            for (c, gu) in row.iter_mut().zip(&filter_u) {
                *c *= gu * gv;
            }
        }
        // Back to space along u, then, column by column, along v with the shear's shift (the
        // sheared coordinate w = v − shear·u, exactly, by the Fourier shift theorem).
        self.plans.rows(&mut intensity, nu, false);
        let mut t = std::mem::take(&mut self.plans.transposed);
        t.resize(nu * nv, Complex32::new(0.0, 0.0));
        transpose(&intensity, &mut t, nu, nv);
        if self.shear != 0.0 {
            for (i, column) in t.chunks_exact_mut(nv).enumerate() {
                // w = v − shear·u: the column's pattern moves by −shear·u, a phase ramp
                // e^{+i2π f shear u} over its bins (positive frequencies up to Nyquist, then the
                // negative ones), built by recurrence. Only the real part is kept afterwards.
                let shift_um = self.shear * (u0_px + i as i64) as f64 * upp;
                let turn = Complex32::from_polar(
                    1.0,
                    (std::f64::consts::TAU * shift_um / (nv as f64 * fine_um)) as f32,
                );
                let (positive, negative) = column.split_at_mut(nv / 2 + 1);
                let mut phase = Complex32::new(1.0, 0.0);
                for c in positive.iter_mut() {
                    *c *= phase;
                    phase *= turn;
                }
                let mut phase = turn.conj();
                for c in negative.iter_mut().rev() {
                    *c *= phase;
                    phase *= turn.conj();
                }
            }
        }
        self.plans.rows(&mut t, nv, false);
        transpose(&t, &mut intensity, nv, nu);
        self.plans.transposed = t;
        Some(TipPatch {
            data: intensity.iter().map(|c| c.re).collect(),
            nu,
            nv,
            u0_px,
        })
    }

    /// The 2-D object spectrum of a tip window and its per-bin table, cached: neither depends
    /// on focus.
    fn tip_spectrum(&mut self, window: TipWindow) -> (Arc<Vec<Complex32>>, Arc<SpectralTable>) {
        let TipWindow {
            nu,
            nv,
            front,
            glass,
            fade,
        } = window;
        let o = self.optics;
        let upp = o.um_per_px;
        let fine_um = V_STEP_PX * upp;
        let table = self
            .tip_tables
            .entry((nu, nv))
            .or_insert_with(|| {
                Arc::new(SpectralTable::new(
                    &o,
                    (0..nu * nv).map(|idx| {
                        let (fu, fv) = (frequency(idx % nu, nu, upp), frequency(idx / nu, nv, fine_um));
                        fu * fu + fv * fv
                    }),
                    box_filter(nu, upp, upp),
                    box_filter(nv, fine_um, upp),
                ))
            })
            .clone();
        if let Some(s) = self.tip_spectra.get(&window) {
            return (s.clone(), table);
        }
        let one = Complex32::new(1.0, 0.0);
        let mut field = vec![one; nu * nv];
        for j in 0..nv {
            let v_um = (j as f64 - (nv / 2) as f64) * fine_um;
            for i in front..(front + glass + fade).min(nu) {
                let u_px = i - front;
                // The apex face halves the cell centred on it: its glass half is sub-sampled.
                let t = if u_px == 0 {
                    o.cell_transmission(0.25 * upp, v_um, 0.5 * upp, fine_um)
                } else {
                    o.cell_transmission(u_px as f64 * upp, v_um, upp, fine_um)
                };
                // Past the glass's length its deviation fades out by a raised cosine.
                let keep = if u_px == 0 {
                    0.5
                } else if u_px < glass {
                    1.0
                } else {
                    0.5 * (1.0 + (std::f64::consts::PI * (u_px - glass) as f64 / fade as f64).cos()) as f32
                };
                field[j * nu + i] = one + (t - one) * keep;
            }
        }
        self.plans.grid(&mut field, nu, nv, true);
        let field = Arc::new(field);
        if self.tip_spectra.len() >= TIP_SPECTRA_CAPACITY {
            // Any entry can go: they are recomputed identically when needed again.
            self.tip_spectra.clear();
        }
        self.tip_spectra.insert(window, field.clone());
        (field, table)
    }
}

/// The image of a small absorbing, phase-delaying disc (a dust mote) `delta_um` out of focus:
/// `n × n` px (returned), centred on pixel `(n/2, n/2)`, background 1; the same optics as the
/// pipette (thin element, angular spectrum, pupil, condenser blur, pixel box).
pub(crate) fn defocused_mote(
    optics: &GlassOptics,
    diameter_um: f64,
    density: f64,
    delta_um: f64,
) -> (Vec<f32>, usize) {
    let upp = optics.um_per_px;
    let n = fft_len(
        2.0 * (optics.spread_um(delta_um) + diameter_um + GUARD_UM) / upp,
        32,
        2048,
    );
    // The disc, area-sampled on 4×4 sub-samples per pixel: amplitude 10^(−density/2) (optical
    // density is of intensity) and a delay of `density` rad.
    let inside = Complex32::from_polar(10f32.powf(-0.5 * density as f32), density as f32);
    let one = Complex32::new(1.0, 0.0);
    let radius2 = (0.5 * diameter_um / upp).powi(2);
    let centre = (n / 2) as f64;
    const SUB: usize = 4;
    let mut field: Vec<Complex32> = (0..n * n)
        .map(|idx| {
            let (x, y) = ((idx % n) as f64 - centre, (idx / n) as f64 - centre);
            if x * x + y * y > radius2 + 2.0 * radius2.sqrt() + 2.0 {
                return one;
            }
            let covered = (0..SUB * SUB)
                .filter(|q| {
                    let (sx, sy) = (
                        x + ((q % SUB) as f64 + 0.5) / SUB as f64 - 0.5,
                        y + ((q / SUB) as f64 + 0.5) / SUB as f64 - 0.5,
                    );
                    sx * sx + sy * sy <= radius2
                })
                .count() as f32
                / (SUB * SUB) as f32;
            one + (inside - one) * covered
        })
        .collect();
    let mut plans = FftPlans::default();
    plans.grid(&mut field, n, n, true);
    let scale = 1.0 / (n * n) as f32;
    let tau = std::f64::consts::TAU;
    for (idx, c) in field.iter_mut().enumerate() {
        let (fu, fv) = (frequency(idx % n, n, upp), frequency(idx / n, n, upp));
        let (kz, pupil) = optics.axial_frequency_and_pupil(fu * fu + fv * fv);
        *c *= Complex32::from_polar(scale * pupil, (tau * delta_um) as f32 * kz);
    }
    plans.grid(&mut field, n, n, false);
    for c in field.iter_mut() {
        *c = Complex32::new(c.norm_sqr(), 0.0);
    }
    plans.grid(&mut field, n, n, true);
    let sigma = optics.blur_sigma_um(delta_um);
    let boxes = box_filter(n, upp, upp);
    let (mut fu, mut fv) = (Vec::new(), Vec::new());
    intensity_filter(n, upp, sigma, 0.0, scale, &boxes, &mut fu);
    intensity_filter(n, upp, sigma, 0.0, 1.0, &boxes, &mut fv);
    for (row, gv) in field.chunks_exact_mut(n).zip(&fv) {
        for (c, gu) in row.iter_mut().zip(&fu) {
            *c *= gu * gv;
        }
    }
    plans.grid(&mut field, n, n, false);
    (field.iter().map(|c| c.re).collect(), n)
}

/// A profile centred on the axis cut to where it deviates from the background by more than
/// [`DEVIATION_FLOOR`] (symmetrically; empty if nowhere).
fn trim(samples: Vec<f32>) -> Vec<f32> {
    let half = samples.len() / 2;
    let reach = samples
        .iter()
        .enumerate()
        .filter(|(_, s)| (**s - 1.0).abs() > DEVIATION_FLOOR)
        .map(|(j, _)| j.abs_diff(half))
        .max();
    match reach {
        Some(r) => {
            let r = (r + 1).min(half);
            samples[half - r..=half + r].to_vec()
        }
        None => Vec::new(),
    }
}

/// The error function (Abramowitz & Stegun 7.1.26, |error| < 1.5e-7).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let poly = ((((1.061_405_429 * t - 1.453_152_027) * t + 1.421_413_741) * t - 0.284_496_736) * t
        + 0.254_829_592)
        * t;
    let y = 1.0 - poly * (-x * x).exp();
    if x >= 0.0 {
        y
    } else {
        -y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Scene;

    fn renderer() -> GlassRenderer {
        GlassRenderer::new(&SimConfig::for_scene(Scene::Pipette))
    }

    #[test]
    fn tube_chord_is_the_wall_crossed() {
        let (t, slope) = tube_chord(2.0, 1.0, 0.0);
        assert!((t - 2.0).abs() < 1e-12 && slope == 0.0);
        // Between the radii only the outer circle's chord: 2·√(R² − v²).
        let (t, slope) = tube_chord(2.0, 1.0, 1.5);
        assert!((t - 2.0 * (4.0f64 - 2.25).sqrt()).abs() < 1e-12);
        assert!(slope < 0.0);
        assert_eq!(tube_chord(2.0, 1.0, 2.5), (0.0, 0.0));
        // Inside the lumen the glass thickens away from the axis.
        assert!(tube_chord(2.0, 1.0, 0.5).0 > tube_chord(2.0, 1.0, 0.0).0);
    }

    #[test]
    fn soft_pupil_rolls_off_over_the_condenser_band() {
        assert_eq!(soft_pupil(0.5, 1.0, 0.1), 1.0);
        assert!((soft_pupil(1.0, 1.0, 0.1) - 0.5).abs() < 1e-12);
        assert_eq!(soft_pupil(1.2, 1.0, 0.1), 0.0);
        assert_eq!(soft_pupil(1.0, 1.0, 0.0), 1.0);
        assert_eq!(soft_pupil(1.01, 1.0, 0.0), 0.0);
    }

    #[test]
    fn fft_lengths_are_even_and_5_smooth() {
        for n in [1.0, 63.0, 130.0, 1000.0, 4097.0] {
            let m = fft_len(n, 2, usize::MAX);
            assert!(
                m as f64 >= n && m.is_multiple_of(2) && is_5_smooth(m),
                "{n} -> {m}"
            );
            assert!((m as f64) < 1.25 * n + 2.0, "{n} -> {m}");
        }
    }

    #[test]
    fn sparse_columns_are_increasing_and_found_again() {
        let mut last = -1.0;
        for k in 0..3000 {
            let u = sparse_column_u_px(k);
            assert!(u > last, "{k}");
            assert_eq!(sparse_column_before(u), k);
            assert_eq!(sparse_column_before(u + 0.5), k);
            last = u;
        }
        assert_eq!(sparse_column_u_px(SPARSE_FIRST_RUN), SPARSE_FIRST_RUN as f64);
        assert_eq!(
            sparse_column_u_px(SPARSE_FIRST_RUN + 1),
            SPARSE_FIRST_RUN as f64 + 2.0
        );
    }

    #[test]
    fn defocus_sign_follows_the_light() {
        let mut c = SimConfig::for_scene(Scene::Pipette);
        c.optics.upright = false;
        let inverted = GlassOptics::new(&c);
        c.optics.upright = true;
        let upright = GlassOptics::new(&c);
        // Apex 2 µm above focus; 10 µm up the shank it is higher still.
        assert!(inverted.defocus_um(2.0, 10.0) > inverted.defocus_um(2.0, 0.0));
        assert_eq!(inverted.defocus_um(2.0, 0.0), 2.0);
        assert_eq!(upright.defocus_um(2.0, 10.0), -inverted.defocus_um(2.0, 10.0));
        // Ahead of the apex there is no glass: its defocus is the apex's.
        assert_eq!(inverted.defocus_um(2.0, -5.0), 2.0);
    }

    #[test]
    fn glass_matched_to_the_medium_is_invisible() {
        let mut c = SimConfig::for_scene(Scene::Pipette);
        c.needle.glass_refractive_index = c.optics.medium_refractive_index;
        let mut r = GlassRenderer::new(&c);
        for step in [-20, 0, 7] {
            let plane = r.plane(step, 300.0);
            let worst = (0..200)
                .flat_map(|u| (-60..60).map(move |v| (u as f64 - 20.0, v as f64 * 0.5)))
                .map(|(u, v)| (plane.sample(u, v) - 1.0).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-4, "step {step}: {worst}");
        }
    }

    #[test]
    fn pipette_is_dark_cone_with_bright_lumen_and_nothing_ahead_of_a_tip_in_focus() {
        let mut r = renderer();
        let plane = r.plane(0, 400.0);
        let upp = r.optics().um_per_px;
        let u = 20.0 / upp; // 20 µm behind the apex
        let outer_px = r.optics().outer_radius_um(20.0 / r.optics().elevation_cos) / upp;
        let lumen = plane.sample(u, 0.0);
        let wall = (1..(outer_px as i32))
            .map(|v| plane.sample(u, f64::from(v)))
            .fold(f32::MAX, f32::min);
        assert!(lumen > 1.2, "lumen {lumen}");
        assert!(wall < 0.5, "wall {wall}");
        // Well ahead of the apex: background.
        assert!((plane.sample(-40.0, 0.0) - 1.0).abs() < 0.01);
        // Far to the side: background.
        assert!((plane.sample(u, 150.0) - 1.0).abs() < 0.01);
    }

    #[test]
    fn the_2d_tip_and_the_1d_shank_agree_where_they_are_blended() {
        let mut r = renderer();
        let upp = r.optics().um_per_px;
        for offset in [-4.0, 0.0, 4.0] {
            let patch = r.tip_patch(offset).unwrap();
            let u_px = (TIP_ZONE_UM / upp).round() as i64;
            let k = sparse_column_before(u_px as f64);
            assert_eq!(sparse_column_u_px(k), u_px as f64);
            let one_d = r.column_1d(k, offset);
            let half = one_d.len() / 2;
            let two_d: Vec<f32> = patch.column(u_px, half).unwrap().collect();
            let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
            let (ma, mb) = (mean(&one_d), mean(&two_d));
            let cov: f32 = one_d.iter().zip(&two_d).map(|(a, b)| (a - ma) * (b - mb)).sum();
            let va: f32 = one_d.iter().map(|a| (a - ma).powi(2)).sum();
            let vb: f32 = two_d.iter().map(|b| (b - mb).powi(2)).sum();
            let corr = cov / (va * vb).sqrt();
            assert!(corr > 0.95, "offset {offset}: correlation {corr}");
        }
    }

    #[test]
    fn coarse_levels_follow_the_finest_samples_where_the_pattern_is_smooth() {
        let mut r = renderer();
        for offset in [-6.0, 0.0, 5.0] {
            let (u0, columns, sigma) = r.compute_columns(offset, 700.0);
            let zeros = vec![0.0; sigma.len()];
            let fine = GlassPlane::from_columns(offset, u0, &columns, &zeros, r.layout, r.shear);
            let mixed = GlassPlane::from_columns(offset, u0, &columns, &sigma, r.layout, r.shear);
            assert!(
                mixed.stretches.iter().any(|s| s.level > 0),
                "offset {offset}: no coarse level"
            );
            assert!(mixed.sample_count() < fine.sample_count() / 2);
            let mut worst = 0.0f32;
            for k in 0..20_000 {
                // A deterministic scatter over the plane.
                let u = u0 + (k as f64 * 0.618_034 % 1.0) * (columns.len() - 2) as f64;
                let v = ((k as f64 * 0.414_214 % 1.0) - 0.5) * 600.0;
                worst = worst.max((fine.sample(u, v) - mixed.sample(u, v)).abs());
            }
            assert!(worst < 0.03, "offset {offset}: {worst}");
        }
    }

    #[test]
    fn the_sheared_layout_draws_the_same_pattern() {
        let mut c = SimConfig::for_scene(Scene::Pipette);
        c.needle.azimuth_deg = -20.0;
        let mut sheared = GlassRenderer::new(&c);
        assert!(sheared.shear.abs() > 0.3);
        let mut plain = GlassRenderer::new(&c);
        plain.shear = 0.0;
        for step in [-15, 0, 10] {
            let (a, b) = (sheared.plane(step, 600.0), plain.plane(step, 600.0));
            let mut differences: Vec<f32> = (0..20_000)
                .map(|k| {
                    let u = (k as f64 * 0.618_034 % 1.0) * 600.0 - 20.0;
                    let v = ((k as f64 * 0.414_214 % 1.0) - 0.5) * 300.0;
                    (a.sample(u, v) - b.sample(u, v)).abs()
                })
                .collect();
            differences.sort_by(f32::total_cmp);
            // Both are bilinear interpolations of the same samples' pattern on grids half a
            // pixel fine: they differ by the interpolation's own error, at the finest fringes.
            let (p99, worst) = (
                differences[differences.len() * 99 / 100],
                differences[differences.len() - 1],
            );
            eprintln!("step {step}: 99th percentile {p99}, worst {worst}");
            assert!(
                p99 < 0.01 && worst < 0.06,
                "step {step}: 99th percentile {p99}, worst {worst}"
            );
        }
    }

    #[test]
    fn planes_are_reproducible_whatever_was_computed_before() {
        let mut a = renderer();
        let mut b = renderer();
        let _ = b.plane(-30, 500.0);
        let _ = b.plane(11, 200.0);
        let (pa, pb) = (a.plane(4, 300.0), b.plane(4, 300.0));
        for k in 0..5000 {
            let (u, v) = (k as f64 * 0.07 - 20.0, (k % 97) as f64 - 48.0);
            assert_eq!(pa.sample(u, v).to_bits(), pb.sample(u, v).to_bits());
        }
    }
}
