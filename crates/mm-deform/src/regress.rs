//! Ordinary least squares of `ln α` on the displacement (paper eq. 2) and the radius (eq. 3),
//! reported like the paper's Table 2: coefficients, standard errors, t and two-sided P values,
//! `S`, `R²`, adjusted `R²`.
//!
//! The fit is a Householder QR of the design matrix (the columns `1, d², d` differ by ten
//! orders of magnitude, too far apart for the normal equations), `β = R⁻¹Qᵀy`. With `n`
//! observations and `p` coefficients: `S² = RSS/(n − p)`, `Cov(β) = S²(RᵀR)⁻¹`,
//! `tᵢ = βᵢ/SE(βᵢ)` with `P = P(|T_{n−p}| ≥ |tᵢ|)`, `R² = 1 − RSS/TSS`,
//! `R²_adj = 1 − (1 − R²)(n − 1)/(n − p)`.

use std::fmt;

use nalgebra::{DMatrix, DVector};

use crate::error::DeformError;
use crate::stats::{student_t_quantile, two_sided_p};

/// Confidence level of [`Term::ci95`].
const CONFIDENCE: f64 = 0.95;
/// A column whose QR diagonal is below this share of the largest is collinear.
const RANK_TOLERANCE: f64 = 1e-12;

/// One estimated coefficient.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Term {
    /// Name, as in Table 2 (`Constant`, `d^2`, `d`, `r`).
    pub name: String,
    /// The estimate.
    pub coef: f64,
    /// Its standard error.
    pub std_error: f64,
    /// `coef / std_error`.
    pub t: f64,
    /// Two-sided P value of `t` with `n − p` degrees of freedom.
    pub p: f64,
    /// 95 % confidence interval, `coef ∓ t₀.₉₇₅ · std_error`.
    pub ci95: [f64; 2],
}

/// An OLS fit.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Regression {
    /// The response, e.g. `ln(alpha)`.
    pub response: String,
    /// One term per design column, in order.
    pub terms: Vec<Term>,
    /// Residual standard error `S`.
    pub s: f64,
    /// Coefficient of determination.
    pub r_squared: f64,
    /// Adjusted `R²`.
    pub adj_r_squared: f64,
    /// Observations.
    pub n: usize,
    /// Residual degrees of freedom, `n − p`.
    pub dof: usize,
}

impl Regression {
    /// The term called `name`.
    pub fn term(&self, name: &str) -> Option<&Term> {
        self.terms.iter().find(|t| t.name == name)
    }

    /// The prediction at one design row (the same columns as the fit, constant included).
    pub fn predict(&self, row: &[f64]) -> f64 {
        self.terms.iter().zip(row).map(|(t, x)| t.coef * x).sum()
    }
}

