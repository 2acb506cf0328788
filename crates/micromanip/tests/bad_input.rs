//! Bad and unusual input through the binary (issue 19): each case asserts the exit code, that
//! the message names the problem, and that no partial output is left behind.
#![allow(clippy::unwrap_used)] // test code

mod common;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Output;

use common::{micromanip, stderr, write};

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Fails with exit code 1 and a message holding every one of `needles`.
fn assert_refused(o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(1), "stderr: {err}\nstdout: {}", stdout(o));
    for n in needles {
        assert!(err.contains(n), "{n:?} not in: {err}");
    }
}

/// Nothing in `dir` but the `keep` names (no output folder, no hidden work folder).
fn assert_only(dir: &Path, keep: &[&str]) {
    let mut left: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !keep.contains(&n.as_str()))
        .collect();
    left.sort();
    assert!(left.is_empty(), "left behind in {}: {left:?}", dir.display());
}

fn grey_png(path: &Path, width: u32, height: u32, value: impl Fn(u32, u32) -> u8) {
    image::GrayImage::from_fn(width, height, |x, y| image::Luma([value(x, y)]))
        .save(path)
        .unwrap();
}

fn labels_png(path: &Path, width: u32, height: u32, label: impl Fn(u32, u32) -> u16) {
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(width, height, |x, y| {
        image::Luma([label(x, y)])
    })
    .save(path)
    .unwrap();
}

