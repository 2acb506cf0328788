//! `micromanip segment`, `score-masks` and `plan` end to end, on a real DSB2018 H&E tile
//! (CC0, in mm-vision's test data) and on a simulated 40x tissue frame.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use std::path::PathBuf;

use common::{micromanip, stderr};

fn tile(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../mm-vision/tests/data/dsb2018_he")
        .join(name)
        .to_str()
        .unwrap()
        .to_owned()
}

#[test]
fn segments_nuclei_of_a_real_tile_and_scores_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("labels.png");
    let out = out.to_str().unwrap();
    let o = micromanip(&[
        "segment",
        "--image",
        &tile("3b070948.png"),
        "--target",
        "nuclei",
        "--out",
        out,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = micromanip(&[
        "score-masks",
        "--pred",
        out,
        "--truth",
        &tile("3b070948_labels.png"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let score: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in ["ap50", "precision", "recall", "mean_iou"] {
        assert!(score[key].is_number(), "{key} missing: {score}");
    }
    // mm-vision's segment_dsb2018 measures 0.833 on this tile.
    assert!(score["ap50"].as_f64().unwrap() >= 0.7, "{score}");
    // A labelling scored against itself is perfect.
    let o = micromanip(&["score-masks", "--pred", out, "--truth", out]);
    let score: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(score["ap50"], 1.0);
}

#[test]
fn bad_masks_are_explained() {
    let dir = tempfile::tempdir().unwrap();
    // An RGB photograph is not a label image.
    let o = micromanip(&[
        "score-masks",
        "--pred",
        &tile("3b070948.png"),
        "--truth",
        &tile("3b070948_labels.png"),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("not a label image") && stderr(&o).contains("3b070948.png"),
        "{}",
        stderr(&o)
    );
    // Masks of another size than the image.
    let sim = dir.path().join("t.png");
    let o = micromanip(&[
        "sim",
        "render",
        "--scene",
        "tissue",
        "--out",
        sim.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = micromanip(&[
        "plan",
        "--image",
        sim.to_str().unwrap(),
        "--masks",
        &tile("3b070948_labels.png"),
        "--all",
        "--um-per-px",
        "0.2",
        "--out",
        dir.path().join("p").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("label image is 320x256 but the image it segments is 1280x1024"),
        "{}",
        stderr(&o)
    );
    let o = micromanip(&[
        "segment",
        "--image",
        &tile("3b070948.png"),
        "--target",
        "nuclei",
        "--nucleus-radius-px",
        "-2",
        "--out",
        dir.path().join("x.png").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--nucleus-radius-px"), "{}", stderr(&o));
}

#[test]
fn plans_paths_around_segmented_sim_cells_in_px_and_um() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_owned();
    let o = micromanip(&[
        "sim",
        "render",
        "--scene",
        "tissue",
        "--seed",
        "3",
        "--out",
        &path("t.png"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = micromanip(&["segment", "--image", &path("t.png"), "--out", &path("labels.png")]);
    assert!(o.status.success(), "{}", stderr(&o));
    // A calibration of the simulated 5x rig, only to exercise the µm output.
    let small = common::write(
        dir.path(),
        "small.toml",
        "[camera]\nwidth_px = 640\nheight_px = 512\n",
    );
    let o = micromanip(&[
        "calibrate",
        "--sim",
        "dfts",
        "--config",
        &small,
        "--out",
        &path("cal"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let calib = path("cal/calib.toml");
    let o = micromanip(&[
        "plan",
        "--image",
        &path("t.png"),
        "--masks",
        &path("labels.png"),
        "--separated",
        "--calib",
        &calib,
        "--um-per-px",
        "0.203125",
        "--out",
        &path("plan"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path("plan/plan.json")).unwrap()).unwrap();
    let cuts = doc["plan"]["cuts"].as_array().unwrap();
    assert!(cuts.len() >= 5, "only {} cuts", cuts.len());
    assert_eq!(doc["plan"]["refused"].as_array().unwrap().len(), 0);
    assert_eq!(doc["robot_um"]["cuts"].as_array().unwrap().len(), cuts.len());
    let csv = std::fs::read_to_string(path("plan/paths.csv")).unwrap();
    let first = csv.lines().nth(1).unwrap();
    assert_eq!(first.split(',').count(), 7);
    assert!(
        first.split(',').all(|f| !f.is_empty()),
        "µm columns filled with --calib: {first}"
    );
    assert!(dir.path().join("plan/overlay.png").is_file());

    // Selecting every cell of packed tissue refuses them with reasons, never silently.
    let o = micromanip(&[
        "plan",
        "--image",
        &path("t.png"),
        "--masks",
        &path("labels.png"),
        "--all",
        "--um-per-px",
        "0.203125",
        "--out",
        &path("all"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let refused = std::fs::read_to_string(path("all/refused.csv")).unwrap();
    assert!(refused.lines().count() > 20, "{refused}");
    // Bad selections.
    let (image, masks) = (path("t.png"), path("labels.png"));
    for (args, expected) in [
        (vec!["--cells", "3,x"], "--cells"),
        (vec!["--cells", "60000"], "60000"),
        (vec![], "exactly one of"),
    ] {
        let out = path("bad");
        let mut all = vec![
            "plan",
            "--image",
            &image,
            "--masks",
            &masks,
            "--um-per-px",
            "0.2",
            "--out",
            &out,
        ];
        all.extend(args);
        let o = micromanip(&all);
        assert!(!o.status.success());
        assert!(stderr(&o).contains(expected), "{expected}: {}", stderr(&o));
    }
}
