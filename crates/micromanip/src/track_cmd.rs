//! `micromanip track`: find the tip, then track it frame by frame, and measure the result
//! against ground truth where there is some.

use std::fs;
use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};
use mm_core::{Frame, PixelFormat, Point2, Px};
use mm_rig::{Camera, Guarded, Manipulator, ReplayCamera};
use mm_sim::motions::{MotionKind, MotionPlan, MotionScript};
use mm_sim::{GroundTruth, Scene, SimConfig, Simulator};
use mm_vision::tracker::TrackState;

use crate::cli::{SceneArgs, TrackArgs};
use crate::detect_cmd::detector_by_name;
use crate::follow::{follower_for, FollowStep};
use crate::input::read_frame;
use crate::metrics::{accuracy, success_svg};
use crate::output::prepare_dir;
use crate::sim_cmd::{load_config, positive};

/// Frames between progress lines.
const PROGRESS_EVERY: u64 = 100;
/// Share of the smaller side of the view a default motion spans.
const DEFAULT_MOTION_SHARE_OF_VIEW: f64 = 0.3;
/// Default motion duration for one motion size, s.
const DEFAULT_SECONDS_PER_SIZE: f64 = 2.0;

/// Where frames come from.
enum Source {
    Replay {
        camera: ReplayCamera,
        truth: Option<Vec<Point2<Px>>>,
        um_per_px: f64,
    },
    Sim {
        camera: mm_sim::SimCamera,
        arm: Guarded<mm_sim::SimManipulator>,
        script: MotionScript,
        truth: GroundTruth,
        fps: f64,
        frames: u64,
        um_per_px: f64,
    },
}

impl Source {
    /// Grabs frame `index`; `Ok(None)` at the end of the sequence.
    fn next(&mut self, index: u64, frame: &mut Frame) -> Result<Option<Option<Point2<Px>>>> {
        match self {
            Source::Replay { camera, truth, .. } => {
                if index as usize >= camera.len() {
                    return Ok(None);
                }
                camera.grab(frame)?;
                Ok(Some(truth.as_ref().and_then(|t| t.get(index as usize).copied())))
            }
            Source::Sim {
                camera,
                arm,
                script,
                truth,
                fps,
                frames,
                ..
            } => {
                if index >= *frames {
                    return Ok(None);
                }
                let status = arm.status()?;
                if let Some(command) = script.next(index, *fps, &status) {
                    arm.send(command)?;
                }
                camera.grab(frame)?;
                Ok(Some(truth.last_frame_tip().map(|t| t.tip_px)))
            }
        }
    }

    fn um_per_px(&self) -> f64 {
        match self {
            Source::Replay { um_per_px, .. } | Source::Sim { um_per_px, .. } => *um_per_px,
        }
    }
}

/// Reads `truth.csv` (as `sim record` writes it): the true tip per frame, in order.
fn read_truth_csv(path: &Path) -> Result<Vec<Point2<Px>>> {
    let text = fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| {
        header
            .iter()
            .position(|h| h.trim() == name)
            .with_context(|| format!("no column {name} in {}", path.display()))
    };
    let (cx, cy) = (column("tip_x_px")?, column("tip_y_px")?);
    lines
        .enumerate()
        .map(|(row, line)| {
            let fields: Vec<&str> = line.split(',').collect();
            let value = |c: usize| -> Result<f64> {
                fields
                    .get(c)
                    .and_then(|v| v.trim().parse::<f64>().ok())
                    .with_context(|| {
                        format!(
                            "row {} has no number in column {}: {}",
                            row + 2,
                            header[c],
                            path.display()
                        )
                    })
            };
            Ok(Point2::new(value(cx)?, value(cy)?))
        })
        .collect()
}

fn open_source(args: &TrackArgs) -> Result<(Source, String)> {
    match (&args.frames, &args.sim) {
        (Some(dir), None) => {
            let truth_json = dir.join("truth.json");
            let meta: Option<serde_json::Value> = fs::read_to_string(&truth_json)
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok());
            let fps = meta.as_ref().and_then(|m| m["fps"].as_f64()).unwrap_or(args.fps);
            let um_per_px = meta
                .as_ref()
                .and_then(|m| m["um_per_px"].as_f64())
                .unwrap_or(f64::NAN);
            let camera = ReplayCamera::open(dir)?.with_fps(fps).context("--fps")?;
            let truth_csv = dir.join("truth.csv");
            let truth = if truth_csv.exists() {
                Some(read_truth_csv(&truth_csv)?)
            } else {
                None
            };
            Ok((
                Source::Replay {
                    camera,
                    truth,
                    um_per_px,
                },
                format!("{}", dir.display()),
            ))
        }
        (None, Some(scene)) => {
            let kind = MotionKind::from_name(&args.motion).with_context(|| {
                format!(
                    "--motion {:?} is not a motion; choose one of {}",
                    args.motion,
                    MotionKind::ALL.map(MotionKind::name).join(", ")
                )
            })?;
            let scene_args = SceneArgs {
                scene: scene.clone(),
                seed: args.seed,
                config: args.config.clone(),
            };
            let (s, config): (Scene, SimConfig) = load_config(&scene_args)?;
            let view_um = config.um_per_px() * config.camera.width_px.min(config.camera.height_px) as f64;
            let size_um =
                positive("--size-um", args.size_um)?.unwrap_or(DEFAULT_MOTION_SHARE_OF_VIEW * view_um);
            let speed = positive("--speed-um-per-s", args.speed_um_per_s)?
                .unwrap_or(size_um / DEFAULT_SECONDS_PER_SIZE);
            if args.count == 0 {
                bail!("--count must be at least 1");
            }
            let fps = config.camera.fps;
            let sim = Simulator::new(config, args.seed)?;
            let device = sim.manipulator();
            let limits = device.limits();
            let mut arm = Guarded::new(device, limits)?;
            let plan = MotionPlan {
                kind,
                size_um,
                speed_um_per_s: speed,
                grid_points: 4,
                settle_frames: 10,
            };
            let script = MotionScript::new(plan, arm.position()?);
            let source = Source::Sim {
                camera: sim.camera(),
                arm,
                script,
                truth: sim.ground_truth(),
                fps,
                frames: args.count,
                um_per_px: sim.um_per_px(),
            };
            Ok((source, format!("simulator scene {} seed {}", s.name(), args.seed)))
        }
        (None, None) => bail!("give --frames DIR (a recorded sequence) or --sim SCENE"),
        (Some(_), Some(_)) => bail!("give either --frames or --sim, not both"),
    }
}

