//! # micromanip: workflows and the command line
//!
//! ## Overview
//! The binary is glue: [`cli`] parses raw arguments, each command validates them into a
//! configuration, runs against the device traits (the simulator by default) and writes its
//! outputs.
//!
//! ## Entry points
//! - [`run`]: parse arguments, run the command, map errors to an exit code.
//! - [`sim_cmd`]: `micromanip sim config|render|record`.
//! - [`bench_cmd`]: `micromanip bench sim`, JSON lines for side-by-side timing.
//! - [`detect_cmd`]: `micromanip detect-tip`, the tip in one image as JSON.
//! - [`track_cmd`]: `micromanip track`, detection then tracking, with accuracy metrics.
//! - [`calibrate_cmd`]: `micromanip calibrate`, marker-free camera-robot calibration.
//! - [`focus_cmd`]: `micromanip focus`, self-focusing on the simulator or a real z-stack.
//! - [`follow`]: detector + tracker, the tip in every frame.
//! - [`segment_cmd`]: `micromanip segment` and `score-masks`.
//! - [`plan_cmd`]: `micromanip plan`, cutting paths for selected cells.
//! - [`dissect_cmd`]: `micromanip dissect`, calibrate, segment, plan and cut on the simulator.
//! - [`dfts`]: `micromanip dfts`, detect, focus, track and servo along a user's path.
//! - [`rigs`]: the rig every workflow runs on, `--sim` or `--rig rig.toml`, as one type.
//! - [`devices_cmd`]: `micromanip devices list|probe|jog|check|fake`.
//! - [`serve`]: `micromanip serve`, the live web page: watch, steer and stop the rig.
//! - [`html_report`]: a small self-contained HTML report (tables, inline SVG, images).

pub mod bench_cmd;
pub mod bench_control;
pub mod bench_deform;
pub mod bench_vision;
pub mod calibrate_cmd;
pub mod cli;
pub mod deform_cmd;
pub mod detect_cmd;
pub mod devices_cmd;
pub mod dfts;
pub mod dissect_cmd;
pub mod dissect_report;
pub mod draw;
pub mod focus_cmd;
pub mod follow;
pub mod html_report;
pub mod inject;
pub mod input;
pub mod metrics;
pub mod observers;
pub mod output;
pub mod plan_cmd;
pub mod record;
pub mod rigs;
pub mod run_folder;
pub mod runner;
pub mod segment_cmd;
pub mod serve;
pub mod sim_cmd;
pub mod survey_cmd;
pub mod svg_plot;
pub mod track_cmd;

use std::ffi::OsString;
use std::process::ExitCode;

use clap::Parser;

/// Runs `micromanip` with the given arguments (the first is the program name).
pub fn run<I: IntoIterator<Item = OsString>>(args: I) -> ExitCode {
    let cli = match cli::Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            // clap prints help and version to stdout with success, usage errors to stderr.
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    let result = match cli.command {
        cli::Command::Sim(sim) => sim_cmd::run(sim),
        cli::Command::Bench(bench) => bench_cmd::run(bench),
        cli::Command::DetectTip(args) => detect_cmd::run(&args),
        cli::Command::Track(args) => track_cmd::run(&args),
        cli::Command::Calibrate(args) => calibrate_cmd::run(&args),
        cli::Command::Focus(args) => focus_cmd::run(&args),
        cli::Command::Segment(args) => segment_cmd::run_segment(&args),
        cli::Command::ScoreMasks(args) => segment_cmd::run_score(&args),
        cli::Command::Plan(args) => plan_cmd::run(&args),
        cli::Command::Dissect(args) => dissect_cmd::run(&args),
        cli::Command::Dfts(args) => dfts::run(&args),
        cli::Command::Deform(args) => deform_cmd::run(&args),
        cli::Command::Replay(args) => record::run(&args),
        cli::Command::Survey(cli::SurveyCommand::Dissect(args)) => survey_cmd::run(&args),
        cli::Command::Devices(command) => devices_cmd::run(command),
        cli::Command::Serve(args) => serve::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
