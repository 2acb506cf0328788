//! `micromanip calibrate` end to end on the simulator's 5x DFTS scene (640x512 to keep it
//! quick): every method is fitted and validated, the best one is written and loads back.
//!
//! Measured (2026-12-14, seed 7): the best method (AFFINE+RANSAC) validates at 0.60 µm mean
//! (0.17 px at 3.5 µm/px) on the fresh 50 µm rectangle and circle; SVDT = QT 0.89 µm, because
//! a rigid map cannot absorb the simulated per-axis scale errors.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::{micromanip, stderr, write};

#[test]
fn calibrates_the_dfts_rig_and_writes_a_loadable_file() {
    let dir = tempfile::tempdir().unwrap();
    let config = write(
        dir.path(),
        "small.toml",
        "[camera]\nwidth_px = 640\nheight_px = 512\n",
    );
    let out = dir.path().join("cal");
    let o = micromanip(&[
        "calibrate",
        "--sim",
        "dfts",
        "--config",
        &config,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["calib.toml", "report.json", "table.md", "boxplot.svg"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let file = mm_calib::CalibrationFile::load(&out.join("calib.toml")).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let methods = report["methods"].as_array().unwrap();
    let names: Vec<&str> = methods.iter().map(|m| m["method"].as_str().unwrap()).collect();
    for expected in [
        "SVDT",
        "SVDTK",
        "QT",
        "QTK",
        "UMEYAMA",
        "AFFINE",
        "AFFINE+RANSAC",
        "AFFINE+HUBER",
    ] {
        assert!(names.contains(&expected), "{expected} not in {names:?}");
    }
    assert_eq!(report["points_lost"], 0);
    let chosen = methods.iter().find(|m| m["method"] == file.method()).unwrap();
    let mean = chosen["validation_um"]["mean"].as_f64().unwrap();
    let um_per_px = file.um_per_px();
    // Half a pixel at 5x: the detector's own noise is about a fifth of that.
    assert!(mean <= 0.5 * um_per_px, "best validation mean {mean:.3} µm");
    assert_eq!(
        chosen["validation_um"]["count"], 72,
        "40 rectangle + 32 circle points"
    );
    let round_trip = file.image_from_robot() * (file.robot_from_image() * mm_core::Point2::new(320.0, 256.0));
    assert!((round_trip.x - 320.0).abs() < 1e-6 && (round_trip.y - 256.0).abs() < 1e-6);
}

#[test]
fn bad_calibrate_arguments_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cal");
    let out = out.to_str().unwrap();
    for (args, expected) in [
        (vec!["--trajectory", "spiral"], "--trajectory"),
        (vec!["--approach-um", "-1"], "--approach-um"),
        (vec!["--average-frames", "0"], "--average-frames"),
        (vec!["--step-um", "nan"], "--step-um"),
    ] {
        let mut all = vec!["calibrate", "--sim", "dfts", "--out", out];
        all.extend(args);
        let o = micromanip(&all);
        assert!(!o.status.success());
        assert!(stderr(&o).contains(expected), "{expected}: {}", stderr(&o));
    }
}
