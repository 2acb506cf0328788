//! Motion-cue tip detection against the simulator's ground truth (DFTS §IV-B/C).
//!
//! The tool runs the DFTS test motion: a line, back and forth, driven through the guarded
//! manipulator; every frame pair goes through [`MotionCueDetector`], and each estimate is
//! compared with the true apex in the *later* frame of the pair (mid-exposure truth). Ground
//! truth is read only here, never handed to the detector.
//!
//! Targets (the paper's figures in brackets): mean error ≤ 1.0 px on the clean scene (1.78 px),
//! ≤ 2.0 px on the blurred, cluttered scene (3.21 px), ≥ 99.5 % of estimates within 5 px
//! (98.2 %). The paper measured the distance to the datum line only; we measure the full 2-D
//! distance to the true apex, which is stricter.
//!
//! The camera is cut to 640×512 to keep the test fast; optics stay the DFTS ones (3.5 µm/px,
//! 30 fps). Speeds are 100 and 200 µm/s (≈ 1 and 2 px a frame), as a hand-driven or scripted
//! DFTS motion cue; the mounting rotation, hence the angle between motion and needle, is drawn
//! per seed.
#![allow(clippy::unwrap_used)]

use mm_core::{Frame, PixelFormat, Point2, Px};
use mm_rig::{Camera, Guarded, Manipulator};
use mm_sim::motions::{MotionKind, MotionPlan, MotionScript};
use mm_sim::{Scene, SimConfig, Simulator};
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector, TipRefinement};

const WIDTH_PX: u32 = 640;
const HEIGHT_PX: u32 = 512;
/// Length of the line, µm (≈ 170 px at 3.5 µm/px).
const LINE_UM: f64 = 600.0;
/// Frames per run.
const FRAMES: u64 = 200;
/// The true tip moved at least this far between the two frames: the pair carries a motion
/// cue (slower frames are the turning points of the line).
const MOVING_PX: f64 = 0.3;
/// Success tolerance of the paper's Fig. 6 (17.5 µm).
const TOLERANCE_PX: f64 = 5.0;

/// (seed, speed µm/s) of the runs per scene.
const RUNS: [(u64, f64); 3] = [(1, 100.0), (2, 200.0), (3, 150.0)];

#[derive(Debug, Default)]
struct Errors {
    values: Vec<f64>,
}

impl Errors {
    fn push(&mut self, e: f64) {
        self.values.push(e);
    }
    fn mean(&self) -> f64 {
        self.values.iter().sum::<f64>() / self.values.len().max(1) as f64
    }
    fn max(&self) -> f64 {
        self.values.iter().fold(0.0, |m, &v| m.max(v))
    }
    fn within(&self, tolerance: f64) -> f64 {
        let n = self.values.iter().filter(|&&v| v <= tolerance).count();
        100.0 * n as f64 / self.values.len().max(1) as f64
    }
    fn summary(&self) -> String {
        format!(
            "n = {:4}, mean {:.2} px, max {:.2} px, {:.1} % within {TOLERANCE_PX} px",
            self.values.len(),
            self.mean(),
            self.max(),
            self.within(TOLERANCE_PX)
        )
    }
}

#[derive(Debug, Default)]
struct Outcome {
    estimates: Errors,
    consensus: Errors,
    moving_pairs: usize,
    estimated_moving_pairs: usize,
}

impl Outcome {
    fn detection_rate(&self) -> f64 {
        100.0 * self.estimated_moving_pairs as f64 / self.moving_pairs.max(1) as f64
    }
}

fn run_scene(scene: Scene, refinement: TipRefinement) -> Outcome {
    run_scene_with(scene, refinement, &RUNS)
}

