//! `micromanip dissect` end to end on the simulator's 40x tissue scene (640x512 to keep it
//! quick, one cell): calibrate, segment, plan, cut under MPC, judge the cell by ground truth.
//!
//! Measured (2026-12-14, 640x512, defaults: 10 µm/s, N = 20, tip 1.5 µm below the section's
//! top, clearance 1 µm; path error = true tip to the planned path in the image, µm):
//! - seed 7, one cell (this test): intact, mask IoU 0.94, path error mean ≈ 0.1 µm.
//! - seeds 1–20, `--max-cells 3` (36 cells cut): 34 intact (94.4 %; target ≥ 95 %), 2
//!   damaged by segmentation errors, none not freed, no run stopped; path error mean of the
//!   per-cell means 0.156 µm (target ≤ 0.3 µm), worst 1.15 µm. At the default 1280x1024
//!   (2026-12-15): 58 of 60 intact (96.7 %). See the `dissect_cmd` docs.
//! - `--trial circle|rectangle` (these tests, seed 7 at 640x512, 2026-12-15): path error
//!   mean 0.14 / 0.11 µm, max 0.40 / 0.72 µm; at 1280x1024 over seven other seeds, 14 of 14 laps
//!   within the 0.3 / 1 µm.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::{check_loop_time, micromanip, stderr, write};

#[test]
fn dissects_one_cell_on_the_tissue_scene() {
    let (_dir, out, o) = one_cell(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["ending"]["status"], "completed", "{}", report["ending"]);
    let cells = report["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 1, "{report}");
    let cell = &cells[0];
    assert_eq!(cell["completed"], true);
    assert_eq!(cell["outcome"], "intact", "{cell}");
    assert!(cell["mask_iou"].as_f64().unwrap() > 0.8, "{cell}");
    let mean = cell["path_error_um"]["mean"].as_f64().unwrap();
    assert!(mean < 0.2, "path error mean {mean} µm");
    assert_eq!(report["success_rate"], 1.0);
    // The focal sweep before the cut puts the apex at the commanded 1.5 µm on average
    // (simulator truth; the tilt along the path spreads it).
    let depth = cell["true_depth_um"]["mean"].as_f64().unwrap();
    assert!((depth - 1.5).abs() < 0.75, "true depth {depth} µm");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("<svg") && html.contains("overlay.png"),
        "report.html lacks its plot or overlay"
    );
    assert!(out.join("overlay.png").exists());
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let rows = trace.lines().count();
    assert!(rows > 100, "{rows} trace rows");
    // Every control frame of the cut is timed, and the report's distribution is theirs.
    let times = check_loop_time(&out, &report["loop_time"]);
    assert_eq!(times.len(), rows - 1);
    assert_eq!(
        cell["loop_time"]["count"], report["loop_time"]["count"],
        "one cut"
    );
}

#[test]
fn refuses_a_scene_without_a_section() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d");
    let o = micromanip(&["dissect", "--sim", "dfts", "--out", out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no section"), "{}", stderr(&o));
}

#[test]
fn trial_arguments_are_checked_before_anything_moves() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d");
    let out = out.to_str().unwrap();
    for (extra, says) in [
        (
            &["--trial", "triangle"][..],
            "invalid value 'triangle' for '--trial",
        ),
        (
            &["--trial", "circle", "--cells", "3"][..],
            "leave out the cells and the masks",
        ),
        (
            &["--trial", "circle", "--trial-size-um", "-5"][..],
            "--trial-size-um",
        ),
        (
            &["--controller", "pid"][..],
            "invalid value 'pid' for '--controller",
        ),
        (
            &["--controller", "pservo", "--gain-per-s", "0"][..],
            "--gain-per-s",
        ),
    ] {
        let mut args = vec!["dissect", "--sim", "tissue", "--out", out];
        args.extend_from_slice(extra);
        let o = micromanip(&args);
        assert!(!o.status.success(), "{extra:?}");
        assert!(stderr(&o).contains(says), "{extra:?}: {}", stderr(&o));
        assert!(!std::path::Path::new(out).join("report.json").exists());
    }
}

