//! `micromanip dissect`: the dissection workflow end to end on the simulator (dissection paper,
//! first cut): find and calibrate the tip, segment the section, plan cuts, and follow each
//! path under MPC with the tip inside the section.
//!
//! The steps:
//! 1. The tip starts in focus 1 µm above the section, as for `calibrate`.
//! 2. Calibration reuses `calibrate`'s rig loop: seek with the motion cue, visit the 4x4
//!    rectangle, fit an affine map (no validation runs) → `robot_from_image`.
//! 3. The first frame grabbed at rest after calibration, with the focal plane moved to the
//!    middle of the section for it (the section is blurred from the calibration plane), is segmented (or `--masks` is read),
//!    relabelled sequentially and planned as `plan` does (needle 1.12 µm, clearance 1 µm, turn
//!    radius 2 µm); the plan goes to robot µm through the fitted map.
//! 4. Per cut: move above its start at the calibration plane, lower to the cutting depth, follow
//!    the path under MPC (eq. 14) at one command per camera frame, then lift.
//! 5. `report.json` (per cell: outcome from the simulator's ground truth, path error, time),
//!    `report.html` (overlay of paths and grooves, path error plot; `dissect_report`) and
//!    `trace.csv` (per following frame).
//!
//! ## Cutting depth
//! The section is `specimen.thickness_um` thick on the slide (stage z = 0); the calibration
//! plane puts the tip at stage z = thickness + 1 µm. Any depth below the top cuts, but the
//! needle, tilted 35° to the slide, also ploughs a slot from its apex back along its axis for
//! `depth / tan 35°` (the simulator's cutting model): 4.3 µm at the 40 % height first proposed
//! (depth 3 µm of 5), which reaches into the cell on the side the needle points to and damaged
//! every cell tried (seeds 3 and 7, even on the true masks). The default is therefore 1.5 µm
//! below the top (`--depth-um`; at most 60 % of the section): a 2.1 µm slot. The robot's z axis
//! is tilted against the stage by up to the mounting's tilt (≤ 2° by default), so across a
//! 40 µm path the depth drifts by up to ±0.7 µm from the start's; at 1 µm that lifted the tip
//! out of the section on part of the path and left 4 of 40 cells not freed over seeds 1–20
//! (640x512), all four intact at 1.5 µm. The focal plane follows the tip down (and back up),
//! so the tracker sees the tip in focus while it cuts, as in `mm-vision/tests/tracking_tissue.rs`.
//!
//! ## The slot, fragments, transits
//! The slot behind the apex reaches into the cell wherever the shank points towards it, which
//! the clearance alone does not cover. So the shank's direction is measured in the darkening
//! image at rest after calibration ([`shank_direction`]), and each selected cell is planned
//! around its mask swept by the slot (`mm_plan::swept_for_slot`), the slot taken at the deepest
//! point of the path (depth + the mount tilt, ≤ 2°, over the largest cell's extent). Without a
//! measured direction the clearance grows by the slot on every side. Well-separated labels
//! under 40 % of the median label are left out (fragments: a cut round one crosses its cell).
//! When the cells are chosen automatically (`--cells separated`), a cell the planner refuses
//! (its path would leave the image, a neighbour too close) gives way to the next largest
//! candidate (`dissect_plan`; `report.json` lists it under `passed_over`); cells named with
//! `--cells` keep their refusal. Between cuts the tool moves 5 µm above the calibration plane
//! plus the tilt allowance below (the tilt could otherwise dip a long transit into the
//! section); a tip lost on the way is found again by the motion cue once before the run
//! stops.
//!
//! Seeds 1–20 at 640x512, `--max-cells 3` (39 selected, 3 refused by the planner, 36 cut):
//! 34 intact (94.4 %), 2 damaged, both by segmentation errors (a mask missing a corner of its
//! cell, seed 6; half a cell split off, IoU 0.48, seed 9), 0 not freed, no run stopped; path
//! error mean of the per-cell means 0.156 µm, median 0.103, worst 1.15 µm (seed 20); 19.1 s
//! per cell (median, simulated), at most 23.6 s. Before these changes: 29 of 40 (72.5 %).
//!
//! ## The plane's height at each cut
//! Across the default 1280x1024 view (260x208 µm) the mount's tilt (≤ 2°) moves the
//! section's height at a cell by up to `tan 2° · d` from the calibration start's, `d` the
//! distance from it: 3.5 µm at 100 µm, more than the cut's depth. Without correction the
//! commanded 1.5 µm became −0.5 to 4.9 µm (seed 8, the trace's `true_depth_um`), and 20 seeds
//! gave 45 of 59 cells intact (76.3 %), 10 not freed. So before each cut the tool comes down to
//! 4 µm above the calibration plane plus that allowance, and the focal plane is swept down
//! from above the highest the apex can be (`tool_focus`): the focal height of the sharpest
//! apex tells how far above the section it is here, and the tool goes down to the plane's
//! height there. Transits, approaches and the sweep all carry the allowance for where they go
//! (without it, seed 5's sweep started below an apex 4.1 µm off the start's plane, found no
//! peak, cut too shallow and lost the tip). The focal plane is carried over from the cut into
//! the transit (it restarted from the calibration plane's height and lost the tip).
//!
//! Seeds 1–20 at 1280x1024, `--max-cells 3` (2026-12-15, with the background pass of
//! `cut_background`): 60 cells cut (one refused cell passed over for the next, seed 9), 58
//! intact (96.7 %), 2 damaged, 0 not freed, no run stopped. Path error mean of the per-cell
//! means 0.181 µm (median 0.103). 24.4 s of simulated time per cell (median, at most 31.1 s;
//! the pass adds about 1.3 s). The damaged are the two of the run before:
//! - seed 8 cell 15: mask IoU 0.97, path error 0.12 µm, cause not traced;
//! - seed 9 cell 18: cut 3.0–4.5 µm deep instead of 1.5 µm (the focal sweep put the plane
//!   about 2 µm too high there; the seed's other cuts ran 2.6 µm deep), path error 1.5 µm.
//!
//! Seed 12's last two cells ran 0.72 and 0.94 µm off (0.15 and 0.13 before). There the
//! calibration is 1.2 µm off, and the running offset's bound (below) lets the gate refuse a
//! correct tracker. The run before (no pass, unbounded offset, 1 µm gate): 58 intact, path
//! error 0.166 µm (median 0.114), 23.1 s per cell. Before the tilt allowance and the
//! replacement of refused cells: 55 of 58 cut (94.8 %).
//!
//! ## Trial figures
//! `--trial rectangle|circle` (`--trial-size-um`, default 50) follows the dissection paper's
//! accuracy figures (its Fig. 8 g, h) instead of cells, centred where the tool was calibrated,
//! through the same approach, focal sweep, background pass, lowering and lap.
//!
//! At 1280x1024 (2026-12-15), seeds 1, 2, 4, 5, 6, 8 and 11, both figures: 14 of 14 laps whole
//! and within the targets (mean ≤ 0.3 µm, max ≤ 1 µm). Path error mean 0.08–0.23 µm,
//! max 0.36–0.85 µm. Seeds 3 and 7, which the changes below were made on: circle 0.12/0.52 µm
//! (seed 3), rectangle 0.11/0.58 µm (seed 7). At 640x512, seed 7 (the `dissect_cli` tests): circle 0.14/0.40 µm,
//! rectangle 0.11/0.72 µm.
//!
//! Before, seed 7's laps both stopped at about 94 % on a lost tip. Seed 3's circle ran 1.5 µm
//! off the apex for the whole lap (mean 1.21 µm, max 2.19 µm). Three causes:
//! - a darkening background kept through every focal plane, which showed in-focus nuclei
//!   as tool (`cut_background`);
//! - a background leak in grey levels, which erased the shank over dark nuclei
//!   (`mm_vision::background`);
//! - an odometry offset free to learn the tracker's slide.
//!
//! The proportional servo (`--controller pservo`, gain 10/s) on seed 7 does as well as the MPC:
//! circle 0.13/0.73 µm against 0.14/0.83 µm, rectangle 0.10/0.41 µm against 0.11/0.58 µm.
//! On the full rig the error is the tracker's, not the controller's. The MPC's advantage
//! shows on the ideal integrator (`mm-control/tests/mpc_closed_loop.rs`).
//!
//! What is left: over its own fresh groove the needle's darkening fades, since the
//! groove is brighter than the background the model has seen under the shank. There the
//! tracker slides by up to 0.5 µm before the odometry gate takes over (the largest errors
//! above).
//!
//! ## Following
//! Every frame: the tracker's tip (the NCC measurement, else the Kalman estimate), px →
//! `robot_from_image` → µm; one frame of latency is compensated as the MPC docs describe
//! (predict `x + Δt·u_pending`, reference window shifted by one period); the MPC's `u` goes out
//! as `Command::Velocity` (z velocity 0) through `Guarded`. The tracked tip is checked against
//! the manipulator's own position (mid-exposure, plus their running offset, learnt slowly and
//! bounded at 0.4 µm): a frame where they differ by more than 0.6 µm takes the manipulator's
//! position instead, three such frames in a row restart the tracker there, and 60 stop the run. The lap ends when the reference has
//! been run once (two periods past its start, so the groove closes). A lost tip or a device
//! fault stops the tool, lifts it and ends the run with the reason in the report.
//!
//! ## Path error
//! `path_error_um`, per cut over the following frames: the true tip in the image (simulator
//! ground truth, mid-exposure) to the planned pixel polyline, times the nominal pixel size:
//! what the cell sees, control and calibration error together. `robot_frame_path_error_um` is
//! the true tip in the robot frame against the planned robot-frame polyline; it runs
//! 0.1–0.4 µm higher because the calibration pairs the image with the robot's *reported*
//! position after an approach from −x, −y (backlash, 0.3 µm, taken up one way), while the true
//! position carries the backlash of the current direction of travel, and the 2-D map was fitted
//! at the calibration plane, not at the cutting depth. It is reported, not used for judging.

