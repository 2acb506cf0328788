//! `micromanip sim config|render|record`.

use std::fs;
use std::path::Path;

use anyhow::{bail, Context, Result};
use mm_core::{Frame, LabelImage, PixelFormat};
use mm_rig::{Camera, Guarded, Manipulator};
use mm_sim::embryo::EmbryoConfig;
use mm_sim::motions::{MotionKind, MotionPlan, MotionScript};
use mm_sim::{Scene, SimConfig, Simulator};

use crate::cli::{ConfigSceneArg, SceneArg, SceneArgs, SimCommand};
use crate::output::{check_file, check_not_input, write_labels_png, write_png};
use crate::run_folder::RunFolder;

/// Share of the smaller side of the view a default motion spans.
const DEFAULT_MOTION_SHARE_OF_VIEW: f64 = 0.4;
/// Frames between progress lines.
const PROGRESS_EVERY: u64 = 50;

/// One row of `truth.csv`: the simulator's true tip at a frame.
#[derive(serde::Serialize)]
struct TruthRow {
    frame: u64,
    time_s: f64,
    tip_x_px: f64,
    tip_y_px: f64,
    tip_x_um: f64,
    tip_y_um: f64,
    tip_z_um: f64,
    focus_offset_um: f64,
}

/// The scene and configuration named by the arguments, validated.
pub fn load_config(args: &SceneArgs) -> Result<(Scene, SimConfig)> {
    let scene = Scene::from(args.scene);
    let config = match &args.config {
        Some(path) => SimConfig::load(scene, path)?,
        None => SimConfig::for_scene(scene),
    };
    Ok((scene, config))
}

/// Runs a `sim` subcommand.
pub fn run(command: SimCommand) -> Result<()> {
    match command {
        SimCommand::Config { scene, config } => {
            let rig_scene = match scene {
                ConfigSceneArg::Tissue => SceneArg::Tissue,
                ConfigSceneArg::Dfts => SceneArg::Dfts,
                ConfigSceneArg::Clutter => SceneArg::Clutter,
                ConfigSceneArg::Pipette => SceneArg::Pipette,
                ConfigSceneArg::Embryo => {
                    let c = match &config {
                        Some(path) => EmbryoConfig::load(path)?,
                        None => EmbryoConfig::default(),
                    };
                    print!(
                        "# micromanip simulator configuration, scene \"embryo\" (micromanip deform --sim \
                         embryo; {:.4} µm per pixel).\n# Pass a file with any subset of these keys as \
                         --config FILE; the rest keep these values.\n\n{}",
                        c.um_per_px(),
                        c.to_documented_toml()
                    );
                    return Ok(());
                }
            };
            let args = SceneArgs {
                scene: rig_scene,
                seed: 0,
                config,
            };
            let (s, config) = load_config(&args)?;
            print!("{}", documented_config(s, &config));
            Ok(())
        }
        SimCommand::Render {
            scene,
            out,
            focus_offset_um,
            overwrite,
        } => render(&scene, &out, focus_offset_um, overwrite),
        SimCommand::Record {
            scene,
            motion,
            frames,
            size_um,
            speed_um_per_s,
            grid_points,
            settle_frames,
            focus_offset_um,
            plane_above_specimen_um,
            out,
            overwrite,
        } => {
            let kind: MotionKind = motion.into();
            let options = RecordOptions {
                kind,
                frames,
                size_um,
                speed_um_per_s,
                grid_points,
                settle_frames,
                focus_offset_um,
                plane_above_specimen_um,
            };
            record(&scene, &options, &out, overwrite)
        }
    }
}

fn documented_config(scene: Scene, config: &SimConfig) -> String {
    format!(
        "# micromanip simulator configuration, scene \"{}\" ({:.4} µm per pixel).\n\
         # Pass a file with any subset of these keys as --config FILE; the rest keep these values.\n\n{}",
        scene.name(),
        config.um_per_px(),
        config.to_documented_toml()
    )
}

fn render(args: &SceneArgs, out: &Path, focus_offset_um: f64, overwrite: bool) -> Result<()> {
    if !focus_offset_um.is_finite() {
        bail!("--focus-offset-um must be a number, got {focus_offset_um}");
    }
    let (_, mut config) = load_config(args)?;
    config.manipulator.start_focus_offset_um += focus_offset_um;
    config.validate().context("--focus-offset-um")?;
    check_not_input(out, &args.config.iter().map(|p| p.as_path()).collect::<Vec<_>>())?;
    check_file(out, overwrite)?;
    let sim = Simulator::new(config, args.seed)?;
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8)?;
    sim.camera().grab(&mut frame)?;
    write_png(&frame, out)?;
    let tip = sim.ground_truth().last_frame_tip().context("no frame rendered")?;
    println!(
        "wrote {} ({}x{} {}, {:.4} µm/px, tip at ({:.2}, {:.2}) px, {:.2} µm from focus)",
        out.display(),
        frame.width(),
        frame.height(),
        frame.format(),
        sim.um_per_px(),
        tip.tip_px.x,
        tip.tip_px.y,
        tip.focus_offset_um
    );
    Ok(())
}

