//! `micromanip calibrate`: marker-free camera↔robot calibration on the simulator, through
//! `mm_workflow::calibrate` (the steps and the methods are documented there). The command
//! puts the tip in focus just above the specimen, runs the workflow, and writes the run
//! folder: `calib.toml` (the best method by validation error), `report.json` (every method's
//! eq. 15 errors, and the true errors from the simulator's ground truth), `table.md`
//! (the paper's Table II layout), `boxplot.svg` (its Fig. 9), `commands.csv`.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use mm_calib::{CalibrationFile, CalibrationMeta};
use mm_core::utc_now_iso8601;
use mm_workflow::calibrate::{run_calibrate, CalibrateConfig, CalibrateReport};
use mm_workflow::{Run, Workflow};

use crate::cli::CalibrateArgs;
use crate::metrics::boxplot_svg;
use crate::observers;
use crate::rigs::{RigChoice, RigSetup};
use crate::run_folder::RunFolder;
use crate::runner::{cancel_on_interrupt, conclude, failure_reason, flag_error, write_json};

/// Runs `calibrate`.
pub fn run(args: &CalibrateArgs) -> Result<()> {
    let config = CalibrateConfig {
        trajectory: args.trajectory.into(),
        step_um: args.step_um,
        speed_um_per_s: args.speed_um_per_s,
        settle_frames: args.settle_frames,
        approach_um: args.approach_um,
        average_frames: args.average_frames,
        detector: args.detector.into(),
        ransac_seed: args.seed,
    };
    config.validate().map_err(flag_error)?;
    let choice = RigChoice::from_flags(args.rig.as_deref(), args.sim, args.seed, args.config.as_deref())?;
    let mut setup = RigSetup::load(&choice)?;
    let above = args.plane_above_specimen_um;
    if !(above.is_finite() && above >= 0.0) {
        bail!("--plane-above-specimen-um must be zero or a positive number of µm, not {above}");
    }
    let mut magnification = setup.rig_file().and_then(|f| f.magnification);
    if let Some(sim_config) = setup.sim_config_mut() {
        // Calibrate with the tip in focus just above the specimen, so it does not cut
        // (bringing a tip to focus is `micromanip focus`).
        sim_config.optics.focal_plane_z_um = sim_config.specimen.thickness_um + above;
        sim_config.manipulator.start_focus_offset_um = 0.0;
        magnification = Some(sim_config.optics.magnification);
    }
    let Some(magnification) = magnification else {
        bail!("calib.toml records the magnification: give it as `magnification` in the rig file");
    };
    let mut inputs: Vec<PathBuf> = args.config.clone().into_iter().collect();
    inputs.extend(setup.inputs());
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    let folder = RunFolder::create(&args.out, args.overwrite, &inputs)?;
    let mut rig = setup.open(Vec::new())?.rig;
    let observers = observers::standard(folder.path(), args.record)?;
    let mut run = Run::start(&mut rig, Workflow::Calibrate, observers, cancel_on_interrupt());
    let report = run_calibrate(&mut run, &config).map_err(flag_error)?;
    let summary = run.close();
    write_outputs(folder.path(), &report, magnification)?;
    let failure = failure_reason(&report.ending, &summary);
    let path = conclude(folder, failure)?;
    println!(
        "calibrated with {} points ({} lost); best method {} (validation mean {:.3} µm); wrote calib.toml, \
         report.json, table.md, boxplot.svg to {}",
        report.points,
        report.points_lost,
        report.chosen_method.as_deref().unwrap_or("none"),
        report.chosen_validation_mean_um.unwrap_or(f64::NAN),
        path.display()
    );
    Ok(())
}

/// The run folder's files besides the observers': `calib.toml` (the best method), `report.json`,
/// `table.md`, `boxplot.svg` (also written by `micromanip serve`).
pub(crate) fn write_outputs(out: &Path, report: &CalibrateReport, magnification: f64) -> Result<()> {
    if let Some((chosen, method)) = &report.chosen {
        let mut file = CalibrationFile::new(
            chosen,
            CalibrationMeta {
                date: utc_now_iso8601(),
                magnification,
                robot_z_um: report.robot_z_um.unwrap_or(f64::NAN),
            },
        )?;
        for (name, visit) in &report.validation_visits {
            let (_, stats) = chosen.validate(&visit.observations(method.kalman_filtered))?;
            file.add_validation(name, stats);
        }
        file.save(&out.join("calib.toml"))?;
    }
    write_json(out, "report.json", report)?;
    write_table_and_plot(out, report)
}

/// `table.md` (the paper's Table II layout: one row per method) and `boxplot.svg` (Fig. 9: the
/// validation errors per method).
fn write_table_and_plot(out: &Path, report: &CalibrateReport) -> Result<()> {
    let mut table = String::from(
        "| method | validation mean (µm) | median | q1 | q3 | max | true mean (µm) | calibration residual mean (µm) |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let mut boxes = Vec::new();
    for row in &report.methods {
        let name = &row.method;
        let Some(v) = row.validation_um else {
            table.push_str(&format!(
                "| {name} | failed: {} | | | | | | |\n",
                row.error.as_deref().unwrap_or("no validation")
            ));
            continue;
        };
        let mean_of = |s: Option<mm_calib::ErrorStats>| s.map_or(f64::NAN, |s| s.mean);
        table.push_str(&format!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
            v.mean,
            v.median,
            v.q1,
            v.q3,
            v.max,
            mean_of(row.validation_true_um),
            mean_of(row.calibration_residual_um),
        ));
        boxes.push((name.clone(), [v.min, v.q1, v.median, v.q3, v.max]));
    }
    let table_path = out.join("table.md");
    fs::write(&table_path, table).with_context(|| format!("cannot write {}", table_path.display()))?;
    let svg_path = out.join("boxplot.svg");
    fs::write(
        &svg_path,
        boxplot_svg(&boxes, "validation error per method (eq. 15), µm"),
    )
    .with_context(|| format!("cannot write {}", svg_path.display()))?;
    Ok(())
}
