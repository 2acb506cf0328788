//! The geometric detector on the simulator's ground truth and on real glass-pipette images.
//!
//! Current measured performance (2026-12-14): DFTS clean scene, 18 placements and needle
//! directions: mean 0.32 px, max 0.69 px. holypipette stack 0: a tip in all 17 focus planes;
//! in-focus planes of stacks 0–9 (10 µm steps): straight-line fit RMS 1.02 px (the target of
//! 1.0 px is not met yet; OpenCV NCC with an in-focus template reaches 0.96 px). The bounds
//! below guard these figures against regressions.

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
    let mut detector = GeometricDetector::new(GeometricParams::default()).unwrap();
    for plane in 0..17 {
        let d = detector
            .detect(&load_gray(dir.join(format!("stack0.{plane}.jpg"))))
            .unwrap();
        let d = d.unwrap_or_else(|| panic!("no tip in plane {plane}"));
        // The metadata's rough tip (leftmost blob pixel) is about x 706–771, y 517–527.
        assert!(
            (690.0..780.0).contains(&d.tip.x) && (505.0..535.0).contains(&d.tip.y),
            "plane {plane}: {:?}",
            d.tip
        );
    }
}

#[test]
fn real_pipette_steps_fall_on_a_straight_line() {
    let Some(dir) = holypipette() else { return };
    let mut detector = GeometricDetector::new(GeometricParams::default()).unwrap();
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
    // Steps go left: about 54 px per 10 µm.
    assert!(tips.windows(2).all(|w| w[1].x < w[0].x), "{tips:?}");
    assert!(rms <= 1.1, "line-fit RMS {rms:.3} px: {tips:?}");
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
