//! The camera sensor: expected photo-electrons → shot and read noise → digital numbers.
//!
//! Noise is drawn for every sample of every frame, so it must be cheap: eight xorshift32
//! generators run in lock-step (the loop vectorises), and each standard-normal draw is the sum
//! of the four bytes of one 32-bit word, centred and scaled (Irwin–Hall with n = 4: variance
//! and mean exact, tails bounded at ±3.5σ). For a camera simulator that is a fair trade: the
//! noise has the right level and spectrum, with slightly light tails.

use crate::config::CameraConfig;
use crate::rng::SimRng;

/// Lanes of the vectorised generator.
const LANES: usize = 8;
/// Sum of four uniform bytes: mean 4 × 127.5, standard deviation sqrt(4 × (256² − 1) / 12).
const BYTE_SUM_MEAN: f32 = 510.0;
const BYTE_SUM_INV_SD: f32 = 1.0 / 147.800_54;

/// Sum of the four bytes of `x`: two 16-bit partial sums at once, then their sum.
#[inline(always)]
fn byte_sum(x: u32) -> u32 {
    let pairs = (x & 0x00FF_00FF) + ((x >> 8) & 0x00FF_00FF);
    (pairs & 0xFFFF) + (pairs >> 16)
}

/// Eight xorshift32 generators in lock-step; state saves and restores exactly.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct NoiseLanes {
    state: [u32; LANES],
}

impl NoiseLanes {
    /// Seeds the lanes from the simulator's generator (never zero, which xorshift cannot leave).
    pub fn new(rng: &mut SimRng) -> Self {
        let mut state = [0u32; LANES];
        for s in &mut state {
            *s = (rng.next_u64() >> 32) as u32 | 1;
        }
        Self { state }
    }

    /// Fills `out` with approximately standard-normal samples.
    pub fn fill_normal(&mut self, out: &mut [f32]) {
        let mut st = self.state;
        let mut chunks = out.chunks_exact_mut(LANES);
        for chunk in &mut chunks {
            for (o, s) in chunk.iter_mut().zip(st.iter_mut()) {
                let mut x = *s;
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                *s = x;
                let bytes = byte_sum(x);
                *o = (bytes as f32 - BYTE_SUM_MEAN) * BYTE_SUM_INV_SD;
            }
        }
        for (o, s) in chunks.into_remainder().iter_mut().zip(st.iter_mut()) {
            let mut x = *s;
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            *s = x;
            let bytes = byte_sum(x);
            *o = (bytes as f32 - BYTE_SUM_MEAN) * BYTE_SUM_INV_SD;
        }
        self.state = st;
    }
}

/// Constants of the read-out, precomputed from the camera config.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Readout {
    /// Read noise variance, electrons².
    pub read_variance: f32,
    /// Saturation, electrons.
    pub full_well: f32,
    /// Digital numbers per electron.
    pub gain: f32,
    /// Black level, digital numbers.
    pub black_level: f32,
    /// Largest digital number.
    pub max_dn: f32,
}

impl Readout {
    /// From a validated camera config.
    pub fn new(c: &CameraConfig) -> Self {
        let max_dn = ((1u32 << c.bit_depth) - 1) as f32;
        let black_level = (c.black_level_fraction as f32 * max_dn).round();
        Self {
            read_variance: (c.read_noise_electrons * c.read_noise_electrons) as f32,
            full_well: c.full_well_electrons as f32,
            gain: (max_dn - black_level) / c.full_well_electrons as f32,
            black_level,
            max_dn,
        }
    }

    /// Digital number (unrounded, within `[0, max_dn]`) of a sample from its expected electrons
    /// and a standard-normal draw.
    #[inline(always)]
    pub fn digitise(&self, electrons: f32, normal: f32) -> f32 {
        let e = electrons.max(0.0);
        let noisy = e + (e + self.read_variance).sqrt() * normal;
        (self.black_level + noisy.min(self.full_well) * self.gain).clamp(0.0, self.max_dn)
    }
}

/// Adding 2²³ leaves round(x) in the low mantissa bits for 0 ≤ x < 2²³: a rounding conversion
/// that vectorises, where a saturating `as u8` does not.
const ROUND_MAGIC: f32 = 8_388_608.0;