fn run_scene_with(scene: Scene, refinement: TipRefinement, runs: &[(u64, f64)]) -> Outcome {
    let mut outcome = Outcome::default();
    for &(seed, speed_um_per_s) in runs {
        let mut config = SimConfig::for_scene(scene);
        config.camera.width_px = WIDTH_PX;
        config.camera.height_px = HEIGHT_PX;
        let fps = config.camera.fps;
        let sim = Simulator::new(config, seed).unwrap();
        let truth = sim.ground_truth();
        let mut camera = sim.camera();
        let device = sim.manipulator();
        let limits = device.limits();
        let mut arm = Guarded::new(device, limits).unwrap();
        let plan = MotionPlan {
            kind: MotionKind::Line,
            size_um: LINE_UM,
            speed_um_per_s,
            grid_points: 2,
            settle_frames: 0,
        };
        let mut script = MotionScript::new(plan, arm.position().unwrap());
        let mut detector = MotionCueDetector::new(MotionCueConfig {
            refinement,
            ..MotionCueConfig::default()
        })
        .unwrap();
        let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
        let mut previous_tip: Option<Point2<Px>> = None;
        for index in 0..FRAMES {
            let status = arm.status().unwrap();
            if let Some(command) = script.next(index, fps, &status) {
                arm.send(command).unwrap();
            }
            camera.grab(&mut frame).unwrap();
            let report = detector.push_frame(&frame).unwrap();
            // Evaluation only: the true apex in this (the later) frame.
            let tip = truth.last_frame_tip().unwrap();
            assert!(tip.in_view, "seed {seed}: the tip left the view at frame {index}");
            let moving = previous_tip.is_some_and(|p| p.distance(&tip.tip_px) >= MOVING_PX);
            previous_tip = Some(tip.tip_px);
            if moving {
                outcome.moving_pairs += 1;
                outcome.estimated_moving_pairs += usize::from(report.estimate.is_some());
            }
            if let Some(estimate) = report.estimate {
                outcome.estimates.push(estimate.position.distance(&tip.tip_px));
            }
            if let Some(consensus) = report.consensus {
                outcome.consensus.push(consensus.position.distance(&tip.tip_px));
            }
        }
    }
    println!(
        "{:8} {:12}: estimates {}; consensus {}; estimates on {:.1} % of {} moving pairs",
        scene.name(),
        format!("{refinement:?}"),
        outcome.estimates.summary(),
        outcome.consensus.summary(),
        outcome.detection_rate(),
        outcome.moving_pairs
    );
    outcome
}

#[test]
fn clean_linear_path_meets_the_accuracy_targets() {
    let o = run_scene(Scene::Dfts, TipRefinement::Silhouette);
    assert!(o.estimates.mean() <= 1.0, "mean {:.2} px", o.estimates.mean());
    assert!(
        o.estimates.within(TOLERANCE_PX) >= 99.5,
        "{}",
        o.estimates.summary()
    );
    assert!(o.consensus.mean() <= 1.0, "{}", o.consensus.summary());
    assert!(
        o.consensus.within(TOLERANCE_PX) >= 99.5,
        "{}",
        o.consensus.summary()
    );
    assert!(
        o.detection_rate() >= 90.0,
        "estimates on {:.1} % of moving pairs",
        o.detection_rate()
    );
}

#[test]
fn cluttered_blurred_path_meets_the_accuracy_targets() {
    let o = run_scene(Scene::Clutter, TipRefinement::Silhouette);
    assert!(o.estimates.mean() <= 2.0, "mean {:.2} px", o.estimates.mean());
    assert!(
        o.estimates.within(TOLERANCE_PX) >= 99.5,
        "{}",
        o.estimates.summary()
    );
    assert!(o.consensus.mean() <= 2.0, "{}", o.consensus.summary());
    assert!(
        o.detection_rate() >= 70.0,
        "estimates on {:.1} % of moving pairs",
        o.detection_rate()
    );
}

/// The paper's method alone (strongest Harris corner of the thresholded relative difference),
/// for comparison. Measured: estimates mean 4.9 px (max 346 px: at the line's turning points
/// the tip stops and the strongest corner is wherever the shank still moves), 94 % within
/// 5 px; its consensus, which drops such frames, 1.3 px. The difference spans both frames'
/// tips, so even good estimates trail the tip by about half a frame's motion.
#[test]
fn harris_corner_alone_is_the_papers_baseline() {
    let o = run_scene(Scene::Dfts, TipRefinement::HarrisCorner);
    assert!(
        o.estimates.within(TOLERANCE_PX) >= 90.0,
        "{}",
        o.estimates.summary()
    );
    assert!(o.consensus.mean() <= 3.0, "{}", o.consensus.summary());
}

/// A wider survey for tuning (about a minute): ten more seeds at each of four speeds, both
/// scenes. Run with `cargo test --profile ci -p mm-vision --test motion_cue_sim -- --ignored
/// --nocapture`. Last run: clean 0.24–0.31 px mean (50–300 µm/s), max 4.0 px, 100 % within
/// 5 px; clutter 0.80–1.05 px at 100–300 µm/s (99.9–100 % within 5 px), 1.79 px at 50 µm/s
/// (99.2 %, one gross outlier in 890, and only half the pairs give an estimate); the consensus
/// drops the outlier.
#[test]
#[ignore]
fn survey_many_seeds_and_speeds() {
    for scene in [Scene::Dfts, Scene::Clutter] {
        for speed in [50.0, 100.0, 200.0, 300.0] {
            let runs: Vec<(u64, f64)> = (10..20).map(|seed| (seed, speed)).collect();
            print!("{speed} µm/s: ");
            let o = run_scene_with(scene, TipRefinement::Silhouette, &runs);
            assert!(
                o.estimates.within(TOLERANCE_PX) >= 99.0,
                "{}",
                o.estimates.summary()
            );
        }
    }
}

