//! `stats` against SciPy 1.17 (`special.betainc`, `stats.t.cdf/sf/ppf`), values made by
//! `tests/data/scipy_stats_reference.py`. Measured: relative error below 1e-13 for the
//! incomplete beta and the t CDF / P values, 1e-10 for the quantiles (bisection tolerance).
#![allow(clippy::unwrap_used)]

use mm_deform::stats::{regularized_incomplete_beta, student_t_cdf, student_t_quantile, two_sided_p};

const REFERENCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/scipy_stats.json");

fn close(got: f64, want: f64, rel: f64) -> bool {
    (got - want).abs() <= rel * want.abs().max(1e-300)
}

#[test]
fn incomplete_beta_and_student_t_match_scipy() {
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(REFERENCE).unwrap()).unwrap();
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
    for case in r["betainc"].as_array().unwrap() {
        let got = regularized_incomplete_beta(f(case, "a"), f(case, "b"), f(case, "x"));
        assert!(close(got, f(case, "value"), 1e-13), "{case}: {got}");
    }
    for case in r["t_cdf"].as_array().unwrap() {
        let (t, dof) = (f(case, "t"), f(case, "dof"));
        let got = student_t_cdf(t, dof);
        assert!(close(got, f(case, "value"), 1e-13), "{case}: {got}");
        let p = two_sided_p(t, dof);
        assert!(close(p, f(case, "two_sided"), 1e-12), "{case}: {p}");
    }
    for case in r["t_ppf"].as_array().unwrap() {
        let got = student_t_quantile(f(case, "p"), f(case, "dof"));
        assert!(close(got, f(case, "value"), 1e-10), "{case}: {got}");
    }
    assert!(regularized_incomplete_beta(-1.0, 1.0, 0.5).is_nan());
    assert!(student_t_cdf(f64::NAN, 3.0).is_nan());
}
