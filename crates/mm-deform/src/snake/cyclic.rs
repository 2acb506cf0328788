//! The Snake's internal-energy matrix `A + γI` (periodic, pentadiagonal, symmetric positive
//! definite) factored once, then solved in `O(n)` per iteration.
//!
//! `A = −α·D2 + β·D4` with the periodic central differences `D2 = [1, −2, 1]` and
//! `D4 = [1, −4, 6, −4, 1]` (Kass, Witkin & Terzopoulos 1988, eq. 12; the same matrix as
//! scikit-image's `active_contour`), so `A + γI` has `2α + 6β + γ` on the diagonal,
//! `−α − 4β` on the first and `β` on the second off-diagonals, wrapping around. Its symbol
//! `γ + α(2 − 2cos θ) + β(2 − 2cos θ)²` is at least `γ > 0` for `α, β ≥ 0`, so it is SPD.
//!
//! The inverse of a cyclic band matrix is dense (scikit-image multiplies by it, `O(n²)` per
//! iteration). Here the matrix is split as `[[P, Q], [Qᵀ, R]]` with `P` the leading
//! `(n−2)×(n−2)` block (plain pentadiagonal, banded Cholesky), `Q` its last two columns and
//! `R` the `2×2` corner: `x₂ = S⁻¹(b₂ − Qᵀ P⁻¹ b₁)` with the Schur complement
//! `S = R − Qᵀ P⁻¹ Q`, then `x₁ = P⁻¹ b₁ − P⁻¹ Q x₂`. Same solution to rounding (~1e-15).

use crate::error::DeformError;

/// Fewest points of a periodic snake: below 5 the second differences wrap onto themselves.
pub const MIN_SNAKE_POINTS: usize = 5;

/// The factored matrix `A + γI` for one `(n, α, β, γ)`.
#[derive(Clone, Debug, Default)]
pub struct CyclicPentadiagonal {
    n: usize,
    key: [f64; 3],
    /// Banded Cholesky of `P`: `l0[i] = L[i][i]`, `l1[i] = L[i][i−1]`, `l2[i] = L[i][i−2]`.
    l0: Vec<f64>,
    l1: Vec<f64>,
    l2: Vec<f64>,
    /// `Q` (columns for global indices `n−2` and `n−1`), then `W = P⁻¹Q`, both `(n−2)` long.
    q: [Vec<f64>; 2],
    w: [Vec<f64>; 2],
    /// Inverse of the Schur complement, row-major 2×2.
    s_inv: [f64; 4],
    scratch: Vec<f64>,
}

impl CyclicPentadiagonal {
    /// An empty factorisation; [`CyclicPentadiagonal::prepare`] fills it.
    pub fn new() -> Self {
        Self::default()
    }

    /// Points this factorisation serves (0 before the first [`CyclicPentadiagonal::prepare`]).
    pub fn len(&self) -> usize {
        self.n
    }

    /// True before the first [`CyclicPentadiagonal::prepare`].
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Factors `A + γI` for `n` points, unless it already holds that `(n, α, β, γ)`.
    pub fn prepare(&mut self, n: usize, alpha: f64, beta: f64, gamma: f64) -> Result<(), DeformError> {
        if n < MIN_SNAKE_POINTS {
            return Err(DeformError::TooFewPoints {
                what: "snake",
                count: n,
                min: MIN_SNAKE_POINTS,
            });
        }
        let valid = alpha.is_finite() && beta.is_finite() && gamma.is_finite();
        if !(valid && alpha >= 0.0 && beta >= 0.0 && gamma > 0.0) {
            return Err(not_definite(alpha, beta, gamma));
        }
        let key = [alpha, beta, gamma];
        if n == self.n && key == self.key {
            return Ok(());
        }
        let diag = 2.0 * alpha + 6.0 * beta + gamma;
        let off1 = -alpha - 4.0 * beta;
        let off2 = beta;
        // Entry by cyclic distance; n >= 5 keeps the two wraps of each band apart.
        let entry = |i: usize, j: usize| {
            let d = i.abs_diff(j);
            match d.min(n - d) {
                0 => diag,
                1 => off1,
                2 => off2,
                _ => 0.0,
            }
        };
        let m = n - 2;
        for v in [&mut self.l0, &mut self.l1, &mut self.l2, &mut self.scratch] {
            v.clear();
            v.resize(m, 0.0);
        }
        for i in 0..m {
            let a2 = if i >= 2 { entry(i, i - 2) } else { 0.0 };
            let a1 = if i >= 1 { entry(i, i - 1) } else { 0.0 };
            let l2 = if i >= 2 { a2 / self.l0[i - 2] } else { 0.0 };
            let l1 = if i >= 1 {
                let above = if i >= 2 { l2 * self.l1[i - 1] } else { 0.0 };
                (a1 - above) / self.l0[i - 1]
            } else {
                0.0
            };
            let pivot = entry(i, i) - l1 * l1 - l2 * l2;
            if !(pivot > 0.0 && pivot.is_finite()) {
                return Err(not_definite(alpha, beta, gamma));
            }
            self.l0[i] = pivot.sqrt();
            self.l1[i] = l1;
            self.l2[i] = l2;
        }
        for (col, global) in [n - 2, n - 1].into_iter().enumerate() {
            self.q[col].clear();
            self.q[col].extend((0..m).map(|i| entry(i, global)));
            let mut w = std::mem::take(&mut self.w[col]);
            w.clear();
            w.extend_from_slice(&self.q[col]);
            self.solve_p_in_place(&mut w);
            self.w[col] = w;
        }
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let s00 = entry(n - 2, n - 2) - dot(&self.q[0], &self.w[0]);
        let s01 = entry(n - 2, n - 1) - dot(&self.q[0], &self.w[1]);
        let s11 = entry(n - 1, n - 1) - dot(&self.q[1], &self.w[1]);
        let det = s00 * s11 - s01 * s01;
        if !(det > 0.0 && det.is_finite() && s00 > 0.0) {
            return Err(not_definite(alpha, beta, gamma));
        }
        self.s_inv = [s11 / det, -s01 / det, -s01 / det, s00 / det];
        self.n = n;
        self.key = key;
        Ok(())
    }

