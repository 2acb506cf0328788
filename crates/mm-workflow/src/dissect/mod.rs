//! `dissect`: autonomous single-cell dissection (the dissection paper): find and calibrate the
//! tip, segment the section, plan cuts around cells, and follow each path under MPC with the
//! tip inside the section.
//!
//! ## Steps
//! 1. The tip starts in focus just above the section ([`DissectConfig::plane_above_section_um`]).
//! 2. Calibration ([`crate::calibrate::affine_calibration`]): seek with the motion cue, visit the
//!    4x4 rectangle, one affine map → `robot_from_image`.
//! 3. At rest, the shank's direction is measured in the darkening image; with the focal plane
//!    mid-section, one frame is segmented (or the given masks are used), relabelled and planned
//!    (`plan`): each cell around its mask swept by the slot the tilted needle ploughs behind its
//!    apex, a refused automatic pick giving way to the next candidate. A trial plans the
//!    paper's 50 µm rectangle or circle instead.
//! 4. Per cut: transit above the plane (plus the mount-tilt allowance), find the plane's height
//!    there with a focal sweep, learn the tracker's background at the cutting focus, lower
//!    into the section, follow the path once round ([`cut`]), lift.
//!
//! ## Cutting depth
//! The needle, tilted to the slide, ploughs a slot from its apex back along its axis for
//! `depth / tan(elevation)`; a deep cut reaches into the cell on the side the needle points
//! to. The default is 1.5 µm below the section's top (at most 60 % of it), a 2.1 µm slot at
//! 35°. The robot's z axis is tilted against the stage by up to [`MAX_MOUNT_TILT_DEG`], so the
//! section's height at a cell differs from the calibration start's by up to `tan 2° · d`:
//! before each cut the focal sweep measures it ([`approach::tip_focal_height`]), and every
//! height away from the start (transits, approaches, the sweep's start) carries that
//! allowance. The focal plane follows the tip down and back up, so the tracker sees the tip in
//! focus while it cuts.
//!
//! ## Safety
//! Every way the run ends early (a lost tip, a fault, a controller error, a stop request, an
//! observer that failed) goes through the run's one safe exit: Stop, then straight up to the
//! transit height of the current cut. Results per seed and the history of these choices are in
//! `docs/dissect.md`.
//!
//! ## Path error
//! `path_error_um`, per cut over the following frames: the true tip in the image (ground
//! truth, mid-exposure) to the planned pixel polyline, times the nominal pixel size: what the
//! cell sees, control and calibration error together. `robot_frame_path_error_um` is the true
//! tip in the robot frame against the robot-frame polyline; it runs 0.1–0.4 µm higher because
//! the calibration pairs the image with the robot's *reported* position after an approach from
//! −x, −y (backlash taken up one way), and the 2-D map was fitted at the calibration plane, not
//! at the cutting depth. It is reported, not used for judging.

pub mod approach;
mod cell;
pub mod config;
pub mod cut;
pub mod plan;
pub mod report;

use mm_calib::{Calibration, ErrorStats};
use mm_core::{LabelImage, Point2, Point3, Px, Um, Vector2};
use mm_plan::PlanParams;
use mm_rig::{Camera, Command, Focus, Manipulator};
use mm_vision::segment::{segment, SegmentParams};
use mm_vision::tool_axis::{shank_direction, ShankDirection};
use mm_vision::tracker::TrackState;

pub use config::{CellChoice, DissectConfig};
pub use plan::{Trial, MAX_MOUNT_TILT_DEG};
pub use report::{CellReport, DissectReport};

use self::approach::Z_SPEED_UM_PER_S;
use self::cell::{cut_cell, CellGeometry, CutEnd};
use self::plan::{
    automatic_candidates, plan_cuts, started_across_shank, trial_plan, CutGeometry, PlannedCuts,
    MIN_TURN_RADIUS_UM, NEEDLE_WIDTH_UM,
};
use self::report::{CalibrationSummary, LoopTime, Refusal, SlotSummary, NOTES};
use crate::calibrate::{affine_calibration, AffineCalibrationParams};
use crate::config::ConfigError;
use crate::event::{Ending, Event, Phase, PlannedPath, ProgressUnit};
use crate::follow::{DetectorKind, FollowStep, FollowerSpec};
use crate::hooks::CellOutcome;
use crate::run::{Abort, Run, SafeExitPlan};

