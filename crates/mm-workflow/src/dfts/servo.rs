//! DFTS step 4: tracking with depth compensation while the visual servo follows the path.

use mm_calib::{Calibration, PixelScale};
use mm_control::{DepthCompensationParams, DepthCompensator, DepthMethod, MpcParams};
use mm_core::{Clock, Point2, Point3, Px, RealClock, Um, Vector2, Vector3};
use mm_rig::{Camera, Command, Focus, Manipulator, MotionLimits, Workspace};
use mm_vision::tracker::TrackState;

use super::path::{
    across_line, distance_to_line, sample_legs, segment_name, DftsPath, Leg, RefSample, Timing,
};
use super::report::{DftsReport, DrawnSegment, GuardedBox, ServoSetup};
use super::{template_margin_px, DepthCompensation, DftsConfig, LIFT_SPEED_UM_PER_S};
use crate::event::{AbortCause, DeviceRole, Event, Phase, ProgressUnit, TipState};
use crate::follow::FollowStep;
use crate::run::{Abort, Run};
use crate::servo::Servo;
use crate::trace::{DftsRow, DftsStage, SegmentId, TraceRow};

/// Frames settled, then averaged, for the tip at rest before the servo (the origin of µm
/// paths).
const SETTLE_FRAMES: u32 = 10;
const TIP_AVERAGE_FRAMES: u32 = 5;
/// Reference: acceleration, µm/s²; dwell at each leg's end, frames; transit speed over path
/// speed; legs shorter than this (µm) are skipped.
const REFERENCE_ACCEL_UM_PER_S2: f64 = 200.0;
const DWELL_FRAMES: usize = 15;
pub(super) const TRANSIT_SPEED_OVER_SPEED: f64 = 4.0;
const MIN_TRANSIT_UM: f64 = 1.0;
/// The servo's speed limit as a multiple of the fastest leg's speed.
const U_MAX_OVER_SPEED: f64 = 2.0;
/// MPC input-increment weight ρ, s² (as `dissect`).
const MPC_RHO: f64 = 0.05;
/// The servo's guarded box: the path's bounding box grown by this, µm.
const SERVO_MARGIN_UM: f64 = 50.0;
/// z follows the depth compensator's target with this gain (1/s) up to this speed (µm/s),
/// ignoring differences below this share of the depth of field (motor steps). Slowly: the
/// robot's z axis is tilted up to 2° against the optical axis, so a z step also moves the tip
/// in the image; at 100 µm/s a 20 µm step shifts it by ≤ 3.5 µm/s, which the servo follows.
const Z_GAIN_PER_S: f64 = 15.0;
const Z_SPEED_UM_PER_S: f64 = 100.0;
const Z_DEADBAND_DOF: f64 = 0.05;
/// Depth compensation on the 5x rig (`mm-control/tests/depth_compensation_sim.rs`): 0.3 DOF
/// steps judged on means of 8 scores once the step has reached the image, reach 4.5 DOF;
/// dither ±0.3 DOF. The deadband is 0.004 NCC: with the focal plane still, 0.002 let the
/// compensator step on the score's noise, and every step shifts and blurs the tracked tip.
const DEPTH_STEP_DOF: f64 = 0.3;
const DEPTH_DEADBAND: f64 = 0.004;
const DEPTH_AVERAGE: u32 = 8;
const DEPTH_REACH_DOF: f64 = 4.5;
const DEPTH_MIN_SCORE: f64 = 0.5;
/// Frames grabbed at rest after the last segment.
const END_FRAMES: u32 = 5;

/// The trace row of the frame just grabbed, with its ground truth.
fn row_now<C: Camera, M: Manipulator, F: Focus>(
    run: &Run<'_, C, M, F>,
    phase: DftsStage,
    segment: Option<usize>,
    z_offset_um: f64,
) -> DftsRow {
    let truth = run.true_tip();
    let mut row = DftsRow::new(
        run.frame.info.index,
        run.frame.info.timestamp.as_secs_f64(),
        phase,
    );
    row.segment = segment.map(SegmentId);
    row.true_x_px = truth.map(|t| t.image_px.x);
    row.true_y_px = truth.map(|t| t.image_px.y);
    row.true_focus_offset_um = truth.and_then(|t| t.focus_offset_um);
    row.z_offset_um = z_offset_um;
    row
}

fn push(run: &mut Run<'_, impl Camera, impl Manipulator, impl Focus>, report: &mut DftsReport, row: DftsRow) {
    run.emit(Event::Trace(TraceRow::Dfts(row)));
    report.records.push(row);
}