/// OLS of `y` on the named `columns` (each `y.len()` long; include a column of ones for a
/// constant). Errors: mismatched lengths, `n ≤ p`, non-finite data, collinear columns.
pub fn ols(response: &str, names: &[&str], columns: &[&[f64]], y: &[f64]) -> Result<Regression, DeformError> {
    let (n, p) = (y.len(), columns.len());
    if names.len() != p {
        return Err(DeformError::LengthMismatch {
            what: "regression column names",
            expected: p,
            actual: names.len(),
        });
    }
    for col in columns {
        if col.len() != n {
            return Err(DeformError::LengthMismatch {
                what: "regression column",
                expected: n,
                actual: col.len(),
            });
        }
    }
    if n <= p || p == 0 {
        return Err(DeformError::TooFewObservations {
            observations: n,
            coefficients: p,
        });
    }
    if let Some(bad) = y
        .iter()
        .chain(columns.iter().flat_map(|c| c.iter()))
        .find(|v| !v.is_finite())
    {
        return Err(DeformError::InvalidParameter {
            name: "regression data",
            value: *bad,
            reason: "must be finite",
        });
    }
    let x = DMatrix::from_fn(n, p, |i, j| columns[j][i]);
    let yv = DVector::from_column_slice(y);
    let qr = x.clone().qr();
    let r = qr.r();
    let largest = (0..p).map(|j| r[(j, j)].abs()).fold(0.0, f64::max);
    for j in 0..p {
        let pivot = r[(j, j)].abs();
        if pivot.is_nan() || pivot <= RANK_TOLERANCE * largest {
            return Err(DeformError::SingularDesign {
                column: j,
                name: names[j].to_string(),
            });
        }
    }
    let qty = qr.q().transpose() * &yv;
    let beta = r
        .solve_upper_triangular(&qty)
        .ok_or_else(|| DeformError::SingularDesign {
            column: 0,
            name: names[0].to_string(),
        })?;
    let residuals = &yv - &x * &beta;
    let rss = residuals.norm_squared();
    let mean = y.iter().sum::<f64>() / n as f64;
    let tss: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
    let dof = n - p;
    let s2 = rss / dof as f64;
    let r_inv = r
        .clone()
        .try_inverse()
        .ok_or_else(|| DeformError::SingularDesign {
            column: 0,
            name: names[0].to_string(),
        })?;
    let cov = &r_inv * r_inv.transpose() * s2;
    let t_crit = student_t_quantile(0.5 + CONFIDENCE / 2.0, dof as f64);
    let terms = (0..p)
        .map(|j| {
            let se = cov[(j, j)].max(0.0).sqrt();
            let t = beta[j] / se;
            Term {
                name: names[j].to_string(),
                coef: beta[j],
                std_error: se,
                t,
                p: two_sided_p(t, dof as f64),
                ci95: [beta[j] - t_crit * se, beta[j] + t_crit * se],
            }
        })
        .collect();
    let r_squared = if tss > 0.0 { 1.0 - rss / tss } else { f64::NAN };
    Ok(Regression {
        response: response.to_string(),
        terms,
        s: s2.sqrt(),
        r_squared,
        adj_r_squared: 1.0 - (1.0 - r_squared) * (n as f64 - 1.0) / dof as f64,
        n,
        dof,
    })
}

/// `ln α` from the dimple angles, refusing angles that are not positive and finite.
fn ln_alpha(alpha_deg: &[f64]) -> Result<Vec<f64>, DeformError> {
    alpha_deg
        .iter()
        .map(|&a| {
            if a.is_finite() && a > 0.0 {
                Ok(a.ln())
            } else {
                Err(DeformError::InvalidParameter {
                    name: "alpha_deg",
                    value: a,
                    reason: "dimple angles must be finite and > 0",
                })
            }
        })
        .collect()
}

/// Eq. 2: `ln α = b0 + b1·d² + b2·d` (α in degrees, d in µm), terms `Constant, d^2, d`.
pub fn fit_eq2(d_um: &[f64], alpha_deg: &[f64]) -> Result<Regression, DeformError> {
    let y = ln_alpha(alpha_deg)?;
    let ones = vec![1.0; d_um.len()];
    let d2: Vec<f64> = d_um.iter().map(|d| d * d).collect();
    ols("ln(alpha)", &["Constant", "d^2", "d"], &[&ones, &d2, d_um], &y)
}

/// Eq. 3: `ln α = b0 + b1·d² + b2·d + b3·r` (r, the embryo radius, in µm).
pub fn fit_eq3(d_um: &[f64], radius_um: &[f64], alpha_deg: &[f64]) -> Result<Regression, DeformError> {
    let y = ln_alpha(alpha_deg)?;
    let ones = vec![1.0; d_um.len()];
    let d2: Vec<f64> = d_um.iter().map(|d| d * d).collect();
    ols(
        "ln(alpha)",
        &["Constant", "d^2", "d", "r"],
        &[&ones, &d2, d_um, radius_um],
        &y,
    )
}

