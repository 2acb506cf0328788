//! One cell's cut: transit above the section (finding a tip lost on the way), the focal sweep
//! for the section's height there, the background pass at the cutting focus, lowering, one lap
//! (`cut`), lifting.

use mm_calib::Calibration;
use mm_core::{Point3, Px, Um, Vector2};
use mm_plan::RobotCut;
use mm_rig::{Camera, Command, Focus, Manipulator};
use mm_vision::tracker::TrackState;

use super::approach::{learn_at_cutting_focus, move_z, tip_focal_height, Pass};
use super::cut::{self, Lap};
use super::{
    tilt_allowance_um, DissectConfig, DissectReport, FOCUS_SEARCH_ABOVE_UM,
    FOCUS_SWEEP_LOWEST_ABOVE_SECTION_UM, FOCUS_SWEEP_MARGIN_UM, SETTLE_FRAMES, TRANSIT_LIFT_UM,
};
use crate::event::{AbortCause, Phase};
use crate::follow::FollowStep;
use crate::moves::SEEK_SQUARE_SHARE_OF_VIEW;
use crate::run::{Abort, Run};

/// What every cut shares.
pub(super) struct CellGeometry {
    pub(super) start: Point3<Um>,
    pub(super) plane_focal_z: f64,
    pub(super) cut_focal_z: f64,
    pub(super) depth_um: f64,
    pub(super) um_per_px: f64,
    pub(super) across_shank_um: Vector2<Um>,
    pub(super) shank_axis: Option<Vector2<Px>>,
    pub(super) view_min_um: f64,
}

/// How a cut ended once its lap began.
pub(super) struct CutEnd {
    pub(super) lap: Lap,
    pub(super) plane_offset_um: Option<f64>,
    /// Why the run must stop after this cell (the lap or the lift failed).
    pub(super) failure: Option<Abort>,
}

