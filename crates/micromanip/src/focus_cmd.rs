//! `micromanip focus`: ROI-specific self-focusing (DFTS §III-C) on the simulator, or choosing
//! the in-focus plane of a real z-stack.
//!
//! On the simulator: detect the tip (the motion cue while the tool makes a sideways square, else
//! the geometric detector on the frame at rest), put a small region of interest on it (a quarter
//! of its side ahead of a steel tip, so the rising shank does not pull the focus below the apex;
//! centred on a glass tip), then let the search move the tool's z: `bracket` (ours: coarse
//! bracket, then a fitted focus curve; for glass, the dip between the halos) or `dfts` (the
//! paper's Table I). The report gives every sample, moves, travel, the time the moves would take
//! at `--speed-um-per-s`, and the true start and final distance from focus (simulator ground
//! truth, evaluation only).

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use mm_control::{
    choose_plane, BracketFitParams, BracketFitSearch, CurveShape, DftsLoop, DftsParams, DftsSearch,
    FocusOutcome, FocusSearch, FocusStep, MotionCost, ToolOptics,
};
use mm_core::{Frame, ImageView, PixelFormat, Point2, Point3, Px, Vector2, Vector3};
use mm_rig::{Camera, Guarded, Manipulator};
use mm_sim::{SimCamera, SimManipulator, Simulator};
use mm_vision::focus::{FocusMeasure, FocusMeasureKind};
use mm_vision::geometric::GeometricDetector;
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector};
use serde_json::json;

use crate::cli::{FocusArgs, SceneArgs};
use crate::detect_cmd::geometric_params_for;
use crate::input::read_frame;
use crate::output::{prepare_dir, write_png};
use crate::sim_cmd::{load_config, positive};

/// Side of the region of interest, px.
const ROI_SIDE_PX: u32 = 24;
/// A steel tip's ROI sits this many sides ahead of the tip.
const ROI_AHEAD_SIDES: f64 = 0.25;
/// The motion cue's sideways square: leg, as a share of the view's smaller side.
const CUE_LEG_SHARE_OF_VIEW: f64 = 0.13;
/// Seconds per leg of the sideways square.
const CUE_SECONDS_PER_LEG: f64 = 1.5;
/// The search may range this many depths of field either side of the start.
const RANGE_DOF: f64 = 12.0;
/// Latency and settling charged per move in the reported time, s.
const OVERHEAD_SECS_PER_MOVE: f64 = 0.1;
/// DFTS Table I: step and tolerance (grey levels² of σ_hist) and an iteration cap.
const DFTS_STEP_UM: f64 = 25.0;
const DFTS_TOL: f64 = 3.0;
const DFTS_MAX_ITERATIONS: u32 = 60;
/// Frames allowed for one move.
const MAX_MOVE_FRAMES: u32 = 20_000;

fn optics_for(tool: &str) -> Result<ToolOptics> {
    match tool {
        "steel" => Ok(ToolOptics::Opaque),
        "glass" => Ok(ToolOptics::Phase),
        other => bail!("--tool {other:?} is not a tool kind; choose steel or glass"),
    }
}

fn measure_by_name(name: &str) -> Result<Box<dyn FocusMeasure>> {
    let kind = FocusMeasureKind::from_name(name).with_context(|| {
        format!(
            "--measure {name:?} is not a focus measure; choose one of {}",
            FocusMeasureKind::ALL.map(FocusMeasureKind::name).join(", ")
        )
    })?;
    Ok(kind.build())
}

struct Rig {
    camera: SimCamera,
    arm: Guarded<SimManipulator>,
    frame: Frame,
    speed_um_per_s: f64,
}

impl Rig {
    fn grab(&mut self) -> Result<()> {
        Ok(self.camera.grab(&mut self.frame)?)
    }

    /// Grabs until the arm has stopped, then one frame exposed at rest.
    fn settle(&mut self) -> Result<()> {
        for _ in 0..MAX_MOVE_FRAMES {
            self.grab()?;
            let status = self.arm.status()?;
            if let Some(fault) = status.fault {
                self.arm.stop()?;
                bail!("the manipulator reported a fault ({fault:?}); motion stopped");
            }
            if !status.moving {
                return self.grab();
            }
        }
        self.arm.stop()?;
        bail!("a move did not finish in {MAX_MOVE_FRAMES} frames; motion stopped")
    }

