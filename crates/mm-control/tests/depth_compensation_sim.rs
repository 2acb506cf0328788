//! Score-based depth compensation on the simulator (DFTS §III-D): the tip, in focus, is
//! tracked by template (NCC) while it runs back and forth along a line; meanwhile the focal
//! plane drifts (a slide that is not flat, a thermal drift). The compensator nudges the tool's z
//! from the tracker's NCC score alone; ground truth only evaluates.
//!
//! The tracker starts on the motion cue's consensus, as in the DFTS flow. The in-plane path is
//! streamed as one setpoint a frame (x, y from the line, z = start + the compensator's offset).
//!
//! The tracker keeps its first, in-focus template (a re-cut template would follow the blur).
//!
//! Measured (2026-12-15, DFTS 5x scene, depth of field 67 µm, 640×512 at 30 fps, 600 frames;
//! the focal plane ramps up 120 µm = 1.8 DOF and back; corrections of 20 µm on means of 8
//! scores, deadband 0.002; |apex − focal plane|, mean / max, µm):
//!
//! | seed | none | step (DFTS rule) | dither ±20 µm |
//! |---|---|---|---|
//! | 3 | 60.0 / 120.6 | 16.4 / 54.9 | 34.7 / 94.8 |
//! | 5 | 60.3 / 116.6 | 19.0 / 55.0 | 21.1 / 62.5 |
//! | 8 | 60.0 / 120.3 | 23.5 / 89.6 | 24.3 / 75.3 |
//!
//! No frame lost. The limit is the score itself: on this rig the NCC of the in-focus template
//! is 0.99 at focus, 0.988 at 50 µm and 0.98 at 100 µm of defocus, while the path (the
//! background under the template) moves it by ±0.003 from frame to frame, so the score cannot
//! tell focus apart within about one depth of field. Asserted for the step rule: no frame
//! lost, mean ≤ DOF/2, max ≤ 1.5 DOF, and at most half the uncompensated mean.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use mm_control::{DepthCompensationParams, DepthCompensator, DepthMethod};
use mm_core::{Frame, PixelFormat, Point3, Vector3};
use mm_rig::{Camera, Focus, Guarded, Manipulator};
use mm_sim::{Scene, SimConfig, Simulator};
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector};
use mm_vision::tracker::{TrackState, Tracker, TrackerParams};

const FRAMES: u32 = 600;
/// Peak drift of the focal plane, µm.
const DRIFT_UM: f64 = 120.0;
/// The in-plane line: half-length, µm, and speed, µm/s.
const LINE_HALF_UM: f64 = 200.0;
const LINE_SPEED_UM_PER_S: f64 = 150.0;

/// Depth compensation for the 5x rig: 20 µm corrections (0.3 DOF), scores averaged over 8
/// frames, a deadband of 0.002 NCC; the dither swings ±20 µm.
fn params(method: DepthMethod) -> DepthCompensationParams {
    DepthCompensationParams {
        method,
        step_um: 20.0,
        deadband: 0.002,
        settle_ticks: 1,
        average_ticks: 8,
        max_offset_um: 300.0,
        min_score: 0.5,
    }
}

/// The tracker keeps its first (in-focus) template: a re-cut template would follow the blur,
/// and its score would stop measuring focus.
fn tracker_params() -> TrackerParams {
    let defaults = TrackerParams::default();
    TrackerParams {
        refresh_score: defaults.lost_score,
        ..defaults
    }
}

struct Run {
    /// |apex − focal plane| each tracked frame, µm.
    errors_um: Vec<f64>,
    lost: usize,
    dof_um: f64,
}

