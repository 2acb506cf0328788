//! `micromanip dissect`: the dissection workflow (`mm_workflow::dissect`, whose docs give the
//! steps) on the simulator. The command puts the tip in focus 1 µm above the section, runs the
//! workflow, and writes the run folder: `report.json` (per cell the simulator's verdict, path
//! error, time; how the run ended), `report.html` (`dissect_report`), `trace.csv` (one row per
//! control frame), `commands.csv`, `plan.json`, `labels.png`, and the simulator's
//! `truth_grooves.png` and `truth_labels.png`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use mm_core::{Frame, Pixels};
use mm_workflow::dissect::{run_dissect, CellChoice, DissectConfig, DissectReport};
use mm_workflow::{Phase, Run, Workflow};

use crate::cli::DissectArgs;
use crate::dissect_report;
use crate::inject::schedule;
use crate::input::{check_labels_fit, read_labels};
use crate::observers;
use crate::output::{write_labels_png, write_png};
use crate::rigs::{RigChoice, RigSetup};
use crate::run_folder::RunFolder;
use crate::runner::{cancel_on_interrupt, conclude, failure_reason, flag_error, write_json};

/// `separated` or a list of labels.
fn parse_cells(text: &str) -> Result<CellChoice> {
    if text == "separated" {
        return Ok(CellChoice::Separated);
    }
    let ids = text
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<u32>()
                .with_context(|| format!("--cells: {t:?} is not a cell label (or 'separated')"))
        })
        .collect::<Result<_>>()?;
    Ok(CellChoice::Labels(ids))
}

/// Runs `dissect`.
pub fn run(args: &DissectArgs) -> Result<()> {
    let choice = RigChoice::from_flags(args.rig.as_deref(), args.sim, args.seed, args.config.as_deref())?;
    let mut setup = RigSetup::load(&choice)?;
    let Some(sim_config) = setup.sim_config_mut() else {
        bail!(
            "dissect needs the section's thickness and the camera's size, which only the simulator's camera knows \
             here: use camera.kind = \"sim\" in the rig file"
        );
    };
    let config = DissectConfig {
        cells: parse_cells(&args.cells)?,
        max_cells: args.max_cells,
        trial: args.trial.map(Into::into),
        trial_size_um: args.trial_size_um,
        speed_um_per_s: args.speed_um_per_s,
        horizon: args.horizon,
        controller: args.controller.into(),
        gain_per_s: args.gain_per_s,
        clearance_um: args.clearance_um,
        depth_um: args.depth_um,
        section_thickness_um: sim_config.specimen.thickness_um,
        plane_above_section_um: 1.0,
    };
    config.validate(args.masks.is_some()).map_err(flag_error)?;
    let schedule = schedule(
        args.sim_fault.as_deref(),
        args.sim_defocus_um.as_deref(),
        Phase::Cutting,
    )?;
    let (width, height) = (sim_config.camera.width_px, sim_config.camera.height_px);
    let masks = match &args.masks {
        Some(path) => {
            let labels = read_labels(path)?;
            check_labels_fit(&labels, width, height, path)?;
            Some(labels)
        }
        None => None,
    };
    // The tip starts in focus just above the section (as for `calibrate`).
    sim_config.optics.focal_plane_z_um = config.section_thickness_um + config.plane_above_section_um;
    sim_config.manipulator.start_focus_offset_um = 0.0;
    let mut inputs: Vec<PathBuf> = args.config.iter().chain(&args.masks).cloned().collect();
    inputs.extend(setup.inputs());
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    let folder = RunFolder::create(&args.out, args.overwrite, &inputs)?;
    let mut rig = setup.open(schedule)?.rig;
    let observers = observers::standard(folder.path(), args.record)?;
    let mut run = Run::start(&mut rig, Workflow::Dissect, observers, cancel_on_interrupt());
    let report = run_dissect(&mut run, &config, masks).map_err(flag_error)?;
    let summary = run.close();
    write_outputs(folder.path(), &report)?;
    let failure = failure_reason(&report.ending, &summary);
    let path = conclude(folder, failure)?;
    match (config.trial, report.cells.first()) {
        (Some(figure), Some(lap)) => println!(
            "trial {}: {} lap; path error mean {:.3} µm, max {:.3} µm; wrote report.json, report.html, trace.csv to {}",
            figure.name(),
            if lap.completed { "whole" } else { "unfinished" },
            lap.path_error_um.map_or(f64::NAN, |s| s.mean),
            lap.path_error_um.map_or(f64::NAN, |s| s.max),
            path.display()
        ),
        _ => println!(
            "{} of {} cells intact; wrote report.json, report.html, trace.csv to {}",
            report.intact,
            report.attempted,
            path.display()
        ),
    }
    Ok(())
}

/// The run folder's files besides the observers' (`trace.csv`, `commands.csv`); also written
/// by `micromanip serve`.
pub(crate) fn write_outputs(out: &Path, report: &DissectReport) -> Result<()> {
    write_json(out, "report.json", report)?;
    if let Some(labels) = &report.label_image {
        write_labels_png(labels, &out.join("labels.png"))?;
    }
    if let Some(plan) = &report.plan {
        write_json(out, "plan.json", plan)?;
    }
    if let Some(truth) = &report.true_labels {
        write_labels_png(truth, &out.join("truth_labels.png"))?;
    }
    if let (Some(coverage), Some(section)) = (&report.grooves, &report.section) {
        let grooves = Frame::from_pixels(
            section.width(),
            section.height(),
            Pixels::Gray8(
                coverage
                    .iter()
                    .map(|&c| (255.0 * c.clamp(0.0, 1.0)).round() as u8)
                    .collect(),
            ),
        )?;
        write_png(&grooves, &out.join("truth_grooves.png"))?;
    }
    if let Some(section) = &report.section {
        dissect_report::write(out, report, section)?;
    }
    Ok(())
}
