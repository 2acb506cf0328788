//! `micromanip track`: find the tip, then track it frame by frame (`mm_workflow::track`), on
//! the simulator (the tool moving by a scripted motion) or on a recorded sequence. The run
//! folder: `trace.csv` (one row a frame), `commands.csv`, and where there is ground truth
//! (`--sim`, or a sequence with `truth.csv`) `metrics.json` and `success.svg`.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use mm_core::{Frame, Point2, Px, SimClock};
use mm_rig::script::{MotionKind, MotionPlan};
use mm_rig::ReplayCamera;
use mm_workflow::follow::{DetectorKind, ToolKind};
use mm_workflow::track::{run_track, TrackConfig, TrackReport};
use mm_workflow::{NoFocus, NoManipulator, Observers, RealTime, RecordedTruth, Rig, RigInfo, Run, Workflow};
use serde::Deserialize;

use crate::cli::TrackArgs;
use crate::input::read_frame;
use crate::metrics::success_svg;
use crate::observers;
use crate::rigs::{RigChoice, RigSetup};
use crate::run_folder::RunFolder;
use crate::runner::{cancel_on_interrupt, conclude, failure_reason, flag_error, write_json};
use crate::sim_cmd::{positive, start_above_specimen};

/// Share of the smaller side of the view a default motion spans.
const DEFAULT_MOTION_SHARE_OF_VIEW: f64 = 0.3;
/// Default motion duration for one motion size, s.
const DEFAULT_SECONDS_PER_SIZE: f64 = 2.0;

/// A row of `truth.csv` (as `sim record` writes it).
#[derive(Deserialize)]
struct TruthRow {
    tip_x_px: f64,
    tip_y_px: f64,
}

/// Reads `truth.csv`: the true tip per frame, in order.
fn read_truth_csv(path: &Path) -> Result<Vec<Point2<Px>>> {
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    reader
        .deserialize::<TruthRow>()
        .enumerate()
        .map(|(i, row)| {
            let row = row.with_context(|| format!("row {} of {}", i + 2, path.display()))?;
            Ok(Point2::new(row.tip_x_px, row.tip_y_px))
        })
        .collect()
}

/// Frames per second of a recorded sequence that does not say.
const DEFAULT_REPLAY_FPS: f64 = 30.0;

/// The tool (`--tool`, else `rig_tool`) and the detector (`--detector`, else the tool's
/// default, [`DetectorKind::default_for`]).
fn tool_and_detector(args: &TrackArgs, rig_tool: ToolKind) -> (ToolKind, DetectorKind) {
    let tool = args.tool.map_or(rig_tool, ToolKind::from);
    let detector = args
        .detector
        .map_or(DetectorKind::default_for(tool), DetectorKind::from);
    (tool, detector)
}

