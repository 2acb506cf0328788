//! `micromanip survey dissect`: the dissection workflow over a range of seeds (each seed a run
//! folder of its own, as `micromanip dissect --seed S` writes it), summarised in
//! `summary.json`, a `summary.md` table and `summary.svg`. Every multi-seed figure about
//! dissection in the README and `docs/` comes from this command, with its arguments stated.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use mm_core::{Clock, RealClock};
use mm_sim::SimConfig;
use mm_workflow::dissect::{run_dissect, DissectConfig, DissectReport};
use mm_workflow::event::Ending;
use mm_workflow::sim::sim_rig;
use mm_workflow::{CancelToken, Observers, Run, Workflow};
use serde::Serialize;

use crate::cli::{SceneArgs, SurveyDissectArgs};
use crate::dissect_cmd::write_outputs;
use crate::observers::{CommandsCsv, TraceCsv};
use crate::run_folder::RunFolder;
use crate::runner::{cancel_on_interrupt, flag_error, write_json};
use crate::sim_cmd::load_config;
use crate::svg_plot::{plot, Series, Style, PALETTE};

/// The quick preset's camera: 640x512 (the CI's size).
const QUICK_WIDTH_PX: u32 = 640;
const QUICK_HEIGHT_PX: u32 = 512;
/// Largest number of seeds one survey takes.
const MAX_SEEDS: usize = 10_000;

/// Parses `A-B` or `A,B,C` (or a mix: `1-5,9`).
pub fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let mut seeds = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (lo, hi) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let number = |t: &str| {
            t.parse::<u64>()
                .with_context(|| format!("--seeds: {t:?} is not a seed (use A-B or A,B,C)"))
        };
        let (lo, hi) = (number(lo)?, number(hi)?);
        if hi < lo {
            bail!("--seeds: the range {part:?} runs backwards");
        }
        if (hi - lo) as usize >= MAX_SEEDS || seeds.len() + (hi - lo) as usize >= MAX_SEEDS {
            bail!("--seeds: at most {MAX_SEEDS} seeds in one survey");
        }
        seeds.extend(lo..=hi);
    }
    if seeds.is_empty() {
        bail!("--seeds names no seed");
    }
    seeds.sort_unstable();
    seeds.dedup();
    Ok(seeds)
}

/// One cell of one seed, for the table.
#[derive(Clone, Debug, Serialize)]
struct CellRow {
    cell: u32,
    outcome: Option<String>,
    completed: bool,
    path_error_mean_um: Option<f64>,
    path_error_max_um: Option<f64>,
    loop_time_p99_us: Option<f64>,
}

/// One seed's run.
#[derive(Clone, Debug, Serialize)]
struct SeedRow {
    seed: u64,
    /// completed, stopped, or failed (the run could not start).
    status: String,
    reason: Option<String>,
    cells: Vec<CellRow>,
    intact: usize,
    attempted: usize,
    refused: usize,
    passed_over: usize,
    frames_lost: u64,
    tip_found_again: u32,
    simulated_s: f64,
    wall_s: f64,
}

/// Figures over every seed.
#[derive(Clone, Debug, Default, Serialize)]
struct Totals {
    seeds: usize,
    runs_completed: usize,
    runs_stopped: usize,
    runs_failed: usize,
    cells_cut: usize,
    laps_whole: usize,
    intact: usize,
    damaged: usize,
    not_freed: usize,
    intact_share: f64,
    refused: usize,
    cells_over_mean_target: usize,
    cells_over_max_target: usize,
    mean_of_path_error_means_um: Option<f64>,
    worst_path_error_um: Option<f64>,
    loop_time_p99_us_worst: Option<f64>,
}

/// The targets a cell's path error is counted against (issue 18, the paper's ≤ 0.61 µm).
const MEAN_TARGET_UM: f64 = 0.3;
const MAX_TARGET_UM: f64 = 1.0;

#[derive(Serialize)]
struct Summary<'a> {
    command: String,
    seeds: &'a [SeedRow],
    totals: Totals,
    targets: serde_json::Value,
}

