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
    // A calibration at the image's own scale (plan refuses an --um-per-px that contradicts
    // it), rotated 30° and offset, written here rather than measured: this test is about
    // plan's µm output, `calibrate` has its own tests.
    let (scale, angle) = (0.203125_f64, 30f64.to_radians());
    let m = [
        [scale * angle.cos(), -scale * angle.sin()],
        [scale * angle.sin(), scale * angle.cos()],
    ];
    let t = [12000.0, 11000.0];
    let inv = [
        [angle.cos() / scale, angle.sin() / scale],
        [-angle.sin() / scale, angle.cos() / scale],
    ];
    let inv_t = [
        -(inv[0][0] * t[0] + inv[0][1] * t[1]),
        -(inv[1][0] * t[0] + inv[1][1] * t[1]),
    ];
    let calib = common::write(
        dir.path(),
        "calib.toml",
        &format!(
            "format_version = 1\nmethod = \"AFFINE\"\ndate = \"2026-12-22\"\npoints = 16\ninliers = 16\n\
             magnification = 40.0\num_per_px = {scale}\nmeasured_um_per_px = {scale}\nrobot_z_um = 12500.0\n\
             [robot_from_image]\nmatrix = [[{}, {}], [{}, {}]]\ntranslation = [{}, {}]\n\
             [image_from_robot]\nmatrix = [[{}, {}], [{}, {}]]\ntranslation = [{}, {}]\n\
             [residuals_um]\ncount = 16\nmean = 0.05\nmedian = 0.05\nq1 = 0.03\nq3 = 0.07\nmin = 0.01\nmax = 0.1\nrms = 0.06\n",
            m[0][0], m[0][1], m[1][0], m[1][1], t[0], t[1],
            inv[0][0], inv[0][1], inv[1][0], inv[1][1], inv_t[0], inv_t[1],
        ),
    );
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
    // Every point's µm is the calibration's map of its px.
    for row in csv.lines().skip(1) {
        let v: Vec<f64> = row.split(',').skip(3).map(|f| f.parse().unwrap()).collect();
        let (x, y) = (
            m[0][0] * v[0] + m[0][1] * v[1] + t[0],
            m[1][0] * v[0] + m[1][1] * v[1] + t[1],
        );
        assert!(
            (x - v[2]).abs() < 1e-6 && (y - v[3]).abs() < 1e-6,
            "{row}: expected ({x}, {y}) µm"
        );
    }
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

/// Even-odd rule: is `p` inside the closed polygon `poly`?
fn inside(poly: &[(f64, f64)], p: (f64, f64)) -> bool {
    let mut inside = false;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        if (a.1 > p.1) != (b.1 > p.1) && p.0 < a.0 + (p.1 - a.1) * (b.0 - a.0) / (b.1 - a.1) {
            inside = !inside;
        }
    }
    inside
}

#[test]
fn manual_clicks_become_a_closed_path_around_them() {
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
    let clicks: Vec<(f64, f64)> = (0..7)
        .map(|k| {
            let a = std::f64::consts::TAU * f64::from(k) / 7.0;
            (300.0 + 60.0 * a.cos(), 700.0 + 45.0 * a.sin())
        })
        .collect();
    let mut csv = String::from("outline,x_px,y_px\n");
    for (x, y) in &clicks {
        csv.push_str(&format!("5,{x},{y}\n"));
    }
    let clicks_csv = common::write(dir.path(), "clicks.csv", &csv);
    let o = micromanip(&[
        "plan",
        "--image",
        &path("t.png"),
        "--clicks",
        &clicks_csv,
        "--um-per-px",
        "0.203125",
        "--out",
        &path("manual"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path("manual/plan.json")).unwrap()).unwrap();
    let cut = &doc["plan"]["cuts"][0];
    assert_eq!(cut["source"], "manual");
    let points: Vec<(f64, f64)> = cut["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
        .collect();
    assert_eq!(points.first(), points.last(), "closed");
    let margin_px = (1.12 + 1.0) / 0.203125;
    for &c in &clicks {
        assert!(inside(&points, c), "click {c:?} not enclosed");
        let nearest = points
            .iter()
            .map(|p| (p.0 - c.0).hypot(p.1 - c.1))
            .fold(f64::MAX, f64::min);
        assert!(
            nearest >= margin_px - 0.5,
            "click {c:?} only {nearest:.2} px from the path"
        );
    }
    let bad = common::write(dir.path(), "bad.csv", "outline,x_px,y_px\n1,nan,3\n");
    let o = micromanip(&[
        "plan",
        "--image",
        &path("t.png"),
        "--clicks",
        &bad,
        "--um-per-px",
        "0.2",
        "--out",
        &path("b"),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("line 2: x_px \"nan\" is not a number") && stderr(&o).contains("bad.csv"),
        "{}",
        stderr(&o)
    );
}
