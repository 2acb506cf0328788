//! Workflows end to end over the real drivers and their protocol fakes (`tests/rigs/`): the
//! simulator's camera and tissue section, the manipulator a driver speaking its wire protocol
//! to the fake, which runs in process on simulated time and whose axes move the simulated
//! needle (`micromanip::rigs::tether`).
//!
//! Measured (2026-12-22, 640x512 tissue scene, seed 7, one cell, ci profile, machine loaded):
//! - `--sim`: cell 8 intact, path error mean 0.115 µm.
//! - `--rig fake-sensapex.toml` (Sensapex driver, loopback UDP): cell 8 intact, path error
//!   mean 0.117 µm. The same outcome; the figures differ a little because the tool's
//!   mechanics are the fake's (no backlash, latency or vibration, 5 nm steps, SMCP round trips)
//!   and not the simulator's (0.3 µm backlash, 8 ms latency, 50 nm steps), and the world sees
//!   the fake's position once a frame.
//! - `--rig fake-sutter.toml` (Sutter driver, pty): cell 8 intact, path error mean 0.184 µm.
//!   An MPC-200's slowest straight move is 81.25 µm/s and it ignores moves under 1 µm: near
//!   targets go in one straight run, far ones (the cut) in ~1 µm hops that the tool lags
//!   behind by up to a hop (`rigs::slow`), hence the larger error.
//! - A Sensapex or Sutter fake that goes silent mid-cut (`--sim-fault timeout@cutting:40`; it
//!   still executes what it receives): the run stops in the cutting phase with a timeout, the
//!   lift is sent blind, the tip ends above the section top (Sensapex: 7.6 µm), and the report
//!   says the lift could not be confirmed.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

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

/// The report of the `--sim` run on the same seed, made once for every test that compares
/// with it.
fn sim_report() -> &'static serde_json::Value {
    static SIM: OnceLock<serde_json::Value> = OnceLock::new();
    SIM.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sim");
        let o = dissect(
            &[
                "--sim",
                "tissue",
                "--seed",
                "7",
                "--config",
                &rig("small-tissue.toml"),
            ],
            &out,
        );
        assert!(o.status.success(), "{}", stderr(&o));
        report(&out)
    })
}

/// Dissects one cell over the rig file `name` and checks it has the outcome of `--sim` on the
/// same seed: completed, the same cell, intact, a path error mean of at most 0.3 µm on both and
/// within 0.15 µm of each other. Returns the run's report.
fn same_outcome_as_the_simulator(name: &str) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rig");
    let sim = std::thread::spawn(sim_report);
    let over_fake = dissect(&["--rig", &rig(name)], &out);
    let a = sim.join().unwrap();
    assert!(over_fake.status.success(), "{name}: {}", stderr(&over_fake));
    let b = report(&out);
    assert_eq!(b["ending"]["status"], "completed", "{name}: {}", b["ending"]);
    let (cell_a, cell_b) = (&a["cells"][0], &b["cells"][0]);
    assert!(cell_a["cell"].is_u64(), "{cell_a}");
    assert_eq!(
        cell_a["cell"], cell_b["cell"],
        "{name}: the same cell is planned on the same seed"
    );
    assert_eq!(cell_a["outcome"], cell_b["outcome"], "{name}: {cell_a}\n{cell_b}");
    assert_eq!(cell_b["outcome"], "intact", "{name}: {cell_b}");
    let (ea, eb) = (
        cell_a["path_error_um"]["mean"].as_f64().unwrap(),
        cell_b["path_error_um"]["mean"].as_f64().unwrap(),
    );
    eprintln!(
        "{name}: cell {} {}, path error mean {eb:.3} µm in {} s (--sim: cell {}, {ea:.3} µm in {} s)",
        cell_b["cell"], cell_b["outcome"], cell_b["time_s"], cell_a["cell"], cell_a["time_s"]
    );
    assert!(
        ea <= 0.3 && eb <= 0.3 && (ea - eb).abs() <= 0.15,
        "{name}: path error mean: sim {ea} µm, over the fake {eb} µm"
    );
    // Every command went through the driver: commands.csv has them.
    let commands = std::fs::read_to_string(out.join("commands.csv")).unwrap();
    assert!(
        commands.lines().count() > 100,
        "{name}: {} commands",
        commands.lines().count()
    );
    b
}

#[test]
fn dissect_over_the_sensapex_fake_has_the_simulators_outcome() {
    same_outcome_as_the_simulator("fake-sensapex.toml");
}

/// Regression: slow point-to-point moves went in 1 µm hops, one every fourth frame, and the
/// motion-cue seek never found the tip (`rigs::slow`).
#[test]
fn dissect_over_the_sutter_fake_has_the_simulators_outcome() {
    let b = same_outcome_as_the_simulator("fake-sutter.toml");
    assert_eq!(b["ending"]["status"], "completed");
}