/// Runs `track`.
pub fn run(args: &TrackArgs) -> Result<()> {
    let template = match &args.template {
        Some(p) => Some(read_frame(p)?),
        None => None,
    };
    let mut inputs: Vec<PathBuf> = args
        .config
        .iter()
        .chain(&args.template)
        .chain(&args.frames)
        .cloned()
        .collect();
    let mut config = TrackConfig {
        detector: DetectorKind::MotionCue,
        tool: None,
        motion: None,
        frames: None,
    };
    let (report, folder, summary) = match (&args.frames, &args.sim, &args.rig) {
        (Some(dir), None, None) => {
            let (tool, detector) = tool_and_detector(args, ToolKind::Steel);
            config.tool = Some(tool);
            config.detector = detector;
            config.validate(template.is_some()).map_err(flag_error)?;
            let meta: Option<serde_json::Value> = fs::read_to_string(dir.join("truth.json"))
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok());
            let recorded_fps = meta.as_ref().and_then(|m| m["fps"].as_f64());
            if let Some(v) = recorded_fps.filter(|v| !(v.is_finite() && *v > 0.0)) {
                bail!(
                    "fps {v} is not a frame rate (it must be above 0; fix the file or remove the key \
                     and give --fps): {}",
                    dir.join("truth.json").display()
                );
            }
            let fps = match (recorded_fps, args.fps) {
                (Some(recorded), Some(given)) if recorded != given => bail!(
                    "--fps {given}: {} records {recorded} frames/s; drop --fps",
                    dir.join("truth.json").display()
                ),
                (Some(recorded), _) => recorded,
                (None, given) => given.unwrap_or(DEFAULT_REPLAY_FPS),
            };
            let um_per_px = meta.as_ref().and_then(|m| m["um_per_px"].as_f64());
            let camera = ReplayCamera::open(dir)?.with_fps(fps)?;
            let truth_csv = dir.join("truth.csv");
            let truth = if truth_csv.exists() {
                Some(read_truth_csv(&truth_csv)?)
            } else {
                None
            };
            let source = format!("{}", dir.display());
            let info = RigInfo {
                source: source.clone(),
                um_per_px,
                tool,
                tool_elevation_deg: None,
                has_manipulator: false,
                depth_of_field_um: None,
            };
            let mut rig = Rig::new(
                camera,
                NoManipulator,
                None,
                None::<NoFocus>,
                info,
                Arc::new(SimClock::new()),
                Box::new(RealTime),
            )?;
            if let Some(tips) = truth {
                rig = rig.with_evaluator(Box::new(RecordedTruth::new(source, tips)));
            }
            let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
            let folder = RunFolder::create(&args.out, args.overwrite, &inputs)?;
            let (report, summary) =
                track_on(&mut rig, &config, template.as_ref(), folder.path(), args.record)?;
            (report, folder, summary)
        }
        (None, scene, rig) if scene.is_some() || rig.is_some() => {
            let kind: MotionKind = args.motion.into();
            let choice = RigChoice::from_flags(rig.as_deref(), *scene, args.seed, args.config.as_deref())?;
            let mut setup = RigSetup::load(&choice)?;
            if let Some(sim_config) = setup.sim_config_mut() {
                // A tip far out of focus is `micromanip focus`'s job; tracking starts where
                // `calibrate` and `dissect` do.
                start_above_specimen(
                    sim_config,
                    args.plane_above_specimen_um,
                    "--plane-above-specimen-um",
                )?;
            }
            inputs.extend(setup.inputs());
            let mut rig = setup.open(Vec::new())?.rig;
            let (tool, detector) = tool_and_detector(args, rig.info().tool);
            config.tool = Some(tool);
            config.detector = detector;
            let format = mm_rig::Camera::format(rig.camera());
            let Some(um_per_px) = rig.info().um_per_px else {
                bail!("a scripted motion is sized by the view: the rig needs its pixel size (pixel_size_um)");
            };
            let view_um = um_per_px * f64::from(format.width.min(format.height));
            let size_um =
                positive("--size-um", args.size_um)?.unwrap_or(DEFAULT_MOTION_SHARE_OF_VIEW * view_um);
            let speed = positive("--speed-um-per-s", args.speed_um_per_s)?
                .unwrap_or(size_um / DEFAULT_SECONDS_PER_SIZE);
            if args.count == 0 {
                bail!("--count must be at least 1");
            }
            config.motion = Some(MotionPlan {
                kind,
                size_um,
                speed_um_per_s: speed,
                grid_points: 4,
                settle_frames: 10,
            });
            config.frames = Some(args.count);
            config.validate(template.is_some()).map_err(flag_error)?;
            let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
            let folder = RunFolder::create(&args.out, args.overwrite, &inputs)?;
            let (report, summary) =
                track_on(&mut rig, &config, template.as_ref(), folder.path(), args.record)?;
            (report, folder, summary)
        }
        (None, None, None) => bail!("give --frames DIR (a recorded sequence), --sim SCENE or --rig FILE"),
        _ => bail!("give one of --frames, --sim and --rig"),
    };
    write_outputs(folder.path(), &report)?;
    let failure = failure_reason(&report.ending, &summary);
    let path = conclude(folder, failure)?;
    println!(
        "tracked {} frames of {} ({} seeking, {} lost); wrote trace.csv to {}",
        report.frames - report.frames_seeking,
        report.source,
        report.frames_seeking,
        report.frames_lost,
        path.display()
    );
    if let Some(m) = &report.measured {
        println!(
            "tracking accuracy against the truth: mean distance {:.3} px ({:.3} µm), max {:.3} px; orthogonal {:.3} px; within 5 px {:.1} %",
            m.mean_error_px,
            m.mean_error_um,
            m.max_error_px,
            m.mean_orthogonal_px,
            100.0 * m.success_within(5.0).unwrap_or(f64::NAN)
        );
    }
    Ok(())
}

/// The run folder's `report.json`, and with ground truth `metrics.json` and `success.svg`;
/// also written by `micromanip serve`.
pub(crate) fn write_outputs(out: &Path, report: &TrackReport) -> Result<()> {
    write_json(out, "report.json", report)?;
    if let Some(m) = &report.measured {
        write_json(out, "metrics.json", report)?;
        let svg = out.join("success.svg");
        fs::write(
            &svg,
            success_svg(m, "tip tracking: success rate against tolerance"),
        )
        .with_context(|| format!("cannot write {}", svg.display()))?;
    }
    Ok(())
}

/// Runs the workflow on `rig` with the standard observers writing into `folder`.
fn track_on<C: mm_rig::Camera, M: mm_rig::Manipulator, F: mm_rig::Focus>(
    rig: &mut Rig<C, M, F>,
    config: &TrackConfig,
    template: Option<&Frame>,
    folder: &Path,
    record: bool,
) -> Result<(TrackReport, mm_workflow::observer::ObserverSummary)> {
    let observers: Observers = observers::standard(folder, record)?;
    if let (true, Some(t)) = (record, template) {
        crate::output::write_png(
            t,
            &folder
                .join(crate::record::RECORD_DIR)
                .join(crate::record::TEMPLATE_FILE),
        )?;
    }
    let mut run = Run::start(rig, Workflow::Track, observers, cancel_on_interrupt());
    let report = run_track(&mut run, config, template).map_err(flag_error)?;
    Ok((report, run.close()))
}