    /// The motion cue during a sideways square: the tip and the direction towards it.
    fn motion_cue(&mut self, leg_um: f64, um_per_px: f64) -> Result<Option<(Point2<Px>, Vector2<Px>)>> {
        let mut detector = MotionCueDetector::new(MotionCueConfig::for_pixel_size(um_per_px)?)?;
        let mut luma = Vec::new();
        self.grab()?;
        detector.push(&grey_view(&self.frame, &mut luma)?, self.frame.info.timestamp)?;
        let speed = leg_um / CUE_SECONDS_PER_LEG;
        let mut found = None;
        'legs: for (x, y) in [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)] {
            self.arm
                .move_by(Vector3::new(x * leg_um, y * leg_um, 0.0), speed)?;
            for _ in 0..MAX_MOVE_FRAMES {
                self.grab()?;
                let report = detector.push(&grey_view(&self.frame, &mut luma)?, self.frame.info.timestamp)?;
                if let (Some(d), Some(dir)) = (report.consensus, detector.diagnostics().tip_direction) {
                    found = Some((d.position, dir));
                    break 'legs;
                }
                if !self.arm.status()?.moving {
                    break;
                }
            }
        }
        self.arm.stop()?;
        self.settle()?;
        Ok(found)
    }
}

/// `frame` as 8-bit grey (colour as luma) in the reused buffer `luma`.
fn grey_view<'a>(frame: &Frame, luma: &'a mut Vec<u8>) -> Result<ImageView<'a, u8>> {
    frame.luma8_into(luma);
    Ok(ImageView::from_slice(luma, frame.width(), frame.height(), 1)?)
}

/// The ROI's top-left corner for a tip and the direction towards it.
fn roi_at(tip: Point2<Px>, towards_tip: Vector2<Px>, ahead_px: f64, width: u32, height: u32) -> (u32, u32) {
    let side = f64::from(ROI_SIDE_PX);
    let (w, h) = (f64::from(width), f64::from(height));
    let x = (tip.x + ahead_px * towards_tip.x - side / 2.0)
        .round()
        .clamp(0.0, w - side) as u32;
    let y = (tip.y + ahead_px * towards_tip.y - side / 2.0)
        .round()
        .clamp(0.0, h - side) as u32;
    (x, y)
}

/// Runs `focus`.
pub fn run(args: &FocusArgs) -> Result<()> {
    let optics = optics_for(&args.tool)?;
    measure_by_name(&args.measure)?;
    if !["bracket", "dfts"].contains(&args.strategy.as_str()) {
        bail!(
            "--strategy {:?} is not a search; choose bracket or dfts",
            args.strategy
        );
    }
    match (&args.sim, &args.stack) {
        (Some(scene), None) => run_sim(args, scene, optics),
        (None, Some(dir)) => run_stack(args, dir, optics),
        (None, None) => {
            bail!("give --sim SCENE (self-focus on the simulator) or --stack DIR (a real z-stack)")
        }
        (Some(_), Some(_)) => bail!("give either --sim or --stack, not both"),
    }
}

