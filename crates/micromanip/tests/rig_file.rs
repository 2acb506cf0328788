//! Rig files: bad keys and values are refused with the key and the file named, `--rig` and
//! `--sim` exclude each other, and the rig file's limits are the guard's (a fuzzed sequence of
//! jogs through each driver over its fake never leaves the box).

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use std::path::Path;

use common::{micromanip, stderr, write};
use micromanip::rigs::file::RigFile;
use micromanip::rigs::{RigChoice, RigSetup};
use mm_core::Vector3;
use proptest::prelude::*;

fn parse_err(text: &str) -> String {
    format!(
        "{:#}",
        RigFile::parse(text, Path::new("/lab/rig.toml")).unwrap_err()
    )
}

const SIM_CAMERA: &str = "[camera]\nkind = \"sim\"\n";

#[test]
fn bad_rig_files_are_refused_naming_the_key_and_the_file() {
    for (text, says) in [
        (format!("{SIM_CAMERA}[manipulator]\nkind = \"sensapex\"\nadress = \"x\"\n"), "adress"),
        (format!("{SIM_CAMERA}[manipulator]\nkind = \"thorlabs\"\n"), "thorlabs"),
        (format!("{SIM_CAMERA}[manipulator]\nkind = \"sutter\"\nfake = true\ndrive = 7\n"), "manipulator.drive = 7"),
        (format!("{SIM_CAMERA}[manipulator]\nkind = \"sensapex\"\n"), "manipulator.address is required"),
        (
            format!("{SIM_CAMERA}[manipulator]\nkind = \"sensapex\"\naddress = \"169.254.255.255\"\n"),
            "broadcast",
        ),
        (format!("{SIM_CAMERA}[manipulator]\nkind = \"sensapex\"\naddress = \"10.0.0.2\"\nport = \"/dev/ttyUSB0\"\n"), "manipulator.port is only for"),
        (
            "[camera]\nkind = \"replay\"\npath = \"f\"\n[manipulator]\nkind = \"none\"\n".to_owned(),
            "pixel_size_um is required",
        ),
        (
            "pixel_size_um = 0.2\n[camera]\nkind = \"replay\"\npath = \"f\"\n[manipulator]\nkind = \"sutter\"\nfake = true\n".to_owned(),
            "manipulator.fake = true needs camera.kind = \"sim\"",
        ),
        (
            format!("{SIM_CAMERA}[manipulator]\nkind = \"sim\"\n[limits]\nmin_um = [0, 0, 10]\nmax_um = [1, 1, 5]\nmax_speed_um_per_s = 5\n"),
            "limits.min_um[2] = 10",
        ),
        (
            format!("{SIM_CAMERA}[manipulator]\nkind = \"sim\"\n[limits]\nmin_um = [0, 0, 0]\nmax_um = [1, 1, 5]\nmax_speed_um_per_s = -5\n"),
            "limits.max_speed_um_per_s = -5",
        ),
        (format!("{SIM_CAMERA}fps = 30\n[manipulator]\nkind = \"sim\"\n"), "camera.fps is only for"),
        (
            "pixel_size_um = 0.2\n[camera]\nkind = \"genicam\"\naddress = \"127.0.0.1\"\npixel_format = \"RGB8\"\n[manipulator]\nkind = \"none\"\n".to_owned(),
            "camera.pixel_format = \"RGB8\"",
        ),
    ] {
        let e = parse_err(&text);
        assert!(e.contains(says), "{text}\n--- said: {e}");
        assert!(e.contains("/lab/rig.toml"), "the file is not named: {e}");
    }
}

#[test]
fn rig_and_sim_exclude_each_other_and_a_missing_rig_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let o = micromanip(&[
        "dissect",
        "--sim",
        "tissue",
        "--rig",
        "rig.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("cannot be used with"), "{}", stderr(&o));
    let missing = dir.path().join("nowhere.toml");
    let o = micromanip(&[
        "calibrate",
        "--rig",
        missing.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("nowhere.toml"), "{}", stderr(&o));
    let bad = write(
        dir.path(),
        "rig.toml",
        "[camera]\nkind = \"sim\"\nscene = \"moon\"\n[manipulator]\nkind = \"sim\"\n",
    );
    let o = micromanip(&["focus", "--rig", &bad, "--out", out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("camera.scene"), "{}", stderr(&o));
}

/// A rig file over the simulator's camera whose manipulator is `kind`'s fake, with `limits`.
fn fake_rig(dir: &Path, kind: &str, min: [f64; 3], max: [f64; 3], speed: f64) -> std::path::PathBuf {
    let text = format!(
        "[camera]\nkind = \"sim\"\nscene = \"dfts\"\nconfig = \"small.toml\"\n\n[manipulator]\nkind = \"{kind}\"\nfake = true\n\n\
         [limits]\nmin_um = [{}, {}, {}]\nmax_um = [{}, {}, {}]\nmax_speed_um_per_s = {speed}\n",
        min[0], min[1], min[2], max[0], max[1], max[2]
    );
    write(dir, "small.toml", "[camera]\nwidth_px = 160\nheight_px = 128\n");
    std::path::PathBuf::from(write(dir, "rig.toml", &text))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 6, ..ProptestConfig::default() })]

    /// Random jogs (many far outside the box) through the rig file's guard: the devices'
    /// positions never leave the rig file's box, and the guard's limits lie inside it.
    #[test]
    fn jogs_never_leave_the_rig_files_box(
        driver in prop::sample::select(vec!["sensapex", "sutter"]),
        half in prop::array::uniform3(5.0f64..40.0),
        jogs in prop::collection::vec((prop::array::uniform3(-120.0f64..120.0), 90.0f64..400.0), 4..8),
    ) {
        let dir = tempfile::tempdir().unwrap();
        // The simulated scene's tool starts at the middle of its travel (12500 µm each axis).
        let min = half.map(|h| 12_500.0 - h);
        let max = half.map(|h| 12_500.0 + h);
        let path = fake_rig(dir.path(), driver, min, max, 300.0);
        let mut rig = RigSetup::load(&RigChoice::File(path)).unwrap().open(Vec::new()).unwrap().rig;
        let limits = rig.limits();
        for axis in 0..3 {
            let (lo, hi) = ([limits.workspace.min.x, limits.workspace.min.y, limits.workspace.min.z][axis],
                            [limits.workspace.max.x, limits.workspace.max.y, limits.workspace.max.z][axis]);
            prop_assert!(lo >= min[axis] - 1e-9 && hi <= max[axis] + 1e-9);
        }
        prop_assert!(limits.max_speed_um_per_s <= 300.0);
        let mut frame = mm_core::Frame::new(1, 1, mm_core::PixelFormat::Gray8).unwrap();
        for (delta, speed) in jogs {
            rig.jog(Vector3::new(delta[0], delta[1], delta[2]), speed).unwrap();
            for _ in 0..200 {
                rig.grab(&mut frame).unwrap();
                let s = rig.status().unwrap();
                let p = [s.position.x, s.position.y, s.position.z];
                for axis in 0..3 {
                    // One µstep of rounding (Sutter: 1/16 µm).
                    prop_assert!(p[axis] >= min[axis] - 0.07 && p[axis] <= max[axis] + 0.07,
                        "{driver}: axis {axis} at {} outside {}..{}", p[axis], min[axis], max[axis]);
                }
                if !s.moving {
                    break;
                }
            }
        }
    }
}