/// The dissection paper's accuracy figures (its Fig. 8 g, h: 50 µm, at most 0.61 µm off) through
/// the whole workflow: calibrate, approach, focal sweep, background pass, lower into the
/// section, one lap under MPC on the tracked tip. The targets: mean ≤ 0.3 µm, max ≤ 1 µm
/// (the true tip in the image against the planned path; the survey over seeds is in the
/// `dissect_cmd` docs).
fn trial_lap(figure: &str) {
    let (_dir, out, o) = one_cell(&["--trial", figure]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let lap = &report["cells"][0];
    assert_eq!(lap["completed"], true, "{report}");
    let (mean, max) = (
        lap["path_error_um"]["mean"].as_f64().unwrap(),
        lap["path_error_um"]["max"].as_f64().unwrap(),
    );
    assert!(
        mean <= 0.3 && max <= 1.0,
        "{figure}: path error mean {mean} µm, max {max} µm"
    );
    let rows = std::fs::read_to_string(out.join("trace.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let steps = lap["reference_steps"].as_u64().unwrap() as usize;
    assert!(rows > steps, "{rows} trace rows for a {steps}-step lap");
}

#[test]
fn follows_the_papers_50_um_circle_within_the_targets() {
    trial_lap("circle");
}

#[test]
fn follows_the_papers_50_um_rectangle_within_the_targets() {
    trial_lap("rectangle");
}

/// Runs `dissect` on seed 7 at 640x512 for one cell with `extra` arguments; the folder (kept
/// alive by the returned guard), the run folder and the process output.
fn one_cell(extra: &[&str]) -> (tempfile::TempDir, std::path::PathBuf, std::process::Output) {
    let dir = tempfile::tempdir().unwrap();
    let config = write(
        dir.path(),
        "small.toml",
        "[camera]\nwidth_px = 640\nheight_px = 512\n",
    );
    let out = dir.path().join("dissect");
    let mut args = vec![
        "dissect",
        "--sim",
        "tissue",
        "--seed",
        "7",
        "--config",
        &config,
        "--max-cells",
        "1",
    ];
    args.extend_from_slice(extra);
    args.extend(["--out", out.to_str().unwrap()]);
    let o = micromanip(&args);
    (dir, out, o)
}

/// Runs one cut on seed 7 with a simulator disturbance; returns the exit status, stderr, report.
fn disturbed(flag: &str, value: &str) -> (bool, String, serde_json::Value, String) {
    let (_dir, out, o) = one_cell(&[flag, value]);
    let report = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    (o.status.success(), stderr(&o), report, trace)
}

#[test]
fn a_device_fault_stops_the_cut_lifts_the_tool_and_says_why() {
    let (ok, err, report, trace) = disturbed("--sim-fault", "limit-switch@40");
    assert!(!ok, "a fault must end the run with an error");
    assert!(
        err.contains("LimitSwitch") && err.contains("tool lifted"),
        "{err}"
    );
    let ending = &report["ending"];
    assert_eq!(ending["phase"], "cutting", "{ending}");
    assert_eq!(ending["cause"]["fault"], "limit_switch", "{ending}");
    assert!(ending["reason"].as_str().unwrap().contains("fault"), "{ending}");
    assert_eq!(ending["safe_exit"]["lifted"], true);
    // Ground truth: the apex is out of the section again (it cut 1.5 µm below the top).
    let height = report["truth_final_tip_above_section_um"].as_f64().unwrap();
    assert!(height > 0.0, "the tip ends {height} µm above the section top");
    // No command after the fault: the 40 frames before it, one row each.
    assert_eq!(trace.lines().count() - 1, 40, "trace rows");
}

#[test]
fn a_manipulator_that_stops_answering_ends_the_run_with_the_reason() {
    let (ok, err, report, _) = disturbed("--sim-fault", "disconnected@40");
    assert!(!ok);
    assert!(err.contains("does not answer"), "{err}");
    assert!(
        err.contains("check the rig by hand"),
        "the report must not claim a lift: {err}"
    );
    let exit = &report["ending"]["safe_exit"];
    assert_eq!(exit["lifted"], false, "{exit}");
    assert_eq!(exit["stopped"], false, "{exit}");
    assert_eq!(report["cells"][0]["completed"], false);
}

#[test]
fn losing_the_tip_stops_within_one_frame_and_lifts() {
    // A bumped focus knob: the focal plane jumps 1.5 mm, the tracker loses the tip.
    let (ok, err, report, trace) = disturbed("--sim-defocus-um", "1500@40");
    assert!(!ok);
    let reason = report["ending"]["reason"].as_str().unwrap();
    assert!(reason.contains("lost the tip at frame"), "{err}");
    let lost_frame: u64 = reason.rsplit(' ').next().unwrap().parse().unwrap();
    // The trace has one row per velocity command: the last is the frame before the lost one.
    let last = trace.lines().last().unwrap();
    let last_frame: u64 = last.split(',').nth(1).unwrap().parse().unwrap();
    assert_eq!(
        last_frame + 1,
        lost_frame,
        "a command was sent after the tip was lost: {last}"
    );
    assert_eq!(report["ending"]["safe_exit"]["lifted"], true);
    let height = report["truth_final_tip_above_section_um"].as_f64().unwrap();
    assert!(height > 0.0, "the tip ends {height} µm above the section top");
}
