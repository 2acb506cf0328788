#![allow(clippy::unwrap_used)] // test code: a panic is the failure report
//! The embryo scene: determinism, the dimple-angle law on the true contour, the contour's
//! geometry, the rendered rim against the truth, illumination, configuration errors.
//!
//! The lead's preview images: `cargo test -p mm-sim --profile ci --test embryo -- --ignored`
//! writes /tmp/embryo_d0.png, /tmp/embryo_d400.png, /tmp/embryo_d800.png (and a pre-contact
//! /tmp/embryo_dm100.png).

mod common;

use common::hash_frame;
use mm_core::{Frame, PixelFormat, Pixels, Point2, Px};
use mm_sim::embryo::{
    default_displacements_um, measure_alpha_deg, EmbryoConfig, EmbryoScene, EmbryoTruth, MAX_DISPLACEMENT_UM,
};
use mm_sim::ConfigError;

fn scene(seed: u64) -> EmbryoScene {
    EmbryoScene::new(EmbryoConfig::default(), seed).unwrap()
}

fn new_frame() -> Frame {
    Frame::new(1, 1, PixelFormat::Gray8).unwrap()
}

fn gray(frame: &Frame) -> &[u8] {
    match frame.pixels() {
        Pixels::Gray8(v) => v,
        other => panic!("expected Gray8, got {:?}", other.format()),
    }
}

/// Bilinear sample of a Gray8 frame at a sub-pixel position.
fn sample(frame: &Frame, x: f64, y: f64) -> f64 {
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    let px = gray(frame);
    let (x0, y0) = (
        x.floor().clamp(0.0, (w - 2) as f64),
        y.floor().clamp(0.0, (h - 2) as f64),
    );
    let (tx, ty) = (x - x0, y - y0);
    let (i, j) = (x0 as usize, y0 as usize);
    let at = |i: usize, j: usize| f64::from(px[j * w + i]);
    let top = at(i, j) * (1.0 - tx) + at(i + 1, j) * tx;
    let bottom = at(i, j + 1) * (1.0 - tx) + at(i + 1, j + 1) * tx;
    top * (1.0 - ty) + bottom * ty
}

fn median_patch(frame: &Frame, x0: usize, y0: usize, size: usize) -> f64 {
    let w = frame.width() as usize;
    let mut values: Vec<u8> = (y0..y0 + size)
        .flat_map(|y| gray(frame)[y * w + x0..y * w + x0 + size].to_vec())
        .collect();
    values.sort_unstable();
    f64::from(values[values.len() / 2])
}

fn segments_cross(a: Point2<Px>, b: Point2<Px>, c: Point2<Px>, d: Point2<Px>) -> bool {
    let orient = |p: Point2<Px>, q: Point2<Px>, r: Point2<Px>| (q - p).cross(&(r - p));
    let (d1, d2) = (orient(a, b, c), orient(a, b, d));
    let (d3, d4) = (orient(c, d, a), orient(c, d, b));
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}

#[test]
fn same_seed_and_displacement_give_identical_bytes() {
    let (mut a, mut b) = (scene(3), scene(3));
    let (mut fa, mut fb) = (new_frame(), new_frame());
    let ta = a.render(400.0, &mut fa);
    // Whatever was rendered before, d = 400 renders the same.
    b.render(800.0, &mut fb);
    b.render(-30.0, &mut fb);
    let tb = b.render(400.0, &mut fb);
    assert_eq!(ta, tb);
    assert_eq!(hash_frame(&fa), hash_frame(&fb));
    let again = a.render(400.0, &mut fa);
    assert_eq!(again, ta);
    assert_eq!(hash_frame(&fa), hash_frame(&fb));
    // Another seed, another embryo; another d, another noise.
    let mut c = scene(4);
    c.render(400.0, &mut fb);
    assert_ne!(hash_frame(&fa), hash_frame(&fb));
    assert_ne!(c.radius_um(), a.radius_um());
    a.render(410.0, &mut fb);
    assert_ne!(hash_frame(&fa), hash_frame(&fb));
}