fn seed_row(seed: u64, report: &DissectReport, wall_s: f64) -> SeedRow {
    let (status, reason) = match &report.ending {
        Ending::Completed => ("completed".to_owned(), None),
        Ending::Stopped { phase, reason, .. } => (
            "stopped".to_owned(),
            Some(format!("during {}: {reason}", phase.name())),
        ),
    };
    SeedRow {
        seed,
        status,
        reason,
        cells: report
            .cells
            .iter()
            .map(|c| CellRow {
                cell: c.cell,
                outcome: c.outcome.clone(),
                completed: c.completed,
                path_error_mean_um: c.path_error_um.map(|s| s.mean),
                path_error_max_um: c.path_error_um.map(|s| s.max),
                loop_time_p99_us: c.loop_time.map(|l| l.p99_us),
            })
            .collect(),
        intact: report.intact,
        attempted: report.attempted,
        refused: report.refused.len(),
        passed_over: report.passed_over.len(),
        frames_lost: report.frames_lost,
        tip_found_again: report.tip_found_again,
        simulated_s: report.cells.iter().map(|c| c.time_s).sum(),
        wall_s,
    }
}

fn totals(rows: &[SeedRow]) -> Totals {
    let mut t = Totals {
        seeds: rows.len(),
        ..Totals::default()
    };
    let mut means = Vec::new();
    for r in rows {
        match r.status.as_str() {
            "completed" => t.runs_completed += 1,
            "stopped" => t.runs_stopped += 1,
            _ => t.runs_failed += 1,
        }
        t.refused += r.refused;
        for c in &r.cells {
            t.cells_cut += 1;
            if c.completed {
                t.laps_whole += 1;
            }
            match c.outcome.as_deref() {
                Some("intact") => t.intact += 1,
                Some("damaged") => t.damaged += 1,
                Some("not_freed") => t.not_freed += 1,
                _ => {}
            }
            if let Some(m) = c.path_error_mean_um {
                means.push(m);
                if m > MEAN_TARGET_UM {
                    t.cells_over_mean_target += 1;
                }
            }
            if let Some(m) = c.path_error_max_um {
                t.worst_path_error_um = Some(t.worst_path_error_um.map_or(m, |w: f64| w.max(m)));
                if m > MAX_TARGET_UM {
                    t.cells_over_max_target += 1;
                }
            }
            if let Some(p) = c.loop_time_p99_us {
                t.loop_time_p99_us_worst = Some(t.loop_time_p99_us_worst.map_or(p, |w: f64| w.max(p)));
            }
        }
    }
    t.intact_share = if t.cells_cut > 0 {
        t.intact as f64 / t.cells_cut as f64
    } else {
        0.0
    };
    t.mean_of_path_error_means_um =
        (!means.is_empty()).then(|| means.iter().sum::<f64>() / means.len() as f64);
    t
}

fn number(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".into(), |x| format!("{x:.digits$}"))
}