/// Calibration as `calibrate`'s defaults.
const CALIBRATION: AffineCalibrationParams = AffineCalibrationParams {
    step_um: 50.0,
    settle_frames: SETTLE_FRAMES,
    average_frames: 5,
    approach_um: 5.0,
};
/// Frames at rest before measuring.
pub(crate) const SETTLE_FRAMES: u32 = 15;
/// The shank is looked for between these distances from the tip, µm, and must stand out by
/// this many grey levels of darkening.
const SHANK_FROM_UM: f64 = 1.0;
const SHANK_TO_UM: f64 = 6.0;
const SHANK_MIN_CONTRAST: f64 = 10.0;
/// Before each cut the tool comes down to this far above the calibration plane plus the
/// tilt allowance, where the focal sweep finds the apex's height, µm.
pub(crate) const FOCUS_SEARCH_ABOVE_UM: f64 = 4.0;
/// The focal sweep starts this far above the highest the apex can be (the approach height
/// plus the allowance), µm, and ends this far above the section's top (the section's own
/// texture sharpens below).
pub(crate) const FOCUS_SWEEP_MARGIN_UM: f64 = 1.5;
pub(crate) const FOCUS_SWEEP_LOWEST_ABOVE_SECTION_UM: f64 = 0.5;
/// Moves between cuts this far above the calibration plane plus the allowance at the farther
/// end of the move, µm.
pub(crate) const TRANSIT_LIFT_UM: f64 = 5.0;
/// The safe exit lifts at least this far, µm.
const SAFE_EXIT_MIN_LIFT_UM: f64 = 1.0;

/// How far the section's height can differ between `from` and `to` (robot frame) through the
/// mount's tilt, µm.
pub(crate) fn tilt_allowance_um(from: Point2<Um>, to: Point2<Um>) -> f64 {
    MAX_MOUNT_TILT_DEG.to_radians().tan() * from.distance(&to)
}

/// The true cell (ground-truth label) covering most of segmented cell `cell`'s pixels, and the
/// intersection over union of the two masks (evaluation only).
fn true_cell(labels: &LabelImage, truth: &LabelImage, cell: u32) -> Option<(u32, f64)> {
    let mut counts = std::collections::BTreeMap::<u32, usize>::new();
    for (&l, &t) in labels.as_slice().iter().zip(truth.as_slice()) {
        if l == cell && t != 0 {
            *counts.entry(t).or_default() += 1;
        }
    }
    let (id, overlap) = counts.into_iter().max_by_key(|&(_, c)| c)?;
    let union = labels
        .as_slice()
        .iter()
        .zip(truth.as_slice())
        .filter(|&(&l, &t)| l == cell || t == id)
        .count();
    Some((id, overlap as f64 / union.max(1) as f64))
}

/// Runs `dissect` on the rig; `masks` replaces the built-in segmentation.
pub fn run_dissect<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &DissectConfig,
    masks: Option<LabelImage>,
) -> Result<DissectReport, ConfigError> {
    config.validate(masks.is_some())?;
    if let Some(m) = &masks {
        let format = run.rig().camera().format();
        if (m.width(), m.height()) != (format.width, format.height) {
            return Err(ConfigError::new(
                "masks",
                format!(
                    "the label image is {}x{} but the camera delivers {}x{}",
                    m.width(),
                    m.height(),
                    format.width,
                    format.height
                ),
            ));
        }
    }
    let mut report = DissectReport {
        source: run.rig().info().source.clone(),
        config: config.clone(),
        um_per_px_nominal: run.rig().info().um_per_px,
        calibration: None,
        segmentation: if masks.is_some() {
            "given masks"
        } else if config.trial.is_some() {
            "none (trial figure)"
        } else {
            "built-in (cells_40x)"
        },
        labels: 0,
        selected: Vec::new(),
        refused: Vec::new(),
        passed_over: Vec::new(),
        cut_depth_um_below_plane: Some(config.plane_above_section_um + config.depth()),
        slot: None,
        controller: config.controller,
        cells: Vec::new(),
        intact: 0,
        attempted: 0,
        success_rate: 0.0,
        success_rate_of_selected: 0.0,
        mean_of_path_error_means_um: None,
        frames: 0,
        frames_lost: 0,
        tip_found_again: 0,
        truth_final_tip_above_section_um: None,
        ending: Ending::Completed,
        notes: NOTES,
        section: None,
        label_image: None,
        plan: None,
        error_traces: Vec::new(),
        grooves: None,
        true_labels: None,
        loop_time: None,
        loop_times_us: Vec::new(),
    };
    let result = body(run, config, masks, &mut report);
    report.ending = run.finish(result);
    conclude(run, &mut report);
    Ok(report)
}

