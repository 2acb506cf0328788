//! `micromanip bench deform`: the deformation pipeline's time per frame and per step at the
//! paper's 1280x1024 (simulated embryo, the indentation run −100, −50, 0, 10, …, 800 µm), and
//! the Snake alone on the baseline's embryo frame with the baseline's setup (`baseline_cv.py`
//! `run_embryo_ops`: 100 points on a circle R + 20 around the manifest's centre, α 0.01,
//! β 0.1, γ 0.01, w_edge 1, max move 1 px, convergence 0.1), timed as scikit-image's
//! `active_contour` is: field set-up and iterations, not the Gaussian smoothing.
//!
//! Lines (JSON, as `bench/baselines/`): `deform/pipeline/total` and
//! `deform/pipeline/{pipette_detection,enhancement,tracking,dimple}` (medians over every
//! frame but each pass's first, which builds the template and fits the circle on the whole
//! frame: that one is `deform/pipeline/first_frame`), and `snake/skimage_mode/converge0.1`
//! (`baseline_op`: `snake/active_contour/converge0.1`).

use crate::bench_cmd::read_manifest;
use std::path::Path;

use anyhow::{bail, Context, Result};
use mm_core::{Clock, Frame, ImageView, PixelFormat, Point2, Px, RealClock};
use mm_deform::snake::skimage::{gaussian, unit_from_u8, SkimageField};
use mm_deform::snake::{Snake, SnakeParams};
use mm_deform::{DeformTracker, StepTimings, TrackerConfig};
use mm_sim::embryo::{default_displacements_um, EmbryoConfig, EmbryoScene};
use serde_json::{json, Value};

use crate::cli::BenchDeformArgs;
use crate::input::read_frame;

/// Snake runs timed on the baseline frame (as the baseline's `min_reps`).
const SNAKE_REPS: usize = 10;

fn median_min(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let median = if n.is_multiple_of(2) {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    } else {
        v[n / 2]
    };
    (median, v[0])
}

fn line(op: &str, size: &str, times_us: Vec<f64>, extra: Value) {
    let reps = times_us.len();
    let (median, min) = median_min(times_us);
    let mut v = json!({"op": op, "size": size, "median_us": (median * 10.0).round() / 10.0,
                       "min_us": (min * 10.0).round() / 10.0, "reps": reps, "threads": 1});
    if let (Some(obj), Value::Object(more)) = (v.as_object_mut(), extra) {
        obj.extend(more);
    }
    println!("{v}");
}

fn pipeline(args: &BenchDeformArgs) -> Result<()> {
    if args.passes == 0 {
        bail!("--passes must be at least 1");
    }
    let config = EmbryoConfig::default();
    let size = format!("{}x{}", config.camera.width_px, config.camera.height_px);
    let tracker_config = TrackerConfig::for_optics(config.um_per_px(), 100.0, [180.0, 480.0]);
    let mut scene = EmbryoScene::new(config, args.seed)?;
    let displacements: Vec<f64> = [-100.0, -50.0]
        .into_iter()
        .chain(default_displacements_um())
        .collect();
    // Render first: the pipeline is timed, not the simulator.
    let mut frames = Vec::with_capacity(displacements.len());
    for &d in &displacements {
        let mut frame = Frame::new(1, 1, PixelFormat::Gray8)?;
        scene.render(d, &mut frame);
        let mut luma = Vec::new();
        frame.luma8_into(&mut luma);
        frames.push((luma, frame.width(), frame.height(), d));
    }
    let mut steps: Vec<StepTimings> = Vec::new();
    let mut first = Vec::new();
    let mut measured = 0usize;
    for _ in 0..args.passes {
        let mut tracker = DeformTracker::new(tracker_config)?;
        let mut result = mm_deform::FrameResult::default();
        for (i, (luma, w, h, d)) in frames.iter().enumerate() {
            let view = ImageView::from_slice(luma, *w, *h, 1)?;
            tracker.process_into(view, *d, &mut result);
            if i == 0 {
                first.push(result.timings.total_ns as f64 * 1e-3);
            } else {
                steps.push(result.timings);
                measured += usize::from(result.dimple.is_some());
            }
        }
    }
    let us = |f: fn(&StepTimings) -> u64| steps.iter().map(|t| f(t) as f64 * 1e-3).collect::<Vec<_>>();
    line(
        "deform/pipeline/total",
        &size,
        us(|t| t.total_ns),
        json!({"frames_with_alpha": measured, "target_us": 7000}),
    );
    line(
        "deform/pipeline/pipette_detection",
        &size,
        us(|t| t.pipette_ns),
        json!({}),
    );
    line(
        "deform/pipeline/enhancement",
        &size,
        us(|t| t.enhance_ns),
        json!({}),
    );
    line("deform/pipeline/tracking", &size, us(|t| t.track_ns), json!({}));
    line("deform/pipeline/dimple", &size, us(|t| t.dimple_ns), json!({}));
    line("deform/pipeline/first_frame", &size, first, json!({}));
    Ok(())
}

fn snake(dir: &Path) -> Result<()> {
    let manifest_path = dir.join("manifest.json");
    let manifest = read_manifest(dir)?;
    let e = &manifest["embryo"];
    let number = |v: &Value, what: &str| {
        v.as_f64().with_context(|| {
            format!(
                "manifest embryo.{what} is missing or not a number: {}",
                manifest_path.display()
            )
        })
    };
    let (cx, cy, r) = (
        number(&e["center"][0], "center")?,
        number(&e["center"][1], "center")?,
        number(&e["radius"], "radius")?,
    );
    let file = e["file"].as_str().unwrap_or("embryo_400x400.png");
    let frame = read_frame(&dir.join(file))?;
    let mut luma = Vec::new();
    frame.luma8_into(&mut luma);
    let view = ImageView::from_slice(&luma, frame.width(), frame.height(), 1)?;
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    let mut unit = Vec::new();
    unit_from_u8(view, &mut unit);
    let smooth = gaussian(&unit, w, h, 2.0)?;
    let init: Vec<Point2<Px>> = (0..100)
        .map(|k| {
            let s = std::f64::consts::TAU * f64::from(k) / 100.0;
            Point2::new(cx + (r + 20.0) * s.cos(), cy + (r + 20.0) * s.sin())
        })
        .collect();
    let params = SnakeParams {
        alpha: 0.01,
        beta: 0.1,
        gamma: 0.01,
        max_px_move: 1.0,
        max_iterations: 2500,
        convergence: 0.1,
    };
    let clock = RealClock::new();
    let mut times = Vec::with_capacity(SNAKE_REPS);
    let mut iterations = 0;
    for _ in 0..=SNAKE_REPS {
        let mut pts = init.clone();
        let t0 = clock.now();
        let field = SkimageField::new(&smooth, w, h, 0.0, 1.0)?;
        let mut snake = Snake::new(params)?;
        let outcome = snake.evolve(&mut pts, &field)?;
        times.push(clock.now().saturating_since(t0).as_secs_f64() * 1e6);
        iterations = outcome.iterations;
    }
    times.remove(0); // warm-up
    line(
        "snake/skimage_mode/converge0.1",
        &format!("{w}x{h}"),
        times,
        json!({"baseline_op": "snake/active_contour/converge0.1", "iterations": iterations}),
    );
    Ok(())
}

/// Runs `bench deform`.
pub fn run(args: &BenchDeformArgs) -> Result<()> {
    pipeline(args)?;
    if let Some(dir) = &args.inputs {
        snake(dir)?;
    }
    Ok(())
}
