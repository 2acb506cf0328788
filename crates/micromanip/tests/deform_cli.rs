//! `micromanip deform` end to end on the simulator's `embryo` scene (1280x1024, 4 µm/px, the
//! paper's rig), judged by the scene's ground truth: the dimple angle within 2° of the truth
//! (the target; met from d = 20 µm on, not at d = 0 and 10 µm where the dimple is
//! under 1.5 px deep: +10..15° and +3..5° there), the contour within 1 px of the true
//! membrane on average, and the regression of eq. 2 recovering the scene's c1 and c2; plus
//! the outputs, and the errors for bad input.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::{micromanip, stderr, write};

fn report(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

#[test]
fn meets_the_targets_on_two_embryos() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("deform");
    let o = micromanip(&[
        "deform",
        "--sim",
        "embryo",
        "--seed",
        "3",
        "--embryos",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = report(&out);
    // 2 pre-contact frames and 81 in contact per embryo, every contact frame measured.
    assert_eq!(r["frames"], 166, "{r}");
    assert_eq!(r["measured_frames"], 162, "{}", r["failures_by_reason"]);
    let acc = &r["accuracy"];
    let alpha_max = acc["alpha_abs_error_deg_from_20um"]["max"].as_f64().unwrap();
    let alpha_mean = acc["alpha_abs_error_deg_from_20um"]["mean"].as_f64().unwrap();
    let all_max = acc["alpha_abs_error_deg"]["max"].as_f64().unwrap();
    let contour_mean = acc["contour_error_px"]["mean"].as_f64().unwrap();
    eprintln!(
        "α error from 20 µm: mean {alpha_mean:.3}°, max {alpha_max:.3}° (every frame: max {all_max:.1}°); contour {contour_mean:.3} px"
    );
    assert!(
        alpha_max <= 2.0,
        "α error max {alpha_max}° from d = 20 µm (target 2°)"
    );
    assert!(
        contour_mean <= 1.0,
        "contour error mean {contour_mean} px (target 1 px)"
    );
    // Each embryo has its own c0 (the law's per-embryo offset); c1 and c2 are shared. The
    // pooled fit over every measured frame must hold them within 5 % and 12 %.
    let truth = &r["truth"][0];
    let terms = r["regression_eq2"]["terms"].as_array().unwrap();
    for (name, key, tolerance) in [("d^2", "c2", 0.12), ("d", "c1", 0.05)] {
        let t = terms.iter().find(|t| t["name"] == name).unwrap();
        let (coef, se) = (t["coef"].as_f64().unwrap(), t["std_error"].as_f64().unwrap());
        let want = truth[key].as_f64().unwrap();
        eprintln!(
            "{name}: {coef:e} ± {se:e} (truth {want:e}, {:+.1} %)",
            100.0 * (coef / want - 1.0)
        );
        assert!(
            (coef / want - 1.0).abs() <= tolerance,
            "{name}: {coef} ± {se}, truth {want}"
        );
    }
    assert!(r["regression_eq2"]["r_squared"].as_f64().unwrap() > 0.9);
    assert!(r["regression_eq3"].is_object(), "two embryos give eq. 3");
    for file in [
        "frames.csv",
        "regression.md",
        "report.html",
        "alpha_vs_d.svg",
        "fit_vs_measured.svg",
        "ln_alpha_vs_r.svg",
    ] {
        assert!(out.join(file).exists(), "{file} missing");
    }
    let csv = std::fs::read_to_string(out.join("frames.csv")).unwrap();
    assert_eq!(csv.lines().count(), 167);
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("<svg") && html.contains("overlay/"),
        "report.html lacks plots or the overlay"
    );
    assert!(std::fs::read_dir(out.join("overlay")).unwrap().count() >= 18);
}

#[test]
fn bad_input_names_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o").to_str().unwrap().to_owned();
    let o = micromanip(&["deform", "--out", &out]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--sim embryo or --frames"), "{}", stderr(&o));
    let o = micromanip(&["deform", "--sim", "tissue", "--out", &out]);
    assert!(stderr(&o).contains("embryo scene only"), "{}", stderr(&o));
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    let o = micromanip(&["deform", "--frames", frames.to_str().unwrap(), "--out", &out]);
    assert!(stderr(&o).contains("--displacements"), "{}", stderr(&o));
    let d = write(dir.path(), "d.csv", "d_um\n0\n10\n");
    let o = micromanip(&[
        "deform",
        "--frames",
        frames.to_str().unwrap(),
        "--displacements",
        &d,
        "--out",
        &out,
    ]);
    assert!(stderr(&o).contains("no PNG or TIFF frames"), "{}", stderr(&o));
    let bad = write(dir.path(), "bad.csv", "d_um\n0\nten\n");
    let o = micromanip(&[
        "deform",
        "--sim",
        "embryo",
        "--displacements",
        &bad,
        "--out",
        &out,
    ]);
    assert!(stderr(&o).contains("bad.csv line 3"), "{}", stderr(&o));
    let cfg = write(dir.path(), "e.toml", "[embryo]\nradius_um = -5\n");
    let o = micromanip(&["deform", "--sim", "embryo", "--config", &cfg, "--out", &out]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("radius_um"), "{}", stderr(&o));
}

#[test]
fn a_frame_without_an_embryo_is_reported_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    // Two simulated frames with a blank (medium only) frame between them.
    let mut scene = mm_sim::embryo::EmbryoScene::new(mm_sim::embryo::EmbryoConfig::default(), 2).unwrap();
    let mut frame = mm_core::Frame::new(1, 1, mm_core::PixelFormat::Gray8).unwrap();
    for (d, name) in [(-50.0, "f0.png"), (0.0, "f2.png")] {
        scene.render(d, &mut frame);
        let mut luma = Vec::new();
        frame.luma8_into(&mut luma);
        image::GrayImage::from_raw(frame.width(), frame.height(), luma)
            .unwrap()
            .save(frames.join(name))
            .unwrap();
    }
    image::GrayImage::from_pixel(1280, 1024, image::Luma([190u8]))
        .save(frames.join("f1.png"))
        .unwrap();
    let d = write(dir.path(), "frames_d.csv", "frame,d_um\n0,-50\n1,-40\n2,0\n");
    let out = dir.path().join("real");
    let o = micromanip(&[
        "deform",
        "--frames",
        frames.to_str().unwrap(),
        "--displacements",
        &d,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("frames.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 3);
    assert!(rows[1].contains(",lost,"), "the blank frame: {}", rows[1]);
    assert!(
        !rows[1].contains(",\"\","),
        "the blank frame has a reason: {}",
        rows[1]
    );
}