fn table(command: &str, rows: &[SeedRow], t: &Totals) -> String {
    let mut md = format!(
        "# Dissection survey\n\n`{command}`\n\n| seed | status | cells (intact/cut) | outcomes | path error mean per cell (µm) | max per cell (µm) | refused | lost-tip recoveries | frames lost | simulated s | wall s |\n|---:|---|---:|---|---|---|---:|---:|---:|---:|---:|\n"
    );
    for r in rows {
        let outcomes: Vec<String> = r
            .cells
            .iter()
            .map(|c| c.outcome.clone().unwrap_or("–".into()))
            .collect();
        let means: Vec<String> = r.cells.iter().map(|c| number(c.path_error_mean_um, 3)).collect();
        let maxes: Vec<String> = r.cells.iter().map(|c| number(c.path_error_max_um, 2)).collect();
        md += &format!(
            "| {} | {}{} | {}/{} | {} | {} | {} | {} | {} | {} | {:.0} | {:.0} |\n",
            r.seed,
            r.status,
            r.reason.as_ref().map_or(String::new(), |why| format!(" ({why})")),
            r.intact,
            r.cells.len(),
            outcomes.join(", "),
            means.join(", "),
            maxes.join(", "),
            r.refused,
            r.tip_found_again,
            r.frames_lost,
            r.simulated_s,
            r.wall_s
        );
    }
    md += &format!("\nLaps followed whole: {} of {}.\n", t.laps_whole, t.cells_cut);
    md += &format!(
        "\n**{} of {} cut cells intact ({:.1} %)**, {} damaged, {} not freed; {} cells refused by the planner; \
         runs: {} completed, {} stopped, {} failed to start. Path error: mean of the per-cell means {} µm, \
         worst single frame {} µm; cells over the targets (mean {MEAN_TARGET_UM} µm, max {MAX_TARGET_UM} µm): \
         {} and {}. Worst per-cell loop-time p99: {} µs.\n",
        t.intact,
        t.cells_cut,
        100.0 * t.intact_share,
        t.damaged,
        t.not_freed,
        t.refused,
        t.runs_completed,
        t.runs_stopped,
        t.runs_failed,
        number(t.mean_of_path_error_means_um, 3),
        number(t.worst_path_error_um, 2),
        t.cells_over_mean_target,
        t.cells_over_max_target,
        number(t.loop_time_p99_us_worst, 0)
    );
    md
}

fn chart(rows: &[SeedRow]) -> String {
    let outcome_series = |name: &str, colour: &'static str, wanted: Option<&str>| Series {
        name: name.into(),
        colour,
        style: Style::Points,
        points: rows
            .iter()
            .flat_map(|r| {
                r.cells
                    .iter()
                    .filter(|c| c.outcome.as_deref() == wanted)
                    .map(move |c| (r.seed as f64, c.path_error_mean_um.unwrap_or(f64::NAN)))
            })
            .collect(),
    };
    plot(
        "Path error per cut cell, by seed",
        "seed",
        "path error mean (µm)",
        &[
            outcome_series("intact", PALETTE[2], Some("intact")),
            outcome_series("damaged", PALETTE[3], Some("damaged")),
            outcome_series("not freed", PALETTE[1], Some("not_freed")),
            outcome_series("not judged", PALETTE[7 % PALETTE.len()], None),
        ],
    )
}

