//! Frame time of the `pipette` scene (the glass pipette as a phase object, `src/glass.rs`) at
//! 1280x1024, on one thread, with the focus moving, and what a focus not seen before costs.
//!
//! ```text
//! cargo run --profile ci -p mm-sim --example render_pipette [-- FRAMES]
//! ```
//!
//! Each line gives the wall time per frame (median, 90th percentile, worst) and the mean CPU
//! time the rendering thread ran per frame (`/proc/thread-self/schedstat`, Linux; on a loaded
//! machine the wall time includes waiting for a core, the CPU time does not):
//!
//! - **arm only**: `FRAMES` grabs (default 300) with the focus still and the arm moving ±5 µm
//!   along x, as in the bench, so every frame renders the pipette somewhere new;
//! - **focus moving**: `FRAMES` grabs while, besides, the focus sweeps ±0.5 µm around the tip,
//!   0.05 µm a frame: the pipette comes from planes already in the cache (the sweep spans fewer
//!   planes than it holds), and the specimen's defocus blur is redone whenever it changes
//!   (`world.rs`, as in every scene);
//! - **cold**: grabs at focus offsets 2 µm apart, never seen before, so each computes one or two
//!   new planes ([`FOCUS_STEP_UM`] apart);
//! - **glass only**: the pipette's part of a focus-moving frame, `GlassRenderer::draw` alone;
//! - **tissue**: the `tissue` scene, arm only, as a yardstick of how loaded the machine is.
//!
//! Each timed phase also prints the range of the tip's focus offset and how many
//! [`FOCUS_STEP_UM`] brackets no earlier frame needed. The divan bench
//! (`benches/bench_render.rs`) times the same scene by wall clock. Results: `docs/pipette.md`.
#![allow(clippy::disallowed_methods)] // a timing tool: it reads the wall clock on purpose

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use mm_core::{Frame, PixelFormat, Vector3};
use mm_rig::{Camera, Focus, Manipulator};
use mm_sim::glass::{GlassRenderer, FOCUS_STEP_UM};
use mm_sim::needle::NeedlePose;
use mm_sim::{Scene, SimConfig, Simulator};

const WIDTH: u32 = 1280;
const HEIGHT: u32 = 1024;
const SEED: u64 = 7;
/// Half the focus sweep of the cached phase, µm, and its step per frame.
const SWEEP_HALF_UM: f64 = 0.5;
const SWEEP_STEP_UM: f64 = 0.05;
/// The arm's move, µm along x, every `ARM_PERIOD` frames (alternating sign).
const ARM_MOVE_UM: f64 = 5.0;
const ARM_PERIOD: usize = 20;
/// Cold grabs and the focus offset between them, µm.
const COLD_FRAMES: usize = 10;
const COLD_SPACING_UM: f64 = 2.0;

/// Every `ARM_PERIOD` frames, moves the arm `ARM_MOVE_UM` along x, alternating sign.
fn move_arm(k: usize, arm: &mut mm_sim::SimManipulator) -> Result<(), mm_rig::RigError> {
    if k.is_multiple_of(ARM_PERIOD) {
        let sign = if (k / ARM_PERIOD).is_multiple_of(2) {
            1.0
        } else {
            -1.0
        };
        arm.move_by(Vector3::new(sign * ARM_MOVE_UM, 0.0, 0.0), 100.0)?;
    }
    Ok(())
}

/// CPU time this thread has run (Linux), else zero.
fn thread_cpu() -> Duration {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|text| text.split_whitespace().next()?.parse().ok())
        .map(Duration::from_nanos)
        .unwrap_or_default()
}

/// Per-frame times of one phase.
#[derive(Default)]
struct Times {
    wall: Vec<Duration>,
    cpu: Vec<Duration>,
}

impl Times {
    fn time(&mut self, work: impl FnOnce()) {
        let (wall, cpu) = (Instant::now(), thread_cpu());
        work();
        self.cpu.push(thread_cpu().saturating_sub(cpu));
        self.wall.push(wall.elapsed());
    }

