//! `micromanip focus` on the simulator's DFTS trial (tip ±375 µm from focus) and on the real
//! holypipette z-stack (GPL data in `../shared/data`, skipped when absent). The 50-trial
//! statistics are in `mm-control/tests/self_focus_sim.rs`.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use std::path::PathBuf;

use common::{micromanip, stderr, write};

#[test]
fn self_focus_brings_the_dfts_tip_within_half_the_depth_of_field() {
    let dir = tempfile::tempdir().unwrap();
    let config = write(
        dir.path(),
        "small.toml",
        "[camera]\nwidth_px = 640\nheight_px = 512\n",
    );
    for (seed, offset) in [("3", "-375"), ("7", "375")] {
        let out = dir.path().join(format!("f{seed}"));
        let o = micromanip(&[
            "focus",
            "--sim",
            "dfts",
            "--seed",
            seed,
            "--config",
            &config,
            "--start-offset-um",
            offset,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
        assert_eq!(r["truth"]["within_half_depth_of_field"], true, "seed {seed}: {r}");
        assert!(
            r["moves"].as_u64().unwrap() <= 8,
            "seed {seed}: {} moves",
            r["moves"]
        );
        assert!(r["time_s_at_speed"].as_f64().unwrap() > 0.0);
        assert!(out.join("final.png").is_file());
    }
}

#[test]
fn picks_the_nominal_plane_of_the_real_glass_pipette_stack() {
    let stack =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/holypipette/stacks_2017-11-02");
    if !stack.is_dir() {
        eprintln!(
            "skipped: ../shared/data/holypipette not present (GPL data, not shipped in this repository)"
        );
        return;
    }
    let o = micromanip(&[
        "focus",
        "--stack",
        stack.to_str().unwrap(),
        "--prefix",
        "stack0.",
        "--tool",
        "glass",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["plane"], 8, "{r}");
    assert!(r["shape"].as_str().unwrap().starts_with("dip"), "{r}");
    // Without --prefix the folder's ten stacks collide, and the error says what to do.
    let o = micromanip(&["focus", "--stack", stack.to_str().unwrap(), "--tool", "glass"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--prefix"), "{}", stderr(&o));
}

#[test]
fn bad_focus_arguments_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("f");
    let out = out.to_str().unwrap();
    for (args, expected) in [
        (
            vec!["--sim", "dfts", "--measure", "sharpness", "--out", out],
            "--measure",
        ),
        (vec!["--sim", "dfts", "--tool", "wood", "--out", out], "--tool"),
        (
            vec!["--sim", "dfts", "--strategy", "random", "--out", out],
            "--strategy",
        ),
        (vec!["--sim", "dfts"], "--out"),
        (vec![], "--sim SCENE"),
        (vec!["--stack", out], "cannot read the stack folder"),
    ] {
        let mut all = vec!["focus"];
        all.extend(args);
        let o = micromanip(&all);
        assert!(!o.status.success());
        assert!(stderr(&o).contains(expected), "{expected}: {}", stderr(&o));
    }
}