/// A fake that goes silent mid-cut (it still executes what it receives, as a device whose
/// reply path has failed) over the rig file `name`: the run stops in the cutting phase with a
/// timeout, the lift goes out blind, the report says it could not be confirmed, and the fake's
/// true axes (the simulated tool is placed on them every frame) end above the section, where
/// the cut had the tip below it. Returns the report's safe exit.
fn silent_mid_cut_is_lifted_blind(name: &str) -> (serde_json::Value, String) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("silent");
    let o = dissect(&["--rig", &rig(name), "--sim-fault", "timeout@cutting:40"], &out);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(err.contains("stopped during cutting"), "{name}: {err}");
    assert!(
        err.contains("could not be confirmed") && err.contains("check the rig by hand"),
        "{name}: {err}"
    );
    let folder = find_run_folder(dir.path(), "silent");
    let r = failed_report(&folder);
    let ending = &r["ending"];
    assert_eq!(ending["status"], "stopped", "{name}: {ending}");
    assert_eq!(ending["phase"], "cutting", "{name}: {ending}");
    assert_eq!(ending["cause"]["fault"], "timeout", "{name}: {ending}");
    // Nothing the device says confirms the lift...
    let exit = &ending["safe_exit"];
    assert_eq!(exit["lifted"], false, "{name}: {exit}");
    assert_eq!(exit["lift_unconfirmed"], true, "{name}: {exit}");
    assert!(
        exit["lift_error"]
            .as_str()
            .is_some_and(|e| e.contains("could not be confirmed")),
        "{name}: {exit}"
    );
    // ...but the device executed it.
    let above = r["truth_final_tip_above_section_um"].as_f64().unwrap();
    assert!(
        above > 0.0,
        "{name}: the tip ends {above} µm above the section top"
    );
    let commands = std::fs::read_to_string(folder.join("commands.csv")).unwrap();
    let last = commands.lines().last().unwrap();
    assert!(
        last.contains("move_to") && last.ends_with("false"),
        "{name}: {last}"
    );
    eprintln!("{name}: silent mid-cut, the tip ends {above:.2} µm above the section top");
    (exit.clone(), err)
}

#[test]
fn a_sensapex_fake_that_goes_silent_mid_cut_is_lifted_blind_and_the_report_says_why() {
    let (exit, err) = silent_mid_cut_is_lifted_blind("fake-sensapex.toml");
    // A Sensapex Stop is a request that waits for its ACK.
    assert_eq!(exit["stopped"], false, "{exit}");
    assert!(err.contains("did not answer"), "{err}");
}

#[test]
fn a_sutter_fake_that_goes_silent_mid_cut_is_lifted_blind_and_the_report_says_why() {
    silent_mid_cut_is_lifted_blind("fake-sutter.toml");
}

/// The Sutter's slow moves (`rigs::slow`) on the fake's own axes, one frame (60 frames/s) at a
/// time: a seek square's side goes in one straight run that moves the tool in more than 5
/// frames in a row (the motion cue's consensus) and still takes the commanded time; a far
/// target (what the guard makes of the cut's velocity) is followed in hops of about 1 µm.
#[test]
fn a_sutter_seeks_in_one_run_and_follows_far_targets_in_hops_at_the_commanded_pace() {
    use micromanip::rigs::file::ManipulatorKind;
    use micromanip::rigs::tether::{start_fake, RunningFake};
    use mm_core::Vector3;
    use mm_drivers::time::{DriverClock, VirtualTime};
    use mm_rig::Manipulator;

    const FRAME: std::time::Duration = std::time::Duration::from_nanos(16_666_667);
    let time = VirtualTime::new();
    let (fake, mut arm, _) = start_fake(ManipulatorKind::Sutter, 1, [12_500.0; 3], &time).unwrap();
    let RunningFake::Sutter(sutter, _) = &fake else {
        panic!("not a Sutter fake")
    };
    let start = arm.position().unwrap();
    // A seek square's side at 0.2 µm/px, at its seek speed.
    let corner = start + Vector3::new(8.32, 0.0, 0.0);
    let moves_before = sutter.targets().len();
    let t0 = time.now();
    arm.move_to(corner, 16.64).unwrap();
    let (mut last_x, mut run, mut longest_run) = (start.x, 0, 0);
    while arm.status().unwrap().moving {
        time.sleep(FRAME);
        let x = fake.true_position_um()[0];
        run = if x != last_x { run + 1 } else { 0 };
        longest_run = longest_run.max(run);
        last_x = x;
        assert!(
            time.now().saturating_since(t0).as_secs_f64() < 2.0,
            "the side never ended"
        );
    }
    let took = time.now().saturating_since(t0).as_secs_f64();
    assert!((0.5..0.6).contains(&took), "8.32 µm at 16.64 µm/s took {took} s");
    assert_eq!(sutter.targets().len() - moves_before, 1, "one straight run");
    assert!(
        longest_run >= 6,
        "the tool moved in {longest_run} frames in a row"
    );
    assert!((fake.true_position_um()[0] - corner.x).abs() <= 1.0 / 16.0);
    // A far target at the cut's 10 µm/s: after 1 s the tool is within a hop of the set point.
    let far = corner + Vector3::new(0.0, 5_000.0, 0.0);
    let moves_before = sutter.targets().len();
    arm.move_to(far, 10.0).unwrap();
    for _ in 0..60 {
        time.sleep(FRAME);
        arm.status().unwrap();
    }
    let y = fake.true_position_um()[1] - corner.y;
    assert!((8.8..=10.1).contains(&y), "moved {y} µm in 1 s at 10 µm/s");
    let hops = sutter.targets().len() - moves_before;
    assert!((8..=10).contains(&hops), "{hops} hops");
    arm.stop().unwrap();
    assert!(sutter.violations().is_empty(), "{:?}", sutter.violations());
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