/// The tissue scene at 40x (0.203 µm/px, 60 fps, colour camera fed as luma) with the
/// high-magnification preset: a 30 µm square at 20 µm/s, the tip within ±0.8 µm of focus, 9
/// runs of 400 frames. Run with `cargo test --profile ci -p mm-vision --test motion_cue_sim
/// survey_tissue_40x -- --ignored --nocapture` (about 20 s). Last run: while the tip cuts the
/// section, estimates on 62 % of the pairs, mean 0.87 px (median 0.71, 90th percentile 1.48,
/// max 67 px once), 99.9 % within 5 px, consensus mean 0.71 px; the error lies along the axis
/// (apex 0.63 px behind the true one, median; lateral 0.03 px), from the groove the tip cuts.
/// With the focal plane and the tip 1.5 µm above the section (not cutting): 0.24 px, 100 %
/// within 5 px, consensus 0.24 px. `tests/tracking_tissue.rs` asserts on the same scene.
#[test]
#[ignore]
fn survey_tissue_40x() {
    const SQUARE_UM: f64 = 30.0;
    const SPEED_UM_PER_S: f64 = 20.0;
    const TISSUE_FRAMES: u64 = 400;
    const HOVER_UM: f64 = 1.5;
    for hovering in [false, true] {
        let mut outcome = Outcome::default();
        let (mut along, mut lateral) = (Vec::new(), Vec::new());
        for seed in [5, 7, 11] {
            for focus_offset_um in [-0.8, 0.0, 0.8] {
                let mut config = SimConfig::for_scene(Scene::Tissue);
                config.camera.width_px = WIDTH_PX;
                config.camera.height_px = HEIGHT_PX;
                config.manipulator.start_focus_offset_um = focus_offset_um;
                if hovering {
                    config.optics.focal_plane_z_um = config.specimen.thickness_um + HOVER_UM;
                }
                let fps = config.camera.fps;
                let sim = Simulator::new(config, seed).unwrap();
                let truth = sim.ground_truth();
                let mut camera = sim.camera();
                let device = sim.manipulator();
                let limits = device.limits();
                let mut arm = Guarded::new(device, limits).unwrap();
                let plan = MotionPlan {
                    kind: MotionKind::Square,
                    size_um: SQUARE_UM,
                    speed_um_per_s: SPEED_UM_PER_S,
                    grid_points: 2,
                    settle_frames: 0,
                };
                let mut script = MotionScript::new(plan, arm.position().unwrap());
                let config = MotionCueConfig::for_pixel_size(sim.um_per_px()).unwrap();
                let mut detector = MotionCueDetector::new(config).unwrap();
                let mut frame = Frame::new(1, 1, PixelFormat::Rgb8).unwrap();
                let mut luma = Vec::new();
                // The needle's axis in the image, tip direction (evaluation only).
                let azimuth = SimConfig::for_scene(Scene::Tissue)
                    .needle
                    .azimuth_deg
                    .to_radians();
                let u = (-azimuth.cos(), -azimuth.sin());
                for index in 0..TISSUE_FRAMES {
                    let status = arm.status().unwrap();
                    if let Some(command) = script.next(index, fps, &status) {
                        arm.send(command).unwrap();
                    }
                    camera.grab(&mut frame).unwrap();
                    frame.luma8_into(&mut luma);
                    let view =
                        mm_core::ImageView::from_slice(&luma, frame.width(), frame.height(), 1).unwrap();
                    let report = detector.push(&view, frame.info.timestamp).unwrap();
                    let tip = truth.last_frame_tip().unwrap().tip_px;
                    if index > 0 {
                        outcome.moving_pairs += 1;
                        outcome.estimated_moving_pairs += usize::from(report.estimate.is_some());
                    }
                    if let Some(e) = report.estimate {
                        outcome.estimates.push(e.position.distance(&tip));
                        let (dx, dy) = (e.position.x - tip.x, e.position.y - tip.y);
                        along.push(dx * u.0 + dy * u.1);
                        lateral.push(-dx * u.1 + dy * u.0);
                    }
                    if let Some(c) = report.consensus {
                        outcome.consensus.push(c.position.distance(&tip));
                    }
                }
            }
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        println!(
            "tissue {}: estimates {}; consensus {}; estimates on {:.1} % of {} pairs; median along {:.2} px, lateral {:.2} px",
            if hovering { "hovering" } else { "cutting" },
            outcome.estimates.summary(),
            outcome.consensus.summary(),
            outcome.detection_rate(),
            outcome.moving_pairs,
            median(&mut along),
            median(&mut lateral)
        );
        assert!(
            outcome.estimates.within(TOLERANCE_PX) >= 99.0,
            "{}",
            outcome.estimates.summary()
        );
    }
}