#[test]
fn measured_alpha_matches_the_law_within_a_tenth_of_a_degree() {
    let mut worst: f64 = 0.0;
    for seed in 1..=8 {
        let s = scene(seed);
        for d in default_displacements_um() {
            let t = s.truth(d);
            let law = s.law().alpha_deg(d);
            assert_eq!(t.alpha_deg, Some(law));
            let measured = measure_alpha_deg(&t.contour_px, t.axis_y_px, t.half_width_px, t.tip_px.x)
                .unwrap_or_else(|| panic!("seed {seed} d {d}: no angle"));
            let error = (measured - law).abs();
            worst = worst.max(error);
            assert!(error < 0.1, "seed {seed} d {d}: measured {measured}, law {law}");
        }
    }
    println!("worst |measured − law| = {worst:.5}°");
}

#[test]
fn off_axis_pipettes_and_other_scales_keep_the_law() {
    for (offset_px, um_per_px, injection_um) in [(6.0, 4.0, 100.0), (-9.0, 2.5, 100.0), (0.0, 6.0, 60.0)] {
        let mut config = EmbryoConfig::default();
        config.pipettes.axis_offset_px = offset_px;
        config.pipettes.injection_outer_diameter_um = injection_um;
        config.camera.um_per_px = um_per_px;
        config.embryo.centre_px = [600.0, 500.0];
        for seed in [1, 2] {
            let s = EmbryoScene::new(config.clone(), seed).unwrap();
            for d in (0..=80).map(|i| f64::from(i) * 10.0) {
                let t = s.truth(d);
                let law = t.alpha_deg.unwrap();
                let measured =
                    measure_alpha_deg(&t.contour_px, t.axis_y_px, t.half_width_px, t.tip_px.x).unwrap();
                assert!(
                    (measured - law).abs() < 0.1,
                    "offset {offset_px} scale {um_per_px} seed {seed} d {d}: {measured} vs {law}"
                );
            }
        }
    }
}

/// O(n²) check that no two non-adjacent edges of a closed polygon cross.
fn assert_simple(c: &[Point2<Px>], what: &str) {
    let n = c.len();
    for i in 0..n {
        for j in i + 2..n {
            if i == 0 && j == n - 1 {
                continue;
            }
            let (a, b, p, q) = (c[i], c[(i + 1) % n], c[j], c[(j + 1) % n]);
            if a.x.max(b.x) < p.x.min(q.x) || p.x.max(q.x) < a.x.min(b.x) {
                continue;
            }
            assert!(!segments_cross(a, b, p, q), "{what}: segments {i} and {j} cross");
        }
    }
}

#[test]
fn extreme_laws_still_draw_simple_membranes_with_their_angle() {
    let (mut drawn, mut worst) = (0, 0.0f64);
    for alpha0 in [150.0f64, 198.4, 280.0] {
        for c1 in [-0.004, -0.0015] {
            for c2 in [0.0, 2e-6] {
                let mut config = EmbryoConfig::default();
                config.law.c0 = alpha0.ln();
                config.law.c1 = c1;
                config.law.c2 = c2;
                config.law.stiffness_sd_fraction = 0.0;
                let Ok(s) = EmbryoScene::new(config, 1) else {
                    continue;
                };
                drawn += 1;
                for d in (0..=50).map(|i| f64::from(i) * 20.0) {
                    let t = s.truth(d);
                    let what = format!("α0 {alpha0} c1 {c1} c2 {c2} d {d}");
                    assert_simple(&t.contour_px, &what);
                    let law = t.alpha_deg.unwrap();
                    let measured =
                        measure_alpha_deg(&t.contour_px, t.axis_y_px, t.half_width_px, t.tip_px.x).unwrap();
                    assert!((measured - law).abs() < 0.1, "{what}: {measured} vs {law}");
                    worst = worst.max((measured - law).abs());
                }
            }
        }
    }
    println!("{drawn} laws drawn, worst |measured − law| = {worst:.4}°");
    assert!(drawn >= 6, "only {drawn} laws valid");
}

