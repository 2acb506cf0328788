//! The geometric detector on the simulator's ground truth and on real glass-pipette images.
//!
//! Measured (2026-12-14): DFTS clean scene, 18 placements and needle directions (default
//! params): mean 0.32 px, max 0.68 px. holypipette with `GeometricParams::glass_pipette()`:
//! stack 0, all 17 focus planes (±8 µm) give a tip near (700, 520): x 694.7–702.3,
//! y 516.3–523.3 (the apparent apex sits ~5 px further out 5–8 µm from focus on either side,
//! and drifts ~6 px across the axis through the stack); in-focus planes of stacks 0–9 (10 µm
//! commanded steps, ≈ 54 px apart): straight-line fit RMS 0.96 px (target ≤ 1.0 px; the stage's
//! own step error is ≈ 0.9 px; OpenCV NCC with an in-focus template: 0.96 px). Run with
//! `--nocapture` to see the figures.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::path::PathBuf;

use mm_core::{Frame, PixelFormat, Pixels, Point2, Px};
use mm_rig::Camera;
use mm_sim::{Scene, SimConfig, Simulator};
use mm_vision::geometric::{GeometricDetector, GeometricParams};

fn errors_on(scene: Scene) -> Vec<f64> {
    let mut detector = GeometricDetector::new(GeometricParams::default()).unwrap();
    let mut errors = Vec::new();
    for seed in 0..6u64 {
        for (fx, fy) in [(0.5, 0.5), (0.3, 0.6), (0.6, 0.35)] {
            let mut c = SimConfig::for_scene(scene);
            c.manipulator.start_in_view = [fx, fy];
            c.needle.azimuth_deg = -130.0 + 40.0 * seed as f64;
            let sim = Simulator::new(c, seed).unwrap();
            let mut f = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
            sim.camera().grab(&mut f).unwrap();
            let truth = sim.ground_truth().last_frame_tip().unwrap().tip_px;
            let found = detector.detect(&f).unwrap().map(|d| d.tip.distance(&truth));
            errors.push(found.unwrap_or(f64::INFINITY));
        }
    }
    errors
}

#[test]
fn finds_the_steel_tip_on_the_clean_dfts_scene_to_sub_pixel() {
    let errors = errors_on(Scene::Dfts);
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let max = errors.iter().copied().fold(0.0, f64::max);
    eprintln!("DFTS clean scene: mean {mean:.3} px, max {max:.3} px");
    assert!(
        mean <= 0.6 && max <= 1.5,
        "mean {mean:.3}, max {max:.3}: {errors:?}"
    );
}

fn holypipette() -> Option<PathBuf> {
    let dir =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/holypipette/stacks_2017-11-02");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "skipped: ../shared/data/holypipette not present (GPL data, not shipped in this repository)"
        );
        None
    }
}

fn load_gray(path: PathBuf) -> Frame {
    let img = image::open(&path).unwrap().to_luma8();
    let (w, h) = img.dimensions();
    Frame::from_pixels(w, h, Pixels::Gray8(img.into_raw())).unwrap()
}

#[test]
fn finds_the_glass_pipette_in_every_focus_plane_of_a_real_stack() {
    let Some(dir) = holypipette() else { return };
    let mut detector = GeometricDetector::new(GeometricParams::glass_pipette()).unwrap();
    let mut tips = Vec::new();
    for plane in 0..17 {
        let d = detector
            .detect(&load_gray(dir.join(format!("stack0.{plane}.jpg"))))
            .unwrap();
        let d = d.unwrap_or_else(|| panic!("no tip in plane {plane}"));
        eprintln!(
            "stack0 plane {plane:2}: tip ({:.2}, {:.2}) px, confidence {:.3}",
            d.tip.x, d.tip.y, d.confidence
        );
        // The metadata's rough tip (leftmost blob pixel) is about x 706–771, y 517–527; by eye
        // the apex is near (700, 520) in every plane.
        assert!(
            (688.0..708.0).contains(&d.tip.x) && (512.0..528.0).contains(&d.tip.y),
            "plane {plane}: {:?}",
            d.tip
        );
        tips.push(d.tip);
    }
    // How the apparent tip moves with focus: a few px along the axis, none of it a jump.
    let spread = |f: fn(&Point2<Px>) -> f64| {
        let v: Vec<f64> = tips.iter().map(f).collect();
        v.iter().copied().fold(f64::MIN, f64::max) - v.iter().copied().fold(f64::MAX, f64::min)
    };
    let (sx, sy) = (spread(|p| p.x), spread(|p| p.y));
    eprintln!("stack0 over 17 planes (±8 µm): x spread {sx:.2} px, y spread {sy:.2} px");
    assert!(sx <= 10.0 && sy <= 10.0, "x spread {sx:.2}, y spread {sy:.2}");
}

#[test]
fn real_pipette_steps_fall_on_a_straight_line() {
    let Some(dir) = holypipette() else { return };
    let mut detector = GeometricDetector::new(GeometricParams::glass_pipette()).unwrap();
    let tips: Vec<Point2<Px>> = (0..10)
        .map(|k| {
            detector
                .detect(&load_gray(dir.join(format!("stack{k}.8.jpg"))))
                .unwrap()
                .unwrap()
                .tip
        })
        .collect();
    let n = tips.len() as f64;
    let (mx, my) = (
        tips.iter().map(|p| p.x).sum::<f64>() / n,
        tips.iter().map(|p| p.y).sum::<f64>() / n,
    );
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in &tips {
        sxx += (p.x - mx).powi(2);
        syy += (p.y - my).powi(2);
        sxy += (p.x - mx) * (p.y - my);
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (nx, ny) = (-angle.sin(), angle.cos());
    let rms = (tips
        .iter()
        .map(|p| ((p.x - mx) * nx + (p.y - my) * ny).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    eprintln!("in-focus tips of stacks 0-9: {tips:?}; line-fit RMS {rms:.3} px");
    // Steps go left: about 54 px per 10 µm.
    assert!(tips.windows(2).all(|w| w[1].x < w[0].x), "{tips:?}");
    assert!(rms <= 1.0, "line-fit RMS {rms:.3} px: {tips:?}");
}

#[test]
fn bad_parameters_are_errors() {
    let bad = GeometricParams {
        threshold_sigmas: f64::NAN,
        ..GeometricParams::default()
    };
    assert!(GeometricDetector::new(bad).is_err());
    let bad = GeometricParams {
        dark_fraction: 1.5,
        ..GeometricParams::default()
    };
    assert!(GeometricDetector::new(bad).is_err());
    let tiny = Frame::new(4, 4, PixelFormat::Gray8).unwrap();
    assert!(GeometricDetector::new(GeometricParams::default())
        .unwrap()
        .detect(&tiny)
        .is_err());
}