/// One cell: transit, focal sweep, background pass, lowering, the lap, lifting. An error
/// before the lap is returned (nothing was cut); from the lap on, the cell's figures come back
/// with the failure.
#[allow(clippy::too_many_arguments)]
pub(super) fn cut_cell<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &DissectConfig,
    g: &CellGeometry,
    cut_px: &mm_plan::CellPath,
    cut: &RobotCut,
    calibration: &Calibration,
    odometry_bias: &mut Vector2<Um>,
    report: &mut DissectReport,
) -> Result<CutEnd, Abort> {
    let plane_z = g.start.z;
    // Transit well above the plane: the robot's xy plane is tilted against the slide, so over
    // tens of µm a move at the plane's height could dip into the section. A tip lost on the
    // way (out of the section) is found again by the motion cue, once.
    run.set_phase(Phase::Transit);
    let here_xy = run.position()?.xy();
    let tilt_here_um = tilt_allowance_um(g.start.xy(), here_xy);
    let tilt_um = tilt_allowance_um(g.start.xy(), cut.start);
    let transit_z = plane_z + TRANSIT_LIFT_UM + tilt_here_um.max(tilt_um);
    let transit_focal_z = g.plane_focal_z + (transit_z - plane_z);
    let approach_z = plane_z + FOCUS_SEARCH_ABOVE_UM + tilt_um;
    let mut plan = run.safe_exit_plan();
    plan.clear_z_um = Some(transit_z);
    run.set_safe_exit(plan);
    for attempt in 0..2 {
        let here = run.position()?;
        // Where the focal plane is (it followed the tool, from the last cut's own plane height).
        let focal_here = run.focus_z()?;
        let leg = (|| {
            move_z(run, here.xy(), here.z, transit_z, Some(focal_here))?;
            run.move_to(Point3::new(cut.start.x, cut.start.y, transit_z))?;
            run.set_phase(Phase::Approach);
            move_z(run, cut.start, transit_z, approach_z, Some(transit_focal_z))
        })();
        match leg {
            Ok(()) => break,
            Err(e) if e.cause == AbortCause::LostTip && attempt == 0 => {
                run.send(Command::Stop)?;
                run.warn(format!(
                    "cell {}: {}; lifting and finding the tip again",
                    cut.cell, e.message
                ));
                run.set_phase(Phase::Seek);
                let here = run.position()?;
                let focal_here = run.focus_z()?;
                if here.z < transit_z {
                    // The tracker is lost: the lift is blind, at the focus drive's pace.
                    let _ = move_z(run, here.xy(), here.z, transit_z, Some(focal_here));
                }
                run.reset_follower();
                let above = Point3::new(here.x, here.y, transit_z.max(here.z));
                run.seek(above, SEEK_SQUARE_SHARE_OF_VIEW * g.view_min_um)?;
                report.tip_found_again += 1;
                run.set_phase(Phase::Transit);
            }
            Err(e) => return Err(e),
        }
    }
    // The height of the calibration plane here (the mount's tilt): with the tool held above,
    // sweep the focal plane down past the apex; its focal height says how far above the
    // section the apex is here.
    run.set_phase(Phase::FocusSweep);
    let approach_focal_z = g.plane_focal_z + (approach_z - plane_z);
    let mut tip_here = None;
    for _ in 0..3 {
        if let FollowStep::Tracked(u) = run.step()? {
            tip_here = (u.state != TrackState::Lost).then(|| u.measured.unwrap_or(u.filtered));
        }
    }
    let lowest_focal_z =
        g.plane_focal_z - config.plane_above_section_um + FOCUS_SWEEP_LOWEST_ABOVE_SECTION_UM;
    let found = match (g.shank_axis, tip_here) {
        (Some(axis), Some(tip)) => tip_focal_height(
            run,
            tip,
            axis,
            g.um_per_px,
            approach_focal_z + tilt_um + FOCUS_SWEEP_MARGIN_UM,
            lowest_focal_z,
        )?,
        _ => None,
    };
    // Back to following the tip in focus, then down to the plane's height here.
    let tip_focal = found.unwrap_or(approach_focal_z);
    run.move_focus_to(tip_focal)?;
    for _ in 0..SETTLE_FRAMES {
        run.step()?;
    }
    if found.is_none() {
        run.warn(format!(
            "cell {}: the tip did not come into focus in the sweep; cutting from the calibration plane",
            cut.cell
        ));
    }
    let cell_plane_z = approach_z - (tip_focal - g.plane_focal_z);
    let cut_z = cell_plane_z - (config.plane_above_section_um + g.depth_um);
    run.info(format!(
        "cell {}: the plane lies {:+.2} µm from the calibration start's here; lowering to {cut_z:.2} µm",
        cut.cell,
        cell_plane_z - plane_z
    ));
    run.set_phase(Phase::Approach);
    move_z(run, cut.start, approach_z, cell_plane_z, Some(tip_focal))?;
    // The background at the cutting focus, then down with the focal plane already there.
    run.set_phase(Phase::Background);
    let pass = Pass {
        centre: Point3::new(cut.start.x, cut.start.y, cell_plane_z),
        across: g.across_shank_um,
        arrival: cut.start - here_xy,
        cutting_focal_z: g.cut_focal_z,
    };
    let tip_before = learn_at_cutting_focus(run, &pass)?;
    run.set_phase(Phase::Lowering);
    // The section's height here against the calibration start's (what the sweep found).
    let plane_offset_um = found.map(|_| cell_plane_z - plane_z);
    let lowered = move_z(run, cut.start, cell_plane_z, cut_z, None);
    if let Err(e) = lowered {
        return Ok(CutEnd {
            lap: Lap {
                failure: Some(e.clone()),
                ..Lap::default()
            },
            plane_offset_um,
            failure: Some(e),
        });
    }
    // The tool is sharp now: its template is cut again at the same tip.
    for _ in 0..SETTLE_FRAMES {
        run.step()?;
    }
    let time = run.frame.info.timestamp;
    run.restart_tracker_at(tip_before, time);
    run.set_phase(Phase::Cutting);
    let lap = cut::follow_lap(run, config, cut, cut_px, calibration, odometry_bias, g.um_per_px)?;
    if let Some(failure) = lap.failure.clone() {
        return Ok(CutEnd {
            lap,
            plane_offset_um,
            failure: Some(failure),
        });
    }
    // Stop and lift; the lift moves the focal plane: back to the background of every plane.
    run.set_phase(Phase::Lifting);
    let lifted = (|| {
        run.send(Command::Stop)?;
        let mut tip_stopped = None;
        for _ in 0..3 {
            if let FollowStep::Tracked(u) = run.step()? {
                tip_stopped = u.measured;
            }
        }
        if let Some(tip) = tip_stopped {
            let time = run.frame.info.timestamp;
            run.restore_background(tip, time);
        }
        let here = run.position()?;
        move_z(run, here.xy(), cut_z, cell_plane_z, Some(g.cut_focal_z))
    })();
    Ok(CutEnd {
        lap,
        plane_offset_um,
        failure: lifted.err(),
    })
}
