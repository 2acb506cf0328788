//! `micromanip bench ...`: one JSON line per timed operation, in the format of
//! `bench/baselines/` (`op`, `size`, `median_us`, `min_us`, `reps`, `threads`), so results join
//! with the OpenCV baselines on (op, size, threads).

use std::path::Path;

use anyhow::{bail, Context, Result};
use mm_core::{Clock, Frame, PixelFormat, RealClock};
use mm_rig::{Camera, Guarded, Manipulator};
use mm_sim::motions::{MotionKind, MotionPlan, MotionScript};
use mm_sim::Simulator;

use crate::cli::BenchCommand;
use crate::sim_cmd::load_config;

/// Untimed frames before timing (caches, first blur of the specimen).
const WARM_UP_FRAMES: u64 = 5;

/// Runs a `bench` subcommand.
pub fn run(command: BenchCommand) -> Result<()> {
    match command {
        BenchCommand::Vision(args) => crate::bench_vision::run(&args),
        BenchCommand::Control(args) => crate::bench_control::run(&args),
        BenchCommand::Deform(args) => crate::bench_deform::run(&args),
        BenchCommand::Sim { scene, reps } => {
            if reps == 0 {
                bail!("--reps must be at least 1");
            }
            let (s, config) = load_config(&scene)?;
            let (w, h, fps) = (config.camera.width_px, config.camera.height_px, config.camera.fps);
            let size_um = 0.3 * config.um_per_px() * w.min(h) as f64;
            let sim = Simulator::new(config, scene.seed)?;
            let mut camera = sim.camera();
            let device = sim.manipulator();
            let limits = device.limits();
            let mut arm = Guarded::new(device, limits)?;
            let plan = MotionPlan {
                kind: MotionKind::Circle,
                size_um,
                speed_um_per_s: size_um,
                grid_points: 2,
                settle_frames: 0,
            };
            let mut script = MotionScript::new(plan, arm.position()?);
            let mut frame = Frame::new(w, h, PixelFormat::Gray8)?;
            let clock = RealClock::new();
            let mut times_us = Vec::with_capacity(reps as usize);
            for index in 0..WARM_UP_FRAMES + reps as u64 {
                let status = arm.status()?;
                if let Some(command) = script.next(index, fps, &status) {
                    arm.send(command)?;
                }
                let t0 = clock.now();
                camera.grab(&mut frame)?;
                let dt = clock.now().saturating_since(t0);
                if index >= WARM_UP_FRAMES {
                    times_us.push(dt.as_secs_f64() * 1e6);
                }
            }
            times_us.sort_by(f64::total_cmp);
            let median = times_us[times_us.len() / 2];
            let line = serde_json::json!({
                "op": format!("sim_render/{}", s.name()),
                "size": format!("{w}x{h}"),
                "median_us": (median * 10.0).round() / 10.0,
                "min_us": (times_us[0] * 10.0).round() / 10.0,
                "reps": reps,
                "threads": 1,
            });
            println!("{line}");
            Ok(())
        }
    }
}

/// The baseline inputs' `manifest.json` in `dir` (written by `bench/baselines/make_inputs.py`);
/// errors name the file.
pub(crate) fn read_manifest(dir: &Path) -> Result<serde_json::Value> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "cannot read {} (run bench/baselines/make_inputs.py DIR)",
            path.display()
        )
    })?;
    serde_json::from_str(&text).with_context(|| format!("not JSON: {}", path.display()))
}
