//! `micromanip dfts` end to end on the simulator's 5x DFTS scene (640x512 to keep it quick):
//! motion-cue detection of the tip 375 µm off focus, self-focus, calibration, then the paper's
//! square (Fig. 11: four linear paths A–D) under the proportional visual servo with depth
//! compensation, and the safety stops.
//!
//! Measured (2026-12-15, 640x512, defaults: pservo K = 10/s, 25 µm/s, step depth compensation;
//! per segment A/B/C/D, mean orthogonal error in px; tracking error = tracked minus true tip
//! across the segment, path error = true tip to the segment's line; the paper's Fig. 11:
//! 0.31/0.41/0.23/0.26 px):
//! - 100 µm square in µm from the tip, seeds 1–12 (`micromanip dfts --path square_um.csv
//!   --config small.toml --seed S`): tracking error 0.03–0.42 px per segment (median 0.11),
//!   path error 0.10–0.41 px, largest single-frame path error 0.44–0.66 px, except seed 11
//!   (2.6 px on segment B: debris under the template drops the NCC score to 0.945 and the
//!   match jumps by up to 2 px).
//! - The runs below: seed 3 µm CSV 0.07–0.16 / 0.12–0.14 px (tracking / path); seed 7 px CSV
//!   and the same square as SVG (identical reports) 0.11–0.46 / 0.15–0.48 px; seed 5 56 µm
//!   SVG polygon 0.08 / 0.10–0.13 px; seed 7 under MPC 0.10–0.24 / 0.14–0.24 px. Single frames
//!   at most 0.89 px off the path.
//! - The largest errors come from the depth compensator: on the px square of seed 7 the DFTS
//!   step rule takes neutral 20 µm steps on the score's background-driven changes and ratchets
//!   the tip 40 µm (0.6 DOF) above focus, where the blurred template's match sits 0.4 px off
//!   the apex; with `--depth-compensation none` the same run gives 0.09–0.16 px.
//!
//! Thresholds: tracking error ≤ 0.5 px per segment (the brief's bound over the paper's worst
//! 0.41 px). Path error ≤ 0.6 px per segment: the servo puts the *tracked* tip on the path (the
//! tracked tip stays 0.10–0.23 px from it), so the true tip's error is the tracking error plus
//! that residue, and the tracking bound plus the motor's half step (0.18 px) rounds to 0.6 px.
//! No single frame more than 1.5 px off the path (seed 11's debris excursion is not among
//! these runs).

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use std::path::Path;

use common::{micromanip, stderr, write};
use serde_json::Value;

const SMALL: &str = "[camera]\nwidth_px = 640\nheight_px = 512\n";
/// The paper's square as 100 µm sides from the tip, clockwise on the display (y down).
const SQUARE_UM: &str = "x_um,y_um\n0,0\n100,0\n100,100\n0,100\n0,0\n";
/// A 28 px (98 µm) square near the centre of the 640x512 view, in pixels.
const SQUARE_PX: &str =
    "# the DFTS paper's square, image pixels\nx_px,y_px\n306,242\n334,242\n334,270\n306,270\n306,242\n";
/// The same square as SVG path data with relative and absolute moves.
const SQUARE_SVG: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" width="640" height="512" viewBox="0 0 640 512">
  <!-- four linear paths A-D -->
  <path id="square" d="M 306 242 h 28 v 28 H 306 Z" fill="none" stroke="red"/>
</svg>
"#;
/// A 16 px (56 µm) square as a polygon.
const SMALL_SQUARE_SVG: &str = r#"<svg xmlns="http://www.w3.org/2000/svg" width="640" height="512">
  <polygon id="square56um" points="312,248 328,248 328,264 312,264"/>
</svg>
"#;

const MAX_TRACKING_ERROR_PX: f64 = 0.5;
const MAX_PATH_ERROR_MEAN_PX: f64 = 0.6;
const MAX_PATH_ERROR_PX: f64 = 1.5;

struct Run {
    out: std::path::PathBuf,
    output: std::process::Output,
    _dir: tempfile::TempDir,
}

fn dfts(path_name: &str, path_text: &str, seed: u64, extra: &[&str]) -> Run {
    let dir = tempfile::tempdir().unwrap();
    let config = write(dir.path(), "small.toml", SMALL);
    let path = write(dir.path(), path_name, path_text);
    let out = dir.path().join("run");
    let seed = seed.to_string();
    let mut args = vec![
        "dfts",
        "--path",
        &path,
        "--sim",
        "dfts",
        "--seed",
        &seed,
        "--config",
        &config,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let output = micromanip(&args);
    Run {
        out,
        output,
        _dir: dir,
    }
}

fn report(out: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

fn csv(path: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(str::to_owned).collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(str::to_owned))
                .collect()
        })
        .collect()
}