#[test]
fn score_masks_on_two_empty_masks_is_undefined_not_perfect() {
    let dir = tempfile::tempdir().unwrap();
    let (pred, truth) = (dir.path().join("pred.png"), dir.path().join("truth.png"));
    labels_png(&pred, 16, 16, |_, _| 0);
    labels_png(&truth, 16, 16, |_, _| 0);
    let o = micromanip(&["score-masks", "--pred", s(&pred), "--truth", s(&truth)]);
    assert_refused(&o, &["no objects in either mask: AP undefined", "pred.png"]);
    assert!(
        !stdout(&o).contains("ap50"),
        "a score was printed: {}",
        stdout(&o)
    );
    // One object on either side is a defined score (0: nothing matched).
    labels_png(&truth, 16, 16, |x, y| {
        u16::from((4..8).contains(&x) && (4..8).contains(&y))
    });
    let o = micromanip(&["score-masks", "--pred", s(&pred), "--truth", s(&truth)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("\"ap50\":0.0"), "{}", stdout(&o));
}

/// A folder of `n` blank frames and a displacement CSV for them.
fn blank_deform_input(dir: &Path, n: usize) -> (PathBuf, PathBuf) {
    let frames = dir.join("frames");
    fs::create_dir(&frames).unwrap();
    for i in 0..n {
        grey_png(&frames.join(format!("frame_{i:03}.png")), 96, 96, |_, _| 128);
    }
    let mut csv = String::from("d_um\n");
    for i in 0..n {
        csv += &format!("{}\n", 10 * i);
    }
    let d = PathBuf::from(write(dir, "d.csv", &csv));
    (frames, d)
}

#[test]
fn deform_that_measures_no_frame_fails_saying_so() {
    let dir = tempfile::tempdir().unwrap();
    let (frames, d) = blank_deform_input(dir.path(), 3);
    let out = dir.path().join("run");
    let o = micromanip(&[
        "deform",
        "--frames",
        s(&frames),
        "--displacements",
        s(&d),
        "--out",
        s(&out),
    ]);
    assert_refused(&o, &["no frame measured: 0 of 3 frames"]);
    // The folder is kept, marked as failed, so what was measured can be read.
    assert!(out.join("FAILED").exists());
    assert!(fs::read_to_string(out.join("FAILED"))
        .unwrap()
        .contains("no frame measured"));
    assert_only(dir.path(), &["frames", "d.csv", "run"]);
}

#[test]
fn deform_refuses_a_displacement_row_with_an_extra_field() {
    let dir = tempfile::tempdir().unwrap();
    let (frames, _) = blank_deform_input(dir.path(), 3);
    let d = write(dir.path(), "bad.csv", "frame,d_um\n0,0\n1,10,99\n2,20\n");
    let out = dir.path().join("run");
    let o = micromanip(&[
        "deform",
        "--frames",
        s(&frames),
        "--displacements",
        &d,
        "--out",
        s(&out),
    ]);
    assert_refused(&o, &["bad.csv line 3 has 3 fields, but the first line has 2"]);
    assert_only(dir.path(), &["frames", "d.csv", "bad.csv"]);
}

/// A 64x64 image and masks: label 1 a square, label 2 two squares far apart.
fn plan_input(dir: &Path) -> (PathBuf, PathBuf) {
    let image = dir.join("image.png");
    grey_png(&image, 64, 64, |_, _| 200);
    let masks = dir.join("masks.png");
    let square = |x: u32, y: u32, x0: u32, y0: u32| (x0..x0 + 8).contains(&x) && (y0..y0 + 8).contains(&y);
    labels_png(&masks, 64, 64, |x, y| {
        if square(x, y, 10, 10) {
            1
        } else if square(x, y, 40, 10) || square(x, y, 40, 44) {
            2
        } else {
            0
        }
    });
    (image, masks)
}

#[test]
fn plan_refuses_a_label_split_into_two_blobs() {
    let dir = tempfile::tempdir().unwrap();
    let (image, masks) = plan_input(dir.path());
    let out = dir.path().join("plan");
    let o = micromanip(&[
        "plan",
        "--image",
        s(&image),
        "--masks",
        s(&masks),
        "--all",
        "--um-per-px",
        "0.5",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let refused = fs::read_to_string(out.join("refused.csv")).unwrap();
    let line = refused
        .lines()
        .find(|l| l.starts_with("2,"))
        .unwrap_or_else(|| panic!("{refused}"));
    assert!(line.contains("split into 2 parts"), "{refused}");
    let paths = fs::read_to_string(out.join("paths.csv")).unwrap();
    assert!(
        paths.lines().skip(1).all(|l| l.split(',').nth(1) == Some("1")),
        "label 2 got a path: {paths}"
    );
    assert!(paths.lines().count() > 1, "label 1 was not planned: {paths}");
}

#[test]
fn plan_refuses_a_pixel_size_that_contradicts_the_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let (image, masks) = plan_input(dir.path());
    let calib = dir.path().join("calib.toml");
    let c = micromanip(&["calibrate", "--help"]);
    assert!(c.status.success());
    fs::write(&calib, CALIB).unwrap();
    let out = dir.path().join("plan");
    let base = [
        "plan",
        "--image",
        s(&image),
        "--masks",
        s(&masks),
        "--all",
        "--calib",
        s(&calib),
        "--out",
        s(&out),
    ];
    let mut args = base.to_vec();
    args.extend(["--um-per-px", "0.3"]);
    let o = micromanip(&args);
    assert_refused(&o, &["--um-per-px 0.3 conflicts", "0.2000 µm/px", "calib.toml"]);
    assert_only(dir.path(), &["image.png", "masks.png", "calib.toml"]);
    // The same scale is accepted.
    let mut args = base.to_vec();
    args.extend(["--um-per-px", "0.2"]);
    let o = micromanip(&args);
    assert!(o.status.success(), "{}", stderr(&o));

    // A 3x3 matrix is refused naming the key, not truncated.
    let bad = CALIB.replace(
        "matrix = [[0.2, 0.0], [0.0, 0.2]]",
        "matrix = [[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 1.0]]",
    );
    assert_ne!(bad, CALIB);
    fs::write(&calib, bad).unwrap();
    let out2 = dir.path().join("plan2");
    let o = micromanip(&[
        "plan",
        "--image",
        s(&image),
        "--masks",
        s(&masks),
        "--all",
        "--calib",
        s(&calib),
        "--out",
        s(&out2),
    ]);
    assert_refused(&o, &["robot_from_image.matrix is 3x3", "2x2", "calib.toml"]);
    assert!(!out2.exists());
}

/// A valid calibration file: 0.2 µm/px, no rotation.
const CALIB: &str = r#"format_version = 1
method = "AFFINE"
date = "2024-05-01T10:00:00Z"
points = 12
inliers = 12
magnification = 32.0
um_per_px = 0.2
measured_um_per_px = 0.2
robot_z_um = 100.0

[robot_from_image]
matrix = [[0.2, 0.0], [0.0, 0.2]]
translation = [0.0, 0.0]

[image_from_robot]
matrix = [[5.0, 0.0], [0.0, 5.0]]
translation = [0.0, 0.0]

[residuals_um]
count = 12
mean = 0.1
median = 0.1
q1 = 0.05
q3 = 0.15
min = 0.0
max = 0.3
rms = 0.12
"#;

#[test]
fn plan_refuses_a_click_row_with_an_extra_field_naming_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let (image, _) = plan_input(dir.path());
    let clicks = write(
        dir.path(),
        "clicks.csv",
        "outline,x_px,y_px\n1,20,20\n1,40,20,7\n1,30,40\n",
    );
    let out = dir.path().join("plan");
    let o = micromanip(&[
        "plan",
        "--image",
        s(&image),
        "--clicks",
        &clicks,
        "--um-per-px",
        "0.5",
        "--out",
        s(&out),
    ]);
    assert_refused(&o, &["line 3 has 4 fields", "outline,x_px,y_px", "clicks.csv"]);
    assert_only(dir.path(), &["image.png", "masks.png", "clicks.csv"]);
}

#[test]
fn plan_says_a_self_crossing_outline_crosses_itself() {
    let dir = tempfile::tempdir().unwrap();
    let (image, _) = plan_input(dir.path());
    // A figure of eight: (20,20) → (40,40) → (40,20) → (20,40).
    let clicks = write(
        dir.path(),
        "clicks.csv",
        "outline,x_px,y_px\n1,20,20\n1,40,40\n1,40,20\n1,20,40\n",
    );
    let out = dir.path().join("plan");
    let o = micromanip(&[
        "plan",
        "--image",
        s(&image),
        "--clicks",
        &clicks,
        "--um-per-px",
        "0.5",
        "--out",
        s(&out),
    ]);
    assert_refused(&o, &["--clicks outline 1", "the outline crosses itself"]);
    assert!(!stderr(&o).contains("px²"), "{}", stderr(&o));
    assert_only(dir.path(), &["image.png", "masks.png", "clicks.csv"]);
}

#[test]
fn plan_names_the_flag_of_a_turning_radius_too_small() {
    let dir = tempfile::tempdir().unwrap();
    let (image, masks) = plan_input(dir.path());
    let out = dir.path().join("plan");
    let o = micromanip(&[
        "plan",
        "--image",
        s(&image),
        "--masks",
        s(&masks),
        "--all",
        "--um-per-px",
        "0.5",
        "--min-turn-radius-um",
        "0.01",
        "--out",
        s(&out),
    ]);
    assert_refused(&o, &["--min-turn-radius-um 0.01"]);
    assert!(!stderr(&o).contains("control_spacing"), "{}", stderr(&o));
    assert_only(dir.path(), &["image.png", "masks.png"]);
}

#[test]
fn out_may_not_be_an_input_and_nothing_is_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let (frames, d) = blank_deform_input(dir.path(), 3);
    let before: Vec<_> = fs::read_dir(&frames).unwrap().collect();
    let o = micromanip(&[
        "deform",
        "--frames",
        s(&frames),
        "--displacements",
        s(&d),
        "--out",
        s(&frames),
        "--overwrite",
    ]);
    assert_refused(&o, &["--out would replace an input"]);
    assert_eq!(fs::read_dir(&frames).unwrap().count(), before.len());
    assert_only(dir.path(), &["frames", "d.csv"]);
    // --out the folder holding the plan's image.
    let (image, masks) = plan_input(dir.path());
    let o = micromanip(&[
        "plan",
        "--image",
        s(&image),
        "--masks",
        s(&masks),
        "--all",
        "--um-per-px",
        "0.5",
        "--out",
        s(dir.path()),
        "--overwrite",
    ]);
    assert_refused(&o, &["--out would replace an input"]);
    assert!(image.exists() && masks.exists());
}

