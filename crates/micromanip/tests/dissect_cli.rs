//! `micromanip dissect` end to end on the simulator's 40x tissue scene (640x512 to keep it
//! quick, one cell): calibrate, segment, plan, cut under MPC, judge the cell by ground truth.
//!
//! Measured (2026-12-14, 640x512, defaults: 10 µm/s, N = 20, tip 1.5 µm below the section's
//! top, clearance 1 µm; path error = true tip to the planned path in the image, µm):
//! - seed 7, one cell (this test): intact, mask IoU 0.94, path error mean ≈ 0.1 µm.
//! - seeds 1–20, `--max-cells 3` (36 cells cut): 34 intact (94.4 %; target ≥ 95 %), 2
//!   damaged by segmentation errors, none not freed, no run stopped; path error mean of the
//!   per-cell means 0.156 µm (target ≤ 0.3 µm), worst 1.15 µm. See the `dissect_cmd` docs.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::{micromanip, stderr, write};

#[test]
fn dissects_one_cell_on_the_tissue_scene() {
    let dir = tempfile::tempdir().unwrap();
    let config = write(
        dir.path(),
        "small.toml",
        "[camera]\nwidth_px = 640\nheight_px = 512\n",
    );
    let out = dir.path().join("dissect");
    let o = micromanip(&[
        "dissect",
        "--sim",
        "tissue",
        "--seed",
        "7",
        "--config",
        &config,
        "--max-cells",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert!(report["aborted"].is_null(), "{}", report["aborted"]);
    let cells = report["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 1, "{report}");
    let cell = &cells[0];
    assert_eq!(cell["completed"], true);
    assert_eq!(cell["outcome"], "intact", "{cell}");
    assert!(cell["mask_iou"].as_f64().unwrap() > 0.8, "{cell}");
    let mean = cell["path_error_um"]["mean"].as_f64().unwrap();
    assert!(mean < 0.2, "path error mean {mean} µm");
    assert_eq!(report["success_rate"], 1.0);
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let rows = trace.lines().count();
    assert!(rows > 100, "{rows} trace rows");
}

#[test]
fn refuses_a_scene_without_a_section() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d");
    let o = micromanip(&["dissect", "--sim", "dfts", "--out", out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no section"), "{}", stderr(&o));
}