/// Fills in what the report says after the run: outcomes not yet judged (a cut that ended
/// early is judged after the safe exit), the totals and the ground truth's final figures.
fn conclude<C: Camera, M: Manipulator, F: Focus>(run: &mut Run<'_, C, M, F>, report: &mut DissectReport) {
    if let Some(evaluator) = run.evaluator() {
        for cell in report.cells.iter_mut().filter(|c| c.outcome.is_none()) {
            cell.outcome = cell
                .true_cell
                .and_then(|id| evaluator.cell_outcome(id))
                .map(|o| o.name().to_owned());
        }
        report.grooves = evaluator.groove_coverage();
    }
    report.truth_final_tip_above_section_um = run.true_tip().and_then(|t| t.above_specimen_um);
    report.frames = run.frames();
    report.frames_lost = run.frames_lost();
    report.intact = report
        .cells
        .iter()
        .filter(|c| c.outcome.as_deref() == Some(CellOutcome::Intact.name()))
        .count();
    report.attempted = report.plan.as_ref().map_or(0, |p| p.cuts.len());
    report.success_rate = if report.attempted > 0 {
        report.intact as f64 / report.attempted as f64
    } else {
        0.0
    };
    report.success_rate_of_selected = if report.selected.is_empty() {
        0.0
    } else {
        report.intact as f64 / report.selected.len() as f64
    };
    let means: Vec<f64> = report
        .cells
        .iter()
        .filter_map(|c| c.path_error_um.map(|s| s.mean))
        .collect();
    report.mean_of_path_error_means_um =
        (!means.is_empty()).then(|| means.iter().sum::<f64>() / means.len() as f64);
    report.loop_time = LoopTime::of(&report.loop_times_us);
}

/// What the planning step made of the section.
struct Planned {
    cuts: PlannedCuts,
    shank: Option<ShankDirection>,
}

