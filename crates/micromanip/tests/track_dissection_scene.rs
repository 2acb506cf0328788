//! `track` on the dissection scene with the default detector (issue 18): `--sim tissue` (the
//! motion cue, after the tool's seeking square), `--sim pipette` (a glass pipette: the
//! geometric detector) and `--frames` on a tissue sequence `sim record` made. These failed
//! with "the motion-cue detector never found the tip": the tissue scene started the tip 10 µm
//! out of focus. Seeds 21–23, none of those the tracker was developed on (3, 7, 11); 640x512
//! to keep each test short. Ground truth is used here only, to judge the run.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use std::path::Path;

use common::{check_loop_time, micromanip, stderr, write};

const SMALL: &str = "[camera]\nwidth_px = 640\nheight_px = 512\n";
const SEEDS: [&str; 3] = ["21", "22", "23"];

fn report(folder: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(folder.join("report.json")).unwrap()).unwrap()
}

/// The run found the tip, lost no frame, and its tracking error's mean is at most
/// `max_mean_px`; returns (mean, max) px.
fn check_tracked(folder: &Path, max_mean_px: f64) -> (f64, f64) {
    let r = report(folder);
    assert_eq!(r["ending"]["status"], "completed", "{r}");
    assert!(r["found_at_frame"].is_u64(), "tip not found: {r}");
    assert_eq!(r["frames_lost"], 0, "{r}");
    let m = &r["measured"];
    let tracked = r["frames"].as_u64().unwrap() - r["frames_seeking"].as_u64().unwrap();
    assert!(tracked >= 100, "{r}");
    assert_eq!(m["frames"].as_u64(), Some(tracked), "{r}");
    assert_eq!(
        m["frames_with_estimate"], m["frames"],
        "a frame without a measurement: {r}"
    );
    let (mean, max) = (
        m["mean_error_px"].as_f64().unwrap(),
        m["max_error_px"].as_f64().unwrap(),
    );
    assert!(mean <= max_mean_px, "{}: mean {mean} px (max {max})", r["source"]);
    // A loop time on every row of the trace (the frames after a seek, or every frame of a
    // recording).
    let times = check_loop_time(folder, &r["loop_time"]);
    let rows = std::fs::read_to_string(folder.join("trace.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(times.len(), rows);
    assert!(rows as u64 >= tracked, "{rows} rows, {tracked} tracked");
    eprintln!(
        "{}: loop time p50 {:.0} µs, p95 {:.0}, p99 {:.0}, max {:.0}",
        r["source"],
        r["loop_time"]["p50_us"].as_f64().unwrap(),
        r["loop_time"]["p95_us"].as_f64().unwrap(),
        r["loop_time"]["p99_us"].as_f64().unwrap(),
        r["loop_time"]["max_us"].as_f64().unwrap()
    );
    (mean, max)
}

fn track_sim(scene: &str, seed: &str, cfg: &str, out: &Path) {
    let o = micromanip(&[
        "track",
        "--sim",
        scene,
        "--seed",
        seed,
        "--config",
        cfg,
        "--count",
        "200",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{scene} seed {seed}: {}", stderr(&o));
}

#[test]
fn track_finds_and_follows_the_tip_on_tissue() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(dir.path(), "small.toml", SMALL);
    for seed in SEEDS {
        let out = dir.path().join(format!("tissue-{seed}"));
        track_sim("tissue", seed, &cfg, &out);
        let r = report(&out);
        assert_eq!(r["detector"], "motion-cue", "{r}");
        // The seek: the tip was found while the tool made its square, before tracking.
        assert!(r["frames_seeking"].as_u64().unwrap() > 0, "{r}");
        let (mean, max) = check_tracked(&out, 1.0);
        eprintln!("tissue seed {seed}: mean {mean:.3} px, max {max:.3} px");
    }
}

#[test]
fn track_finds_and_follows_the_glass_pipette() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(dir.path(), "small.toml", SMALL);
    for seed in SEEDS {
        let out = dir.path().join(format!("pipette-{seed}"));
        track_sim("pipette", seed, &cfg, &out);
        let r = report(&out);
        assert_eq!(r["detector"], "geometric", "{r}");
        assert_eq!(r["config"]["tool"], "glass", "{r}");
        // The simulated glass apex fades out over its last ~6 px (1.1 µm) at focus, and the
        // geometric detector puts the tip where the walls become visible: its detections, which
        // anchor the tracker, sit that far behind the true apex along the axis (2.2–4.2 px
        // mean over these seeds, docs/tracking.md). Finding the faint apex is issue 17's; this
        // test holds the tracking itself: found, no frame lost, within that bias.
        let (mean, max) = check_tracked(&out, 5.0);
        eprintln!("pipette seed {seed}: mean {mean:.3} px, max {max:.3} px");
    }
}

#[test]
fn track_follows_a_recorded_tissue_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(dir.path(), "small.toml", SMALL);
    let rec = dir.path().join("rec");
    let o = micromanip(&[
        "sim",
        "record",
        "--scene",
        "tissue",
        "--config",
        &cfg,
        "--motion",
        "square",
        "--seed",
        "22",
        "--frames",
        "200",
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("track");
    let o = micromanip(&[
        "track",
        "--frames",
        rec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = report(&out);
    assert_eq!(r["detector"], "motion-cue", "{r}");
    let (mean, max) = check_tracked(&out, 1.0);
    eprintln!("recorded tissue seed 22: mean {mean:.3} px, max {max:.3} px");
}