/// Validated `sim record` options.
#[derive(Debug, Clone, Copy)]
pub struct RecordOptions {
    /// Motion.
    pub kind: MotionKind,
    /// Frames to record.
    pub frames: u64,
    /// Motion size, µm (None: 40 % of the view).
    pub size_um: Option<f64>,
    /// Path speed, µm/s (None: one motion size per second).
    pub speed_um_per_s: Option<f64>,
    /// `steps` grid points per side.
    pub grid_points: u32,
    /// `steps` hold frames.
    pub settle_frames: u32,
    /// Start height change of the tip, µm.
    pub focus_offset_um: f64,
    /// The focal plane and the tip this far above the specimen, µm (default: 1 µm on a tissue
    /// section, [`TISSUE_PLANE_ABOVE_SPECIMEN_UM`]; elsewhere the scene's own start).
    pub plane_above_specimen_um: Option<f64>,
}

/// The start height above a tissue section when none is given, µm: the start `calibrate` and
/// `dissect` use (the tip in focus, clear of the section, which it would cut below its top).
pub const TISSUE_PLANE_ABOVE_SPECIMEN_UM: f64 = 1.0;

/// Puts the focal plane, and the tip in it, `above_um` above the specimen's top (the
/// dissection scene's start); without a height, [`TISSUE_PLANE_ABOVE_SPECIMEN_UM`] on a tissue
/// section and the scene's own start elsewhere. `flag` names the option in errors.
pub(crate) fn start_above_specimen(config: &mut SimConfig, above_um: Option<f64>, flag: &str) -> Result<()> {
    let above = match above_um {
        Some(a) if !(a.is_finite() && a >= 0.0) => {
            bail!("{flag} must be zero or a positive number of µm, not {a}")
        }
        Some(a) => a,
        None if config.specimen.kind == mm_sim::config::SpecimenKind::Tissue => {
            TISSUE_PLANE_ABOVE_SPECIMEN_UM
        }
        None => return Ok(()),
    };
    config.optics.focal_plane_z_um = config.specimen.thickness_um + above;
    config.manipulator.start_focus_offset_um = 0.0;
    Ok(())
}

/// `value` when absent or a finite positive number; otherwise an error naming the flag.
pub(crate) fn positive(name: &str, value: Option<f64>) -> Result<Option<f64>> {
    match value {
        Some(v) if !(v.is_finite() && v > 0.0) => bail!("{name} must be a positive number, got {v}"),
        other => Ok(other),
    }
}

/// The longest recording `sim record` makes: an hour at 30 frames/s.
pub const MAX_RECORD_FRAMES: u64 = 108_000;