use std::fs;
use std::io::Write;

use anyhow::{bail, Context, Result};
use mm_calib::{
    calibrate, generate, ErrorStats, FieldOfView, Method, PixelScale, Shape, Solver, TrajectorySpec,
};
use mm_control::{sample_closed_path, Mpc, MpcParams, PServo, ReferenceParams};
use mm_core::{Affine2, Frame, LabelImage, PixelFormat, Point2, Point3, Px, Um, Vector2, Vector3};
use mm_plan::PlanParams;
use mm_rig::{Command, Focus, Guarded, Manipulator};
use mm_sim::{Outcome, Simulator};
use mm_vision::segment::{segment, SegmentParams};
use mm_vision::tool_axis::shank_direction;
use mm_vision::tracker::TrackState;
use serde_json::json;

use crate::legacy_rig::{Rig, SEEK_SQUARE_SHARE_OF_VIEW};
use crate::cli::{DissectArgs, SceneArgs};
use crate::cut_background::{learn_at_cutting_focus, Pass};
use crate::detect_cmd::detector_by_name;
use crate::dissect_plan::{
    automatic_candidates, plan_cuts, started_across_shank, trial_plan, CutGeometry, PlannedCuts, Trial,
    MAX_MOUNT_TILT_DEG, MIN_TURN_RADIUS_UM, NEEDLE_WIDTH_UM,
};
use crate::dissect_report::{self, ErrorTrace};
use crate::follow::{follower_for, FollowStep};
use crate::inject::{parse_defocus, parse_fault};
use crate::input::{check_labels_fit, read_labels};
use crate::output::{prepare_dir, write_labels_png, write_png};
use crate::sim_cmd::{load_config, positive};
use crate::tool_focus::tip_focal_height;

/// The calibration plane this far above the section's top, µm (as `calibrate`'s default).
const PLANE_ABOVE_SECTION_UM: f64 = 1.0;
/// The default cutting depth below the section's top, µm (module docs).
const DEFAULT_DEPTH_UM: f64 = 1.5;
/// At most this share of the section's thickness (thin sections).
const DEPTH_SHARE: f64 = 0.6;
/// Lowering and lifting in steps of at most this, µm, the focus following each.
const Z_STEP_UM: f64 = 0.5;
/// Speed of lowering and lifting, µm/s.
const Z_SPEED_UM_PER_S: f64 = 5.0;
/// Calibration as `calibrate`'s defaults.
const SETTLE_FRAMES: u32 = 15;
const AVERAGE_FRAMES: u32 = 5;
const APPROACH_UM: f64 = 5.0;
const CALIBRATION_STEP_UM: f64 = 50.0;
/// MPC input-increment weight ρ, s².
const MPC_RHO: f64 = 0.05;
/// Reference acceleration limit, µm/s².
const REFERENCE_ACCEL_UM_PER_S2: f64 = 200.0;
/// The MPC's speed limit as a multiple of the path speed.
const U_MAX_OVER_SPEED: f64 = 3.0;
/// The MPC's workspace box: the path's bounding box grown by this, µm.
const WORKSPACE_MARGIN_UM: f64 = 20.0;