fn body<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &DissectConfig,
    masks: Option<LabelImage>,
    report: &mut DissectReport,
) -> Result<(), Abort> {
    let Some(um_per_px) = run.rig().info().um_per_px else {
        return Err(Abort::failed("the rig's pixel size is unknown"));
    };
    let elevation_deg = run.rig().info().tool_elevation_deg.unwrap_or(35.0);
    let thickness = config.section_thickness_um;
    let depth_um = config.depth();
    let plane_focal_z = run.focus_z()?;
    let start = run.position()?;
    let plane_z = start.z;
    run.set_safe_exit(SafeExitPlan {
        clear_z_um: Some(plane_z + TRANSIT_LIFT_UM),
        min_lift_um: SAFE_EXIT_MIN_LIFT_UM,
        lift_speed_um_per_s: Z_SPEED_UM_PER_S,
    });

    // 1–2. Find the tip and calibrate.
    let tool = run.rig().info().tool;
    run.start_follower(
        FollowerSpec {
            detector: DetectorKind::MotionCue,
            tool,
            um_per_px: Some(um_per_px),
            keep_first_template: false,
        },
        None,
    )?;
    let (calibration, visit) = affine_calibration(run, start, CALIBRATION)?;
    report.calibration = Some(CalibrationSummary {
        method: calibration.method.clone(),
        points: visit.points.len(),
        points_lost: visit.lost_points,
        residual_um: ErrorStats::from_errors(&calibration.errors_um).ok(),
        frames: 0,
    });

    // 3. Segment the first frame at rest, plan.
    run.set_phase(Phase::Segment);
    run.move_to(start)?;
    let mut tip_at_rest = None;
    for _ in 0..SETTLE_FRAMES {
        if let FollowStep::Tracked(u) = run.step()? {
            tip_at_rest = (u.state != TrackState::Lost).then(|| u.measured.unwrap_or(u.filtered));
        }
    }
    // Which way the shank runs from the apex, measured now while the tool is at rest and the
    // darkening image shows it clearly (the slot lies that way).
    let shank = match (tip_at_rest, run.follower().and_then(|f| f.evidence())) {
        (Some(tip), Some(evidence)) => shank_direction(
            &evidence,
            tip,
            SHANK_FROM_UM / um_per_px,
            SHANK_TO_UM / um_per_px,
            SHANK_MIN_CONTRAST,
        )?,
        _ => None,
    };
    if let Some(c) = report.calibration.as_mut() {
        c.frames = run.frames();
    }
    // The section is sharp with the focal plane inside it (the calibration plane is above
    // it): focus mid-section for one frame (to segment it, and for the report), focus back.
    let section_focal_z = plane_focal_z - config.plane_above_section_um - 0.5 * thickness;
    run.move_focus_to(section_focal_z)?;
    run.step()?;
    let section = run.frame.clone();
    run.move_focus_to(plane_focal_z)?;
    for _ in 0..SETTLE_FRAMES {
        run.step()?;
    }
    let labels = match (masks, config.trial) {
        (Some(l), _) => l.relabelled_sequential(),
        (None, Some(_)) => LabelImage::zeros(section.width(), section.height())?,
        (None, None) => segment(&section, &SegmentParams::cells_40x())
            .map_err(|e| Abort::failed(format!("segmenting the first frame: {e}")))?
            .relabelled_sequential(),
    };
    report.labels = labels.max_label();
    run.set_phase(Phase::Plan);
    let planned = plan_section(run, config, &labels, &calibration, start, shank, elevation_deg)?;
    let the_plan = planned.cuts.plan.clone();
    report.selected = the_plan.selected.clone();
    report.refused = the_plan
        .refused
        .iter()
        .map(|r| Refusal {
            cell: r.cell,
            reason: r.reason.to_string(),
        })
        .collect();
    report.passed_over = planned
        .cuts
        .passed_over
        .iter()
        .map(|(cell, reason)| Refusal {
            cell: *cell,
            reason: reason.clone(),
        })
        .collect();
    report.slot = Some(SlotSummary {
        length_um: planned.cuts.slot_um,
        needle_elevation_deg: elevation_deg,
        shank_axis_px: planned.shank.map(|s| [s.axis.x, s.axis.y]),
        shank_contrast: planned.shank.map(|s| s.contrast),
        clearance_um: planned.cuts.clearance_um,
    });
    let robot_from_image = calibration.robot_from_image;
    let robot = the_plan.to_robot(&robot_from_image);
    run.emit(Event::Planned {
        paths: the_plan
            .cuts
            .iter()
            .map(|c| PlannedPath {
                cell: c.cell,
                points_px: c.points.clone(),
            })
            .collect(),
        refused: report
            .refused
            .iter()
            .map(|r| (r.cell, r.reason.clone()))
            .collect(),
    });
    run.info(format!(
        "planned {} of {} cells ({} refused)",
        the_plan.cuts.len(),
        the_plan.selected.len(),
        the_plan.refused.len()
    ));
    let truth_labels = run.evaluator().and_then(|e| e.labels());
    report.section = Some(section);
    report.label_image = Some(labels.clone());
    report.true_labels = truth_labels.clone();
    report.plan = Some(the_plan.clone());
    report.attempted = the_plan.cuts.len();

    // 4. Cut.
    let geometry = CellGeometry {
        start,
        plane_focal_z,
        cut_focal_z: plane_focal_z - (config.plane_above_section_um + depth_um),
        depth_um,
        um_per_px,
        across_shank_um: planned
            .shank
            .and_then(|s| {
                robot_from_image
                    .transform_vector(Vector2::<Px>::new(-s.axis.y, s.axis.x))
                    .normalized()
            })
            .unwrap_or(Vector2::new(1.0, 0.0)),
        shank_axis: planned.shank.map(|s| s.axis),
        view_min_um: {
            let format = run.rig().camera().format();
            um_per_px * f64::from(format.width.min(format.height))
        },
    };
    // The running offset between the tracked tip and the manipulator's own position: zero
    // where the calibration was fitted, learnt while they agree, kept from cut to cut.
    let mut odometry_bias = Vector2::<Um>::zero();
    let count = the_plan.cuts.len();
    run.progress(0, count as u64, ProgressUnit::Cells);
    for (index, (cut_px, cut)) in the_plan.cuts.iter().zip(&robot.cuts).enumerate() {
        run.emit(Event::CellStarted {
            cell: cut.cell,
            index,
            count,
        });
        let matched = truth_labels
            .as_ref()
            .and_then(|t| true_cell(&labels, t, cut.cell));
        let t0 = run.frame.info.timestamp;
        let outcome = cut_cell(
            run,
            config,
            &geometry,
            cut_px,
            cut,
            &calibration,
            &mut odometry_bias,
            report,
        );
        let (lap, plane_offset, failure) = match outcome {
            Ok(CutEnd {
                lap,
                plane_offset_um,
                failure,
            }) => (lap, plane_offset_um, failure),
            // Before the lap: no cell entry (as before lowering nothing was cut).
            Err(e) => return Err(e),
        };
        let completed = lap.failure.is_none();
        let judged = failure.is_none();
        let outcome = if judged {
            matched
                .and_then(|(id, _)| run.evaluator().and_then(|e| e.cell_outcome(id)))
                .map(|o| o.name().to_owned())
        } else {
            None
        };
        let cell_report = CellReport {
            cell: cut.cell,
            true_cell: matched.map(|m| m.0),
            mask_iou: matched.map(|m| m.1),
            outcome,
            completed,
            path_length_um: cut.length_um,
            reference_steps: lap.steps,
            plane_offset_um: plane_offset,
            true_depth_um: lap.true_depth(),
            odometry_gated_frames: lap.gated_frames,
            tracker_restarts_on_odometry: lap.odometry_restarts,
            path_error_um: lap.path_error(),
            robot_frame_path_error_um: lap.robot_frame_path_error(),
            loop_time: lap.loop_time(),
            time_s: run.frame.info.timestamp.saturating_since(t0).as_secs_f64(),
        };
        run.emit(Event::CellFinished {
            cell: cut.cell,
            completed,
            outcome: cell_report.outcome.clone(),
            path_error_mean_um: cell_report.path_error_um.map(|s| s.mean),
        });
        report.loop_times_us.extend_from_slice(&lap.loop_times_us);
        report.cells.push(cell_report);
        report.error_traces.push(lap.trace);
        run.progress(index as u64 + 1, count as u64, ProgressUnit::Cells);
        if let Some(f) = failure {
            return Err(f);
        }
    }
    run.send(Command::Stop)
}