/// Records a sequence into `out`.
pub fn record(args: &SceneArgs, options: &RecordOptions, out_arg: &Path, overwrite: bool) -> Result<()> {
    if options.frames == 0 {
        bail!("--frames must be at least 1");
    }
    if options.frames > MAX_RECORD_FRAMES {
        bail!(
            "--frames {}: at most {MAX_RECORD_FRAMES} frames a recording (about 1 MB each at \
             1280x1024); record a longer sequence in parts",
            options.frames
        );
    }
    if options.grid_points < 2 {
        bail!("--grid-points must be at least 2, got {}", options.grid_points);
    }
    let size_um = positive("--size-um", options.size_um)?;
    let speed = positive("--speed-um-per-s", options.speed_um_per_s)?;
    if !options.focus_offset_um.is_finite() {
        bail!(
            "--focus-offset-um must be a number, got {}",
            options.focus_offset_um
        );
    }
    let (scene, mut config) = load_config(args)?;
    start_above_specimen(
        &mut config,
        options.plane_above_specimen_um,
        "--plane-above-specimen-um",
    )?;
    config.manipulator.start_focus_offset_um += options.focus_offset_um;
    config.validate().context("--focus-offset-um")?;
    // Written atomically like a workflow's run folder: a recording that fails half way is
    // marked FAILED, --overwrite replaces the whole folder, --out may not hold --config.
    let inputs: Vec<&Path> = args.config.iter().map(|p| p.as_path()).collect();
    let folder = RunFolder::create(out_arg, overwrite, &inputs)?;
    let out = folder.path();

    let view_um = config.um_per_px() * config.camera.width_px.min(config.camera.height_px) as f64;
    let size_um = size_um.unwrap_or(DEFAULT_MOTION_SHARE_OF_VIEW * view_um);
    let speed = speed.unwrap_or(size_um);
    let plan = MotionPlan {
        kind: options.kind,
        size_um,
        speed_um_per_s: speed,
        grid_points: options.grid_points,
        settle_frames: options.settle_frames,
    };
    let fps = config.camera.fps;
    fs::write(out.join("config.toml"), documented_config(scene, &config))
        .with_context(|| format!("cannot write {}", out.join("config.toml").display()))?;

    let sim = Simulator::new(config, args.seed)?;
    let truth = sim.ground_truth();
    let mut camera = sim.camera();
    let device = sim.manipulator();
    let limits = device.limits();
    let mut arm = Guarded::new(device, limits)?;
    let mut script = MotionScript::new(plan, arm.position()?);

    let csv_path = out.join("truth.csv");
    let cannot = || format!("cannot write {}", csv_path.display());
    let mut csv = csv::Writer::from_path(&csv_path).with_context(cannot)?;
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8)?;
    for index in 0..options.frames {
        let status = arm.status()?;
        if let Some(command) = script.next(index, fps, &status) {
            arm.send(command)?;
        }
        camera.grab(&mut frame)?;
        let path = out.join(format!("frame_{index:05}.png"));
        write_png(&frame, &path)?;
        let t = truth
            .last_frame_tip()
            .context("the simulator returned no ground truth")?;
        csv.serialize(TruthRow {
            frame: index,
            time_s: t.time.as_secs_f64(),
            tip_x_px: t.tip_px.x,
            tip_y_px: t.tip_px.y,
            tip_x_um: t.tip_robot_um.x,
            tip_y_um: t.tip_robot_um.y,
            tip_z_um: t.tip_robot_um.z,
            focus_offset_um: t.focus_offset_um,
        })
        .with_context(cannot)?;
        if (index + 1) % PROGRESS_EVERY == 0 || index + 1 == options.frames {
            eprintln!("recorded {}/{} frames", index + 1, options.frames);
        }
    }
    csv.flush().with_context(cannot)?;

    let labels = truth.labels();
    if !labels.is_empty() {
        // In a subfolder, so the frame folder replays as frames only.
        let truth_dir = out.join("truth");
        fs::create_dir_all(&truth_dir).with_context(|| format!("cannot create {}", truth_dir.display()))?;
        let labels = LabelImage::from_vec(frame.width(), frame.height(), labels)
            .context("simulator labels do not match the frame size")?;
        write_labels_png(&labels, &truth_dir.join("labels.png"))?;
    }
    let stage_from_robot = truth.stage_from_robot();
    let m = stage_from_robot.matrix;
    let meta = serde_json::json!({
        "scene": scene.name(),
        "seed": args.seed,
        "frames": options.frames,
        "fps": fps,
        "um_per_px": sim.um_per_px(),
        "depth_of_field_um": truth.depth_of_field_um(),
        "motion": { "kind": options.kind.name(), "size_um": size_um, "speed_um_per_s": speed },
        "truth_csv": "tip_*_px: apex of the tip in the image at mid-exposure; tip_*_um: where the tool really is in the robot frame (backlash and vibration included); focus_offset_um: apex height above the focal plane",
        "stage_from_robot": {
            "matrix": [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]],
            "translation_um": [stage_from_robot.translation.x, stage_from_robot.translation.y, stage_from_robot.translation.z],
            "note": "stage frame: µm, x along image columns, y along rows, origin at the top-left pixel centre, z up from the slide; image px = stage xy / um_per_px"
        },
        "cells": truth.cells().iter().map(|c| serde_json::json!({
            "id": c.id, "centroid_px": [c.centroid_px.0, c.centroid_px.1], "area_px": c.area_px,
            "diameter_um": c.diameter_um, "touches_border": c.touches_border
        })).collect::<Vec<_>>(),
    });
    let meta_path = out.join("truth.json");
    fs::write(&meta_path, serde_json::to_string_pretty(&meta)?)
        .with_context(|| format!("cannot write {}", meta_path.display()))?;
    let out = folder.finish()?;
    println!(
        "wrote {} frames, truth.csv, truth.json and config.toml to {}",
        options.frames,
        out.display()
    );
    Ok(())
}