/// Rounds a value in `[0, 65535]` to the nearest integer (ties to even).
#[inline(always)]
fn round_to_int(x: f32) -> u32 {
    (x + ROUND_MAGIC).to_bits() & 0xFFFF
}

/// An output sample type.
pub trait Sample: Copy {
    /// From a rounded digital number that fits the type's range.
    fn from_dn(dn: u32) -> Self;
}

impl Sample for u8 {
    #[inline(always)]
    fn from_dn(dn: u32) -> Self {
        dn as u8
    }
}

impl Sample for u16 {
    #[inline(always)]
    fn from_dn(dn: u32) -> Self {
        dn as u16
    }
}

#[inline]
fn digitise_plain<S: Sample>(readout: &Readout, base: &[f32], noise: &[f32], out: &mut [S]) {
    for ((o, &b), &n) in out.iter_mut().zip(base).zip(noise) {
        *o = S::from_dn(round_to_int(readout.digitise(b, n)));
    }
}

#[inline]
fn digitise_scaled<S: Sample>(readout: &Readout, base: &[f32], factor: &[f32], noise: &[f32], out: &mut [S]) {
    for (((o, &b), &f), &n) in out.iter_mut().zip(base).zip(factor).zip(noise) {
        *o = S::from_dn(round_to_int(readout.digitise(b * f, n)));
    }
}

/// Writes one row of samples: expected electrons `base`, times `factor` within `scaled`
/// (sample indices of the row where the needle is; elsewhere the factor is 1 and not read,
/// which saves a third of the memory traffic), plus noise.
pub fn digitise_row<S: Sample>(
    readout: &Readout,
    base: &[f32],
    factor: &[f32],
    scaled: Option<std::ops::Range<usize>>,
    noise: &[f32],
    out: &mut [S],
) {
    match scaled {
        None => digitise_plain(readout, base, noise, out),
        Some(r) => {
            let (a, b) = (r.start.min(out.len()), r.end.min(out.len()));
            digitise_plain(readout, &base[..a], &noise[..a], &mut out[..a]);
            digitise_scaled(readout, &base[a..b], &factor[a..b], &noise[a..b], &mut out[a..b]);
            digitise_plain(readout, &base[b..], &noise[b..], &mut out[b..]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Scene, SimConfig};

    #[test]
    fn byte_sum_adds_the_four_bytes() {
        for x in [0u32, 1, 0xFFFF_FFFF, 0x1234_5678, 0x80FF_0001] {
            let expected: u32 = x.to_le_bytes().iter().map(|&b| b as u32).sum();
            assert_eq!(byte_sum(x), expected, "{x:#x}");
        }
    }

    #[test]
    fn noise_has_unit_variance_and_no_lane_correlation() {
        let mut lanes = NoiseLanes::new(&mut SimRng::new(3, 9));
        let mut buf = vec![0.0f32; 100_003];
        lanes.fill_normal(&mut buf);
        let n = buf.len() as f64;
        let mean = buf.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = buf.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
        let lag1 = buf.windows(2).map(|w| (w[0] * w[1]) as f64).sum::<f64>() / n;
        assert!(lag1.abs() < 0.01, "{lag1}");
    }

    #[test]
    fn shot_noise_grows_with_signal_and_saturates() {
        let r = Readout::new(&SimConfig::for_scene(Scene::Dfts).camera);
        let mut lanes = NoiseLanes::new(&mut SimRng::new(1, 1));
        let mut noise = vec![0.0f32; 50_000];
        lanes.fill_normal(&mut noise);
        let sd_at = |e: f32| {
            let v: Vec<f64> = noise.iter().map(|&n| r.digitise(e, n) as f64).collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        assert!(sd_at(8000.0) > 1.5 * sd_at(1000.0));
        assert_eq!(r.digitise(1e9, 0.0), r.max_dn);
        // No light, no noise: the black level.
        assert_eq!(r.digitise(0.0, 0.0), r.black_level);
        for x in [0.0f32, 0.4, 0.6, 1.5, 2.5, 254.6, 4095.0] {
            assert_eq!(round_to_int(x), x.round_ties_even() as u32, "{x}");
        }
    }
}
