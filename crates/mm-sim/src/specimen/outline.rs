//! Random irregular closed outlines (low-order harmonics of a unit circle), the shape of nuclei
//! and debris.

use crate::rng::SimRng;

/// An irregular closed outline `r(θ) = 1 + Σ_k a_k cos(kθ + φ_k)`, `k = 2..=6`.
pub(super) struct Outline {
    /// `(a_k cos φ_k, a_k sin φ_k)` for `k = 1..`; `k = 1` (a shift) is zero.
    harmonics: Vec<(f64, f64)>,
}

impl Outline {
    const HARMONICS: usize = 6;

    /// Harmonic amplitudes `amplitude · N(0,1) / k`: rougher at low orders, like real outlines.
    pub(super) fn random(rng: &mut SimRng, amplitude: f64) -> Self {
        let harmonics = (1..=Self::HARMONICS)
            .map(|k| {
                if k == 1 {
                    return (0.0, 0.0);
                }
                let a = amplitude * rng.normal() / k as f64;
                let phase = rng.range(0.0, std::f64::consts::TAU);
                (a * phase.cos(), a * phase.sin())
            })
            .collect();
        Self { harmonics }
    }

    /// Relative radius in the direction `(cos θ, sin θ)`; `kθ` by repeated angle addition.
    pub(super) fn radius(&self, cos: f64, sin: f64) -> f64 {
        let (mut ck, mut sk) = (cos, sin);
        let mut r = 1.0;
        for &(ac, as_) in &self.harmonics {
            r += ac * ck - as_ * sk;
            (ck, sk) = (ck * cos - sk * sin, sk * cos + ck * sin);
        }
        r.max(0.2)
    }

    /// An upper bound of [`Outline::radius`].
    pub(super) fn max_radius(&self) -> f64 {
        1.0 + self.harmonics.iter().map(|(c, s)| c.hypot(*s)).sum::<f64>()
    }
}
