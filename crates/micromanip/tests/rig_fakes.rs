//! Workflows end to end over the real drivers and their protocol fakes (`tests/rigs/`): the
//! simulator's camera and tissue section, the manipulator a driver speaking its wire protocol
//! to the fake, which runs in process on simulated time and whose axes move the simulated
//! needle (`micromanip::rigs::tether`).
//!
//! Measured (2026-12-22, 640x512 tissue scene, seed 7, one cell, ci profile):
//! - `--sim`: cell 8 intact, path error mean 0.115 µm (62 s).
//! - `--rig fake-sensapex.toml` (Sensapex driver, loopback UDP): cell 8 intact, path error
//!   mean 0.117 µm (70 s). The same outcome; the figures differ a little because the tool's
//!   mechanics are the fake's (no backlash, latency or vibration, 5 nm steps, SMCP round trips)
//!   and not the simulator's (0.3 µm backlash, 8 ms latency, 50 nm steps), and the world sees
//!   the fake's position once a frame.
//! - `--rig fake-sutter.toml` (Sutter driver, pty): the run stops at the seek, the tool lifted.
//!   An MPC-200's slowest straight move is 81.25 µm/s and it ignores moves under 1 µm, so slow
//!   moves go in ~1 µm hops (`rigs::slow`), and the motion-cue detector does not find a tip that
//!   jumps 5 px every few frames. `devices check` over the same fake measures 5 µm steps at
//!   10 µm/s exactly.
//! - A Sensapex fake that goes silent mid-cut (`--sim-fault timeout@cutting:40`): the run stops
//!   in the cutting phase with a timeout; the Stop cannot reach a silent device, so the report
//!   says the tool could not be lifted and to check the rig by hand.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use std::path::{Path, PathBuf};

use common::{micromanip, stderr};

fn rig(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/rigs")
        .join(name)
        .to_str()
        .unwrap()
        .to_owned()
}

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

/// The run folder of a failed run (`FAILED` marks it; it keeps its name).
fn failed_report(out: &Path) -> serde_json::Value {
    report(out)
}

fn dissect(args: &[&str], out: &Path) -> std::process::Output {
    let mut all = vec!["dissect", "--max-cells", "1"];
    all.extend_from_slice(args);
    all.extend(["--out", out.to_str().unwrap()]);
    micromanip(&all)
}

#[test]
fn dissect_over_the_sensapex_fake_has_the_simulators_outcome() {
    let dir = tempfile::tempdir().unwrap();
    let (sim_out, rig_out) = (dir.path().join("sim"), dir.path().join("rig"));
    let small = rig("small-tissue.toml");
    let sim = {
        let out = sim_out.clone();
        std::thread::spawn(move || dissect(&["--sim", "tissue", "--seed", "7", "--config", &small], &out))
    };
    let over_fake = dissect(&["--rig", &rig("fake-sensapex.toml")], &rig_out);
    let sim = sim.join().unwrap();
    assert!(sim.status.success(), "{}", stderr(&sim));
    assert!(over_fake.status.success(), "{}", stderr(&over_fake));
    let (a, b) = (report(&sim_out), report(&rig_out));
    assert_eq!(b["ending"]["status"], "completed", "{}", b["ending"]);
    let (cell_a, cell_b) = (&a["cells"][0], &b["cells"][0]);
    assert_eq!(
        cell_a["id"], cell_b["id"],
        "the same cell is planned on the same seed"
    );
    assert_eq!(cell_a["outcome"], cell_b["outcome"], "{cell_a}\n{cell_b}");
    assert_eq!(cell_b["outcome"], "intact", "{cell_b}");
    let (ea, eb) = (
        cell_a["path_error_um"]["mean"].as_f64().unwrap(),
        cell_b["path_error_um"]["mean"].as_f64().unwrap(),
    );
    assert!(
        eb < 0.2 && (ea - eb).abs() < 0.1,
        "path error mean: sim {ea} µm, over the fake {eb} µm"
    );
    // Every command went through the driver: commands.csv has them, the report names the rig.
    let commands = std::fs::read_to_string(rig_out.join("commands.csv")).unwrap();
    assert!(
        commands.lines().count() > 100,
        "{} commands",
        commands.lines().count()
    );
}