#[test]
fn law_per_embryo_varies_around_eq2() {
    // c0 follows each embryo's circle (its α at d = 0), c1 and c2 its stiffness factor.
    let circle = |s: &EmbryoScene| {
        let w = 50.0 / s.radius_um();
        (180.0 + 2.0 * w.asin().to_degrees()).ln()
    };
    let scenes: Vec<EmbryoScene> = (1..=40).map(scene).collect();
    for s in &scenes {
        let law = s.law();
        assert!((law.c0 - circle(s) - (5.29055 - circle(&scene_with_mean_radius()))).abs() < 1e-9);
        assert!(
            (law.c2 / law.c1 - 1.573e-6 / -0.00275147).abs() < 1e-15,
            "{law:?}"
        );
    }
    let c0s: Vec<f64> = scenes.iter().map(|s| s.law().c0).collect();
    let mean = c0s.iter().sum::<f64>() / c0s.len() as f64;
    assert!((mean - 5.29055).abs() < 0.003, "{mean}");
    let k: Vec<f64> = scenes.iter().map(|s| s.law().c1 / -0.00275147).collect();
    let k_mean = k.iter().sum::<f64>() / k.len() as f64;
    let k_sd = (k.iter().map(|x| (x - k_mean).powi(2)).sum::<f64>() / k.len() as f64).sqrt();
    assert!((k_mean - 1.0).abs() < 0.015, "{k_mean}");
    assert!(k_sd > 0.015 && k_sd < 0.045, "{k_sd}");
}

/// The scene's mean embryo (no radius spread): its circle gives eq. 2's α at d = 0.
fn scene_with_mean_radius() -> EmbryoScene {
    let mut config = EmbryoConfig::default();
    config.embryo.radius_sd_fraction = 0.0;
    EmbryoScene::new(config, 1).unwrap()
}

#[test]
fn contour_is_closed_simple_counter_clockwise_and_dense() {
    let mut off_axis = EmbryoConfig::default();
    off_axis.pipettes.axis_offset_px = 8.0;
    let scenes = [
        scene(1),
        scene(2),
        scene(5),
        EmbryoScene::new(off_axis, 3).unwrap(),
    ];
    for s in &scenes {
        let seed = s.seed();
        for d in [
            -200.0,
            -1.0,
            0.0,
            3.0,
            10.0,
            50.0,
            150.0,
            400.0,
            620.0,
            800.0,
            MAX_DISPLACEMENT_UM,
        ] {
            let c = s.truth(d).contour_px;
            let n = c.len();
            let mut area2 = 0.0;
            for i in 0..n {
                let (a, b) = (c[i], c[(i + 1) % n]);
                let gap = a.distance(&b);
                assert!(gap <= 1.0 && gap > 1e-6, "seed {seed} d {d}: gap {gap} at {i}");
                area2 += a.x * b.y - b.x * a.y;
            }
            assert!(
                area2 < 0.0,
                "counter-clockwise as displayed means negative in y-down"
            );
            assert_simple(&c, &format!("seed {seed} d {d}"));
        }
    }
}

#[test]
fn tip_is_on_the_dimple_bottom_and_the_membrane_clears_the_pipette() {
    let s = scene(2);
    let mut last_tip_x = f64::INFINITY;
    for d in default_displacements_um() {
        let t = s.truth(d);
        assert_eq!(t.tip_px.y, t.axis_y_px);
        assert_eq!(
            t.contour_px[0], t.tip_px,
            "d {d}: the contact point starts the contour"
        );
        // The tip is the membrane's right-most point on the contact band, and the dimple deepens.
        let band_max_x = t
            .contour_px
            .iter()
            .filter(|p| (p.y - t.axis_y_px).abs() <= t.half_width_px)
            .map(|p| p.x)
            .fold(f64::NEG_INFINITY, f64::max);
        assert!((band_max_x - t.tip_px.x).abs() < 1e-9, "d {d}");
        assert!(t.tip_px.x < last_tip_x || d == 0.0);
        last_tip_x = t.tip_px.x;
        let undeformed = t.centre_px.x + t.radius_px;
        assert!((undeformed - t.depth_px - t.tip_px.x).abs() < 1e-9, "d {d}");
        // No vertex inside the pipette's silhouette.
        for p in &t.contour_px {
            let inside = p.x > t.tip_px.x + 1e-9 && (p.y - t.axis_y_px).abs() < t.half_width_px - 1e-9;
            assert!(!inside, "d {d}: {p:?} inside the pipette");
        }
    }
    let deep = s.truth(800.0);
    let fraction = deep.depth_px / deep.radius_px;
    assert!((0.5..=0.6).contains(&fraction), "{fraction}");
}

#[test]
fn shape_changes_continuously_with_displacement() {
    let s = scene(6);
    let mut previous = s.truth(0.0).contour_px;
    for step in 1..=160 {
        let d = f64::from(step) * 5.0;
        let now = s.truth(d).contour_px;
        let worst = now
            .iter()
            .step_by(4)
            .map(|&p| mm_core::distance_to_polygon(p, &previous))
            .fold(0.0, f64::max);
        // Up to 1.5 px at first contact, where the straight walls leaving the pipette edges
        // (steeper than the circle) grow out of it; under 1 px once the dimple is formed.
        let limit = if d <= 20.0 { 1.5 } else { 1.0 };
        assert!(worst < limit, "d {d}: moved {worst} px in 5 µm");
        previous = now;
    }
}