    fn print(&self, name: &str) {
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        let mut wall = self.wall.clone();
        wall.sort();
        let n = wall.len().max(1);
        // The kernel's CPU-time counter advances in ticks (4 ms here): only the phase's total
        // is meaningful, not a frame's.
        let cpu_mean = self.cpu.iter().sum::<Duration>() / n as u32;
        println!(
            "{name:12} {:4} frames | wall median {:7.2} ms, p90 {:7.2}, max {:7.2} | CPU mean {:7.2} ms",
            wall.len(),
            ms(wall[wall.len() / 2]),
            ms(wall[wall.len() * 9 / 10]),
            ms(wall[wall.len() - 1]),
            ms(cpu_mean),
        );
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let frames: usize = match std::env::args().nth(1) {
        Some(n) => n.parse()?,
        None => 300,
    };
    let mut config = SimConfig::for_scene(Scene::Pipette);
    config.camera.width_px = WIDTH;
    config.camera.height_px = HEIGHT;
    let sim = Simulator::new(config.clone(), SEED)?;
    let (mut camera, mut focus, mut arm) = (sim.camera(), sim.focus(), sim.manipulator());
    let mut frame = Frame::new(WIDTH, HEIGHT, PixelFormat::Gray8)?;
    camera.grab(&mut frame)?;
    let tip_offset = |sim: &Simulator| {
        sim.ground_truth()
            .last_frame_tip()
            .map_or(f64::NAN, |t| t.focus_offset_um)
    };
    // Put the tip in focus: the offset is the tip's height above the focal plane.
    let z0 = focus.z_um()? + tip_offset(&sim);
    focus.move_z_to(z0)?;

    let sweep = |k: usize| {
        let period = (4.0 * SWEEP_HALF_UM / SWEEP_STEP_UM) as usize;
        let phase = (k % period) as f64 * SWEEP_STEP_UM;
        let triangle = if phase <= 2.0 * SWEEP_HALF_UM {
            phase
        } else {
            4.0 * SWEEP_HALF_UM - phase
        };
        z0 - SWEEP_HALF_UM + triangle
    };
    let step = |k: usize,
                arm: &mut mm_sim::SimManipulator,
                focus: &mut mm_sim::SimFocus|
     -> Result<(), Box<dyn std::error::Error>> {
        move_arm(k, arm)?;
        focus.move_z_to(sweep(k))?;
        Ok(())
    };
    // The `FOCUS_STEP_UM` brackets a frame's tip offset needs (`GlassRenderer::draw` blends the
    // two around it), and how many of them no earlier frame needed: at least that many frames of
    // the phase computed a plane.
    let mut seen = BTreeSet::new();
    let mut new_brackets = |offset_um: f64| {
        let lower = (offset_um / FOCUS_STEP_UM).floor() as i64;
        usize::from(seen.insert(lower)) + usize::from(seen.insert(lower + 1))
    };
    // Warm-up: four periods of the sweep and the arm, so every plane the timed frames need is in.
    let warm_up = 4 * ARM_PERIOD.max((4.0 * SWEEP_HALF_UM / SWEEP_STEP_UM) as usize);
    for k in 0..warm_up {
        step(k, &mut arm, &mut focus)?;
        camera.grab(&mut frame)?;
        new_brackets(tip_offset(&sim));
    }
    println!(
        "pipette scene {WIDTH}x{HEIGHT}, seed {SEED}; tip focus offsets in µm, and brackets of \
         {FOCUS_STEP_UM} µm no earlier frame needed"
    );
    focus.move_z_to(z0)?;
    let mut arm_only = Times::default();
    let (mut range, mut added) = ((f64::MAX, f64::MIN), 0);
    for k in 0..frames {
        move_arm(k, &mut arm)?;
        arm_only.time(|| camera.grab(&mut frame).expect("grab"));
        let offset = tip_offset(&sim);
        range = (range.0.min(offset), range.1.max(offset));
        added += new_brackets(offset);
    }
    arm_only.print("arm only");
    println!(
        "{:12} offsets {:+.2}..{:+.2}, {added} new brackets",
        "", range.0, range.1
    );
    let mut moving = Times::default();
    let (mut range, mut added) = ((f64::MAX, f64::MIN), 0);
    for k in warm_up..warm_up + frames {
        step(k, &mut arm, &mut focus)?;
        moving.time(|| camera.grab(&mut frame).expect("grab"));
        let offset = tip_offset(&sim);
        range = (range.0.min(offset), range.1.max(offset));
        added += new_brackets(offset);
    }
    moving.print("focus moving");
    println!(
        "{:12} offsets {:+.2}..{:+.2}, {added} new brackets",
        "", range.0, range.1
    );

    let mut cold = Times::default();
    let mut added = 0;
    for k in 0..COLD_FRAMES {
        focus.move_z_to(z0 + 5.0 + k as f64 * COLD_SPACING_UM)?;
        cold.time(|| camera.grab(&mut frame).expect("grab"));
        added += new_brackets(tip_offset(&sim));
    }
    cold.print("cold");
    println!("{:12} {added} new brackets", "");

    let mut glass = GlassRenderer::new(&config);
    let (w, h) = (WIDTH as usize, HEIGHT as usize);
    let mut factor = vec![1.0f32; w * h];
    let mut glass_times = Times::default();
    for k in 0..warm_up + frames {
        let pose = NeedlePose {
            apex_px: (640.3 + (k % 7) as f64 * 0.3, 512.2 + (k % 5) as f64 * 0.2),
            apex_focus_offset_um: sweep(k) - z0,
        };
        glass.clear(&mut factor, w, 1);
        if k < warm_up {
            glass.draw(pose, &mut factor, w, h, 1);
        } else {
            glass_times.time(|| glass.draw(pose, &mut factor, w, h, 1));
        }
    }
    glass_times.print("glass only");

    let mut tissue = SimConfig::for_scene(Scene::Tissue);
    tissue.camera.width_px = WIDTH;
    tissue.camera.height_px = HEIGHT;
    let sim = Simulator::new(tissue, SEED)?;
    let (mut camera, mut arm) = (sim.camera(), sim.manipulator());
    let mut frame = Frame::new(WIDTH, HEIGHT, PixelFormat::Gray8)?;
    camera.grab(&mut frame)?;
    let mut tissue_times = Times::default();
    for k in 0..frames {
        move_arm(k, &mut arm)?;
        tissue_times.time(|| camera.grab(&mut frame).expect("grab"));
    }
    tissue_times.print("tissue");
    Ok(())
}