/// Checks a completed run of a four-sided square and returns its per-segment tracking errors.
fn check_square(run: &Run, label: &str) -> Vec<f64> {
    assert!(run.output.status.success(), "{label}: {}", stderr(&run.output));
    let r = report(&run.out);
    assert_eq!(r["ending"]["status"], "completed", "{label}: {}", r["ending"]);
    for key in [
        "source",
        "path",
        "config",
        "detect",
        "focus",
        "calibration",
        "servo",
        "segments",
        "overall",
        "frames",
        "time_s",
        "paper_fig11_mean_orthogonal_px",
        "files",
    ] {
        assert!(!r[key].is_null(), "{label}: no {key} in the report");
    }
    assert_eq!(r["path"]["closed"], true, "{label}");
    assert_eq!(r["focus"]["truth"]["within_half_depth_of_field"], true, "{label}");
    let segments = r["segments"].as_array().unwrap();
    let names: Vec<&str> = segments.iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["A", "B", "C", "D"], "{label}");
    let mut tracking = Vec::new();
    for s in segments {
        let name = s["name"].as_str().unwrap();
        assert!(s["frames"].as_u64().unwrap() > 50, "{label} {name}: {s}");
        assert_eq!(s["completed"], true, "{label} {name}");
        for figure in ["tracked_to_path", "tracking_error", "path_error"] {
            for key in ["mean_px", "max_px", "mean_um", "max_um"] {
                assert!(
                    s[figure][key].as_f64().is_some(),
                    "{label} {name}: no {figure}.{key}"
                );
            }
        }
        let t = s["tracking_error"]["mean_px"].as_f64().unwrap();
        let p = s["path_error"]["mean_px"].as_f64().unwrap();
        let p_max = s["path_error"]["max_px"].as_f64().unwrap();
        eprintln!(
            "{label} {name}: tracked to path {:.3} px, tracking error {t:.3} px, path error {p:.3} px (max {p_max:.3})",
            s["tracked_to_path"]["mean_px"].as_f64().unwrap()
        );
        assert!(
            t <= MAX_TRACKING_ERROR_PX,
            "{label} {name}: tracking error {t:.3} px"
        );
        assert!(
            p <= MAX_PATH_ERROR_MEAN_PX,
            "{label} {name}: path error {p:.3} px"
        );
        assert!(
            p_max <= MAX_PATH_ERROR_PX,
            "{label} {name}: path error max {p_max:.3} px"
        );
        tracking.push(t);
    }
    // Outputs: the trace has a row per traced frame, the HTML embeds both plots and the overlay.
    let trace = csv(&run.out.join("trace.csv"));
    assert_eq!(
        trace.len() as u64,
        r["frames"]["traced"].as_u64().unwrap(),
        "{label}"
    );
    assert!(trace.iter().any(|row| row["segment"] == "D"));
    // Every servo frame is timed (not the rows after it), and the report's distribution is theirs.
    let times = common::check_loop_time(&run.out, &r["loop_time"]);
    assert_eq!(
        times.len() as u64,
        r["frames"]["servo"].as_u64().unwrap(),
        "{label}"
    );
    let html = std::fs::read_to_string(run.out.join("report.html")).unwrap();
    for file in r["files"].as_array().unwrap() {
        assert!(
            run.out.join(file.as_str().unwrap()).is_file(),
            "{label}: {file} missing"
        );
    }
    let path_svg = std::fs::read_to_string(run.out.join("path.svg")).unwrap();
    assert!(path_svg.starts_with("<svg"));
    assert!(
        html.contains("tracked tip over the path"),
        "{label}: path.svg not inlined"
    );
    assert!(
        html.contains("orthogonal error against time"),
        "{label}: error.svg not inlined"
    );
    assert!(html.contains("<img src=\"overlay_zoom.png\"") && html.contains("<img src=\"overlay.png\""));
    assert!(html.contains("<td>A</td>"), "{label}: no segment table");
    tracking
}

#[test]
fn follows_the_papers_square_given_in_micrometres() {
    let run = dfts("square_um.csv", SQUARE_UM, 3, &[]);
    check_square(&run, "seed 3, µm CSV");
    let r = report(&run.out);
    assert_eq!(r["path"]["unit"], "um_from_tip");
    // 100 µm sides at the nominal 3.5 µm/px.
    let length = r["segments"][0]["length_um"].as_f64().unwrap();
    assert!((length - 100.0).abs() < 3.0, "{length}");
}