/// Below the section: the slot behind the apex (module docs); the shank is looked for between
/// these distances from the tip, µm, and must stand out by this many grey levels of darkening.
const SHANK_FROM_UM: f64 = 1.0;
const SHANK_TO_UM: f64 = 6.0;
const SHANK_MIN_CONTRAST: f64 = 10.0;
/// The tracked tip and the manipulator's own position (with their running offset) may
/// disagree by this much before the frame is taken from the manipulator instead, µm: twice
/// the backlash across both axes (0.3 µm each), above the usual spread (90 % of frames within
/// 0.25 µm on the trial figures). At 1 µm, with the offset free to learn 0.5 µm of a
/// tracker's slide, the tracked tip reached 1.2 µm off the apex (rectangle, seed 7, 640x512).
const ODOMETRY_GATE_UM: f64 = 0.6;
/// Gated frames in a row before the tracker restarts where the manipulator says the tip is.
const GATED_FRAMES_BEFORE_RESTART: u32 = 3;
/// Gated frames in a row (1 s at 60 fps) before the run stops.
const GATED_FRAMES_BEFORE_ABORT: u32 = 60;
/// Weight of each agreeing frame in the running offset: it settles in about 50 frames
/// (0.8 s), slower than a tracker slides off the apex over its own groove (a few tenths of a
/// second), so the slide shows as disagreement instead of being learnt.
const ODOMETRY_BIAS_GAIN: f64 = 0.02;
/// The running offset stays within this, µm: what backlash (0.3 µm) and the calibration's
/// error at the cutting depth can account for. Unbounded, it learnt a tracker sliding
/// off the apex (1.5 µm over a few seconds, below the gate frame by frame) and then refused the
/// detector's correct restarts as disagreeing with the manipulator (circle trial, seed 3).
/// Where the calibration itself is off by more (1.2 µm far from where it was fitted, seed 12)
/// the bound makes the gate refuse a correct tracker, and the manipulator's position, with
/// the calibration's error, steers the cut (path error 0.7–0.9 µm there).
const ODOMETRY_BIAS_MAX_UM: f64 = 0.4;

/// The robot's xy plane may be tilted against the slide by up to `MAX_MOUNT_TILT_DEG`: a
/// height set at the calibration start is off by up to `tan(2°)·d` (3.5 µm over 100 µm, 9 µm
/// across a 1280-px view at 40x) at `d` from it. Every height away from the start adds that
/// allowance. Before each cut the tool comes down to this far above the calibration plane plus
/// the allowance, where the focal sweep finds the apex's height (`tool_focus`), µm.
const FOCUS_SEARCH_ABOVE_UM: f64 = 4.0;
/// The focal sweep starts this far above the highest the apex can be (the approach height
/// plus the allowance), µm, and ends this far above the section's top (the section's own
/// texture sharpens below).
const FOCUS_SWEEP_MARGIN_UM: f64 = 1.5;
const FOCUS_SWEEP_LOWEST_ABOVE_SECTION_UM: f64 = 0.5;
/// Moves between cuts this far above the calibration plane plus the allowance at the farther
/// end of the move, µm.
const TRANSIT_LIFT_UM: f64 = 5.0;

/// The path follower chosen on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Controller {
    Mpc,
    PServo,
}

/// A cut's path follower.
enum PathFollower {
    Mpc(Box<Mpc>),
    PServo(PServo),
}

/// Evaluates a fallible step of the cuts; an error ends them with its reason (the tool is
/// stopped and the report written after the loop).
macro_rules! or_abort {
    ($e:expr, $cell:expr, $abort:ident, $label:lifetime) => {
        match $e {
            Ok(v) => v,
            Err(e) => {
                $abort = Some(Abort {
                    cell: $cell,
                    reason: format!("{e:#}"),
                    lifted: false,
                });
                break $label;
            }
        }
    };
}

/// Why the run ended early.
#[derive(Debug)]
struct Abort {
    cell: u32,
    reason: String,
    /// Whether the tool was lifted out of the section afterwards.
    lifted: bool,
}

/// Stops the tool where it is, above the section, and says why the run ends.
fn stop_above_section(rig: &mut Rig, cell: u32, reason: String) -> Abort {
    // Already out of the section: a failed stop leaves the tool no deeper.
    let _ = rig.arm.send(Command::Stop);
    Abort {
        cell,
        reason,
        lifted: true,
    }
}

/// Distance from `p` to the closed polyline `path`.
fn distance_to_closed<S: mm_core::Space>(p: Point2<S>, path: &[Point2<S>]) -> f64 {
    let n = path.len();
    (0..n)
        .map(|i| {
            let (a, b) = (path[i], path[(i + 1) % n]);
            let ab = b - a;
            let len2 = ab.dot(&ab);
            let t = if len2 > 0.0 {
                ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            p.distance(&(a + ab * t))
        })
        .fold(f64::INFINITY, f64::min)
}

fn stats_json(errors: &[f64]) -> serde_json::Value {
    match ErrorStats::from_errors(errors) {
        Ok(s) => json!({
            "count": s.count, "mean": s.mean, "median": s.median, "q1": s.q1, "q3": s.q3,
            "min": s.min, "max": s.max, "rms": s.rms,
        }),
        Err(_) => serde_json::Value::Null,
    }
}

/// Count, mean, min and max of signed values (`stats_json` takes distances only); null when
/// empty.
fn signed_stats_json(values: &[f64]) -> serde_json::Value {
    if values.is_empty() {
        return serde_json::Value::Null;
    }
    let n = values.len() as f64;
    let (min, max) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    json!({"count": values.len(), "mean": values.iter().sum::<f64>() / n, "min": min, "max": max})
}

fn outcome_name(o: Outcome) -> &'static str {
    match o {
        Outcome::Intact => "intact",
        Outcome::Damaged => "damaged",
        Outcome::NotFreed => "not_freed",
    }
}

/// The true cell (simulator label) covering most of segmented cell `cell`'s pixels, and the
/// intersection over union of the two masks.
fn true_cell(labels: &LabelImage, truth: &[u32], cell: u32) -> Option<(u32, f64)> {
    let mut counts = std::collections::BTreeMap::<u32, usize>::new();
    for (&l, &t) in labels.as_slice().iter().zip(truth) {
        if l == cell && t != 0 {
            *counts.entry(t).or_default() += 1;
        }
    }
    let (id, overlap) = counts.into_iter().max_by_key(|&(_, c)| c)?;
    let union = labels
        .as_slice()
        .iter()
        .zip(truth)
        .filter(|&(&l, &t)| l == cell || t == id)
        .count();
    Some((id, overlap as f64 / union.max(1) as f64))
}

/// Moves the tip from `from_z` to `to_z` robot µm in small steps, the focal plane with it from
/// `focal_from` (its height at `from_z`), or staying where it is when `None`. Returns a reason
/// when the tip was lost.
fn move_z(
    rig: &mut Rig,
    focus: &mut mm_sim::SimFocus,
    xy: Point2<Um>,
    from_z: f64,
    to_z: f64,
    focal_from: Option<f64>,
) -> Result<Option<String>> {
    let steps = ((to_z - from_z).abs() / Z_STEP_UM).ceil().max(1.0) as usize;
    let speed = std::mem::replace(&mut rig.speed_um_per_s, Z_SPEED_UM_PER_S);
    let lost_before = rig.lost;
    for i in 1..=steps {
        let z = from_z + (to_z - from_z) * i as f64 / steps as f64;
        if let Some(focal) = focal_from {
            focus.move_z_to(focal + (z - from_z))?;
        }
        if let Err(e) = rig.move_to(Point3::new(xy.x, xy.y, z)) {
            rig.speed_um_per_s = speed;
            return Ok(Some(format!("{e:#}")));
        }
    }
    rig.speed_um_per_s = speed;
    Ok((rig.lost > lost_before).then(|| "the tracker lost the tip while the tool moved in z".to_owned()))
}

