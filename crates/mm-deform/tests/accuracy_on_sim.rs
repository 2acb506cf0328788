//! Accuracy of the whole pipeline against the simulator's ground truth (`mm_sim::embryo`, the
//! paper's indentation run: two pre-contact frames, then d = 0, 10, …, 800 µm) for a few
//! embryos. Ground truth is read here only; the tracker sees the frames and `d`.
//!
//! Measured with `cargo test -p mm-deform --profile ci --test accuracy_on_sim -- --nocapture`
//! (seeds 1-3, default scene): mean contour distance about 0.25 px per run; tip within 0.30
//! px; dimple angle over the whole run, d = 0 included: every frame within 2°, median |error|
//! about 0.35°. The survey over seeds 1-12 (`-- --ignored angle_survey`): 969 of 972 contact
//! frames within 2° (99.7 %), mean error +0.07°, sd 0.52°, worst 2.15°. The three beyond 2°
//! (2.06-2.15°) are at d = 10-20 µm, where the simulated free membrane rejoins the circle
//! within the 50 px fit: on the true contour the fit reads 1.5-2.7° high there (exact from
//! 30 µm on and at d = 0), and the tracked contour's noise adds the rest. A 35 px fit has no
//! such bias but twice the noise (sd 1.1°, 76 frames beyond 2°). The paper's quadratic
//! (`DimpleModel::Quadratic`) at its best window, 4-25 px: 66.7 % within 2°, mean +0.89°,
//! sd 1.78°, worst 6.4°.
#![allow(clippy::unwrap_used)]

use std::sync::OnceLock;

use mm_core::{Frame, PixelFormat};
use mm_deform::contour::mean_distance_to_polygon;
use mm_deform::dimple::DimpleModel;
use mm_deform::regress::fit_eq2;
use mm_deform::{DeformTracker, TrackerConfig};
use mm_sim::embryo::{default_displacements_um, AlphaLaw, EmbryoConfig, EmbryoScene};

const SEEDS: [u64; 3] = [1, 2, 3];
const SURVEY_SEEDS: std::ops::RangeInclusive<u64> = 1..=12;
const PRE_CONTACT_UM: [f64; 2] = [-40.0, -20.0];

/// One frame's measurement next to its truth.
#[derive(Debug, Clone)]
struct Eval {
    d_um: f64,
    alpha: Option<f64>,
    true_alpha: Option<f64>,
    contour_px: f64,
    tip_px: f64,
    failures: usize,
}

struct Run {
    seed: u64,
    law: AlphaLaw,
    frames: Vec<Eval>,
}

fn run(seed: u64) -> Run {
    run_with(seed, TrackerConfig::default())
}

fn run_with(seed: u64, config: TrackerConfig) -> Run {
    let mut scene = EmbryoScene::new(EmbryoConfig::default(), seed).unwrap();
    let mut tracker = DeformTracker::new(config).unwrap();
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    let ds = PRE_CONTACT_UM.iter().copied().chain(default_displacements_um());
    let frames = ds
        .map(|d| {
            let truth = scene.render(d, &mut frame);
            let r = tracker.process(frame.gray8().unwrap(), d);
            Eval {
                d_um: d,
                alpha: r.alpha_deg(),
                true_alpha: truth.alpha_deg,
                contour_px: mean_distance_to_polygon(&r.contour_px, &truth.contour_px),
                tip_px: r
                    .pipette
                    .map_or(f64::INFINITY, |p| p.tip_px.distance(&truth.tip_px)),
                failures: r.failures.len(),
            }
        })
        .collect();
    Run {
        seed,
        law: scene.law(),
        frames,
    }
}

fn runs() -> &'static [Run] {
    static RUNS: OnceLock<Vec<Run>> = OnceLock::new();
    RUNS.get_or_init(|| SEEDS.iter().map(|&s| run(s)).collect())
}

fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Prints the angle error of every contact frame for each seed (a table for the report).
#[test]
fn angle_errors_per_frame() {
    let rs = runs();
    let n = rs[0].frames.len();
    let mut line = String::new();
    for i in 0..n {
        let d = rs[0].frames[i].d_um;
        if d < 0.0 {
            continue;
        }
        let e: Vec<f64> = rs
            .iter()
            .map(|r| r.frames[i].alpha.unwrap_or(f64::NAN) - r.frames[i].true_alpha.unwrap())
            .collect();
        line.push_str(&format!("{d}:{:+.1}/{:+.1}/{:+.1} ", e[0], e[1], e[2]));
    }
    eprintln!("ERRS {line}");
}

#[test]
fn every_frame_is_tracked_without_failure() {
    for r in runs() {
        for f in &r.frames {
            assert_eq!(f.failures, 0, "seed {} d {}: {f:?}", r.seed, f.d_um);
        }
    }
}

#[test]
fn contour_lies_within_one_pixel_of_the_membrane() {
    for r in runs() {
        let d: Vec<f64> = r.frames.iter().map(|f| f.contour_px).collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let worst = d.iter().copied().fold(0.0, f64::max);
        eprintln!("seed {}: mean distance of snake points to the true membrane {mean:.3} px (worst frame {worst:.3})", r.seed);
        assert!(
            mean < 0.5 && worst < 1.0,
            "seed {}: mean {mean}, worst {worst}",
            r.seed
        );
    }
}

