//! `micromanip bench vision` on a tiny recorded sequence: one JSON line per operation, named as
//! in `bench/baselines/baseline_cv.py`, and clear errors for arguments it cannot use.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::{micromanip, stderr};

const WIDTH: u32 = 160;
const HEIGHT: u32 = 128;
const TEMPLATE_SIDE: u32 = 32;

/// Every operation, in the order they are printed, with the size each reports.
const EXPECTED: [(&str, &str); 17] = [
    ("harness/noop", "-"),
    ("match_template_full/ccoeff_normed+minMaxLoc", "160x128"),
    ("match_template_full/sqdiff_normed+minMaxLoc", "160x128"),
    ("match_template_full/ccoeff_normed+coarse_to_fine", "160x128"),
    // The score map: (160 − 32 + 1) × (128 − 32 + 1).
    ("minMaxLoc/score_map", "129x97"),
    ("match_template_win128/ccoeff_normed+minMaxLoc", "160x128"),
    ("match_template_win128/sqdiff_normed+minMaxLoc", "160x128"),
    ("match_template_win128/ccoeff_normed+coarse_to_fine", "160x128"),
    ("track_step", "160x128"),
    ("absdiff", "160x128"),
    ("cornerHarris/b2k3", "160x128"),
    ("argmax/f32", "160x128"),
    ("motion_cue/absdiff+cornerHarris+argmax", "160x128"),
    ("motion_cue/detector_push", "160x128"),
    ("gaussian_blur/5x5", "160x128"),
    ("imread/png_gray", "160x128"),
    ("kalman_cv4/filterpy/predict+update", "4x2"),
];