/// `v` shortened to `max` when longer.
fn clamp_norm(v: Vector2<Um>, max: f64) -> Vector2<Um> {
    let n = v.norm();
    if n > max {
        v * (max / n)
    } else {
        v
    }
}

/// How far the section's height can differ between `from` and `to` (robot frame) through the
/// mount's tilt, µm.
fn tilt_allowance_um(from: Point2<Um>, to: Point2<Um>) -> f64 {
    MAX_MOUNT_TILT_DEG.to_radians().tan() * from.distance(&to)
}

/// Runs `dissect`.
pub fn run(args: &DissectArgs) -> Result<()> {
    if args.max_cells == 0 {
        bail!("--max-cells must be at least 1");
    }
    let path_speed = positive("--speed-um-per-s", Some(args.speed_um_per_s))?.unwrap_or(args.speed_um_per_s);
    if args.horizon == 0 || args.horizon > mm_control::mpc::MAX_HORIZON {
        bail!(
            "--horizon must be between 1 and {} steps, not {}",
            mm_control::mpc::MAX_HORIZON,
            args.horizon
        );
    }
    let scene_args = SceneArgs {
        scene: args.sim.clone(),
        seed: args.seed,
        config: args.config.clone(),
    };
    let (scene, mut config) = load_config(&scene_args)?;
    let thickness = config.specimen.thickness_um;
    if thickness <= 0.0 {
        bail!(
            "scene {} has no section to cut (specimen.thickness_um = {thickness})",
            scene.name()
        );
    }
    let depth_um =
        positive("--depth-um", args.depth_um)?.unwrap_or(DEFAULT_DEPTH_UM.min(DEPTH_SHARE * thickness));
    if !(args.clearance_um.is_finite() && args.clearance_um >= 0.0) {
        bail!(
            "--clearance-um must be zero or a positive number of µm, not {}",
            args.clearance_um
        );
    }
    if depth_um >= thickness {
        bail!("--depth-um {depth_um} would put the tip through the {thickness} µm section onto the slide");
    }
    let plane_focal_z = thickness + PLANE_ABOVE_SECTION_UM;
    config.optics.focal_plane_z_um = plane_focal_z;
    config.manipulator.start_focus_offset_um = 0.0;
    let view_um = FieldOfView {
        width_um: config.um_per_px() * f64::from(config.camera.width_px),
        height_um: config.um_per_px() * f64::from(config.camera.height_px),
    };
    let dt_s = 1.0 / config.camera.fps;
    // The needle holder's angle is part of the rig's description (as the objective is).
    let elevation_deg = config.needle.elevation_deg;
    let (width, height) = (config.camera.width_px, config.camera.height_px);
    let masks = match &args.masks {
        Some(path) => {
            let labels = read_labels(path)?;
            check_labels_fit(&labels, width, height, path)?;
            Some(labels.relabelled_sequential())
        }
        None => None,
    };
    let requested: Option<Vec<u32>> = match args.cells.as_str() {
        "separated" => None,
        list => Some(
            list.split(',')
                .map(|t| {
                    t.trim()
                        .parse::<u32>()
                        .with_context(|| format!("--cells: {t:?} is not a cell label (or 'separated')"))
                })
                .collect::<Result<_>>()?,
        ),
    };
    let controller = match args.controller.as_str() {
        "mpc" => Controller::Mpc,
        "pservo" => Controller::PServo,
        other => bail!("--controller {other:?}: expected mpc or pservo"),
    };
    positive("--gain-per-s", Some(args.gain_per_s))?;
    let trial = args.trial.as_deref().map(Trial::parse).transpose()?;
    if trial.is_some() {
        positive("--trial-size-um", Some(args.trial_size_um))?;
        if requested.is_some() || args.masks.is_some() {
            bail!("--trial follows a figure instead of cells: leave out --cells and --masks");
        }
    }
    let fault = args
        .sim_fault
        .as_deref()
        .map(|v| parse_fault("--sim-fault", v))
        .transpose()?;
    let defocus = args
        .sim_defocus_um
        .as_deref()
        .map(|v| parse_defocus("--sim-defocus-um", v))
        .transpose()?;
    prepare_dir(&args.out, args.overwrite)?;

    // 1–2. Find the tip and calibrate.
    let sim = Simulator::new(config, args.seed)?;
    let um_per_px = sim.um_per_px();
    let device = sim.manipulator();
    let limits = device.limits();
    let detector = detector_by_name("motion-cue", None, "steel", Some(um_per_px))?;
    let mut focus = sim.focus();
    let mut rig = Rig {
        camera: sim.camera(),
        arm: Guarded::new(device, limits)?,
        truth: sim.ground_truth(),
        follower: follower_for(detector, Some(um_per_px))?,
        frame: Frame::new(1, 1, PixelFormat::Gray8)?,
        frames: 0,
        lost: 0,
        speed_um_per_s: view_um.width_um.min(view_um.height_um) / 2.0,
        approach_um: APPROACH_UM,
    };
    let start = rig.arm.position()?;
    rig.seek(
        start,
        SEEK_SQUARE_SHARE_OF_VIEW * view_um.width_um.min(view_um.height_um),
    )?;
    eprintln!("tip found after {} frames; calibrating", rig.frames);
    let spec = TrajectorySpec {
        step_um: CALIBRATION_STEP_UM,
        ..TrajectorySpec::new(Shape::rectangle(), start.xy(), start.z).fitted_to(view_um)
    };
    let trajectory = generate(&spec).context("calibration trajectory")?;
    let visit = rig.visit(&trajectory.targets, SETTLE_FRAMES, AVERAGE_FRAMES)?;
    let calibration = calibrate(
        &visit.observations(false),
        &Method::new(Solver::Affine),
        PixelScale::new(um_per_px)?,
    )
    .context("affine calibration")?;
    let robot_from_image: Affine2<Um, Px> = calibration.robot_from_image;
    let plane_z = start.z;
    eprintln!(
        "calibrated on {} points ({} lost): residual mean {:.3} µm",
        visit.points.len(),
        visit.lost_points,
        calibration.stats.mean
    );

    // 3. Segment the first frame at rest, plan.
    rig.move_to(start)?;
    let mut tip_at_rest = None;
    for _ in 0..SETTLE_FRAMES {
        if let FollowStep::Tracked(u) = rig.step()? {
            tip_at_rest = (u.state != TrackState::Lost).then(|| u.measured.unwrap_or(u.filtered));
        }
    }
    // Which way the shank runs from the apex, measured now while the tool is at rest and the
    // darkening image shows it clearly (see the module docs: the slot lies that way).
    let shank = match (tip_at_rest, rig.follower.evidence()) {
        (Some(tip), Some(evidence)) => shank_direction(
            &evidence,
            tip,
            SHANK_FROM_UM / um_per_px,
            SHANK_TO_UM / um_per_px,
            SHANK_MIN_CONTRAST,
        )?,
        _ => None,
    };
    let calibration_frames = rig.frames;
    // The section is sharp with the focal plane inside it (the calibration plane is above
    // it): focus mid-section for one frame (to segment it, and for the report), focus back.
    focus.move_z_to(0.5 * thickness)?;
    rig.step()?;
    let section = rig.frame.clone();
    focus.move_z_to(plane_focal_z)?;
    for _ in 0..SETTLE_FRAMES {
        rig.step()?;
    }
    let labels = match (masks, trial) {
        (Some(l), _) => l,
        (None, Some(_)) => LabelImage::zeros(section.width(), section.height())?,
        (None, None) => segment(&section, &SegmentParams::cells_40x())
            .context("segmenting the first frame")?
            .relabelled_sequential(),
    };
    let labels_path = args.out.join("labels.png");
    write_labels_png(&labels, &labels_path)?;
    let plan_um_per_px = calibration.measured_um_per_px();
    let params = PlanParams::for_needle(
        NEEDLE_WIDTH_UM / plan_um_per_px,
        args.clearance_um / plan_um_per_px,
        MIN_TURN_RADIUS_UM / plan_um_per_px,
    );
    params.validate().context("planning parameters")?;
    // Order the cuts from where the calibrated map puts the tool now.
    let tip_px = Some(calibration.image_from_robot * start.xy());
    let planned = match trial {
        Some(t) => PlannedCuts {
            plan: trial_plan(
                t,
                args.trial_size_um,
                start.xy(),
                &calibration.image_from_robot,
                &params,
                (labels.width(), labels.height()),
                tip_px,
            )?,
            slot_um: 0.0,
            clearance_um: args.clearance_um,
            passed_over: Vec::new(),
        },
        None => {
            let requested_none = requested.is_none();
            let cells = match requested {
                Some(ids) => ids,
                None => automatic_candidates(&labels, &params)?,
            };
            if cells.is_empty() {
                bail!(
                    "no well-separated cell in the segmentation ({} labels); nothing to cut",
                    labels.max_label()
                );
            }
            let geometry = CutGeometry {
                um_per_px: plan_um_per_px,
                depth_um,
                clearance_um: args.clearance_um,
                elevation_deg,
            };
            plan_cuts(
                &labels,
                cells,
                args.max_cells,
                requested_none,
                &geometry,
                shank.as_ref(),
                tip_px,
            )?
        }
    };
    let (the_plan, slot_um, clearance_um) = (planned.plan, planned.slot_um, planned.clearance_um);
    // A trial lap starts where it runs across the shank (the needle does not come back along
    // its own first groove); cells keep the topmost start: started across, 20 seeds gave 56 of
    // 60 intact instead of 58 (two runs stopped on a sweep that missed the apex).
    let the_plan = match shank {
        Some(s) if trial.is_some() => started_across_shank(the_plan, s.axis),
        _ => the_plan,
    };
    let robot = the_plan.to_robot(&robot_from_image);
    eprintln!(
        "planned {} of {} cells ({} refused)",
        the_plan.cuts.len(),
        the_plan.selected.len(),
        the_plan.refused.len()
    );
    let truth_labels = rig.truth.labels();

    // 4. Cut.
    let cut_focal_z = plane_focal_z - (PLANE_ABOVE_SECTION_UM + depth_um);
    let trace_path = args.out.join("trace.csv");
    let mut trace = std::io::BufWriter::new(
        fs::File::create(&trace_path).with_context(|| format!("cannot create {}", trace_path.display()))?,
    );
    writeln!(
        trace,
        "time_s,frame,cell,tip_x_px,tip_y_px,tip_x_um,tip_y_um,ref_x_um,ref_y_um,u_x_um_per_s,u_y_um_per_s,true_x_um,true_y_um,error_um,odometry_gap_um,true_depth_um,true_x_px,true_y_px,tracker_restarts"
    )?;
    let mut per_cell = Vec::new();
    let mut traces = Vec::new();
    let mut abort: Option<Abort> = None;
    let mut window = vec![Point2::<Um>::zero(); args.horizon];
    // The running offset between the tracked tip and the manipulator's own position: zero
    // where the calibration was fitted, learnt while they agree, kept from cut to cut.
    let mut odometry_bias = Vector2::<Um>::zero();
    // The background pass before each cut goes across the shank (`cut_background`).
    let across_shank_um = shank
        .and_then(|s| {
            robot_from_image
                .transform_vector(Vector2::<Px>::new(-s.axis.y, s.axis.x))
                .normalized()
        })
        .unwrap_or(Vector2::new(1.0, 0.0));
    let mut recoveries = 0u32;
    let mut cutting_frames = 0usize;
    'cuts: for (cut_px, cut) in the_plan.cuts.iter().zip(&robot.cuts) {
        let cell = cut.cell;
        let t0 = rig.frame.info.timestamp;
        eprintln!("cell {cell}: moving to the start");
        // Transit well above the plane: the robot's xy plane is tilted against the slide, so
        // over tens of µm a move at the plane's height could dip into the section. A tip lost
        // on the way (out of the section) is found again by the motion cue, once.
        let here_xy = or_abort!(rig.arm.position(), cell, abort, 'cuts).xy();
        let tilt_here_um = tilt_allowance_um(start.xy(), here_xy);
        let tilt_um = tilt_allowance_um(start.xy(), cut.start);
        let transit_z = plane_z + TRANSIT_LIFT_UM + tilt_here_um.max(tilt_um);
        let transit_focal_z = plane_focal_z + (transit_z - plane_z);
        let approach_z = plane_z + FOCUS_SEARCH_ABOVE_UM + tilt_um;
        let mut lost = None;
        for attempt in 0..2 {
            let here = or_abort!(rig.arm.position(), cell, abort, 'cuts);
            // Where the focal plane is (it followed the tool, from the last cut's own plane height).
            let focal_here = or_abort!(focus.z_um(), cell, abort, 'cuts);
            lost = match or_abort!(move_z(&mut rig, &mut focus, here.xy(), here.z, transit_z, Some(focal_here)), cell, abort, 'cuts)
            {
                Some(reason) => Some(reason),
                None => {
                    or_abort!(rig.move_to(Point3::new(cut.start.x, cut.start.y, transit_z)), cell, abort, 'cuts);
                    or_abort!(
                        move_z(&mut rig, &mut focus, cut.start, transit_z, approach_z, Some(transit_focal_z)),
                        cell,
                        abort,
                        'cuts
                    )
                }
            };
            let Some(reason) = &lost else { break };
            or_abort!(rig.arm.send(Command::Stop), cell, abort, 'cuts);
            if attempt == 1 {
                break;
            }
            eprintln!("cell {cell}: {reason}; lifting and finding the tip again");
            let here = or_abort!(rig.arm.position(), cell, abort, 'cuts);
            let focal_here = or_abort!(focus.z_um(), cell, abort, 'cuts);
            if here.z < transit_z {
                // The tracker is lost: the lift is blind, at the focus drive's pace.
                let _ = move_z(
                    &mut rig,
                    &mut focus,
                    here.xy(),
                    here.z,
                    transit_z,
                    Some(focal_here),
                );
            }
            rig.follower.reset();
            let above = Point3::new(here.x, here.y, transit_z.max(here.z));
            or_abort!(
                rig.seek(above, SEEK_SQUARE_SHARE_OF_VIEW * view_um.width_um.min(view_um.height_um)),
                cell,
                abort,
                'cuts
            );
            recoveries += 1;
        }
        if let Some(reason) = lost {
            // Lost in transit or on the way down to the plane: above the section.
            abort = Some(Abort {
                cell,
                reason,
                lifted: true,
            });
            break;
        }
        // The height of the calibration plane here (the mount's tilt: `tool_focus`): with the
        // tool held above, sweep the focal plane down past the apex; its focal height says how
        // far above the section the apex is here.
        let approach_focal_z = plane_focal_z + (approach_z - plane_z);
        let mut tip_here = None;
        for _ in 0..3 {
            if let FollowStep::Tracked(u) = or_abort!(rig.step(), cell, abort, 'cuts) {
                tip_here = (u.state != TrackState::Lost).then(|| u.measured.unwrap_or(u.filtered));
            }
        }
        let found = match (shank, tip_here) {
            (Some(s), Some(tip)) => or_abort!(
                tip_focal_height(
                    &mut rig,
                    &mut focus,
                    tip,
                    s.axis,
                    um_per_px,
                    approach_focal_z + tilt_um + FOCUS_SWEEP_MARGIN_UM,
                    thickness + FOCUS_SWEEP_LOWEST_ABOVE_SECTION_UM,
                ),
                cell,
                abort,
                'cuts
            ),
            _ => None,
        };
        // Back to following the tip in focus, then down to the plane's height here.
        let tip_focal = found.unwrap_or(approach_focal_z);
        or_abort!(focus.move_z_to(tip_focal), cell, abort, 'cuts);
        for _ in 0..SETTLE_FRAMES {
            or_abort!(rig.step(), cell, abort, 'cuts);
        }
        if found.is_none() {
            eprintln!("cell {cell}: the tip did not come into focus in the sweep; cutting from the calibration plane");
        }
        let cell_plane_z = approach_z - (tip_focal - plane_focal_z);
        let cut_z = cell_plane_z - (PLANE_ABOVE_SECTION_UM + depth_um);
        eprintln!(
            "cell {cell}: the plane lies {:+.2} µm from the calibration start's here; lowering to {cut_z:.2} µm",
            cell_plane_z - plane_z
        );
        if let Some(reason) = or_abort!(move_z(&mut rig, &mut focus, cut.start, approach_z, cell_plane_z, Some(tip_focal)), cell, abort, 'cuts)
        {
            abort = Some(stop_above_section(&mut rig, cell, reason));
            break;
        }
        // The background at the cutting focus (`cut_background`), then down with the focal
        // plane already there.
        let pass = Pass {
            centre: Point3::new(cut.start.x, cut.start.y, cell_plane_z),
            across: across_shank_um,
            arrival: cut.start - here_xy,
            cutting_focal_z: cut_focal_z,
        };
        let tip_before = match or_abort!(learn_at_cutting_focus(&mut rig, &mut focus, &pass), cell, abort, 'cuts)
        {
            Ok(tip) => tip,
            Err(reason) => {
                abort = Some(stop_above_section(&mut rig, cell, reason));
                break;
            }
        };
        if let Some(reason) =
            or_abort!(move_z(&mut rig, &mut focus, cut.start, cell_plane_z, cut_z, None), cell, abort, 'cuts)
        {
            let stopped = rig.arm.send(Command::Stop).is_ok();
            // The tracker is lost: the lift is blind, and it is done if the moves were.
            let lifted = stopped
                && move_z(
                    &mut rig,
                    &mut focus,
                    cut.start,
                    cut_z,
                    cell_plane_z,
                    Some(cut_focal_z),
                )
                .is_ok();
            abort = Some(Abort { cell, reason, lifted });
            break;
        }
        // The tool is sharp now: its template is cut again at the same tip.
        for _ in 0..SETTLE_FRAMES {
            or_abort!(rig.step(), cell, abort, 'cuts);
        }
        rig.follower.restart_at(tip_before, rig.frame.info.timestamp);
        let reference = sample_closed_path(
            &cut.points,
            &ReferenceParams {
                speed_um_per_s: path_speed,
                accel_um_per_s2: REFERENCE_ACCEL_UM_PER_S2,
                dt_s,
                resample_um: 0.25,
            },
        )?;
        let (mut lo, mut hi) = (cut.points[0], cut.points[0]);
        for p in &cut.points {
            lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        let u_max = U_MAX_OVER_SPEED * path_speed;
        let mut path_follower = match controller {
            Controller::Mpc => PathFollower::Mpc(Box::new(Mpc::new(MpcParams {
                horizon: args.horizon,
                dt_s,
                rho: MPC_RHO,
                x_min: Point2::new(lo.x - WORKSPACE_MARGIN_UM, lo.y - WORKSPACE_MARGIN_UM),
                x_max: Point2::new(hi.x + WORKSPACE_MARGIN_UM, hi.y + WORKSPACE_MARGIN_UM),
                u_max_um_per_s: Vector2::new(u_max, u_max),
            })?)),
            Controller::PServo => {
                PathFollower::PServo(PServo::new(args.gain_per_s, Vector2::new(u_max, u_max))?)
            }
        };
        let mut pending = Vector2::<Um>::zero();
        let (mut gated_frames, mut gated_in_a_row, mut odometry_restarts) = (0u32, 0u32, 0u32);
        let (mut errors, mut image_errors) = (Vec::new(), Vec::new());
        let mut error_trace = ErrorTrace {
            cell,
            points: Vec::new(),
        };
        let mut true_depths = Vec::new();
        let lap = reference.points.len();
        let mut failure = None;
        for k in 0..=lap {
            if let Some((kind, _)) = fault.filter(|&(_, at)| at == cutting_frames) {
                rig.truth.inject_manipulator_fault(kind);
            }
            if let Some((dz, _)) = defocus.filter(|&(_, at)| at == cutting_frames) {
                let z = focus.z_um()?;
                focus.move_z_to(z + dz)?;
            }
            cutting_frames += 1;
            let step = match rig.step() {
                Ok(step) => step,
                Err(e) => {
                    failure = Some(format!("the camera or tracker failed: {e:#}"));
                    break;
                }
            };
            let status = match rig.arm.status() {
                Ok(status) => status,
                Err(e) => {
                    failure = Some(format!("the manipulator does not answer: {e}"));
                    break;
                }
            };
            if let Some(fault) = status.fault {
                failure = Some(format!("the manipulator reported a fault ({fault:?})"));
                break;
            }
            let update = match step {
                FollowStep::Tracked(u) if u.state != TrackState::Lost => u,
                _ => {
                    failure = Some(format!(
                        "the tracker lost the tip at frame {}",
                        rig.frame.info.index
                    ));
                    break;
                }
            };
            let tip_px: Point2<Px> = update.measured.unwrap_or(update.filtered);
            let tracked_um: Point2<Um> = robot_from_image * tip_px;
            // The controller's own position at mid-exposure, plus its running offset from the
            // camera's view of the tip (backlash, calibration): where the tip should be seen.
            let reported = match rig.arm.position() {
                Ok(p) => p.xy(),
                Err(e) => {
                    failure = Some(format!("the manipulator does not answer: {e}"));
                    break;
                }
            };
            let raw_odometry = reported - pending * (0.5 * dt_s);
            let odometry_um = raw_odometry + odometry_bias;
            let odometry_gap = tracked_um.distance(&odometry_um);
            let tip_um = if odometry_gap > ODOMETRY_GATE_UM {
                gated_frames += 1;
                gated_in_a_row += 1;
                if gated_in_a_row > GATED_FRAMES_BEFORE_ABORT {
                    failure = Some(format!(
                        "the tracked tip disagreed with the manipulator's position by more than \
                         {ODOMETRY_GATE_UM} µm for {GATED_FRAMES_BEFORE_ABORT} frames"
                    ));
                    break;
                }
                if gated_in_a_row % GATED_FRAMES_BEFORE_RESTART == 0 {
                    let at = calibration.image_from_robot * odometry_um;
                    if rig.follower.restart_at(at, rig.frame.info.timestamp) {
                        odometry_restarts += 1;
                    }
                }
                odometry_um
            } else {
                gated_in_a_row = 0;
                odometry_bias = clamp_norm(
                    odometry_bias + (tracked_um - odometry_um) * ODOMETRY_BIAS_GAIN,
                    ODOMETRY_BIAS_MAX_UM,
                );
                tracked_um
            };
            let x_next = tip_um + pending * dt_s;
            // The command takes effect one period from now: the reference from k + 2 on.
            let step = match &mut path_follower {
                PathFollower::Mpc(mpc) => {
                    reference.window_into(k + 2, &mut window);
                    mpc.set_previous_input(pending);
                    mpc.step(x_next, &window).map(|s| s.u)
                }
                PathFollower::PServo(servo) => Ok(servo.command(x_next, reference.at(k + 2))),
            };
            let u = match step {
                Ok(u) => u,
                Err(e) => {
                    failure = Some(format!("the controller could not continue: {e}"));
                    break;
                }
            };
            let sent = rig.arm.send(Command::Velocity {
                velocity_um_per_s: Vector3::new(u.x, u.y, 0.0),
            });
            if let Err(e) = sent {
                failure = Some(format!("the velocity command failed: {e}"));
                break;
            }
            pending = u;
            let truth = rig.truth.last_frame_tip();
            // Evaluation only: how far below the section's top the apex really is.
            let true_depth = truth.map_or(f64::NAN, |t| thickness - t.tip_stage_um.z);
            if true_depth.is_finite() {
                true_depths.push(true_depth);
            }
            let true_px = truth.map_or(Point2::new(f64::NAN, f64::NAN), |t| t.tip_px);
            let (true_um, error) = match truth {
                Some(t) => {
                    let p = t.tip_robot_um.xy();
                    let e = distance_to_closed(p, &cut.points);
                    errors.push(e);
                    let image_error = um_per_px * distance_to_closed(t.tip_px, &cut_px.points);
                    image_errors.push(image_error);
                    error_trace.points.push((k as f64 * dt_s, image_error));
                    (p, e)
                }
                None => (Point2::new(f64::NAN, f64::NAN), f64::NAN),
            };
            let r = reference.at(k);
            writeln!(
                trace,
                "{:.5},{},{cell},{:.3},{:.3},{:.4},{:.4},{:.4},{:.4},{:.3},{:.3},{:.4},{:.4},{:.4},{:.4},{:.3},{:.3},{:.3},{}",
                rig.frame.info.timestamp.as_secs_f64(),
                rig.frame.info.index,
                tip_px.x,
                tip_px.y,
                tip_um.x,
                tip_um.y,
                r.x,
                r.y,
                u.x,
                u.y,
                true_um.x,
                true_um.y,
                error,
                odometry_gap,
                true_depth,
                true_px.x,
                true_px.y,
                rig.follower.restarts()
            )?;
        }
        // Stop and lift, whatever went wrong; a lift that fails is the reason the run ends.
        let stopped = rig.arm.send(Command::Stop);
        let mut tip_stopped = None;
        for _ in 0..3 {
            if let Ok(FollowStep::Tracked(u)) = rig.step() {
                tip_stopped = u.measured;
            }
        }
        // The lift moves the focal plane: back to the background of every plane (a lost tip
        // leaves the tracker as it is, and the lift reports it).
        if let Some(tip) = tip_stopped {
            rig.follower.restore_background(tip, rig.frame.info.timestamp);
        }
        let lift = match (stopped, rig.arm.position()) {
            (Ok(()), Ok(here)) => {
                match move_z(
                    &mut rig,
                    &mut focus,
                    here.xy(),
                    cut_z,
                    cell_plane_z,
                    Some(cut_focal_z),
                ) {
                    Ok(lost) => lost,
                    Err(e) => Some(format!("the tool could not be lifted: {e:#}")),
                }
            }
            (Err(e), _) | (_, Err(e)) => Some(format!("the tool could not be stopped and lifted: {e}")),
        };
        let lifted = !lift.as_ref().is_some_and(|r| r.starts_with("the tool could not"));
        let cuts = rig.truth.cell_cuts();
        let matched = true_cell(&labels, &truth_labels, cell);
        let truth_id = matched.map(|m| m.0);
        let outcome = truth_id
            .and_then(|id| cuts.iter().find(|c| c.id == id))
            .map(|c| c.outcome());
        let seconds = rig.frame.info.timestamp.saturating_since(t0).as_secs_f64();
        let error_stats = stats_json(&errors);
        let image_stats = stats_json(&image_errors);
        let stat = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
        match &args.trial {
            Some(figure) => eprintln!(
                "trial {figure}: {} lap; path error mean {:.3} µm, max {:.3} µm (robot frame mean {:.3} µm); {seconds:.1} s",
                if failure.is_none() { "whole" } else { "unfinished" },
                stat(&image_stats, "mean"),
                stat(&image_stats, "max"),
                stat(&error_stats, "mean")
            ),
            None => eprintln!(
                "cell {cell} (true cell {truth_id:?}, mask IoU {:.2}): {}; path error mean {:.3} µm (robot frame {:.3} µm); {seconds:.1} s",
                matched.map_or(f64::NAN, |m| m.1),
                outcome.map_or("unknown", outcome_name),
                stat(&image_stats, "mean"),
                stat(&error_stats, "mean")
            ),
        }
        traces.push(error_trace);
        per_cell.push(json!({
            "cell": cell,
            "true_cell": truth_id,
            "mask_iou": matched.map(|m| m.1),
            "outcome": outcome.map(outcome_name),
            "completed": failure.is_none(),
            "lifted": lifted,
            "path_length_um": cut.length_um,
            "reference_steps": lap,
            "plane_offset_um": found.map(|z| z - plane_z),
            "true_depth_um": signed_stats_json(&true_depths),
            "odometry_gated_frames": gated_frames,
            "tracker_restarts_on_odometry": odometry_restarts,
            "path_error_um": image_stats,
            "robot_frame_path_error_um": error_stats,
            "time_s": seconds,
        }));
        let reason = match (failure, lift) {
            (Some(f), Some(l)) if !lifted => Some(format!("{f}; {l}")),
            (f, l) => f.or(l),
        };
        if let Some(reason) = reason {
            abort = Some(Abort { cell, reason, lifted });
            break;
        }
    }
    trace
        .flush()
        .with_context(|| format!("cannot write {}", trace_path.display()))?;
    let _ = rig.arm.send(Command::Stop);

    // Evaluation output (simulator ground truth): the grooves cut, and the plan.
    let coverage = rig.truth.groove_coverage();
    let grooves = Frame::from_pixels(
        width,
        height,
        mm_core::Pixels::Gray8(
            coverage
                .iter()
                .map(|&c| (255.0 * c.clamp(0.0, 1.0)).round() as u8)
                .collect(),
        ),
    )?;
    write_png(&grooves, &args.out.join("truth_grooves.png"))?;
    let truth_labels_image = LabelImage::from_vec(width, height, truth_labels.clone())?;
    write_labels_png(&truth_labels_image, &args.out.join("truth_labels.png"))?;
    let plan_path = args.out.join("plan.json");
    fs::write(&plan_path, serde_json::to_string_pretty(&the_plan)?)
        .with_context(|| format!("cannot write {}", plan_path.display()))?;

    // 5. Report.
    let intact = per_cell.iter().filter(|c| c["outcome"] == "intact").count();
    let attempted = the_plan.cuts.len();
    let success_rate = if attempted > 0 {
        intact as f64 / attempted as f64
    } else {
        0.0
    };
    let all_errors: Vec<f64> = per_cell
        .iter()
        .filter_map(|c| c["path_error_um"]["mean"].as_f64())
        .collect();
    let report = json!({
        "source": format!("simulator scene {} seed {}", scene.name(), args.seed),
        "um_per_px_nominal": um_per_px,
        "calibration": {
            "method": calibration.method,
            "points": visit.points.len(),
            "points_lost": visit.lost_points,
            "residual_um": stats_json(&calibration.errors_um),
            "frames": calibration_frames,
        },
        "segmentation": if args.masks.is_some() { "--masks" } else { "built-in (cells_40x)" },
        "labels": labels.max_label(),
        "selected": the_plan.selected,
        "refused": the_plan.refused.iter().map(|r| json!({"cell": r.cell, "reason": r.reason.to_string()})).collect::<Vec<_>>(),
        "trial": args.trial.as_ref().map(|t| json!({"figure": t, "size_um": args.trial_size_um})),
        "passed_over": planned.passed_over.iter().map(|(cell, reason)| json!({"cell": cell, "reason": reason})).collect::<Vec<_>>(),
        "cut_depth_um_below_plane": PLANE_ABOVE_SECTION_UM + depth_um,
        "slot": json!({
            "length_um": slot_um,
            "needle_elevation_deg": elevation_deg,
            "shank_axis_px": shank.map(|s| [s.axis.x, s.axis.y]),
            "shank_contrast": shank.map(|s| s.contrast),
            "clearance_um": clearance_um,
        }),
        "speed_um_per_s": path_speed,
        "controller": args.controller,
        "servo_gain_per_s": (controller == Controller::PServo).then_some(args.gain_per_s),
        "horizon": args.horizon,
        "cells": per_cell,
        "intact": intact,
        "attempted": attempted,
        "success_rate": success_rate,
        "success_rate_of_selected": if the_plan.selected.is_empty() { 0.0 } else { intact as f64 / the_plan.selected.len() as f64 },
        "mean_of_path_error_means_um": if all_errors.is_empty() { None } else { Some(all_errors.iter().sum::<f64>() / all_errors.len() as f64) },
        "aborted": abort.as_ref().map(|a| json!({"cell": a.cell, "reason": a.reason, "tool_lifted": a.lifted})),
        "frames": rig.frames,
        "frames_lost": rig.lost,
        "tip_found_again": recoveries,
        "truth_final_tip_above_section_um": rig.truth.last_frame_tip().map(|t| t.tip_stage_um.z - thickness),
        "notes": "outcome: simulator ground truth (intact = freed and undamaged) of the true cell covering most of the segmented cell; path_error_um: the true tip in the image (mid-exposure) to the planned pixel polyline times the nominal pixel size, over the following frames (control and calibration error together); robot_frame_path_error_um: the true tip in the robot frame to the planned robot-frame polyline; success_rate: intact / cut, success_rate_of_selected: intact / selected (refused cells count as failures); time_s: simulated time from leaving for the cut to the end of the lift",
    });
    let report_path = args.out.join("report.json");
    fs::write(&report_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", report_path.display()))?;
    dissect_report::write(&args.out, &report, &section, &coverage, &the_plan, &traces)?;
    if args.trial.is_none() {
        eprint!("{intact} of {attempted} cells intact; ");
    }
    eprintln!(
        "wrote report.json, report.html, trace.csv to {}",
        args.out.display()
    );
    if let Some(a) = abort {
        bail!(
            "the run ended early at cell {} ({}; report.json written): {}",
            a.cell,
            if a.lifted {
                "motion stopped, tool lifted"
            } else {
                "the tool could not be lifted"
            },
            a.reason
        );
    }
    Ok(())
}
