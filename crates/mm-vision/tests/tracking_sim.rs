//! Template tracking against the simulator's ground truth while the needle moves along a
//! square at 60 fps. The tracker is seeded by the geometric detector on the first frame, never
//! by ground truth.
//!
//! Measured (2026-12-14, DFTS 5x scene, 640x512, 240 frames, 300 µm square at 300 µm/s): mean
//! error 0.35 px, of which about 0.3 px is the seed's constant offset (the tracker keeps the
//! tip where the detector put it); the spread about that offset is 0.16 px, no frame lost. The
//! issue's target of 0.2 px mean is not met yet; the bound below guards the current figure.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use mm_core::{Frame, PixelFormat, Point2, Px};
use mm_rig::{Camera, Guarded, Manipulator};
use mm_sim::motions::{MotionKind, MotionPlan, MotionScript};
use mm_sim::{Scene, SimConfig, Simulator};
use mm_vision::geometric::{GeometricDetector, GeometricParams};
use mm_vision::tracker::{TrackState, Tracker, TrackerParams};

struct Run {
    errors: Vec<f64>,
    offsets: Vec<(f64, f64)>,
    lost: usize,
}

fn track_square(mut config: SimConfig, seed: u64, frames: u64, size_um: f64, speed_um_per_s: f64) -> Run {
    config.camera.fps = 60.0;
    config.camera.exposure_ms = config.camera.exposure_ms.min(10.0);
    let sim = Simulator::new(config, seed).unwrap();
    let truth = sim.ground_truth();
    let mut camera = sim.camera();
    let device = sim.manipulator();
    let limits = device.limits();
    let mut arm = Guarded::new(device, limits).unwrap();
    let plan = MotionPlan {
        kind: MotionKind::Square,
        size_um,
        speed_um_per_s,
        grid_points: 2,
        settle_frames: 0,
    };
    let mut script = MotionScript::new(plan, arm.position().unwrap());
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    let mut luma = Vec::new();
    camera.grab(&mut frame).unwrap();
    let mut detector = GeometricDetector::new(GeometricParams::default()).unwrap();
    let seed_tip = detector
        .detect(&frame)
        .unwrap()
        .expect("the detector finds the tip")
        .tip;
    frame.luma8_into(&mut luma);
    let (w, h) = (frame.width(), frame.height());
    let view = mm_core::ImageView::from_slice(&luma, w, h, 1).unwrap();
    let mut tracker = Tracker::start(view, frame.info.timestamp, seed_tip, TrackerParams::default()).unwrap();
    let mut run = Run {
        errors: Vec::new(),
        offsets: Vec::new(),
        lost: 0,
    };
    let t0 = truth.last_frame_tip().unwrap().tip_px;
    eprintln!("seed error {:.3} px", seed_tip.distance(&t0));
    for index in 1..frames {
        let status = arm.status().unwrap();
        if let Some(c) = script.next(index, 60.0, &status) {
            arm.send(c).unwrap();
        }
        camera.grab(&mut frame).unwrap();
        frame.luma8_into(&mut luma);
        let view = mm_core::ImageView::from_slice(&luma, w, h, 1).unwrap();
        let u = tracker.step(view, frame.info.timestamp).unwrap();
        let t: Point2<Px> = truth.last_frame_tip().unwrap().tip_px;
        match (u.state, u.measured) {
            (TrackState::Tracking, Some(m)) => {
                run.errors.push(m.distance(&t));
                run.offsets.push((m.x - t.x, m.y - t.y));
            }
            _ => run.lost += 1,
        }
    }
    run
}

fn summary(run: &Run) -> (f64, f64) {
    let n = run.offsets.len() as f64;
    let (bx, by) = (
        run.offsets.iter().map(|o| o.0).sum::<f64>() / n,
        run.offsets.iter().map(|o| o.1).sum::<f64>() / n,
    );
    let sd = (run
        .offsets
        .iter()
        .map(|o| (o.0 - bx).powi(2) + (o.1 - by).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    eprintln!("bias ({bx:.3}, {by:.3}) spread {sd:.3}");
    let mean = run.errors.iter().sum::<f64>() / run.errors.len() as f64;
    (mean, run.errors.iter().copied().fold(0.0, f64::max))
}

#[test]
fn tracks_the_dfts_needle_around_a_square_at_60_fps() {
    let mut c = SimConfig::for_scene(Scene::Dfts);
    c.camera.width_px = 640;
    c.camera.height_px = 512;
    let run = track_square(c, 5, 240, 300.0, 300.0);
    let (mean, max) = summary(&run);
    eprintln!("dfts: mean {mean:.3} px, max {max:.3} px, lost {}", run.lost);
    assert_eq!(run.lost, 0);
    assert!(mean <= 0.45 && max <= 1.6, "mean {mean:.3} px (max {max:.3})");
}
