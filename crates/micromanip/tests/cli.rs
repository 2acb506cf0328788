//! The command line as a user meets it: outputs, and clear errors for bad input.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use mm_core::{Frame, PixelFormat};
use mm_rig::{Camera, ReplayCamera};

use common::{micromanip, stderr, write};

#[test]
fn sim_config_prints_documented_toml_that_reads_back() {
    let o = micromanip(&["sim", "config", "--scene", "dfts"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(
        text.contains("[camera]") && text.contains("fps = 30.0  # frames per second"),
        "{text}"
    );
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "dfts.toml", &text);
    let back = micromanip(&["sim", "config", "--scene", "dfts", "--config", &path]);
    assert!(back.status.success(), "{}", stderr(&back));
    assert_eq!(String::from_utf8(back.stdout).unwrap(), text);
}

#[test]
fn bad_config_values_name_key_value_range_and_file() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "fps.toml",
            "[camera]\nfps = -5\n",
            vec!["camera.fps = -5", "1 to 10000", "fps.toml"],
        ),
        (
            "unknown.toml",
            "[camera]\nframerate = 30\n",
            vec!["unknown key camera.framerate", "fps", "unknown.toml"],
        ),
        (
            "type.toml",
            "[optics]\nnumerical_aperture = \"high\"\n",
            vec!["optics.numerical_aperture", "wrong type"],
        ),
        (
            "syntax.toml",
            "[camera\nfps = 30\n",
            vec!["invalid TOML", "syntax.toml"],
        ),
        (
            "nested.toml",
            "[specimen.tissue]\ncell_diameter_min_um = 80.0\n",
            vec!["specimen.tissue.cell_diameter"],
        ),
    ];
    for (name, text, needles) in cases {
        let path = write(dir.path(), name, text);
        let out = dir.path().join("f.png");
        let o = micromanip(&["sim", "render", "--config", &path, "--out", out.to_str().unwrap()]);
        assert!(!o.status.success(), "{name} accepted");
        let e = stderr(&o);
        for n in needles {
            assert!(e.contains(n), "{name}: {e:?} lacks {n:?}");
        }
        assert!(!out.exists(), "{name}: wrote output despite the error");
    }
    let o = micromanip(&[
        "sim",
        "render",
        "--config",
        "/no/such/file.toml",
        "--out",
        "x.png",
    ]);
    assert!(stderr(&o).contains("/no/such/file.toml"), "{}", stderr(&o));
    let o = micromanip(&["sim", "render", "--scene", "brain", "--out", "x.png"]);
    assert!(
        stderr(&o).contains("invalid value 'brain' for '--scene")
            && stderr(&o).contains("possible values: tissue, dfts, clutter, pipette"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn record_writes_frames_truth_and_config_and_replays() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    let cfg = write(
        dir.path(),
        "small.toml",
        "[camera]\nwidth_px = 160\nheight_px = 128\n",
    );
    let o = micromanip(&[
        "sim",
        "record",
        "--scene",
        "tissue",
        "--config",
        &cfg,
        "--motion",
        "square",
        "--frames",
        "12",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("truth.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "frame,time_s,tip_x_px,tip_y_px,tip_x_um,tip_y_um,tip_z_um,focus_offset_um"
    );
    assert_eq!(lines.count(), 12);
    assert!(
        out.join("config.toml").exists()
            && out.join("truth.json").exists()
            && out.join("truth/labels.png").exists()
    );
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("truth.json")).unwrap()).unwrap();
    assert_eq!(meta["seed"], 3);
    // The recorded set plays back through the replay camera, frame for frame.
    let mut replay = ReplayCamera::open(&out).unwrap();
    assert_eq!(replay.len(), 12);
    let mut f = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    replay.grab(&mut f).unwrap();
    assert_eq!((f.width(), f.height(), f.format()), (160, 128, PixelFormat::Rgb8));
    // The saved config reproduces the recording byte for byte.
    let again = dir.path().join("again");
    let saved = out.join("config.toml");
    let o = micromanip(&[
        "sim",
        "record",
        "--scene",
        "tissue",
        "--config",
        saved.to_str().unwrap(),
        "--motion",
        "square",
        "--frames",
        "12",
        "--seed",
        "3",
        "--out",
        again.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for name in ["frame_00000.png", "frame_00011.png", "truth.csv"] {
        assert_eq!(
            std::fs::read(out.join(name)).unwrap(),
            std::fs::read(again.join(name)).unwrap(),
            "{name}"
        );
    }
}

#[test]
fn record_refuses_to_overwrite_and_checks_its_arguments() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("precious.txt"), "data").unwrap();
    let d = dir.path().to_str().unwrap();
    let o = micromanip(&["sim", "record", "--frames", "1", "--out", d]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("not empty"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(dir.path().join("precious.txt")).unwrap(),
        "data"
    );
    let empty = dir.path().join("new");
    let e = empty.to_str().unwrap();
    for (args, needle) in [
        (vec!["--motion", "zigzag"], "'zigzag' for '--motion"),
        (vec!["--frames", "0"], "--frames"),
        (vec!["--size-um", "-3"], "--size-um"),
        (vec!["--speed-um-per-s", "NaN"], "--speed-um-per-s"),
        (vec!["--grid-points", "1"], "--grid-points"),
    ] {
        let mut all = vec!["sim", "record", "--out", e];
        all.extend(args);
        let o = micromanip(&all);
        assert!(!o.status.success());
        assert!(stderr(&o).contains(needle), "{needle}: {}", stderr(&o));
    }
    let png = dir.path().join("precious.txt");
    let o = micromanip(&["sim", "render", "--out", png.to_str().unwrap()]);
    assert!(stderr(&o).contains("exists"), "{}", stderr(&o));
}

#[test]
fn bench_sim_prints_one_json_line_per_op() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "small.toml",
        "[camera]\nwidth_px = 128\nheight_px = 96\n",
    );
    let o = micromanip(&["bench", "sim", "--scene", "dfts", "--config", &cfg, "--reps", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let line: serde_json::Value = serde_json::from_str(String::from_utf8(o.stdout).unwrap().trim()).unwrap();
    assert_eq!(line["op"], "sim_render/dfts");
    assert_eq!(line["size"], "128x96");
    assert_eq!(line["threads"], 1);
    assert!(line["median_us"].as_f64().unwrap() > 0.0);
}

#[test]
fn detect_tip_finds_the_rendered_needle_and_explains_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("dfts.png");
    let o = micromanip(&[
        "sim",
        "render",
        "--scene",
        "dfts",
        "--seed",
        "4",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The render reports the true tip in its summary on stdout: "tip at (x, y) px".
    let e = String::from_utf8_lossy(&o.stdout).into_owned();
    let at = e.split("tip at (").nth(1).unwrap();
    let nums: Vec<f64> = at
        .split(')')
        .next()
        .unwrap()
        .split(", ")
        .map(|v| v.parse().unwrap())
        .collect();
    let o = micromanip(&[
        "detect-tip",
        "--image",
        png.to_str().unwrap(),
        "--method",
        "geometric",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let d: serde_json::Value = serde_json::from_str(String::from_utf8(o.stdout).unwrap().trim()).unwrap();
    let (x, y) = (d["x_px"].as_f64().unwrap(), d["y_px"].as_f64().unwrap());
    assert!(
        ((x - nums[0]).powi(2) + (y - nums[1]).powi(2)).sqrt() < 1.0,
        "{d} vs {nums:?}"
    );
    assert!(d["confidence"].as_f64().unwrap() > 0.5);
    let o = micromanip(&["detect-tip", "--image", "/no/such.png"]);
    assert!(
        !o.status.success() && stderr(&o).contains("/no/such.png"),
        "{}",
        stderr(&o)
    );
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"not a png").unwrap();
    let o = micromanip(&["detect-tip", "--image", junk.to_str().unwrap()]);
    assert!(
        !o.status.success() && stderr(&o).contains("junk.png"),
        "{}",
        stderr(&o)
    );
    let o = micromanip(&[
        "detect-tip",
        "--image",
        png.to_str().unwrap(),
        "--method",
        "psychic",
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("'psychic' for '--method"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn track_on_the_simulator_writes_trace_metrics_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "small.toml",
        "[camera]\nwidth_px = 480\nheight_px = 384\n",
    );
    let out = dir.path().join("track");
    let o = micromanip(&[
        "track",
        "--sim",
        "dfts",
        "--config",
        &cfg,
        "--count",
        "90",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    assert!(
        trace.starts_with("frame,time_s,x_px,y_px,score,state,filtered_x_px,filtered_y_px"),
        "{trace}"
    );
    assert_eq!(trace.lines().count(), 91);
    assert!(trace.contains(",tracking,"));
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let mean = m["measured"]["mean_error_px"].as_f64().unwrap();
    assert!(mean < 1.0, "{mean}");
    assert!(m["measured"]["mean_error_um"].as_f64().unwrap() > mean); // 3.5 µm per px
    assert_eq!(m["measured"]["success"].as_array().unwrap().len(), 12);
    assert!(std::fs::read_to_string(out.join("success.svg"))
        .unwrap()
        .starts_with("<svg"));
}

#[test]
fn track_on_a_recorded_sequence_uses_its_truth_and_explains_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "small.toml",
        "[camera]\nwidth_px = 320\nheight_px = 256\n",
    );
    let rec = dir.path().join("rec");
    let o = micromanip(&[
        "sim",
        "record",
        "--scene",
        "dfts",
        "--config",
        &cfg,
        "--motion",
        "line",
        "--frames",
        "30",
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("track");
    let o = micromanip(&[
        "track",
        "--frames",
        rec.to_str().unwrap(),
        "--detector",
        "geometric",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("metrics.json").exists());
    for (args, needle) in [
        (vec!["track", "--out", "x"], "--frames DIR"),
        (
            vec!["track", "--sim", "dfts", "--detector", "magic", "--out", "x"],
            "invalid value 'magic' for '--detector",
        ),
        (
            vec!["track", "--sim", "dfts", "--detector", "template", "--out", "x"],
            "--template",
        ),
        (
            vec!["track", "--frames", "/no/such/dir", "--out", "x"],
            "/no/such/dir",
        ),
        (
            vec!["track", "--sim", "brain", "--out", "x"],
            "invalid value 'brain' for '--sim",
        ),
    ] {
        let o = micromanip(&args);
        assert!(!o.status.success(), "{args:?}");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
}