/// A frame of the safe exit: a `stop` or `lift` row (tracing is best effort there).
pub(super) fn exit_row<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    report: &mut DftsReport,
    step: Option<FollowStep>,
    lifting: bool,
) {
    if report.last_servo_frame.is_none() && report.servo.is_some() {
        report.last_servo_frame = Some(run.frame.clone());
    }
    let tracked = match step {
        Some(FollowStep::Tracked(u)) if u.state == TrackState::Tracking => u.measured,
        _ => None,
    };
    let z_offset = report.records.last().map_or(0.0, |r| r.z_offset_um);
    let phase = if lifting { DftsStage::Lift } else { DftsStage::Stop };
    let mut row = row_now(run, phase, None, z_offset);
    row.tracked_x_px = tracked.map(|p| p.x);
    row.tracked_y_px = tracked.map(|p| p.y);
    row.state = if tracked.is_some() {
        TipState::Tracking
    } else {
        TipState::Lost
    };
    push(run, report, row);
}

/// A progress line when a leg ends.
fn leg_progress(
    run: &mut Run<'_, impl Camera, impl Manipulator, impl Focus>,
    report: &DftsReport,
    leg: Option<Leg>,
) {
    let Some(Leg::Segment(i)) = leg else { return };
    let on = || {
        report
            .records
            .iter()
            .filter(move |r| r.segment == Some(SegmentId(i)))
    };
    let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let tracked: Vec<f64> = on().filter_map(|r| r.tracked_to_path_px).collect();
    let frames = tracked.len();
    let truth = mean(on().filter_map(|r| r.tracking_error_px).collect());
    run.info(format!(
        "segment {}: {frames} frames, tracked tip to path mean {:.3} px{}",
        segment_name(i),
        mean(tracked).unwrap_or(f64::NAN),
        truth.map_or(String::new(), |m| format!(
            ", orthogonal tracking error mean {m:.3} px"
        ))
    ));
}