/// Records 6 small DFTS frames into `dir/rec` and cuts a template around the tip of frame 0;
/// returns the folder, the template and the true tips (x, y) of the frames.
fn record(dir: &Path) -> (PathBuf, PathBuf, Vec<(f64, f64)>) {
    let config = dir.join("small.toml");
    std::fs::write(
        &config,
        format!("[camera]\nwidth_px = {WIDTH}\nheight_px = {HEIGHT}\n"),
    )
    .unwrap();
    let rec = dir.join("rec");
    let o = micromanip(&[
        "sim",
        "record",
        "--scene",
        "dfts",
        "--config",
        config.to_str().unwrap(),
        "--frames",
        "6",
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let truth = std::fs::read_to_string(rec.join("truth.csv")).unwrap();
    let tips: Vec<(f64, f64)> = truth
        .lines()
        .skip(1)
        .map(|line| {
            let fields: Vec<&str> = line.split(',').collect();
            (fields[2].parse().unwrap(), fields[3].parse().unwrap())
        })
        .collect();
    assert_eq!(tips.len(), 6);
    let frame = image::open(rec.join("frame_00000.png")).unwrap().to_luma8();
    let corner = |c: f64| c.round() as u32 - TEMPLATE_SIDE / 2;
    let template = image::imageops::crop_imm(
        &frame,
        corner(tips[0].0),
        corner(tips[0].1),
        TEMPLATE_SIDE,
        TEMPLATE_SIDE,
    )
    .to_image();
    let template_path = dir.join("template.png");
    template.save(&template_path).unwrap();
    (rec, template_path, tips)
}

/// Runs the benchmark briefly and checks every line: JSON, the expected names and sizes in
/// order, one thread, consistent figures.
fn bench_lines(frames: &Path, template: &Path) -> Output {
    let o = micromanip(&[
        "bench",
        "vision",
        "--frames",
        frames.to_str().unwrap(),
        "--template",
        template.to_str().unwrap(),
        "--target-s",
        "0.01",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout.clone()).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    let names: Vec<(&str, &str)> = lines
        .iter()
        .map(|l| (l["op"].as_str().unwrap(), l["size"].as_str().unwrap()))
        .collect();
    assert_eq!(names, EXPECTED);
    for line in &lines {
        assert_eq!(line["threads"], 1, "{line}");
        let (median, min) = (
            line["median_us"].as_f64().unwrap(),
            line["min_us"].as_f64().unwrap(),
        );
        assert!(min >= 0.0 && median >= min, "{line}");
        assert!((25..=20_000).contains(&line["reps"].as_u64().unwrap()), "{line}");
    }
    o
}

#[test]
fn bench_vision_prints_one_json_line_per_op_with_the_opencv_names() {
    let dir = tempfile::tempdir().unwrap();
    let (rec, template, tips) = record(dir.path());

    // Without ground truth the windows follow the best matches, and a note says so.
    let o = bench_lines(&rec, &template);
    assert!(stderr(&o).contains("no gt_tips.csv"), "{}", stderr(&o));

    // With a `gt_tips.csv` beside the folder, as make_inputs.py writes it, the windows follow
    // the true tips.
    let mut csv = String::from("size,frame,file,tip_x,tip_y\n");
    for (k, (x, y)) in tips.iter().enumerate() {
        csv += &format!("{WIDTH}x{HEIGHT},{k},rec/frame_{k:05}.png,{x},{y}\n");
    }
    std::fs::write(dir.path().join("gt_tips.csv"), csv).unwrap();
    let o = bench_lines(&rec, &template);
    assert!(!stderr(&o).contains("note"), "{}", stderr(&o));
}

#[test]
fn bench_vision_refuses_threads_missing_folders_and_oversized_templates() {
    let dir = tempfile::tempdir().unwrap();
    let (rec, template, _) = record(dir.path());
    let rec = rec.to_str().unwrap();
    let template = template.to_str().unwrap();
    let run = |args: &[&str]| {
        let mut all = vec!["bench", "vision"];
        all.extend(args);
        let o = micromanip(&all);
        assert!(!o.status.success(), "{args:?} accepted");
        assert!(o.stdout.is_empty(), "{args:?} printed results");
        stderr(&o)
    };

    let e = run(&["--frames", rec, "--template", template, "--threads", "2"]);
    assert!(e.contains("--threads 2") && e.contains("only 1"), "{e}");

    let e = run(&["--frames", "/no/such/folder", "--template", template]);
    assert!(e.contains("not found") && e.contains("/no/such/folder"), "{e}");

    let e = run(&["--frames", rec, "--template", "/no/such/template.png"]);
    assert!(
        e.contains("--template") && e.contains("/no/such/template.png"),
        "{e}"
    );

    let big = dir.path().join("big.png");
    image::GrayImage::from_fn(WIDTH + 1, 8, |x, _| image::Luma([x as u8]))
        .save(&big)
        .unwrap();
    let e = run(&["--frames", rec, "--template", big.to_str().unwrap()]);
    assert!(e.contains("larger than the 160x128 frames"), "{e}");
}

/// `bench control` on the MPC problem of `bench/baselines/` (its reference CSV is copied in
/// mm-control's test data; the manifest entry is written here as `make_inputs.py` writes it).
/// The closed loop's mean tracking error must equal OSQP's on the same problem (5.7086 µm in
/// `baseline_cv.py`'s accuracy line, OSQP at eps 1e-4).
#[test]
fn bench_control_times_the_mpc_and_reproduces_the_baselines_closed_loop() {
    let dir = tempfile::tempdir().unwrap();
    let reference =
        std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../mm-control/tests/data/mpc_ref.csv");
    std::fs::copy(&reference, dir.path().join("mpc_ref.csv")).unwrap();
    let manifest = r#"{"mpc": {"file": "mpc_ref.csv", "dt": 0.03333333333333333, "N": 20, "rho": 0.05, "steps": 300,
        "x_min": [-100.0, -60.0], "x_max": [100.0, 60.0], "u_min": [-120.0, -120.0], "u_max": [120.0, 120.0],
        "x0": [0.0, 0.0], "u_prev0": [0.0, 0.0]}}"#;
    std::fs::write(dir.path().join("manifest.json"), manifest).unwrap();
    let o = common::micromanip(&[
        "bench",
        "control",
        "--inputs",
        dir.path().to_str().unwrap(),
        "--passes",
        "3",
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let by_op = |op: &str| {
        lines
            .iter()
            .find(|l| l["op"] == op)
            .unwrap_or_else(|| panic!("no {op}"))
    };
    let step = by_op("mpc/N20/update+solve");
    assert_eq!(step["baseline_op"], "mpc/osqp_N20/update+solve");
    assert_eq!(step["size"], "80var_120con");
    assert!(step["median_us"].as_f64().unwrap() > 0.0);
    let accuracy = by_op("accuracy/mpc_N20")["mean_track_err_um"].as_f64().unwrap();
    assert!((accuracy - 5.7086).abs() < 2e-3, "mean tracking error {accuracy}");
    assert!(by_op("accuracy/servo_p")["mean_track_err_um"].as_f64().unwrap() > accuracy);
    let bad = common::micromanip(&["bench", "control", "--inputs", "/nonexistent-dir"]);
    assert!(!bad.status.success());
    assert!(common::stderr(&bad).contains("manifest.json"));
}