/// Whether this process can write into a folder it made read-only (root can).
fn permissions_ignored(dir: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    fs::set_permissions(dir, fs::Permissions::from_mode(0o555)).unwrap();
    let probe = dir.join("probe");
    let ignored = fs::create_dir(&probe).is_ok();
    let _ = fs::remove_dir(&probe);
    ignored
}

#[test]
fn an_output_folder_that_cannot_be_written_is_found_before_the_work() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let (frames, d) = blank_deform_input(dir.path(), 3);
    let parent = dir.path().join("locked");
    fs::create_dir(&parent).unwrap();
    if permissions_ignored(&parent) {
        eprintln!("SKIPPED: this user writes into read-only folders (root?); cannot test");
        fs::set_permissions(&parent, fs::Permissions::from_mode(0o755)).unwrap();
        return;
    }
    let out = parent.join("run");
    let o = micromanip(&[
        "deform",
        "--frames",
        s(&frames),
        "--displacements",
        s(&d),
        "--out",
        s(&out),
    ]);
    fs::set_permissions(&parent, fs::Permissions::from_mode(0o755)).unwrap();
    assert_refused(&o, &["cannot write the output folder", "locked"]);
    // Found before the work: no frame was processed (the terminal observer prints none).
    assert!(!stderr(&o).contains("frame 1"), "{}", stderr(&o));
    assert_only(&parent, &[]);
}