#[test]
fn pixel_csv_and_svg_give_the_same_run() {
    let csv_run = dfts("square.csv", SQUARE_PX, 7, &[]);
    let csv_errors = check_square(&csv_run, "seed 7, px CSV");
    let svg_run = dfts("square.svg", SQUARE_SVG, 7, &[]);
    let svg_errors = check_square(&svg_run, "seed 7, SVG path");
    assert_eq!(csv_errors, svg_errors, "the same vertices must give the same run");
    let r = report(&svg_run.out);
    assert_eq!(r["path"]["unit"], "px");
    assert!(r["path"]["source"]
        .as_str()
        .unwrap()
        .contains("<path id=\"square\">"));
    assert_eq!(r["segments"][1]["from_px"], serde_json::json!([334.0, 242.0]));
}

#[test]
fn follows_a_small_svg_polygon_and_under_mpc() {
    check_square(
        &dfts("small.svg", SMALL_SQUARE_SVG, 5, &[]),
        "seed 5, 56 µm SVG polygon",
    );
    let mpc = dfts("square_um.csv", SQUARE_UM, 7, &["--controller", "mpc"]);
    check_square(&mpc, "seed 7, µm CSV, MPC");
    assert_eq!(report(&mpc.out)["config"]["controller"], "mpc");
}

