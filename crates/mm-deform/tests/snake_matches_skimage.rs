//! The scikit-image-compatible Snake against `skimage.segmentation.active_contour` 0.26 on the
//! benchmark's embryo frame (fixture made by `scripts/snake_reference.py`).
//!
//! Measured agreement: every intermediate (gaussian, sobel, spline derivatives) within 1e-12,
//! and the snake within 5e-11 px (asserted: 1e-9) of scikit-image's after the same number of iterations (55 to
//! convergence, and a fixed 100). The residual is floating-point rounding: scikit-image
//! multiplies by the dense inverse of `A + γI`, we solve the banded system, and FITPACK fits
//! the spline by Givens rotations where we solve the tridiagonal collocation systems; the
//! contraction of the iteration keeps those 1e-16 differences from growing.
#![allow(clippy::unwrap_used)]

use mm_core::{ImageView, Point2, Px};
use mm_deform::snake::skimage::{gaussian, unit_from_u8, SkimageField};
use mm_deform::snake::{ExternalForce, Snake, SnakeParams};

const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/snake_skimage.json");
const FRAME: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/embryo_400x400.png");
/// Largest difference from scikit-image's snake, px.
const SNAKE_TOLERANCE_PX: f64 = 1e-9;
/// Largest difference of the fields (values of order 1e-2).
const FIELD_TOLERANCE: f64 = 1e-12;

fn points(value: &serde_json::Value) -> Vec<Point2<Px>> {
    value
        .as_array()
        .unwrap()
        .iter()
        .map(|rc| Point2::new(rc[1].as_f64().unwrap(), rc[0].as_f64().unwrap()))
        .collect()
}

struct Setup {
    fixture: serde_json::Value,
    smooth: Vec<f64>,
    width: usize,
    height: usize,
}

fn setup() -> Setup {
    let fixture: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(FIXTURE).unwrap()).unwrap();
    let img = image::open(FRAME).unwrap().to_luma8();
    let (w, h) = img.dimensions();
    let view = ImageView::from_slice(img.as_raw(), w, h, 1).unwrap();
    let mut unit = Vec::new();
    unit_from_u8(view, &mut unit);
    let sigma = fixture["sigma"].as_f64().unwrap();
    let smooth = gaussian(&unit, w as usize, h as usize, sigma).unwrap();
    Setup {
        fixture,
        smooth,
        width: w as usize,
        height: h as usize,
    }
}

fn params(fixture: &serde_json::Value, max_iterations: usize, convergence: f64) -> SnakeParams {
    let p = &fixture["params"];
    SnakeParams {
        alpha: p["alpha"].as_f64().unwrap(),
        beta: p["beta"].as_f64().unwrap(),
        gamma: p["gamma"].as_f64().unwrap(),
        max_px_move: p["max_px_move"].as_f64().unwrap(),
        max_iterations,
        convergence,
    }
}

fn max_difference(a: &[Point2<Px>], b: &[Point2<Px>]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(p, q)| p.distance(q)).fold(0.0, f64::max)
}

#[test]
fn fields_match_skimage() {
    let s = setup();
    let p = &s.fixture["params"];
    let field = SkimageField::new(
        &s.smooth,
        s.width,
        s.height,
        p["w_line"].as_f64().unwrap(),
        p["w_edge"].as_f64().unwrap(),
    )
    .unwrap();
    let edge = mm_deform::snake::skimage::sobel(&s.smooth, s.width, s.height).unwrap();
    for probe in s.fixture["probes_px"].as_array().unwrap() {
        let (x, y) = (
            probe["x"].as_u64().unwrap() as usize,
            probe["y"].as_u64().unwrap() as usize,
        );
        let i = y * s.width + x;
        assert!(
            (s.smooth[i] - probe["gaussian"].as_f64().unwrap()).abs() < FIELD_TOLERANCE,
            "gaussian at {x},{y}"
        );
        assert!(
            (edge[i] - probe["sobel"].as_f64().unwrap()).abs() < FIELD_TOLERANCE,
            "sobel at {x},{y}"
        );
    }
    for probe in s.fixture["probes_spline"].as_array().unwrap() {
        let (x, y) = (probe["x"].as_f64().unwrap(), probe["y"].as_f64().unwrap());
        let (fx, fy) = field.force(x, y);
        let (want_x, want_y) = (probe["fx"].as_f64().unwrap(), probe["fy"].as_f64().unwrap());
        assert!(
            (fx - want_x).abs() < FIELD_TOLERANCE,
            "fx at {x},{y}: {fx} vs {want_x}"
        );
        assert!(
            (fy - want_y).abs() < FIELD_TOLERANCE,
            "fy at {x},{y}: {fy} vs {want_y}"
        );
    }
}

#[test]
fn converged_snake_matches_skimage() {
    let s = setup();
    let field = SkimageField::new(&s.smooth, s.width, s.height, 0.0, 1.0).unwrap();
    let mut snake = Snake::new(params(&s.fixture, 2500, 0.1)).unwrap();
    let mut pts = points(&s.fixture["init_rc"]);
    let outcome = snake.evolve(&mut pts, &field).unwrap();
    assert!(outcome.converged);
    assert_eq!(
        outcome.iterations as u64,
        s.fixture["converged_iterations"].as_u64().unwrap()
    );
    let diff = max_difference(&pts, &points(&s.fixture["converged_rc"]));
    eprintln!("max difference from scikit-image: {diff:e} px");
    assert!(diff < SNAKE_TOLERANCE_PX, "max difference {diff:e} px");
}

#[test]
fn fixed_iterations_match_skimage() {
    let s = setup();
    let field = SkimageField::new(&s.smooth, s.width, s.height, 0.0, 1.0).unwrap();
    let iterations = s.fixture["fixed_iterations"].as_u64().unwrap() as usize;
    let mut snake = Snake::new(params(&s.fixture, iterations, 0.0)).unwrap();
    let mut pts = points(&s.fixture["init_rc"]);
    let outcome = snake.evolve(&mut pts, &field).unwrap();
    assert_eq!(outcome.iterations, iterations);
    let diff = max_difference(&pts, &points(&s.fixture["fixed_rc"]));
    eprintln!("max difference from scikit-image: {diff:e} px");
    assert!(diff < SNAKE_TOLERANCE_PX, "max difference {diff:e} px");
}