#[test]
fn frame_sequences_take_jpeg_and_refuse_mixed_sizes_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    fs::create_dir(&frames).unwrap();
    for i in 0..3 {
        let img = image::GrayImage::from_fn(96, 96, |x, _| image::Luma([(x * 2) as u8]));
        img.save(frames.join(format!("f{i}.jpg"))).unwrap();
    }
    let d = write(dir.path(), "d.csv", "0\n10\n20\n");
    let out = dir.path().join("run");
    let o = micromanip(&[
        "deform",
        "--frames",
        s(&frames),
        "--displacements",
        &d,
        "--out",
        s(&out),
    ]);
    // JPEG frames are read (the run gets as far as measuring, and finds nothing to measure).
    assert_refused(&o, &["no frame measured: 0 of 3 frames"]);
    let o = micromanip(&[
        "track",
        "--frames",
        s(&frames),
        "--detector",
        "geometric",
        "--out",
        s(&dir.path().join("t")),
    ]);
    assert!(!stderr(&o).contains("no PNG"), "{}", stderr(&o));
    assert!(!stderr(&o).contains("EmptyFolder"), "{}", stderr(&o));

    // A frame of another size, named before any work.
    image::GrayImage::from_pixel(80, 96, image::Luma([9]))
        .save(frames.join("f9.jpg"))
        .unwrap();
    let d = write(dir.path(), "d.csv", "0\n10\n20\n30\n");
    let out = dir.path().join("mixed");
    for args in [
        vec![
            "deform",
            "--frames",
            s(&frames),
            "--displacements",
            &d,
            "--out",
            s(&out),
        ],
        vec!["track", "--frames", s(&frames), "--out", s(&out)],
    ] {
        let o = micromanip(&args);
        assert_refused(&o, &["80x96", "f9.jpg"]);
        assert!(!out.exists(), "{:?} left {}", args[0], out.display());
    }
}