/// Runs `survey dissect`.
pub fn run(args: &SurveyDissectArgs) -> Result<()> {
    let seeds = parse_seeds(&args.seeds)?;
    let scene_args = SceneArgs {
        scene: args.sim,
        seed: seeds[0],
        config: args.config.clone(),
    };
    let (scene, mut sim_config) = load_config(&scene_args)?;
    if args.quick {
        sim_config.camera.width_px = QUICK_WIDTH_PX;
        sim_config.camera.height_px = QUICK_HEIGHT_PX;
    }
    let config = DissectConfig {
        max_cells: args.max_cells,
        trial: args.trial.map(Into::into),
        speed_um_per_s: args.speed_um_per_s,
        controller: args.controller.into(),
        section_thickness_um: sim_config.specimen.thickness_um,
        ..DissectConfig::default()
    };
    config.validate(false).map_err(flag_error)?;
    if args.jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    sim_config.optics.focal_plane_z_um = config.section_thickness_um + config.plane_above_section_um;
    sim_config.manipulator.start_focus_offset_um = 0.0;
    let inputs: Vec<&Path> = args.config.iter().map(|p| p.as_path()).collect();
    let folder = RunFolder::create(&args.out, args.overwrite, &inputs)?;
    let command = std::iter::once("micromanip".to_owned())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");
    let cancel = cancel_on_interrupt();
    let bar = ProgressBar::new(seeds.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("survey [{bar:30}] {pos}/{len} seeds · {elapsed} · ETA {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let next = AtomicUsize::new(0);
    let rows: Mutex<Vec<SeedRow>> = Mutex::new(Vec::new());
    let errors: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let jobs = args.jobs.min(seeds.len());
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(&seed) = seeds.get(i) else { break };
                if cancel.is_cancelled() {
                    break;
                }
                let dir = folder.path().join(format!("seed_{seed:04}"));
                match one_seed(seed, scene.name(), &sim_config, &config, &dir, &cancel) {
                    Ok(row) => {
                        bar.set_message(format!("seed {seed}: {}/{} intact", row.intact, row.cells.len()));
                        rows.lock().unwrap_or_else(|p| p.into_inner()).push(row);
                    }
                    Err(e) => {
                        let message = format!("seed {seed}: {e:#}");
                        bar.println(&message);
                        errors
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .push(message.clone());
                        rows.lock().unwrap_or_else(|p| p.into_inner()).push(SeedRow {
                            seed,
                            status: "failed".into(),
                            reason: Some(format!("{e:#}")),
                            cells: Vec::new(),
                            intact: 0,
                            attempted: 0,
                            refused: 0,
                            passed_over: 0,
                            frames_lost: 0,
                            tip_found_again: 0,
                            simulated_s: 0.0,
                            wall_s: 0.0,
                        });
                    }
                }
                bar.inc(1);
            });
        }
    });
    bar.finish_and_clear();
    let mut rows = rows.into_inner().unwrap_or_else(|p| p.into_inner());
    rows.sort_by_key(|r| r.seed);
    let t = totals(&rows);
    let out = folder.path();
    let summary = Summary {
        command: command.clone(),
        seeds: &rows,
        totals: t.clone(),
        targets: serde_json::json!({"path_error_mean_um": MEAN_TARGET_UM, "path_error_max_um": MAX_TARGET_UM}),
    };
    write_json(out, "summary.json", &summary)?;
    let md = table(&command, &rows, &t);
    fs::write(out.join("summary.md"), &md).context("cannot write summary.md")?;
    fs::write(out.join("summary.svg"), chart(&rows)).context("cannot write summary.svg")?;
    let failure = if cancel.is_cancelled() {
        Some("the survey was stopped before every seed ran".to_owned())
    } else {
        let errors = errors.into_inner().unwrap_or_else(|p| p.into_inner());
        (!errors.is_empty()).then(|| format!("{} seed(s) could not run: {}", errors.len(), errors.join("; ")))
    };
    let path = crate::runner::conclude(folder, failure)?;
    println!(
        "{} of {} cut cells intact ({:.1} %) over {} seeds, {} runs stopped; mean of the per-cell path error means {} µm; wrote summary.json, summary.md, summary.svg to {}",
        t.intact,
        t.cells_cut,
        100.0 * t.intact_share,
        t.seeds,
        t.runs_stopped,
        number(t.mean_of_path_error_means_um, 3),
        path.display()
    );
    Ok(())
}

/// One seed: the dissection run into `dir` (its own run folder, as `micromanip dissect`).
fn one_seed(
    seed: u64,
    scene: &str,
    sim_config: &SimConfig,
    config: &DissectConfig,
    dir: &PathBuf,
    cancel: &CancelToken,
) -> Result<SeedRow> {
    let wall = RealClock::new();
    let t0 = wall.now();
    fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let (mut rig, _sim) = sim_rig(sim_config.clone(), seed, scene, Vec::new())?;
    let mut observers = Observers::default();
    observers.add(Box::new(TraceCsv::new(dir.join("trace.csv"))))?;
    observers.add(Box::new(CommandsCsv::new(dir.join("commands.csv"))))?;
    let mut run = Run::start(&mut rig, Workflow::Dissect, observers, cancel.clone());
    let report = run_dissect(&mut run, config, None).map_err(flag_error)?;
    run.close();
    write_outputs(dir, &report)?;
    Ok(seed_row(
        seed,
        &report,
        wall.now().saturating_since(t0).as_secs_f64(),
    ))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn seeds_parse_as_ranges_and_lists() {
        assert_eq!(parse_seeds("1-3").unwrap(), vec![1, 2, 3]);
        assert_eq!(parse_seeds("7, 1-2,2").unwrap(), vec![1, 2, 7]);
        assert!(parse_seeds("5-1").unwrap_err().to_string().contains("backwards"));
        assert!(parse_seeds("a-b").unwrap_err().to_string().contains("not a seed"));
        assert!(parse_seeds("1-100000000").is_err());
    }
}