#[test]
fn rendered_rim_is_darkest_on_the_true_contour() {
    for (seed, d) in [(1, 0.0), (1, 400.0), (7, 800.0), (7, -60.0)] {
        let mut s = scene(seed);
        let mut frame = new_frame();
        let t = s.render(d, &mut frame);
        let c = &t.contour_px;
        let n = c.len();
        let holding_reach = 50.0 + 8.0;
        let (mut sum_abs, mut sum, mut count) = (0.0, 0.0, 0);
        for k in (0..n).step_by(3) {
            let p = c[k];
            let near_injection = p.x > t.tip_px.x - 8.0 && (p.y - t.axis_y_px).abs() < t.half_width_px + 8.0;
            let near_holding =
                p.x < t.centre_px.x - 0.5 * t.radius_px && (p.y - t.centre_px.y).abs() < holding_reach;
            if near_injection || near_holding {
                continue;
            }
            let tangent = c[(k + 2) % n] - c[(k + n - 2) % n];
            let normal = mm_core::Vector2::<Px>::new(tangent.y, -tangent.x)
                .normalized()
                .unwrap();
            let (mut best, mut best_offset) = (f64::INFINITY, 0.0);
            for i in -30..=30 {
                let offset = f64::from(i) * 0.1;
                let q = p + normal * offset;
                let v = sample(&frame, q.x, q.y);
                if v < best {
                    best = v;
                    best_offset = offset;
                }
            }
            assert!(best < 110.0, "seed {seed} d {d}: rim not dark at {p:?}: {best}");
            sum_abs += f64::abs(best_offset);
            sum += best_offset;
            count += 1;
        }
        let (mean_abs, mean) = (sum_abs / count as f64, sum / count as f64);
        println!("seed {seed} d {d}: {count} normals, mean |offset| {mean_abs:.3} px, mean {mean:+.3} px");
        assert!(count > 150);
        assert!(mean_abs < 0.7, "seed {seed} d {d}: {mean_abs}");
        assert!(mean.abs() < 0.25, "seed {seed} d {d}: {mean}");
    }
}

#[test]
fn before_contact_there_is_no_dimple_and_a_gap_of_medium() {
    let mut s = scene(5);
    let mut frame = new_frame();
    let t = s.render(-100.0, &mut frame);
    assert_eq!(t.alpha_deg, None);
    assert_eq!(t.depth_px, 0.0);
    for p in &t.contour_px {
        assert!((p.distance(&t.centre_px) - t.radius_px).abs() < 1e-9);
    }
    let membrane_x = t.centre_px.x + t.radius_px;
    assert!((t.tip_px.x - membrane_x - 25.0).abs() < 1e-9, "100 µm at 4 µm/px");
    // Along the axis: the rim, then bright medium, then the dark pipette wall's end face.
    let y = t.axis_y_px + t.half_width_px - 3.0;
    let rim = sample(&frame, membrane_x, t.axis_y_px);
    let gap = sample(&frame, membrane_x + 12.0, y);
    let wall = sample(&frame, t.tip_px.x + 3.0, y);
    assert!(
        rim < 0.6 * gap && wall < 0.5 * gap,
        "rim {rim} gap {gap} wall {wall}"
    );
    // The same embryo at d = 0 touches: the dimple angle is defined, the contour is still round.
    let touch = s.truth(0.0);
    assert!(touch.alpha_deg.is_some());
}

#[test]
fn illumination_is_non_uniform_by_the_configured_amplitude() {
    for amplitude in [0.0, 0.15, 0.3] {
        let mut config = EmbryoConfig::default();
        config.illumination.non_uniformity = amplitude;
        let mut s = EmbryoScene::new(config, 9).unwrap();
        let mut frame = new_frame();
        let t = s.render(-2000.0, &mut frame);
        let (w, h) = (frame.width() as usize, frame.height() as usize);
        let size = 16;
        let corners = [
            (4, 4),
            (w - 4 - size, 4),
            (4, h - 4 - size),
            (w - 4 - size, h - 4 - size),
        ];
        let corner = corners
            .iter()
            .map(|&(x, y)| median_patch(&frame, x, y, size))
            .sum::<f64>()
            / 4.0;
        // Clear medium just above the embryo, near the image centre.
        let above = (t.centre_px.y - t.radius_px - 40.0) as usize;
        let centre = median_patch(&frame, w / 2 - size / 2, above - size / 2, size);
        let contrast = (centre - corner) / centre;
        println!("amplitude {amplitude}: centre {centre}, corners {corner}, contrast {contrast:.3}");
        assert!(
            (contrast - amplitude).abs() < 0.2 * amplitude + 0.015,
            "{amplitude}: {contrast}"
        );
    }
}