/// Runs `track`.
pub fn run(args: &TrackArgs) -> Result<()> {
    let template = match &args.template {
        Some(p) => Some(read_frame(p)?),
        None => None,
    };
    let (mut source, what) = open_source(args)?;
    let um_per_px = Some(source.um_per_px()).filter(|u| u.is_finite());
    let detector =
        detector_by_name(&args.detector, template.as_ref(), &args.tool, um_per_px).context("--detector")?;
    let detector_name = detector.name();
    let mut follower = follower_for(detector, um_per_px)?;
    prepare_dir(&args.out, args.overwrite)?;
    let trace_path = args.out.join("trace.csv");
    let mut trace = std::io::BufWriter::new(
        fs::File::create(&trace_path).with_context(|| format!("cannot create {}", trace_path.display()))?,
    );
    writeln!(
        trace,
        "frame,time_s,x_px,y_px,score,state,filtered_x_px,filtered_y_px,true_x_px,true_y_px"
    )?;

    let mut frame = Frame::new(1, 1, PixelFormat::Gray8)?;
    let (mut measured, mut filtered, mut truths) = (Vec::new(), Vec::new(), Vec::new());
    let (mut lost, mut seeking) = (0u64, 0u64);
    let mut started = false;
    let mut index = 0u64;
    while let Some(truth) = source.next(index, &mut frame)? {
        let time = frame.info.timestamp;
        let fmt = |v: f64| {
            if v.is_finite() {
                format!("{v:.4}")
            } else {
                String::new()
            }
        };
        let (tx, ty) = truth.map_or((f64::NAN, f64::NAN), |t| (t.x, t.y));
        match follower.observe(&frame)? {
            FollowStep::Seeking => {
                seeking += 1;
                if follower.is_tracking() && !started {
                    started = true;
                    eprintln!("frame {index}: {detector_name} found the tip, tracking");
                }
                writeln!(
                    trace,
                    "{index},{:.6},,,,seeking,,,{},{}",
                    time.as_secs_f64(),
                    fmt(tx),
                    fmt(ty)
                )?;
            }
            FollowStep::Tracked(u) => {
                if u.state == TrackState::Lost {
                    lost += 1;
                }
                let (mx, my) = u.measured.map_or((f64::NAN, f64::NAN), |m| (m.x, m.y));
                writeln!(
                    trace,
                    "{index},{:.6},{},{},{:.5},{},{:.4},{:.4},{},{}",
                    time.as_secs_f64(),
                    fmt(mx),
                    fmt(my),
                    u.score,
                    u.state.name(),
                    u.filtered.x,
                    u.filtered.y,
                    fmt(tx),
                    fmt(ty)
                )?;
                if let Some(t) = truth {
                    measured.push(u.measured);
                    filtered.push(Some(u.filtered));
                    truths.push(t);
                }
            }
        }
        index += 1;
        if index.is_multiple_of(PROGRESS_EVERY) {
            eprintln!("{index} frames");
        }
    }
    trace
        .flush()
        .with_context(|| format!("cannot write {}", trace_path.display()))?;
    if !follower.is_tracking() {
        bail!(
            "the {detector_name} detector never found the tip in {index} frames of {what}; trace: {}",
            trace_path.display()
        );
    }
    eprintln!(
        "tracked {} frames of {what} ({seeking} seeking, {lost} lost)",
        index - seeking
    );
    if !truths.is_empty() {
        let upp = source.um_per_px();
        let raw = accuracy(&measured, &truths, upp);
        let smooth = accuracy(&filtered, &truths, upp);
        let metrics = serde_json::json!({
            "source": what,
            "detector": detector_name,
            "tracker_restarts": follower.restarts(),
            "frames": index,
            "frames_seeking": seeking,
            "frames_lost": lost,
            "um_per_px": upp,
            "measured": raw,
            "filtered": smooth,
            "notes": "errors against ground truth over the tracked frames; lost frames count as failures in the success rates; orthogonal: distance to the polyline of true tips",
        });
        let path = args.out.join("metrics.json");
        fs::write(&path, serde_json::to_string_pretty(&metrics)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let svg = args.out.join("success.svg");
        fs::write(
            &svg,
            success_svg(&raw, "tip tracking: success rate against tolerance"),
        )
        .with_context(|| format!("cannot write {}", svg.display()))?;
        eprintln!(
            "error: mean {:.3} px ({:.3} µm), max {:.3} px; orthogonal {:.3} px; within 5 px {:.1} %",
            raw.mean_error_px,
            raw.mean_error_um,
            raw.max_error_px,
            raw.mean_orthogonal_px,
            100.0
                * raw
                    .success
                    .iter()
                    .find(|s| s.tolerance_px == 5.0)
                    .map_or(f64::NAN, |s| s.success_rate)
        );
    }
    Ok(())
}