#[test]
fn pipette_tip_is_found_within_a_third_of_a_pixel() {
    for r in runs() {
        let worst = r.frames.iter().map(|f| f.tip_px).fold(0.0, f64::max);
        eprintln!("seed {}: worst tip error {worst:.3} px", r.seed);
        assert!(worst < 0.35, "seed {}: {worst}", r.seed);
    }
}

#[test]
fn no_angle_before_contact() {
    for r in runs() {
        for f in r.frames.iter().filter(|f| f.d_um < 0.0) {
            assert_eq!(f.alpha, None, "seed {} d {}", r.seed, f.d_um);
        }
    }
}

/// The angle follows the truth from first contact to the deepest dimple.
#[test]
fn dimple_angle_follows_the_truth() {
    for r in runs() {
        let errors: Vec<f64> = angle_errors(r);
        let median = percentile(errors.iter().map(|e| e.abs()).collect(), 0.5);
        let worst = errors.iter().fold(0.0f64, |w, e| w.max(e.abs()));
        eprintln!(
            "seed {}: |alpha error| over {} contact frames: median {median:.2} deg, worst {worst:.2}",
            r.seed,
            errors.len()
        );
        assert!(median < 0.7, "seed {}: median {median}", r.seed);
        assert!(worst <= 2.0, "seed {}: worst {worst} (target 2 deg)", r.seed);
    }
}

/// Measured minus true α of every contact frame (NaN where nothing was measured).
fn angle_errors(r: &Run) -> Vec<f64> {
    r.frames
        .iter()
        .filter(|f| f.d_um >= 0.0)
        .map(|f| f.alpha.unwrap_or(f64::NAN) - f.true_alpha.unwrap())
        .collect()
}

/// Twelve embryos, every contact frame: the distribution the module docs quote, for the
/// default circle fit and for the paper's quadratic.
#[test]
#[ignore = "survey of 12 embryos (about a minute); run with --ignored"]
fn angle_survey() {
    let survey = |model: DimpleModel, fit_length_px: f64| {
        let mut config = TrackerConfig::default();
        config.dimple.model = model;
        config.dimple.fit_length_px = fit_length_px;
        let errors: Vec<f64> = SURVEY_SEEDS
            .flat_map(|seed| angle_errors(&run_with(seed, config)))
            .collect();
        let n = errors.len() as f64;
        let mean = errors.iter().sum::<f64>() / n;
        let sd = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
        let within = errors.iter().filter(|e| e.abs() <= 2.0).count() as f64 / n;
        let worst = errors.iter().fold(0.0f64, |w, e| w.max(e.abs()));
        eprintln!(
            "{model:?} over {fit_length_px} px: {:.1} % of {n} frames within 2 deg; mean {mean:+.2}, sd {sd:.2}, worst {worst:.2}",
            100.0 * within
        );
        (within, mean, worst)
    };
    let (within, _, worst) = survey(DimpleModel::Circle, TrackerConfig::default().dimple.fit_length_px);
    assert!(within >= 0.99 && worst < 3.0, "{within}, worst {worst}");
    // The paper's quadratic does best over 4-25 px (15, 20, 30 px: 21 %, 50 %, 36 % within 2°).
    let (q_within, q_mean, _) = survey(DimpleModel::Quadratic, 25.0);
    assert!(
        q_within < within,
        "the quadratic {q_within} vs the circle {within}"
    );
    assert!(q_within > 0.5 && q_mean.abs() < 2.0, "{q_within}, mean {q_mean}");
}

/// The regression of eq. 2 on one embryo's measured angles (every contact frame) against its
/// true law.
#[test]
fn regression_recovers_the_law_of_one_embryo() {
    for r in runs() {
        let contact: Vec<&Eval> = r.frames.iter().filter(|f| f.d_um >= 0.0).collect();
        let d: Vec<f64> = contact.iter().map(|f| f.d_um).collect();
        let alpha: Vec<f64> = contact.iter().map(|f| f.alpha.unwrap()).collect();
        let fit = fit_eq2(&d, &alpha).unwrap();
        let (c1, c2) = (fit.term("d").unwrap(), fit.term("d^2").unwrap());
        let inside = |t: &mm_deform::regress::Term, v: f64| t.ci95[0] <= v && v <= t.ci95[1];
        eprintln!(
            "seed {} (true c0 {:.5}, c1 {:.6e}, c2 {:.4e}); c1 in 95 % CI: {}, c2 in 95 % CI: {}, c1 off by {:.1} SE, c2 by {:.1} SE\n{fit}",
            r.seed,
            r.law.c0,
            r.law.c1,
            r.law.c2,
            inside(c1, r.law.c1),
            inside(c2, r.law.c2),
            (c1.coef - r.law.c1) / c1.std_error,
            (c2.coef - r.law.c2) / c2.std_error,
        );
        assert!(
            (c1.coef / r.law.c1 - 1.0).abs() < 0.05,
            "seed {}: c1 {c1:?}",
            r.seed
        );
        assert!(
            (c2.coef / r.law.c2 - 1.0).abs() < 0.12,
            "seed {}: c2 {c2:?}",
            r.seed
        );
        assert!(fit.r_squared > 0.995, "seed {}", r.seed);
    }
}