    /// `P⁻¹ b` in place by the banded Cholesky factors.
    fn solve_p_in_place(&self, b: &mut [f64]) {
        let m = b.len();
        for i in 0..m {
            let mut v = b[i];
            if i >= 1 {
                v -= self.l1[i] * b[i - 1];
            }
            if i >= 2 {
                v -= self.l2[i] * b[i - 2];
            }
            b[i] = v / self.l0[i];
        }
        for i in (0..m).rev() {
            let mut v = b[i];
            if i + 1 < m {
                v -= self.l1[i + 1] * b[i + 1];
            }
            if i + 2 < m {
                v -= self.l2[i + 2] * b[i + 2];
            }
            b[i] = v / self.l0[i];
        }
    }

    /// Solves `(A + γI) x = b` in place (`b.len()` must be the prepared `n`).
    ///
    /// # Panics
    /// When `b.len()` differs from the prepared size (a code invariant of the snake).
    pub fn solve_in_place(&mut self, b: &mut [f64]) {
        assert_eq!(
            b.len(),
            self.n,
            "solve on {} values, prepared for {}",
            b.len(),
            self.n
        );
        let m = self.n - 2;
        let (b1, b2) = b.split_at_mut(m);
        let mut y = std::mem::take(&mut self.scratch);
        y.copy_from_slice(b1);
        self.solve_p_in_place(&mut y);
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let r0 = b2[0] - dot(&self.q[0], &y);
        let r1 = b2[1] - dot(&self.q[1], &y);
        let x0 = self.s_inv[0] * r0 + self.s_inv[1] * r1;
        let x1 = self.s_inv[2] * r0 + self.s_inv[3] * r1;
        for (i, out) in b1.iter_mut().enumerate() {
            *out = y[i] - self.w[0][i] * x0 - self.w[1][i] * x1;
        }
        b2[0] = x0;
        b2[1] = x1;
        self.scratch = y;
    }
}

fn not_definite(alpha: f64, beta: f64, gamma: f64) -> DeformError {
    DeformError::InvalidParameter {
        name: "snake alpha/beta/gamma",
        value: if gamma.is_nan() || gamma <= 0.0 {
            gamma
        } else if alpha.is_nan() || alpha < 0.0 {
            alpha
        } else {
            beta
        },
        reason: "A + gamma*I must be positive definite: alpha >= 0, beta >= 0, gamma > 0",
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn dense(n: usize, alpha: f64, beta: f64, gamma: f64) -> Vec<Vec<f64>> {
        // Built as scikit-image does, from rolled identities.
        let mut m = vec![vec![0.0; n]; n];
        for (i, row) in m.iter_mut().enumerate() {
            let at = |k: isize| (i as isize + k).rem_euclid(n as isize) as usize;
            row[i] += 2.0 * alpha + 6.0 * beta + gamma;
            for k in [-1, 1] {
                row[at(k)] += -alpha - 4.0 * beta;
            }
            for k in [-2, 2] {
                row[at(k)] += beta;
            }
        }
        m
    }

    #[test]
    fn solves_the_dense_cyclic_system() {
        for (n, alpha, beta, gamma) in [
            (5, 0.01, 0.1, 0.01),
            (6, 0.5, 0.0, 1.0),
            (100, 0.01, 0.1, 0.01),
            (37, 0.0, 2.0, 0.001),
        ] {
            let mut solver = CyclicPentadiagonal::new();
            solver.prepare(n, alpha, beta, gamma).unwrap();
            let x_true: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin() * 10.0 + i as f64).collect();
            let m = dense(n, alpha, beta, gamma);
            let mut b: Vec<f64> = m
                .iter()
                .map(|row| row.iter().zip(&x_true).map(|(a, x)| a * x).sum())
                .collect();
            solver.solve_in_place(&mut b);
            let scale = x_true.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            for (got, want) in b.iter().zip(&x_true) {
                assert!((got - want).abs() < 1e-9 * scale, "n={n}: {got} vs {want}");
            }
        }
    }

    #[test]
    fn bad_parameters_are_errors() {
        let mut solver = CyclicPentadiagonal::new();
        assert!(matches!(
            solver.prepare(4, 0.1, 0.1, 0.1),
            Err(DeformError::TooFewPoints { count: 4, .. })
        ));
        assert!(solver.prepare(10, 0.1, 0.1, 0.0).is_err());
        assert!(solver.prepare(10, 0.1, 0.1, f64::NAN).is_err());
        assert!(solver.is_empty());
    }
}