fn run_sim(args: &FocusArgs, scene: &str, optics: ToolOptics) -> Result<()> {
    if !args.start_offset_um.is_finite() {
        bail!(
            "--start-offset-um must be a number of µm, not {}",
            args.start_offset_um
        );
    }
    let speed = positive("--speed-um-per-s", Some(args.speed_um_per_s))?.unwrap_or(args.speed_um_per_s);
    let scene_args = SceneArgs {
        scene: scene.to_owned(),
        seed: args.seed,
        config: args.config.clone(),
    };
    let (scene, mut config) = load_config(&scene_args)?;
    config.manipulator.start_focus_offset_um = args.start_offset_um;
    let dof_um = config.depth_of_field_um();
    let view_um = config.um_per_px() * f64::from(config.camera.width_px.min(config.camera.height_px));
    let Some(out) = &args.out else {
        bail!("--sim needs --out DIR for the report");
    };
    prepare_dir(out, args.overwrite)?;
    let sim = Simulator::new(config, args.seed)?;
    let truth = sim.ground_truth();
    let device = sim.manipulator();
    let limits = device.limits();
    let mut rig = Rig {
        camera: sim.camera(),
        arm: Guarded::new(device, limits)?,
        frame: Frame::new(1, 1, PixelFormat::Gray8)?,
        speed_um_per_s: limits.max_speed_um_per_s.min(1000.0),
    };
    let um_per_px = sim.um_per_px();
    let glass = optics == ToolOptics::Phase;
    let cue = if glass {
        // The motion cue needs a tool darker than the background.
        None
    } else {
        rig.motion_cue(CUE_LEG_SHARE_OF_VIEW * view_um, um_per_px)?
    };
    let (tip, towards_tip, detector) = match cue {
        Some((tip, dir)) => (tip, dir, "motion-cue"),
        None => {
            rig.settle()?;
            let mut geometric = GeometricDetector::new(geometric_params_for(&args.tool)?)?;
            let Some(d) = geometric.detect(&rig.frame)? else {
                bail!(
                    "neither the motion cue nor the geometric detector found the tip in {}",
                    scene.name()
                );
            };
            (d.tip, Vector2::new(-d.axis.x, -d.axis.y), "geometric")
        }
    };
    let ahead = if glass {
        0.0
    } else {
        ROI_AHEAD_SIDES * f64::from(ROI_SIDE_PX)
    };
    let (x0, y0) = roi_at(tip, towards_tip, ahead, rig.frame.width(), rig.frame.height());
    write_png(&rig.frame, &out.join("start.png"))?;
    let start_dz = truth.last_frame_tip().map(|t| t.focus_offset_um);
    let start = rig.arm.position()?;

    let mut search: Box<dyn FocusSearch> = match args.strategy.as_str() {
        "bracket" => {
            let range = RANGE_DOF * dof_um;
            let params =
                BracketFitParams::for_depth_of_field(dof_um, start.z - range, start.z + range, optics)?;
            Box::new(BracketFitSearch::new(params, start.z)?)
        }
        "dfts" => Box::new(DftsSearch::new(
            DftsParams {
                step_um: DFTS_STEP_UM,
                tol: DFTS_TOL,
                max_iterations: DFTS_MAX_ITERATIONS,
                loop_test: DftsLoop::ChangeAtLeastTol,
            },
            start.z,
        )?),
        other => bail!("--strategy {other:?} is not a search; choose bracket or dfts"),
    };
    let mut measure = measure_by_name(&args.measure)?;
    let mut luma = Vec::new();
    let outcome: FocusOutcome = loop {
        let roi = grey_view(&rig.frame, &mut luma)?.sub(x0, y0, ROI_SIDE_PX, ROI_SIDE_PX)?;
        match search.tell(measure.score(roi)?)? {
            FocusStep::MoveTo { z_um } => {
                let here = rig.arm.position()?;
                let speed = rig.speed_um_per_s;
                rig.arm.move_to(Point3::new(here.x, here.y, z_um), speed)?;
                rig.settle()?;
            }
            FocusStep::Done(outcome) => break outcome,
        }
    };
    write_png(&rig.frame, &out.join("final.png"))?;
    let final_dz = truth.last_frame_tip().map(|t| t.focus_offset_um);
    let cost: MotionCost = outcome.cost;
    let secs = cost.time_secs(speed, OVERHEAD_SECS_PER_MOVE)?;
    let within = final_dz.map(|d| d.abs() <= dof_um / 2.0);
    let report = json!({
        "source": format!("simulator scene {} seed {}", scene.name(), args.seed),
        "strategy": search.name(),
        "measure": measure.name(),
        "tool": args.tool,
        "detector": detector,
        "roi_px": { "x": x0, "y": y0, "side": ROI_SIDE_PX },
        "depth_of_field_um": dof_um,
        "moves": cost.moves,
        "travel_um": cost.travel_um,
        "time_s_at_speed": secs,
        "speed_um_per_s": speed,
        "overhead_s_per_move": OVERHEAD_SECS_PER_MOVE,
        "final_z_um": outcome.z_um,
        "stop_reason": format!("{:?}", outcome.reason),
        "samples": search.samples().iter().map(|s| json!({"z_um": s.z_um, "score": s.score})).collect::<Vec<_>>(),
        "truth": {
            "start_focus_offset_um": start_dz,
            "final_focus_offset_um": final_dz,
            "within_half_depth_of_field": within,
        },
        "notes": "time_s_at_speed: travel at --speed-um-per-s plus overhead per move (the simulator moves faster to save time); truth: simulator ground truth, evaluation only",
    });
    let path = out.join("report.json");
    fs::write(&path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!(
        "{}: {} moves, {:.0} µm travel, {secs:.1} s at {speed} µm/s; tip {} → {} µm from focus (depth of field {dof_um:.1} µm); wrote report.json, start.png, final.png to {}",
        search.name(),
        cost.moves,
        cost.travel_um,
        start_dz.map_or("?".into(), |d| format!("{d:.1}")),
        final_dz.map_or("?".into(), |d| format!("{d:.1}")),
        out.display()
    );
    Ok(())
}

/// The stack's planes in order: files whose names hold a plane number, sorted by it (e.g.
/// `stack0.0.jpg` … `stack0.16.jpg`, or `z_000.png` …).
fn stack_planes(dir: &Path, prefix: &str) -> Result<Vec<PathBuf>> {
    let mut planes: Vec<(u64, PathBuf)> = Vec::new();
    for entry in
        fs::read_dir(dir).with_context(|| format!("cannot read the stack folder {}", dir.display()))?
    {
        let path = entry?.path();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or_default()
            .to_ascii_lowercase();
        if !["png", "tif", "tiff", "jpg", "jpeg"].contains(&ext.as_str()) {
            continue;
        }
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
        if !stem.starts_with(prefix) {
            continue;
        }
        // The last run of digits is the plane number.
        let digits: String = stem
            .chars()
            .rev()
            .skip_while(|c| !c.is_ascii_digit())
            .take_while(char::is_ascii_digit)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        if let Ok(n) = digits.parse::<u64>() {
            planes.push((n, path));
        }
    }
    if planes.len() < 3 {
        bail!(
            "a z-stack needs at least 3 numbered image files, found {}: {}",
            planes.len(),
            dir.display()
        );
    }
    planes.sort();
    if let Some(w) = planes.windows(2).find(|w| w[0].0 == w[1].0) {
        bail!(
            "two files have plane number {}: {} and {} (several stacks in one folder? pass --prefix, e.g. stack0.)",
            w[0].0,
            w[0].1.display(),
            w[1].1.display()
        );
    }
    Ok(planes.into_iter().map(|(_, p)| p).collect())
}

fn run_stack(args: &FocusArgs, dir: &Path, optics: ToolOptics) -> Result<()> {
    let planes = stack_planes(dir, &args.prefix)?;
    let first = read_frame(&planes[0])?;
    let mut geometric = GeometricDetector::new(geometric_params_for(&args.tool)?)?;
    let Some(d) = geometric.detect(&first)? else {
        bail!("the geometric detector found no tip in {}", planes[0].display());
    };
    let side = args.roi_px;
    if side < 8 || side > first.width().min(first.height()) {
        bail!("--roi-px must be between 8 and the image's smaller side, not {side}");
    }
    let half = f64::from(side) / 2.0;
    let x0 = (d.tip.x - half)
        .round()
        .clamp(0.0, f64::from(first.width() - side)) as u32;
    let y0 = (d.tip.y - half)
        .round()
        .clamp(0.0, f64::from(first.height() - side)) as u32;
    let mut measure = measure_by_name(&args.measure)?;
    let mut luma = Vec::new();
    let mut scores = Vec::with_capacity(planes.len());
    for path in &planes {
        let frame = read_frame(path)?;
        if (frame.width(), frame.height()) != (first.width(), first.height()) {
            bail!(
                "plane is {}x{}, the stack's first plane {}x{}: {}",
                frame.width(),
                frame.height(),
                first.width(),
                first.height(),
                path.display()
            );
        }
        scores.push(measure.score(grey_view(&frame, &mut luma)?.sub(x0, y0, side, side)?)?);
    }
    let choice = choose_plane(&scores, optics)?;
    let shape = match choice.shape {
        CurveShape::Peak => "peak".to_owned(),
        CurveShape::Dip(d) => format!("dip ({d:?})"),
    };
    println!(
        "{}",
        json!({
            "plane": choice.index,
            "file": planes[choice.index].display().to_string(),
            "shape": shape,
            "measure": measure.name(),
            "tool": args.tool,
            "tip_px": [d.tip.x, d.tip.y],
            "roi_px": { "x": x0, "y": y0, "side": side },
            "scores": scores,
        })
    );
    Ok(())
}
