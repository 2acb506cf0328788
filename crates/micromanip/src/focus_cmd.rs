//! `micromanip focus`: ROI-specific self-focusing (DFTS §III-C, `mm_workflow::focus`) on the
//! simulator, or choosing the in-focus plane of a real z-stack. The simulator's run folder:
//! `report.json` (every sample, moves, travel, time at speed, true start and final distance
//! from focus), `start.png`, `final.png`, `commands.csv`; a stack prints its choice as JSON.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use mm_workflow::focus::{choose_stack_plane, run_focus, FocusConfig};
use mm_workflow::{Run, Workflow};

use crate::cli::FocusArgs;
use crate::input::read_frame;
use crate::observers;
use crate::output::write_png;
use crate::rigs::{RigChoice, RigSetup};
use crate::run_folder::RunFolder;
use crate::runner::{cancel_on_interrupt, conclude, failure_reason, flag_error, write_json};

/// From this magnification on, the default start is a few depths of field from focus.
const HIGH_MAGNIFICATION: f64 = 10.0;
/// The DFTS paper's self-focus trial starts 375 µm from focus (5x).
const DFTS_TRIAL_OFFSET_UM: f64 = 375.0;
/// At 40x (depth of field ~1.6 µm) five depths of field.
const HIGH_MAGNIFICATION_OFFSET_UM: f64 = 8.0;

/// Runs `focus`.
pub fn run(args: &FocusArgs) -> Result<()> {
    match (&args.sim, &args.stack, &args.rig) {
        (Some(_), None, _) | (None, None, Some(_)) => run_sim(args),
        (None, Some(dir), None) => run_stack(args, dir),
        (None, None, None) => {
            bail!("give --sim SCENE (self-focus on the simulator), --rig FILE (a rig) or --stack DIR (a real z-stack)")
        }
        _ => bail!("give one of --sim, --rig and --stack"),
    }
}

fn run_sim(args: &FocusArgs) -> Result<()> {
    if let Some(offset) = args.start_offset_um.filter(|o| !o.is_finite()) {
        bail!("--start-offset-um must be a number of µm, not {offset}");
    }
    let config = FocusConfig {
        strategy: args.strategy.into(),
        measure: args.measure.into(),
        tool: Some(args.tool.into()),
        speed_um_per_s: args.speed_um_per_s,
    };
    if !(config.speed_um_per_s.is_finite() && config.speed_um_per_s > 0.0) {
        bail!(
            "--speed-um-per-s must be a positive number, not {}",
            config.speed_um_per_s
        );
    }
    let choice = RigChoice::from_flags(args.rig.as_deref(), args.sim, args.seed, args.config.as_deref())?;
    let mut setup = RigSetup::load(&choice)?;
    match setup.sim_config_mut() {
        Some(sim_config) => {
            sim_config.manipulator.start_focus_offset_um =
                args.start_offset_um
                    .unwrap_or(if sim_config.optics.magnification < HIGH_MAGNIFICATION {
                        DFTS_TRIAL_OFFSET_UM
                    } else {
                        HIGH_MAGNIFICATION_OFFSET_UM
                    });
        }
        None if args.start_offset_um.is_some() => {
            bail!("--start-offset-um places the simulator's tip; on a rig without the simulator's camera the tool starts where it is")
        }
        None => {}
    }
    let Some(out) = &args.out else {
        bail!("--sim and --rig need --out DIR for the report");
    };
    let mut inputs: Vec<PathBuf> = args.config.clone().into_iter().collect();
    inputs.extend(setup.inputs());
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    let folder = RunFolder::create(out, args.overwrite, &inputs)?;
    let mut rig = setup.open(Vec::new())?.rig;
    let observers = observers::standard(folder.path(), args.record)?;
    let mut run = Run::start(&mut rig, Workflow::Focus, observers, cancel_on_interrupt());
    let report = run_focus(&mut run, &config).map_err(flag_error)?;
    let summary = run.close();
    let dir = folder.path();
    write_json(dir, "report.json", &report)?;
    if let Some(f) = &report.start_frame {
        write_png(f, &dir.join("start.png"))?;
    }
    if let Some(f) = &report.final_frame {
        write_png(f, &dir.join("final.png"))?;
    }
    let failure = failure_reason(&report.ending, &summary);
    let path = conclude(folder, failure)?;
    println!(
        "{}: {} moves, {:.0} µm travel, {:.1} s at {} µm/s; tip {} → {} µm from focus (depth of field {:.1} µm); \
         wrote report.json, start.png, final.png to {}",
        report.strategy.unwrap_or("focus"),
        report.moves,
        report.travel_um,
        report.time_s_at_speed.unwrap_or(f64::NAN),
        config.speed_um_per_s,
        report.truth.start_focus_offset_um.map_or("?".into(), |d| format!("{d:.1}")),
        report.truth.final_focus_offset_um.map_or("?".into(), |d| format!("{d:.1}")),
        report.depth_of_field_um.unwrap_or(f64::NAN),
        path.display()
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

fn run_stack(args: &FocusArgs, dir: &Path) -> Result<()> {
    let paths = stack_planes(dir, &args.prefix)?;
    let mut planes = Vec::with_capacity(paths.len());
    for path in &paths {
        let frame = read_frame(path)?;
        if let Some(first) = planes.first() {
            let first: &mm_core::Frame = first;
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
        }
        planes.push(frame);
    }
    let choice = choose_stack_plane(&planes, args.tool.into(), args.measure.into(), args.roi_px)
        .map_err(|e| anyhow::anyhow!("{e}: {}", dir.display()))?;
    let mut json = serde_json::to_value(&choice)?;
    json["file"] = serde_json::Value::String(paths[choice.plane].display().to_string());
    json["tool"] =
        serde_json::Value::String(mm_workflow::follow::ToolKind::from(args.tool).name().to_owned());
    println!("{json}");
    if choice.shape == "flat" {
        let (lo, hi) = choice
            .scores
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &s| {
                (lo.min(s), hi.max(s))
            });
        bail!(
            "no plane of {} is in focus: the best score ({hi:.4}) is less than {} times the lowest ({lo:.4}), \
             so the curve is flat (identical planes, or a stack that never reaches focus)",
            dir.display(),
            mm_control::MIN_PEAK_PROMINENCE
        );
    }
    Ok(())
}
