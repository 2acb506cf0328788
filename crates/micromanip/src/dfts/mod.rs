//! `micromanip dfts`: the DFTS workflow (`mm_workflow::dfts`, whose docs give the steps) on the
//! simulator's 5x scenes, along a path read from CSV or SVG ([`path_file`]). The run folder:
//! `report.json` (per-segment orthogonal errors as the paper's Fig. 11; how the run ended),
//! `report.html`, `trace.csv` (one row per frame from the servo's start through the stop and
//! lift), `commands.csv` (every command after the guard), `path.svg` (Fig. 11), `error.svg`,
//! `overlay.png` and `overlay_zoom.png` (the last servo frame with the path and the tracked
//! points).

pub mod path_file;
mod plots;
mod report_page;

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use mm_calib::PixelScale;
use mm_sim::Scene;
use mm_workflow::dfts::{run_dfts, template_margin_px, DftsConfig};
use mm_workflow::{Phase, Run, Workflow};

use crate::cli::DftsArgs;
use crate::inject::schedule;
use crate::observers;
use crate::rigs::{RigChoice, RigSetup};
use crate::run_folder::RunFolder;
use crate::runner::{cancel_on_interrupt, conclude, failure_reason, flag_error, write_json};

/// Runs `dfts`.
pub fn run(args: &DftsArgs) -> Result<()> {
    let config = DftsConfig {
        controller: args.controller.into(),
        speed_um_per_s: args.speed_um_per_s,
        gain_per_s: args.gain_per_s,
        horizon: args.horizon,
        focus: args.focus.into(),
        depth_compensation: args.depth_compensation.into(),
        lift_um: args.lift_um,
    };
    config.validate().map_err(flag_error)?;
    if !args.start_offset_um.is_finite() {
        bail!(
            "--start-offset-um must be a number of µm, not {}",
            args.start_offset_um
        );
    }
    let path = path_file::read(&args.path)?;
    let schedule = schedule(
        args.sim_fault.as_deref(),
        args.sim_defocus_um.as_deref(),
        Phase::Servo,
    )?;
    let choice = RigChoice::from_flags(
        args.rig.as_deref(),
        Some(args.sim),
        args.seed,
        args.config.as_deref(),
    )?;
    let mut setup = RigSetup::load(&choice)?;
    if let Some(scene) = setup.scene() {
        if !matches!(scene, Scene::Dfts | Scene::Clutter) {
            bail!(
                "--sim {}: the DFTS workflow runs on the 5x scenes of the DFTS paper's rig, dfts or clutter",
                scene.name()
            );
        }
    }
    if let Some(sim_config) = setup.sim_config_mut() {
        sim_config.manipulator.start_focus_offset_um = args.start_offset_um;
    }
    let mut inputs: Vec<PathBuf> = vec![args.path.clone()];
    inputs.extend(args.config.iter().cloned());
    inputs.extend(setup.inputs());
    let mut rig = setup.open(schedule)?.rig;
    let format = mm_rig::Camera::format(rig.camera());
    let Some(um_per_px) = rig.info().um_per_px else {
        bail!("the DFTS path is checked against the view: the rig needs its pixel size (pixel_size_um)");
    };
    path.check_fits_view(
        format.width,
        format.height,
        template_margin_px(),
        PixelScale::new(um_per_px)?,
    )
    .map_err(flag_error)?;
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    let folder = RunFolder::create(&args.out, args.overwrite, &inputs)?;
    let observers = observers::standard(folder.path(), args.record)?;
    let mut run = Run::start(&mut rig, Workflow::Dfts, observers, cancel_on_interrupt());
    let report = run_dfts(&mut run, &config, &path).map_err(flag_error)?;
    let summary = run.close();
    let files = write_outputs(folder.path(), &report)?;
    let failure = failure_reason(&report.ending, &summary);
    let done = conclude(folder, failure)?;
    println!(
        "dfts completed: overall tracked tip to path mean {} px; wrote {} to {}",
        report
            .overall
            .as_ref()
            .and_then(|o| o.tracked_to_path)
            .map_or("–".into(), |f| format!("{:.3}", f.mean_px)),
        files.join(", "),
        done.display()
    );
    Ok(())
}

/// The run folder's pages, plots and `report.json` (naming the files written); also written by
/// `micromanip serve`. Returns the files' names.
pub(crate) fn write_outputs(out: &Path, report: &mm_workflow::dfts::DftsReport) -> Result<Vec<&'static str>> {
    let files = report_page::write(out, report)?;
    let mut json = serde_json::to_value(report)?;
    json["files"] = serde_json::json!(files);
    write_json(out, "report.json", &json)?;
    Ok(files)
}