#[test]
fn bad_path_input_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    let run = |path: &str| {
        let o = micromanip(&["dfts", "--path", path, "--out", out.to_str().unwrap()]);
        assert!(!o.status.success(), "{path} was accepted");
        assert!(
            !out.exists(),
            "{path}: the output folder was created before the input was checked"
        );
        stderr(&o)
    };
    let missing = dir.path().join("nowhere.csv");
    let e = run(missing.to_str().unwrap());
    assert!(
        e.contains("cannot read path file") && e.contains("nowhere.csv"),
        "{e}"
    );
    let cases = [
        ("mm.csv", "x_mm,y_mm\n0,0\n10,0\n", "unknown unit \"mm\""),
        ("noheader.csv", "0,0\n10,0\n", "header"),
        ("empty.csv", "x_px,y_px\n", "at least 2"),
        (
            "outside.csv",
            "x_px,y_px\n320,256\n700,256\n",
            "outside the 640x512 px field of view",
        ),
        ("far.csv", "x_um,y_um\n0,0\n5000,0\n", "spans 5000.0 x 0.0 µm"),
        (
            "curve.svg",
            "<svg><path id=\"c\" d=\"M0 0 C 1 1 2 2 3 3\"/></svg>",
            "curve command 'C'",
        ),
        (
            "broken.svg",
            "<svg><path d=\"M0 0 L 5 5\"",
            "not a readable SVG document",
        ),
        (
            "two.svg",
            "<svg><path d=\"M0 0 L5 5\"/><polyline points=\"0,0 5,5\"/></svg>",
            "2 shape elements",
        ),
        ("notes.txt", "x_px,y_px\n0,0\n1,1\n", "must be .csv"),
    ];
    for (name, text, expected) in cases {
        let path = write(dir.path(), name, text);
        let config = write(dir.path(), "small.toml", SMALL);
        let o = micromanip(&[
            "dfts",
            "--path",
            &path,
            "--config",
            &config,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(!o.status.success(), "{name} was accepted");
        let e = stderr(&o);
        assert!(e.contains(expected), "{name}: expected {expected:?} in {e}");
        assert!(
            e.contains(name),
            "{name}: the message does not name the file: {e}"
        );
        assert!(!out.exists());
    }
}

/// The stop and the lift after the frame where the run stopped: the first command at or after
/// `frame` is `stop`, then only a vertical lift of `lift_um` from where the tool stopped.
fn check_stop_then_lift(out: &Path, frame: u64, lift_um: f64) {
    let commands = csv(&out.join("commands.csv"));
    let after: Vec<_> = commands
        .iter()
        .filter(|c| c["after_frame"].parse::<u64>().is_ok_and(|f| f >= frame))
        .collect();
    assert!(!after.is_empty(), "no command after frame {frame}");
    assert_eq!(after[0]["command"], "stop", "{:?}", after[0]);
    assert_eq!(
        after[0]["after_frame"],
        frame.to_string(),
        "the stop came late: {:?}",
        after[0]
    );
    let r = report(out);
    let exit = &r["ending"]["safe_exit"];
    assert_eq!(exit["lifted"], true, "{exit}");
    let from = exit["lift_from_um"].as_array().unwrap();
    let moves: Vec<_> = after.iter().filter(|c| c["command"] != "stop").collect();
    assert_eq!(moves.len(), 1, "only the lift may follow the stop: {moves:?}");
    let lift_cmd = moves[0];
    assert_eq!(lift_cmd["command"], "move_to");
    let value = |c: &std::collections::HashMap<String, String>, k: &str| c[k].parse::<f64>().unwrap();
    assert!((value(lift_cmd, "x_um") - from[0].as_f64().unwrap()).abs() < 1e-3);
    assert!((value(lift_cmd, "y_um") - from[1].as_f64().unwrap()).abs() < 1e-3);
    assert!((value(lift_cmd, "z_um") - from[2].as_f64().unwrap() - lift_um).abs() < 1e-3);
    // Ground truth: the apex rose by the lift (the robot's z is tilted ≤ 2° from the stage's).
    let trace = csv(&out.join("trace.csv"));
    let offset =
        |row: &std::collections::HashMap<String, String>| row["true_focus_offset_um"].parse::<f64>().unwrap();
    let at_stop = trace
        .iter()
        .find(|row| row["frame"] == frame.to_string())
        .unwrap();
    let last = trace.last().unwrap();
    assert_eq!(last["phase"], "lift");
    let rose = offset(last) - offset(at_stop);
    assert!((rose - lift_um).abs() < 5.0, "the tip rose {rose:.1} µm");
}

#[test]
fn a_device_fault_stops_lifts_and_reports_why() {
    let run = dfts(
        "square_um.csv",
        SQUARE_UM,
        7,
        &["--sim-fault", "limit-switch@100"],
    );
    assert!(!run.output.status.success());
    let e = stderr(&run.output);
    assert!(
        e.contains("fault (limit switch)") && e.contains("tool lifted"),
        "{e}"
    );
    let r = report(&run.out);
    let ending = &r["ending"];
    assert_eq!(ending["status"], "stopped");
    assert_eq!(ending["cause"]["kind"], "device_fault");
    assert_eq!(ending["cause"]["fault"], "limit_switch");
    assert_eq!(ending["phase"], "servo");
    assert!(run.out.join("FAILED").is_file(), "a stopped run is marked");
    // The fault frame: the servo's 101st frame.
    let trace = csv(&run.out.join("trace.csv"));
    let servo: Vec<_> = trace
        .iter()
        .filter(|row| row["phase"] != "stop" && row["phase"] != "lift")
        .collect();
    assert_eq!(servo.len(), 101);
    let frame = servo[100]["frame"].parse::<u64>().unwrap();
    check_stop_then_lift(&run.out, frame, 100.0);
    // What was measured before the fault is kept.
    assert!(r["segments"][0]["frames"].as_u64().unwrap() > 50);
    assert!(run.out.join("report.html").is_file());
}

#[test]
fn a_manipulator_that_stops_answering_is_reported() {
    let run = dfts("square_um.csv", SQUARE_UM, 7, &["--sim-fault", "disconnected@30"]);
    assert!(!run.output.status.success());
    let e = stderr(&run.output);
    assert!(
        e.contains("(disconnected)") && e.contains("check the rig by hand"),
        "{e}"
    );
    let r = report(&run.out);
    let ending = &r["ending"];
    assert_eq!(ending["cause"]["fault"], "disconnected");
    assert_eq!(ending["safe_exit"]["lifted"], false, "no lift may be claimed");
    assert!(ending["safe_exit"]["stop_error"]
        .as_str()
        .unwrap()
        .contains("does not answer"));
    // Nothing reached the device after the fault.
    let commands = csv(&run.out.join("commands.csv"));
    let last_accepted = commands.iter().rev().find(|c| c["accepted"] == "true").unwrap();
    assert_eq!(last_accepted["command"], "move_to", "{last_accepted:?}");
    assert!(commands.last().unwrap()["accepted"] == "false");
}

#[test]
fn losing_the_tip_stops_within_one_frame_then_lifts() {
    // A bumped focus knob: the focal plane jumps 1500 µm at servo frame 100 and the template's
    // score falls below the tracker's lost threshold.
    let run = dfts("square_um.csv", SQUARE_UM, 7, &["--sim-defocus-um", "1500@100"]);
    assert!(!run.output.status.success());
    let e = stderr(&run.output);
    assert!(e.contains("lost the tip") && e.contains("tool lifted"), "{e}");
    let r = report(&run.out);
    let ending = &r["ending"];
    assert_eq!(ending["cause"]["kind"], "lost_tip", "{ending}");
    let trace = csv(&run.out.join("trace.csv"));
    let lost = trace.iter().find(|row| row["state"] == "lost").unwrap();
    assert_eq!(lost["phase"], "segment");
    let frame = lost["frame"].parse::<u64>().unwrap();
    let reason = ending["reason"].as_str().unwrap();
    assert!(
        reason.contains(&format!("lost the tip at frame {frame} ")),
        "{reason}"
    );
    check_stop_then_lift(&run.out, frame, 100.0);
}