fn run(seed: u64, method: Option<DepthMethod>) -> Run {
    let mut config = SimConfig::for_scene(Scene::Dfts);
    config.camera.width_px = 640;
    config.camera.height_px = 512;
    let fps = config.camera.fps;
    let sim = Simulator::new(config, seed).unwrap();
    let truth = sim.ground_truth();
    let dof_um = truth.depth_of_field_um();
    let mut camera = sim.camera();
    let device = sim.manipulator();
    let limits = device.limits();
    let mut arm = Guarded::new(device, limits).unwrap();
    let mut focus = sim.focus();
    let focal_start = focus.z_um().unwrap();
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();

    // DFTS: the motion cue first (a short sideways move), then the tracker on its consensus.
    let mut cue = MotionCueDetector::new(MotionCueConfig::default()).unwrap();
    let home = arm.position().unwrap();
    arm.move_by(Vector3::new(LINE_HALF_UM, 0.0, 0.0), LINE_SPEED_UM_PER_S)
        .unwrap();
    let mut tracker = None;
    for _ in 0..200 {
        camera.grab(&mut frame).unwrap();
        if let Some(d) = cue.push_frame(&frame).unwrap().consensus {
            let view = frame.gray8().unwrap();
            tracker = Some(Tracker::start(view, frame.info.timestamp, d.position, tracker_params()).unwrap());
            break;
        }
    }
    let mut tracker = tracker.expect("no motion-cue consensus");
    let mut compensator = DepthCompensator::new(params(method.unwrap_or(DepthMethod::Step))).unwrap();
    let mut run = Run {
        errors_um: Vec::new(),
        lost: 0,
        dof_um,
    };
    let start_x = arm.position().unwrap().x;
    let step_um = LINE_SPEED_UM_PER_S / fps;
    for index in 0..FRAMES {
        // The focal plane: up by DRIFT_UM over the first half, back over the second.
        let phase = f64::from(index) / f64::from(FRAMES);
        let drift = DRIFT_UM * (1.0 - (2.0 * phase - 1.0).abs());
        focus.move_z_to(focal_start + drift).unwrap();
        // Back and forth along x around the home position.
        let travelled = start_x - home.x + step_um * f64::from(index);
        let period = 4.0 * LINE_HALF_UM;
        let s = travelled.rem_euclid(period);
        let x = home.x
            + if s < 2.0 * LINE_HALF_UM {
                LINE_HALF_UM - s
            } else {
                s - 3.0 * LINE_HALF_UM
            };
        let z = home.z + compensator.offset_um();
        arm.move_to(Point3::new(x, home.y, z), 4.0 * LINE_SPEED_UM_PER_S)
            .unwrap();
        camera.grab(&mut frame).unwrap();
        let update = tracker
            .step(frame.gray8().unwrap(), frame.info.timestamp)
            .unwrap();
        match update.state {
            TrackState::Tracking => {
                run.errors_um
                    .push(truth.last_frame_tip().unwrap().focus_offset_um.abs());
                if method.is_some() {
                    compensator.tell(update.score).unwrap();
                }
            }
            _ => run.lost += 1,
        }
    }
    run
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn summary(run: &Run) -> (f64, f64) {
    (
        mean(&run.errors_um),
        run.errors_um.iter().copied().fold(0.0, f64::max),
    )
}

#[test]
fn keeps_the_tracked_tip_near_focus_while_the_focal_plane_drifts() {
    for seed in [3, 5, 8] {
        let without = run(seed, None);
        let step = run(seed, Some(DepthMethod::Step));
        let dither = run(seed, Some(DepthMethod::Dither { amplitude_um: 20.0 }));
        let dof_um = step.dof_um;
        for (label, r) in [("none", &without), ("step", &step), ("dither", &dither)] {
            let (m, worst) = summary(r);
            eprintln!(
                "seed {seed}, {label:6}: |dz| mean {m:5.1} µm, max {worst:5.1} µm, lost {}",
                r.lost
            );
        }
        let (m_step, worst_step) = summary(&step);
        let (m_without, _) = summary(&without);
        assert_eq!(step.lost, 0, "seed {seed}");
        assert!(m_step <= dof_um / 2.0, "seed {seed}: mean {m_step:.1} µm");
        assert!(worst_step <= 1.5 * dof_um, "seed {seed}: max {worst_step:.1} µm");
        assert!(
            2.0 * m_step <= m_without,
            "seed {seed}: {m_step:.1} vs {m_without:.1} µm"
        );
    }
}