impl fmt::Display for Regression {
    /// A Markdown table in the layout of the paper's Table 2.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "Regression of {} (n = {})", self.response, self.n)?;
        writeln!(f)?;
        writeln!(f, "| Term | Coef. | SE Coef. | T | P | 95 % CI |")?;
        writeln!(f, "|---|---:|---:|---:|---:|---|")?;
        for t in &self.terms {
            writeln!(
                f,
                "| {} | {:.6e} | {:.4e} | {:.4} | {:.3} | [{:.4e}, {:.4e}] |",
                t.name, t.coef, t.std_error, t.t, t.p, t.ci95[0], t.ci95[1]
            )?;
        }
        writeln!(f)?;
        write!(
            f,
            "S = {:.7}, R-Sq = {:.2}%, R-Sq(adj) = {:.2}%",
            self.s,
            100.0 * self.r_squared,
            100.0 * self.adj_r_squared
        )
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Anscombe's quartet, set I (Anscombe 1973): y = 3.0001 + 0.5001x, slope SE 0.1179,
    /// t = 4.24, P = 0.00217, R² = 0.6665, S = 1.237.
    #[test]
    fn reproduces_anscombe_set_one() {
        let x = [10.0, 8.0, 13.0, 9.0, 11.0, 14.0, 6.0, 4.0, 12.0, 7.0, 5.0];
        let y = [8.04, 6.95, 7.58, 8.81, 8.33, 9.96, 7.24, 4.26, 10.84, 4.82, 5.68];
        let ones = [1.0; 11];
        let fit = ols("y", &["Constant", "x"], &[&ones, &x], &y).unwrap();
        let slope = fit.term("x").unwrap();
        assert!((fit.terms[0].coef - 3.0001).abs() < 1e-4);
        assert!((slope.coef - 0.5001).abs() < 1e-4);
        assert!((slope.std_error - 0.1179).abs() < 1e-4);
        assert!((slope.t - 4.24).abs() < 5e-3);
        assert!((slope.p - 0.00217).abs() < 1e-5);
        assert!((fit.r_squared - 0.6665).abs() < 1e-4);
        assert!((fit.s - 1.237).abs() < 1e-3);
        assert_eq!((fit.n, fit.dof), (11, 9));
        let table = fit.to_string();
        assert!(table.contains("| x | 5.000"), "{table}");
    }

    #[test]
    fn recovers_known_coefficients_of_eq_2() {
        // Noise-free data of the paper's eq. 2: exact recovery.
        let d: Vec<f64> = (0..=80).map(|i| f64::from(i) * 10.0).collect();
        let alpha: Vec<f64> = d
            .iter()
            .map(|d| (1.573e-6 * d * d - 0.00275147 * d + 5.29055).exp())
            .collect();
        let fit = fit_eq2(&d, &alpha).unwrap();
        assert!((fit.terms[0].coef - 5.29055).abs() < 1e-10);
        assert!((fit.term("d^2").unwrap().coef - 1.573e-6).abs() < 1e-15);
        assert!((fit.term("d").unwrap().coef + 0.00275147).abs() < 1e-12);
        assert!(fit.r_squared > 1.0 - 1e-12);
    }

    #[test]
    fn bad_designs_are_errors() {
        let d = [0.0, 10.0, 20.0, 30.0];
        assert!(matches!(
            fit_eq2(&d, &[1.0, 2.0, 3.0]),
            Err(DeformError::LengthMismatch { .. })
        ));
        assert!(matches!(
            fit_eq2(&d[..3], &[1.0, 2.0, 3.0]),
            Err(DeformError::TooFewObservations { .. })
        ));
        assert!(fit_eq2(&d, &[1.0, -2.0, 3.0, 4.0]).is_err());
        let r = [300.0; 4];
        let five = [0.0, 10.0, 20.0, 30.0, 40.0];
        assert!(matches!(
            fit_eq3(&five, &[300.0; 5], &[200.0, 190.0, 180.0, 175.0, 171.0]),
            Err(DeformError::SingularDesign { column: 3, .. })
        ));
        assert!(fit_eq3(&d, &r, &[1.0; 4]).is_err());
    }
}