#[test]
fn an_image_beyond_the_size_limit_is_refused_from_its_header() {
    let dir = tempfile::tempdir().unwrap();
    // A PNG header claiming 20000 x 20000 pixels (400 Mpx) with no pixel data behind it.
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend(20_000u32.to_be_bytes());
    ihdr.extend(20_000u32.to_be_bytes());
    ihdr.extend([8, 0, 0, 0, 0]);
    png.extend(13u32.to_be_bytes());
    png.extend(&ihdr);
    png.extend(crc32(&ihdr).to_be_bytes());
    for name in [b"IDAT", b"IEND"] {
        png.extend(0u32.to_be_bytes());
        png.extend(name);
        png.extend(crc32(name).to_be_bytes());
    }
    let path = dir.path().join("huge.png");
    fs::write(&path, png).unwrap();
    let o = micromanip(&["detect-tip", "--image", s(&path)]);
    assert_refused(&o, &["20000x20000", "100 Mpx limit", "huge.png"]);
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

#[test]
fn results_go_to_stdout_and_progress_to_stderr() {
    let dir = tempfile::tempdir().unwrap();
    let (image, masks) = plan_input(dir.path());
    let out = dir.path().join("plan");
    let o = micromanip(&[
        "plan",
        "--image",
        s(&image),
        "--masks",
        s(&masks),
        "--all",
        "--um-per-px",
        "0.5",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("wrote plan.json"), "stdout: {}", stdout(&o));
    assert!(!stderr(&o).contains("wrote"), "stderr: {}", stderr(&o));
    let labels = dir.path().join("seg.png");
    let o = micromanip(&[
        "segment",
        "--image",
        s(&image),
        "--out",
        s(&labels),
        "--target",
        "nuclei",
    ]);
    if o.status.success() {
        assert!(stdout(&o).contains("wrote"), "stdout: {}", stdout(&o));
        assert!(!stderr(&o).contains("wrote"), "stderr: {}", stderr(&o));
    }
    let o = micromanip(&[
        "track",
        "--sim",
        "dfts",
        "--count",
        "40",
        "--motion",
        "square",
        "--out",
        s(&dir.path().join("t")),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("tracked"), "stdout: {}", stdout(&o));
    assert!(
        !stderr(&o).contains("error"),
        "a successful track wrote 'error' to stderr: {}",
        stderr(&o)
    );
}

#[test]
fn an_output_file_may_not_be_its_input() {
    let dir = tempfile::tempdir().unwrap();
    let (image, _) = plan_input(dir.path());
    let before = fs::read(&image).unwrap();
    let o = micromanip(&["segment", "--image", s(&image), "--out", s(&image), "--overwrite"]);
    assert_refused(&o, &["--out is an input", "image.png"]);
    assert_eq!(fs::read(&image).unwrap(), before, "the input was replaced");
    let config = write(dir.path(), "sim.toml", "");
    let o = micromanip(&[
        "sim",
        "render",
        "--config",
        &config,
        "--out",
        &config,
        "--overwrite",
    ]);
    assert_refused(&o, &["--out is an input", "sim.toml"]);
    assert_eq!(fs::read_to_string(&config).unwrap(), "");
}

#[test]
fn overwrite_replaces_the_whole_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    let o = micromanip(&[
        "sim",
        "record",
        "--scene",
        "dfts",
        "--frames",
        "30",
        "--out",
        s(&frames),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Without truth.csv the run writes no metrics.json: an old one must not survive.
    fs::remove_file(frames.join("truth.csv")).unwrap();
    let out = dir.path().join("run");
    fs::create_dir(&out).unwrap();
    fs::write(out.join("metrics.json"), "{\"stale\": true}").unwrap();
    fs::write(out.join("success.svg"), "<svg/>").unwrap();
    let o = micromanip(&["track", "--frames", s(&frames), "--out", s(&out)]);
    assert_refused(&o, &["not empty", "--overwrite"]);
    assert!(
        out.join("metrics.json").exists(),
        "refused, yet the old run was touched"
    );
    let o = micromanip(&["track", "--frames", s(&frames), "--out", s(&out), "--overwrite"]);
    assert!(out.join("trace.csv").exists(), "{}", stderr(&o));
    assert!(
        !out.join("metrics.json").exists(),
        "stale metrics.json kept beside the new trace"
    );
    assert!(!out.join("success.svg").exists(), "stale success.svg kept");
    assert_only(dir.path(), &["frames", "run"]);
}

#[test]
fn every_commands_help_lists_the_files_it_writes() {
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["calibrate"],
            &[
                "calib.toml",
                "report.json",
                "table.md",
                "boxplot.svg",
                "trace.csv",
                "commands.csv",
                "FAILED",
            ],
        ),
        (
            &["track"],
            &[
                "trace.csv",
                "commands.csv",
                "report.json",
                "metrics.json",
                "success.svg",
                "FAILED",
            ],
        ),
        (
            &["focus"],
            &[
                "report.json",
                "start.png",
                "final.png",
                "trace.csv",
                "commands.csv",
            ],
        ),
        (
            &["dissect"],
            &[
                "report.json",
                "report.html",
                "plan.json",
                "labels.png",
                "overlay.png",
                "path_error.svg",
                "trace.csv",
                "commands.csv",
                "truth_labels.png",
                "truth_grooves.png",
            ],
        ),
        (
            &["dfts"],
            &[
                "report.json",
                "report.html",
                "path.svg",
                "error.svg",
                "overlay.png",
                "overlay_zoom.png",
                "trace.csv",
                "commands.csv",
            ],
        ),
        (
            &["deform"],
            &[
                "frames.csv",
                "report.json",
                "regression.md",
                "alpha_vs_d.svg",
                "fit_vs_measured.svg",
                "ln_alpha_vs_r.svg",
                "overlay/",
                "report.html",
            ],
        ),
        (
            &["plan"],
            &["plan.json", "paths.csv", "refused.csv", "overlay.png"],
        ),
        (&["replay"], &["report.json", "replay.csv"]),
        (
            &["sim", "record"],
            &[
                "frame_NNNNN.png",
                "truth.csv",
                "config.toml",
                "truth.json",
                "truth/labels.png",
            ],
        ),
        (
            &["survey", "dissect"],
            &["seed_NNNN/", "summary.json", "summary.md", "summary.svg"],
        ),
    ];
    for (command, files) in cases {
        let mut args = command.to_vec();
        args.push("--help");
        let o = micromanip(&args);
        assert!(o.status.success(), "{command:?}: {}", stderr(&o));
        // clap wraps the about text; join the lines before looking.
        let help = stdout(&o).split_whitespace().collect::<Vec<_>>().join(" ");
        for file in *files {
            assert!(
                help.contains(file),
                "{command:?} --help does not list {file}: {help}"
            );
        }
    }
}

/// Renders one simulator frame of `scene` (seed `seed`) to `path`.
fn render(scene: &str, seed: &str, path: &Path) {
    let o = micromanip(&[
        "sim",
        "render",
        "--scene",
        scene,
        "--seed",
        seed,
        "--out",
        s(path),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_stack_of_identical_planes_has_no_focus() {
    let dir = tempfile::tempdir().unwrap();
    let stack = dir.path().join("stack");
    fs::create_dir(&stack).unwrap();
    render("dfts", "1", &stack.join("z_0.png"));
    for i in 1..5 {
        fs::copy(stack.join("z_0.png"), stack.join(format!("z_{i}.png"))).unwrap();
    }
    let o = micromanip(&["focus", "--stack", s(&stack)]);
    assert_refused(&o, &["no plane of", "is in focus", "flat", s(&stack)]);
    let choice: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(choice["shape"], "flat", "{choice}");
}

#[test]
fn a_focus_search_far_beyond_its_range_says_it_found_no_focus() {
    // 4999 µm from focus at 5x: the search sees noise only. It used to end "Converged" 5 mm
    // from focus with exit 0.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("far");
    let o = micromanip(&[
        "focus",
        "--sim",
        "dfts",
        "--start-offset-um",
        "4999",
        "--out",
        s(&out),
    ]);
    assert_refused(&o, &["stopped during focus", "no focus found"]);
    assert!(out.join("FAILED").is_file(), "no FAILED marker");
    let report: serde_json::Value =
        serde_json::from_slice(&fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["stop_reason"], "NoPeak", "{report}");
    assert_eq!(report["ending"]["status"], "stopped", "{report}");
    // The simulator's truth agrees that this was no focus.
    assert_eq!(report["truth"]["within_half_depth_of_field"], false, "{report}");
}

#[test]
fn detect_tip_refuses_a_candidate_below_the_confidence_floor() {
    // The tissue scene's tip starts 10 µm out of focus: the geometric detector's best
    // candidate is elsewhere with a confidence near zero. It used to be printed with exit 0.
    let dir = tempfile::tempdir().unwrap();
    let frame = dir.path().join("t.png");
    render("tissue", "3", &frame);
    let o = micromanip(&["detect-tip", "--image", s(&frame)]);
    assert_refused(
        &o,
        &["no tool tip found", "below --min-confidence 0.3", s(&frame)],
    );
    assert!(stdout(&o).is_empty(), "a refused tip printed: {}", stdout(&o));
    // In focus, the same command finds it and says so.
    let pipette = dir.path().join("p.png");
    render("dfts", "3", &pipette);
    let o = micromanip(&["detect-tip", "--image", s(&pipette)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let tip: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(tip["status"], "found", "{tip}");
}

#[test]
fn negative_numbers_reach_the_checks_of_their_flags() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    // Parsed as values and refused by the flag's own range (clap alone called `-1` an
    // unexpected argument).
    let o = micromanip(&["track", "--sim", "dfts", "--seed", "-1", "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("invalid value '-1' for '--seed"),
        "{}",
        stderr(&o)
    );
    let o = micromanip(&[
        "track",
        "--frames",
        s(dir.path()),
        "--fps",
        "-5",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("'-5' for '--fps") && stderr(&o).contains("above zero"),
        "{}",
        stderr(&o)
    );
    // A negative value where it makes sense is taken: a focal plane below the start.
    let o = micromanip(&[
        "sim",
        "render",
        "--scene",
        "dfts",
        "--focus-offset-um",
        "-3",
        "--out",
        s(&dir.path().join("f.png")),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_only(dir.path(), &["f.png"]);
}

#[test]
fn fps_is_only_for_a_recorded_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    for source in [&["--sim", "dfts"][..], &[][..]] {
        let mut args = vec!["track"];
        args.extend_from_slice(source);
        args.extend(["--fps", "5", "--count", "3", "--out", s(&out)]);
        let o = micromanip(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains("--fps"), "{args:?}: {}", stderr(&o));
    }
    assert_only(dir.path(), &[]);
}

#[test]
fn a_recording_too_long_for_the_disk_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    let o = micromanip(&[
        "sim",
        "record",
        "--scene",
        "dfts",
        "--frames",
        "100000000000",
        "--out",
        s(&out),
    ]);
    assert_refused(&o, &["--frames 100000000000", "at most 108000 frames"]);
    assert_only(dir.path(), &[]);
}

#[test]
fn the_embryo_scene_lists_its_keys() {
    let o = micromanip(&["sim", "config", "--scene", "embryo"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("scene \"embryo\""), "{text}");
    // Its keys parse back as a config (`sim config --config` checks a file and prints it)...
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(dir.path(), "embryo.toml", &text);
    let o = micromanip(&["sim", "config", "--scene", "embryo", "--config", &cfg]);
    assert!(
        o.status.success(),
        "the listed keys are not all accepted: {}",
        stderr(&o)
    );
    assert_eq!(stdout(&o), text, "the same configuration printed back");
    // ...and a key that is not one of them is refused, named.
    let bad = write(dir.path(), "bad.toml", &format!("{text}\nbogus_key = 1\n"));
    let o = micromanip(&["sim", "config", "--scene", "embryo", "--config", &bad]);
    assert_refused(&o, &["bogus_key"]);
}

#[test]
fn a_config_error_is_printed_once() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(dir.path(), "bad.toml", "[camera]\nbogus = 1\n");
    let o = micromanip(&[
        "sim",
        "render",
        "--scene",
        "tissue",
        "--config",
        &cfg,
        "--out",
        s(&dir.path().join("f.png")),
    ]);
    assert_refused(&o, &["unknown key camera.bogus", "bad.toml"]);
    assert_eq!(
        stderr(&o).matches("unknown key camera.bogus").count(),
        1,
        "{}",
        stderr(&o)
    );
    assert_only(dir.path(), &["bad.toml"]);
}

/// Cuts `path` short after its PNG header, so the size is read at open and the pixels fail
/// when the frame is decoded.
fn break_png_body(path: &Path) {
    let bytes = fs::read(path).unwrap();
    fs::write(path, &bytes[..64.min(bytes.len())]).unwrap();
}

#[test]
fn a_bad_frame_mid_sequence_marks_the_run_failed_and_keeps_the_rows_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let small = write(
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
        &small,
        "--motion",
        "line",
        "--frames",
        "40",
        "--out",
        s(&rec),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut frames: Vec<PathBuf> = fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    frames.sort();
    assert_eq!(frames.len(), 40, "{frames:?}");
    let broken = frames[30].clone();
    break_png_body(&broken);
    let name = broken.file_name().unwrap().to_str().unwrap().to_owned();

    // track: stops at the broken frame, the folder is marked, its trace ends on whole rows.
    let out = dir.path().join("track");
    let o = micromanip(&[
        "track",
        "--frames",
        s(&rec),
        "--detector",
        "geometric",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains(&name), "{}", stderr(&o));
    let failed = fs::read_to_string(out.join("FAILED")).unwrap();
    assert!(failed.contains(&name), "FAILED says: {failed}");
    let trace = fs::read_to_string(out.join("trace.csv")).unwrap();
    assert!(trace.ends_with('\n'), "a half-written last row");
    let rows: Vec<&str> = trace.lines().collect();
    let columns = rows[0].split(',').count();
    assert!(
        rows.iter().all(|r| r.split(',').count() == columns),
        "ragged rows"
    );
    assert!(
        (10..=31).contains(&(rows.len() - 1)),
        "{} rows before frame 30 broke",
        rows.len() - 1
    );

    // deform: the same for frames.csv.
    let mut csv = String::from("d_um\n");
    for i in 0..40 {
        csv += &format!("{i}\n");
    }
    let d = write(dir.path(), "d.csv", &csv);
    let out = dir.path().join("deform");
    let o = micromanip(&[
        "deform",
        "--frames",
        s(&rec),
        "--displacements",
        &d,
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains(&name), "{}", stderr(&o));
    assert!(fs::read_to_string(out.join("FAILED")).unwrap().contains(&name));
    // What it measured before the broken frame stays, in whole rows.
    let text = fs::read_to_string(out.join("frames.csv")).unwrap();
    assert!(text.ends_with('\n'), "a half-written last row");
    let rows = text.lines().count() - 1;
    assert!((1..=30).contains(&rows), "{rows} rows before frame 30 broke");
}