/// Plans the cells (or the trial figure) of `labels`.
#[allow(clippy::too_many_arguments)]
fn plan_section<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &DissectConfig,
    labels: &LabelImage,
    calibration: &Calibration,
    start: Point3<Um>,
    shank: Option<ShankDirection>,
    elevation_deg: f64,
) -> Result<Planned, Abort> {
    let plan_um_per_px = calibration.measured_um_per_px();
    let params = PlanParams::for_needle(
        NEEDLE_WIDTH_UM / plan_um_per_px,
        config.clearance_um / plan_um_per_px,
        MIN_TURN_RADIUS_UM / plan_um_per_px,
    );
    params
        .validate()
        .map_err(|e| Abort::failed(format!("planning parameters: {e}")))?;
    // Order the cuts from where the calibrated map puts the tool now.
    let tip_px = Some(calibration.image_from_robot * start.xy());
    let mut notes = Vec::new();
    let planned = match config.trial {
        Some(t) => PlannedCuts {
            plan: trial_plan(
                t,
                config.trial_size_um,
                start.xy(),
                &calibration.image_from_robot,
                &params,
                (labels.width(), labels.height()),
                tip_px,
            )?,
            slot_um: 0.0,
            clearance_um: config.clearance_um,
            passed_over: Vec::new(),
            notes: Vec::new(),
        },
        None => {
            let (cells, automatic) = match &config.cells {
                CellChoice::Labels(ids) => (ids.clone(), false),
                CellChoice::Separated => (automatic_candidates(labels, &params, &mut notes)?, true),
            };
            if cells.is_empty() {
                return Err(Abort::failed(format!(
                    "no well-separated cell in the segmentation ({} labels); nothing to cut",
                    labels.max_label()
                )));
            }
            let geometry = CutGeometry {
                um_per_px: plan_um_per_px,
                depth_um: config.depth(),
                clearance_um: config.clearance_um,
                elevation_deg,
            };
            plan_cuts(
                labels,
                cells,
                config.max_cells,
                automatic,
                &geometry,
                shank.as_ref(),
                tip_px,
            )?
        }
    };
    for note in notes.iter().chain(&planned.notes) {
        run.warn(note.clone());
    }
    // A trial lap starts where it runs across the shank (the needle does not come back along
    // its own first groove); cells keep the topmost start (`docs/dissect.md` says why).
    let plan = match shank {
        Some(s) if config.trial.is_some() => started_across_shank(planned.plan, s.axis),
        _ => planned.plan,
    };
    Ok(Planned {
        cuts: PlannedCuts { plan, ..planned },
        shank,
    })
}