/// Follows the path under the servo (the module docs of `dfts`).
pub(super) fn servo<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &DftsConfig,
    path: &DftsPath,
    calibration: &Calibration,
    z_work: f64,
    report: &mut DftsReport,
) -> Result<(), Abort> {
    let dt_s = run.frame_interval_s();
    let um_per_px = report.um_per_px_nominal;
    let dof_um = report.depth_of_field_um.unwrap_or(f64::NAN);
    // The tip at rest: the origin of a µm path.
    let (mut sum, mut n) = (Vector2::<Px>::zero(), 0u32);
    for i in 0..SETTLE_FRAMES + TIP_AVERAGE_FRAMES {
        if let FollowStep::Tracked(u) = run.step()? {
            if let (Some(m), true) = (u.measured, i >= SETTLE_FRAMES) {
                sum += m.to_vector();
                n += 1;
            }
        }
    }
    if n == 0 {
        return Err(Abort::lost_tip(
            "the tracker lost the tip at rest before the servo started",
        ));
    }
    let tip_px0 = (sum / f64::from(n)).to_point();
    let scale = PixelScale::new(um_per_px)?;
    let vertices_px = path.to_px(tip_px0, scale);
    let (width, height) = (run.frame.width(), run.frame.height());
    path.check_in_view(&vertices_px, width, height, template_margin_px())
        .map_err(|e| Abort::failed(e.to_string()))?;
    let robot_from_image = calibration.robot_from_image;
    let image_from_robot = calibration.image_from_robot;
    let vertices_um: Vec<Point2<Um>> = vertices_px.iter().map(|p| robot_from_image * *p).collect();
    let travel = run.limits().workspace;
    for (i, v) in vertices_um.iter().enumerate() {
        if !travel.contains(Point3::new(v.x, v.y, z_work)) {
            return Err(Abort::failed(format!(
                "vertex {} of the path maps to robot ({:.1}, {:.1}, {:.1}) µm, outside the manipulator's \
                 travel {:?}..{:?}: {}",
                i + 1,
                v.x,
                v.y,
                z_work,
                travel.min,
                travel.max,
                path.source
            )));
        }
    }
    let tip_um0 = robot_from_image * tip_px0;
    let mut legs = Vec::new();
    let mut leg_lines_px = Vec::new();
    if tip_um0.distance(&vertices_um[0]) > MIN_TRANSIT_UM {
        legs.push((tip_um0, vertices_um[0], Leg::Transit));
        leg_lines_px.push((tip_px0, vertices_px[0]));
    }
    for (i, w) in vertices_um.windows(2).enumerate() {
        legs.push((w[0], w[1], Leg::Segment(i)));
        leg_lines_px.push((vertices_px[i], vertices_px[i + 1]));
    }
    report.drawn = vertices_px
        .windows(2)
        .enumerate()
        .map(|(i, w)| DrawnSegment {
            name: segment_name(i),
            from: w[0],
            to: w[1],
            mean_px: None,
        })
        .collect();
    let transit_speed = TRANSIT_SPEED_OVER_SPEED * config.speed_um_per_s;
    let timing = Timing {
        speed_um_per_s: config.speed_um_per_s,
        transit_speed_um_per_s: transit_speed,
        accel_um_per_s2: REFERENCE_ACCEL_UM_PER_S2,
        dt_s,
        dwell_periods: DWELL_FRAMES,
    };
    let reference: Vec<RefSample> = sample_legs(&legs, &timing);
    let line_of = |leg: Leg| match leg {
        Leg::Transit => leg_lines_px[0],
        Leg::Segment(i) => (vertices_px[i], vertices_px[i + 1]),
    };

    // The guarded box around the path for the servo.
    let (mut lo, mut hi) = (tip_um0, tip_um0);
    for v in &vertices_um {
        lo = Point2::new(lo.x.min(v.x), lo.y.min(v.y));
        hi = Point2::new(hi.x.max(v.x), hi.y.max(v.y));
    }
    let reach = if config.depth_compensation == DepthCompensation::None {
        0.0
    } else {
        DEPTH_REACH_DOF * dof_um
    };
    let u_max = U_MAX_OVER_SPEED * transit_speed.max(config.speed_um_per_s);
    let servo_limits = run.restrict_limits(MotionLimits {
        workspace: Workspace {
            min: Point3::new(
                lo.x - SERVO_MARGIN_UM,
                lo.y - SERVO_MARGIN_UM,
                z_work - reach - SERVO_MARGIN_UM,
            ),
            max: Point3::new(
                hi.x + SERVO_MARGIN_UM,
                hi.y + SERVO_MARGIN_UM,
                z_work + reach + config.lift_um + SERVO_MARGIN_UM,
            ),
        },
        max_speed_um_per_s: (2.0 * u_max).max(LIFT_SPEED_UM_PER_S).max(Z_SPEED_UM_PER_S),
    })?;
    let box_um = servo_limits.workspace;
    let mut servo = Servo::new(
        config.controller,
        config.gain_per_s,
        MpcParams {
            horizon: config.horizon,
            dt_s,
            rho: MPC_RHO,
            x_min: box_um.min.xy(),
            x_max: box_um.max.xy(),
            u_max_um_per_s: Vector2::new(u_max, u_max),
        },
    )?;
    let method = match config.depth_compensation {
        DepthCompensation::Step => Some(DepthMethod::Step),
        DepthCompensation::Dither => Some(DepthMethod::Dither {
            amplitude_um: DEPTH_STEP_DOF * dof_um,
        }),
        DepthCompensation::None => None,
    };
    let mut compensator = match method {
        None => None,
        Some(method) => Some(DepthCompensator::new(DepthCompensationParams {
            method,
            step_um: DEPTH_STEP_DOF * dof_um,
            deadband: DEPTH_DEADBAND,
            // The nudge reaches the image after the latency and the z move itself.
            settle_ticks: 1 + (DEPTH_STEP_DOF * dof_um / Z_SPEED_UM_PER_S / dt_s).ceil() as u32,
            average_ticks: DEPTH_AVERAGE,
            max_offset_um: DEPTH_REACH_DOF * dof_um,
            min_score: DEPTH_MIN_SCORE,
        })?),
    };
    run.info(format!(
        "servo ({}): {} segment(s), {} frames of reference{}",
        config.controller.name(),
        vertices_px.len() - 1,
        reference.len(),
        if legs.first().is_some_and(|l| l.2 == Leg::Transit) {
            format!(
                ", starting with a {:.1} px transit to the first vertex",
                tip_px0.distance(&vertices_px[0])
            )
        } else {
            String::new()
        }
    ));
    report.servo = Some(ServoSetup {
        tip_at_start_px: tip_px0,
        vertices_px: vertices_px.clone(),
        vertices_robot_um: vertices_um.clone(),
        working_plane_z_um: z_work,
        reference_frames: reference.len(),
        guarded_box_um: GuardedBox {
            min: box_um.min.to_array(),
            max: box_um.max.to_array(),
            max_speed_um_per_s: servo_limits.max_speed_um_per_s,
        },
    });

    run.set_phase(Phase::Servo);
    let z_deadband = Z_DEADBAND_DOF * dof_um;
    let mut z_offset_um = 0.0;
    let mut pending = Vector2::<Um>::zero();
    let mut window = vec![Point2::<Um>::zero(); config.horizon];
    let last = reference.len() - 1;
    let mut current_leg = None;
    let total = reference.len() as u64;
    let wall = RealClock::new();
    for (k, sample) in reference.iter().enumerate() {
        run.grab()?;
        // The loop time: from the grabbed frame to the command sent.
        let started = wall.now();
        let step = run.follow_latest()?;
        let (from, to) = line_of(sample.leg);
        let stage = if sample.dwell {
            DftsStage::Dwell
        } else if sample.leg == Leg::Transit {
            DftsStage::Transit
        } else {
            DftsStage::Segment
        };
        let segment = match sample.leg {
            Leg::Segment(i) => Some(i),
            Leg::Transit => None,
        };
        let mut row = row_now(run, stage, segment, z_offset_um);
        row.ref_x_um = Some(sample.point.x);
        row.ref_y_um = Some(sample.point.y);
        let ref_px = image_from_robot * sample.point;
        row.ref_x_px = Some(ref_px.x);
        row.ref_y_px = Some(ref_px.y);
        let true_px = row
            .true_x_px
            .zip(row.true_y_px)
            .map(|(x, y)| Point2::<Px>::new(x, y));
        if let Some(t) = true_px {
            row.path_error_px = Some(distance_to_line(t, from, to));
        }
        if current_leg != Some(sample.leg) {
            leg_progress(run, report, current_leg);
            current_leg = Some(sample.leg);
        }
        let update = match step {
            FollowStep::Tracked(u) if u.state == TrackState::Tracking => u,
            other => {
                // No further motion on this frame: the safe exit's Stop comes next.
                let score = match other {
                    FollowStep::Tracked(u) => u.score,
                    FollowStep::Seeking => f64::NAN,
                };
                row.state = TipState::Lost;
                row.score = Some(score).filter(|s| s.is_finite());
                push(run, report, row);
                report.last_servo_frame = Some(run.frame.clone());
                return Err(Abort::lost_tip(format!(
                    "the tracker lost the tip at frame {} (NCC score {score:.3} below {})",
                    run.frame.info.index,
                    mm_vision::tracker::TrackerParams::default().lost_score
                )));
            }
        };
        let tip_px = update.measured.unwrap_or(update.filtered);
        row.tracked_x_px = Some(tip_px.x);
        row.tracked_y_px = Some(tip_px.y);
        row.score = Some(update.score);
        row.tracked_to_path_px = Some(distance_to_line(tip_px, from, to));
        if let Some(t) = true_px {
            row.tracking_error_px = Some(across_line(tip_px - t, from, to));
            row.tracking_error_euclidean_px = Some(tip_px.distance(&t));
        }
        let status = match run.status() {
            Ok(s) => s,
            Err(e) => {
                push(run, report, row);
                report.last_servo_frame = Some(run.frame.clone());
                return Err(e);
            }
        };
        if let Some(fault) = status.fault {
            push(run, report, row);
            report.last_servo_frame = Some(run.frame.clone());
            return Err(Abort {
                cause: AbortCause::DeviceFault {
                    device: DeviceRole::Manipulator,
                    fault,
                },
                message: format!(
                    "the manipulator reported a fault ({fault}) at frame {}",
                    run.frame.info.index
                ),
            });
        }
        if let Some(c) = compensator.as_mut() {
            z_offset_um += c.tell(update.score)?;
        }
        let tip_um = robot_from_image * tip_px;
        let predicted = tip_um + pending * dt_s;
        if servo.needs_window() {
            for (i, w) in window.iter_mut().enumerate() {
                *w = reference[(k + 2 + i).min(last)].point;
            }
        }
        let u = servo.command(predicted, pending, reference[(k + 1).min(last)].point, &window)?;
        let dz = z_work + z_offset_um - status.position.z;
        let u_z = if dz.abs() <= z_deadband {
            0.0
        } else {
            (Z_GAIN_PER_S * dz).clamp(-Z_SPEED_UM_PER_S, Z_SPEED_UM_PER_S)
        };
        let command = Vector3::new(u.x, u.y, u_z);
        row.z_offset_um = z_offset_um;
        row.u_x_um_per_s = Some(command.x);
        row.u_y_um_per_s = Some(command.y);
        row.u_z_um_per_s = Some(command.z);
        let sent = run.send(Command::Velocity {
            velocity_um_per_s: command,
        });
        row.loop_time_us = Some(wall.now().saturating_since(started).as_secs_f64() * 1e6);
        push(run, report, row);
        if let Err(e) = sent {
            report.last_servo_frame = Some(run.frame.clone());
            return Err(e);
        }
        pending = u;
        if k % 60 == 59 {
            run.progress(k as u64 + 1, total, ProgressUnit::Steps);
        }
    }
    leg_progress(run, report, current_leg);
    run.send(Command::Stop)?;
    for _ in 0..END_FRAMES {
        run.step()?;
        let row = row_now(run, DftsStage::End, None, z_offset_um);
        push(run, report, row);
    }
    report.last_servo_frame = Some(run.frame.clone());
    Ok(())
}