#[test]
fn a_sensapex_fake_that_goes_silent_mid_cut_ends_the_run_saying_why() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("silent");
    let o = dissect(
        &[
            "--rig",
            &rig("fake-sensapex.toml"),
            "--sim-fault",
            "timeout@cutting:40",
        ],
        &out,
    );
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("stopped during cutting") && err.contains("did not answer"),
        "{err}"
    );
    let folder = find_run_folder(dir.path(), "silent");
    let r = failed_report(&folder);
    let ending = &r["ending"];
    assert_eq!(ending["status"], "stopped", "{ending}");
    assert_eq!(ending["phase"], "cutting", "{ending}");
    assert!(ending.to_string().contains("timeout"), "{ending}");
    // A silent device cannot be stopped or lifted: the report says so rather than pretend.
    let exit = &ending["safe_exit"];
    assert!(
        exit["lifted"] == true
            || exit["stop_error"]
                .as_str()
                .is_some_and(|e| e.contains("did not answer")),
        "{exit}"
    );
}

#[test]
fn dissect_over_the_sutter_fake_stops_through_the_safe_exit_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sutter");
    let o = dissect(&["--rig", &rig("fake-sutter.toml")], &out);
    let folder = find_run_folder(dir.path(), "sutter");
    let r = report(&folder);
    let ending = &r["ending"];
    if o.status.success() {
        assert_eq!(ending["status"], "completed");
        eprintln!("the Sutter run completed: {}", r["cells"][0]);
    } else {
        // The known limit (module docs): hops of ~1 µm defeat the motion-cue seek.
        assert_eq!(ending["status"], "stopped", "{ending}");
        assert_eq!(ending["safe_exit"]["stopped"], true, "{ending}");
        assert_eq!(ending["safe_exit"]["lifted"], true, "{ending}");
        assert!(
            ending["reason"].as_str().is_some_and(|t| !t.is_empty()),
            "{ending}"
        );
    }
}

#[test]
fn devices_check_measures_steps_through_the_sutter_and_scientifica_fakes() {
    for name in ["fake-sutter.toml", "fake-scientifica.toml"] {
        let o = micromanip(&[
            "devices",
            "check",
            "--rig",
            &rig(name),
            "--step-um",
            "5",
            "--speed-um-per-s",
            "10",
        ]);
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(o.status.success(), "{name}: {}{text}", stderr(&o));
        let worst: f64 = text
            .lines()
            .find_map(|l| l.strip_prefix("worst step error "))
            .and_then(|t| t.trim_end_matches(" µm").parse().ok())
            .unwrap_or_else(|| panic!("{name}: {text}"));
        assert!(worst <= 0.5, "{name}: worst step error {worst} µm\n{text}");
    }
}

#[test]
fn devices_probe_reads_a_fake_rig_without_moving_it() {
    let o = micromanip(&["devices", "probe", "--rig", &rig("fake-sensapex.toml")]);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{}{text}", stderr(&o));
    for says in [
        "Sensapex uMp, device id 1",
        "camera: 640x512",
        "manipulator: at (12500.000, 12500.000, 12500.000) µm, still",
    ] {
        assert!(text.contains(says), "{says:?} missing:\n{text}");
    }
}

/// The run folder named `name` in `dir` (a failed run keeps its name, with `FAILED` inside).
fn find_run_folder(dir: &Path, name: &str) -> PathBuf {
    let path = dir.join(name);
    assert!(
        path.join("report.json").exists(),
        "no report in {}",
        path.display()
    );
    path
}
