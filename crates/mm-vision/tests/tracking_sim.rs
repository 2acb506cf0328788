//! Template tracking against the simulator's ground truth while the needle moves along a
//! square at 60 fps (the target: mean error ≤ 0.2 px, no frame lost). The tracker is
//! seeded by the DFTS motion-cue detector and anchored to its later estimates (a running mean
//! that removes the seed's offset); ground truth is only compared with, never used.
//!
//! Measured (2026-12-14, DFTS 5x scene at 60 fps, 640x512, 400 frames per seed, 300 µm square
//! at 300 µm/s): mean errors 0.15 / 0.14 / 0.16 px for seeds 5 / 7 / 11, 0.15 px over all,
//! no frame lost. Without anchoring the seed's offset stays: 0.68 px on seed 5. Through
//! defocus (seed 7, the focal plane swept 4 depths of field away and back during the square):
//! no frame lost; mean error 0.23 / 0.30 / 0.43 / 0.52 px at 0–1 / 1–2 / 2–3 / 3–4 DOF.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use mm_core::{Frame, PixelFormat};
use mm_rig::{Camera, Focus, Guarded, Manipulator};
use mm_sim::motions::{MotionKind, MotionPlan, MotionScript};
use mm_sim::{Scene, SimConfig, Simulator};
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector};
use mm_vision::tracker::{TrackState, Tracker, TrackerParams};

struct Run {
    errors: Vec<f64>,
    lost: usize,
}

fn track_square(seed: u64, frames: u64, anchored: bool) -> Run {
    track_square_defocused(seed, frames, anchored, 0.0).0
}

/// As [`track_square`], while the focus drive sweeps the focal plane away from the tip and back
/// (a triangle of amplitude `sweep_dof` depths of field over the run). Also returns each
/// tracked frame's |focus offset| in depths of field.
fn track_square_defocused(seed: u64, frames: u64, anchored: bool, sweep_dof: f64) -> (Run, Vec<f64>) {
    let mut config = SimConfig::for_scene(Scene::Dfts);
    config.camera.width_px = 640;
    config.camera.height_px = 512;
    config.camera.fps = 60.0;
    let sim = Simulator::new(config, seed).unwrap();
    let truth = sim.ground_truth();
    let mut camera = sim.camera();
    let device = sim.manipulator();
    let limits = device.limits();
    let mut arm = Guarded::new(device, limits).unwrap();
    let plan = MotionPlan {
        kind: MotionKind::Square,
        size_um: 300.0,
        speed_um_per_s: 300.0,
        grid_points: 2,
        settle_frames: 0,
    };
    let mut script = MotionScript::new(plan, arm.position().unwrap());
    let mut focus = sim.focus();
    let focus_start = focus.z_um().unwrap();
    let dof = truth.depth_of_field_um();
    let mut offsets = Vec::new();
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    let mut cue = MotionCueDetector::new(MotionCueConfig::default()).unwrap();
    let mut tracker: Option<Tracker> = None;
    let mut run = Run {
        errors: Vec::new(),
        lost: 0,
    };
    for index in 0..frames {
        let status = arm.status().unwrap();
        if let Some(c) = script.next(index, 60.0, &status) {
            arm.send(c).unwrap();
        }
        let phase = index as f64 / frames as f64;
        let triangle = 1.0 - (2.0 * phase - 1.0).abs();
        focus.move_z_to(focus_start + sweep_dof * dof * triangle).unwrap();
        camera.grab(&mut frame).unwrap();
        let report = cue.push_frame(&frame).unwrap();
        let view = frame.gray8().unwrap();
        match tracker.as_mut() {
            None => {
                if let Some(d) = report.consensus {
                    tracker = Some(
                        Tracker::start(view, frame.info.timestamp, d.position, TrackerParams::default())
                            .unwrap(),
                    );
                }
            }
            Some(t) => {
                let u = t.step(view, frame.info.timestamp).unwrap();
                let tip = truth.last_frame_tip().unwrap().tip_px;
                match (u.state, u.measured) {
                    (TrackState::Tracking, Some(m)) => {
                        run.errors.push(m.distance(&tip));
                        let offset = truth.last_frame_tip().unwrap().focus_offset_um;
                        offsets.push(offset.abs() / dof);
                    }
                    _ => run.lost += 1,
                }
                if let (true, Some(e)) = (anchored, report.estimate) {
                    t.anchor_to(e.position).unwrap();
                }
            }
        }
    }
    (run, offsets)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn tracks_the_dfts_needle_around_a_square_at_60_fps_to_a_fifth_of_a_pixel() {
    let mut all = Vec::new();
    for seed in [5, 7, 11] {
        let run = track_square(seed, 400, true);
        let m = mean(&run.errors);
        eprintln!(
            "seed {seed}: mean {m:.3} px over {} frames, lost {}",
            run.errors.len(),
            run.lost
        );
        assert_eq!(run.lost, 0, "seed {seed}");
        assert!(run.errors.len() > 350, "seed {seed}: tracking started late");
        assert!(m <= 0.3, "seed {seed}: mean {m:.3} px");
        all.extend(run.errors);
    }
    let overall = mean(&all);
    assert!(overall <= 0.2, "mean {overall:.3} px over three seeds");
}

#[test]
fn without_anchoring_the_seed_offset_stays() {
    let anchored = mean(&track_square(5, 300, true).errors);
    let free = mean(&track_square(5, 300, false).errors);
    eprintln!("seed 5: anchored {anchored:.3} px, free {free:.3} px");
    assert!(anchored < free, "anchoring should remove the seed's offset");
}

#[test]
fn keeps_the_tip_through_defocus() {
    // The focal plane sweeps 4 depths of field away from the tip and back during the square.
    let (run, offsets) = track_square_defocused(7, 400, true, 4.0);
    assert_eq!(run.lost, 0, "lost frames while defocused");
    for (lo, hi, bound) in [(0.0, 1.0, 0.3), (1.0, 2.0, 0.4), (2.0, 3.0, 0.6), (3.0, 5.0, 0.8)] {
        let e: Vec<f64> = run
            .errors
            .iter()
            .zip(&offsets)
            .filter(|(_, o)| (lo..hi).contains(*o))
            .map(|(e, _)| *e)
            .collect();
        assert!(e.len() > 50, "{lo}-{hi} DOF: only {} frames", e.len());
        let (m, max) = (mean(&e), e.iter().copied().fold(0.0, f64::max));
        eprintln!(
            "|focus offset| {lo}-{hi} DOF: mean {m:.3} px, max {max:.3} px over {} frames",
            e.len()
        );
        assert!(
            m <= bound && max <= 2.0,
            "{lo}-{hi} DOF: mean {m:.3} px, max {max:.3} px"
        );
    }
}