#[test]
fn toml_errors_name_the_key() {
    let cases: [(&str, &str); 6] = [
        ("[camera]\nfsp = 30", "unknown key camera.fsp"),
        ("[lens]\nzoom = 2", "unknown key lens"),
        ("[law]\nc1 = \"steep\"", "law.c1 = \"steep\" has the wrong type"),
        (
            "[camera]\num_per_px = -4",
            "camera.um_per_px = -4.0 is out of range",
        ),
        ("[embryo]\ncentre_px = [1.0]", "embryo.centre_px"),
        (
            "[noise]\nread_sigma_grey = 1e9",
            "noise.read_sigma_grey = 1000000000",
        ),
    ];
    for (text, expected) in cases {
        let e = EmbryoConfig::from_toml_str(text).unwrap_err();
        assert!(e.to_string().contains(expected), "{text:?}: {e}");
    }
    let e = EmbryoConfig::from_toml_str("[camera\nfps = 2").unwrap_err();
    assert!(matches!(e, ConfigError::Syntax { .. }), "{e}");
    let c = EmbryoConfig::from_toml_str("[camera]\nfps = 25\n[law]\nstiffness_sd_fraction = 0").unwrap();
    assert_eq!((c.camera.fps, c.law.stiffness_sd_fraction), (25.0, 0.0));
    assert_eq!(c.um_per_px(), 4.0);
    let e = EmbryoConfig::load(std::path::Path::new("/nonexistent/embryo.toml")).unwrap_err();
    assert!(e.to_string().ends_with("/nonexistent/embryo.toml"), "{e}");
    let mut bad = EmbryoConfig::default();
    bad.camera.um_per_px = 0.0;
    let e = EmbryoScene::new(bad, 1).unwrap_err();
    assert!(e.to_string().starts_with("camera.um_per_px = 0"), "{e}");
}

#[test]
fn frames_have_the_camera_size_and_scale() {
    let mut s = scene(1);
    let mut frame = new_frame();
    s.render(100.0, &mut frame);
    assert_eq!(
        (frame.width(), frame.height(), frame.format()),
        (1280, 1024, PixelFormat::Gray8)
    );
    assert_eq!(frame.info.pixel_size.unwrap().um_per_px, 4.0);
    let d = default_displacements_um();
    assert_eq!((d.len(), d[0], d[80]), (81, 0.0, 800.0));
}

/// Writes an 8-bit grey preview.
fn write_png(path: &str, frame: &Frame) {
    let (w, h) = (frame.width(), frame.height());
    image::GrayImage::from_raw(w, h, gray(frame).to_vec())
        .unwrap()
        .save(path)
        .unwrap();
}

#[test]
#[ignore = "writes preview images to /tmp for a person to look at"]
fn write_preview_images() {
    let mut s = scene(1);
    let mut frame = new_frame();
    for (d, name) in [(-100.0, "dm100"), (0.0, "d0"), (400.0, "d400"), (800.0, "d800")] {
        let t: EmbryoTruth = s.render(d, &mut frame);
        let path = format!("/tmp/embryo_{name}.png");
        write_png(&path, &frame);
        println!(
            "{path}: alpha {:?}, tip {:?}, depth {:.1} px",
            t.alpha_deg, t.tip_px, t.depth_px
        );
    }
}

#[test]
#[ignore = "timing: run under `time` with EMBRYO_FRAMES set"]
fn render_many_frames() {
    let frames: usize = std::env::var("EMBRYO_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let mut s = scene(1);
    let mut frame = new_frame();
    let mut checksum = 0u64;
    for k in 0..frames {
        s.render((k % 81) as f64 * 10.0, &mut frame);
        checksum ^= hash_frame(&frame);
    }
    println!("{frames} frames, checksum {checksum:x}");
}
