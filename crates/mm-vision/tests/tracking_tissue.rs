//! Tracking the steel tip over H&E tissue at 40x (0.203 µm/px, the dissection paper's rig,
//! whose tracking reaches 0.51 px) against the simulator's ground truth.
//!
//! The workflow, as a dissection would run it: the needle moves along a 30 µm square at
//! 20 µm/s (≈ 1.6 px a frame at 60 fps), the camera cut to 640×512. Every frame goes to the
//! motion-cue detector ([`MotionCueConfig::for_pixel_size`], the high-magnification preset)
//! and to the background model ([`Darkening`]); the tracker runs on the 8-bit darkening, not on
//! the frame, whose tissue texture holds more contrast than the thin tip. The first consensus
//! seeds the tracker; each estimate anchors it; when two estimates in a row disagree with the
//! tracker by more than [`RESEED_PX`], the tracker restarts at the detection. Ground truth is
//! only compared with, never fed to the algorithm.
//!
//! Measured (2026-12-14, 400 frames per seed; the detector's figures count every frame pair):
//!
//! | scene | seed (focus offset) | tracking mean / max | detector estimates: share, mean | consensus mean |
//! |---|---|---|---|---|
//! | cutting | 5 (0 µm) | 1.26 / 13.6 px | 71 %, 0.72 px | 0.58 px |
//! | cutting | 7 (−0.8 µm) | 0.95 / 2.5 px | 75 %, 1.11 px | 0.83 px |
//! | cutting | 11 (+0.8 µm) | 1.99 / 13.3 px | 43 %, 0.79 px | 0.81 px |
//! | hovering | 5 / 7 / 11 | 0.30 / 0.25 / 0.22 px (max 0.87) | 75–93 %, 0.18–0.26 px | 0.19–0.27 px |
//!
//! No frame is lost. Hovering (the tip 1.5 µm above the section, in focus) meets the paper's
//! 0.51 px; cutting does not, and the gap is the groove: inside the section the tip ploughs a
//! slot that is brighter than the tissue it replaces, so the background under the tip is
//! unknown until the tip has left. There the darkening underestimates the needle (the
//! detector's apex lies 0.6–1.2 px behind the true apex; without cutting, 0.05 px), and when
//! the needle moves sideways or back along its axis the submerged part vanishes from the
//! darkening: the tracker slides up to 13 px along the shank until the detector sees the tip
//! again and restarts it (without the restart: 5.9 / 0.9 / 2.2 px).
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use mm_core::{Frame, ImageView, PixelFormat, Point2, Px};
use mm_rig::{Camera, Guarded, Manipulator};
use mm_sim::motions::{MotionKind, MotionPlan, MotionScript};
use mm_sim::{Scene, SimConfig, Simulator};
use mm_vision::background::{Darkening, DarkeningParams};
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector};
use mm_vision::tracker::{TrackState, Tracker, TrackerParams};

const WIDTH_PX: u32 = 640;
const HEIGHT_PX: u32 = 512;
const FPS: f64 = 60.0;
const FRAMES: u64 = 400;
/// Side and speed of the square: a dissection cut.
const SQUARE_UM: f64 = 30.0;
const SPEED_UM_PER_S: f64 = 20.0;
/// The tracker restarts at the detection when this many estimates in a row lie farther than
/// `RESEED_PX` from it.
const RESEED_PX: f64 = 1.5;
const RESEED_AFTER: u32 = 2;
/// Hovering: the focal plane (and the tip) this far above the section's top, µm; more than
/// the z the tilted robot axes add over the square (≈ 1 µm).
const HOVER_UM: f64 = 1.5;
/// (seed, start focus offset µm) of the runs: the tip within the depth of field.
const RUNS: [(u64, f64); 3] = [(5, 0.0), (7, -0.8), (11, 0.8)];
/// The dissection paper's tracking error, px.
const PAPER_MEAN_PX: f64 = 0.51;

#[derive(Debug, Default)]
struct Run {
    tracking: Vec<f64>,
    lost: usize,
    estimates: Vec<f64>,
    consensus: Vec<f64>,
    pairs: usize,
    started_at: Option<u64>,
    reseeds: usize,
}

impl Run {
    fn estimate_share(&self) -> f64 {
        self.estimates.len() as f64 / self.pairs.max(1) as f64
    }

    fn estimates_within(&self, tolerance_px: f64) -> f64 {
        let n = self.estimates.iter().filter(|&&e| e <= tolerance_px).count();
        n as f64 / self.estimates.len().max(1) as f64
    }

    fn summary(&self) -> String {
        format!(
            "tracking mean {:.3} max {:.2} px over {} frames from frame {:?}, lost {}, restarts {}; \
             estimates on {:.0} % of {} pairs, mean {:.2} max {:.2} px; consensus {} frames, mean {:.2} px",
            mean(&self.tracking),
            max(&self.tracking),
            self.tracking.len(),
            self.started_at,
            self.lost,
            self.reseeds,
            100.0 * self.estimate_share(),
            self.pairs,
            mean(&self.estimates),
            max(&self.estimates),
            self.consensus.len(),
            mean(&self.consensus)
        )
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn max(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, &x| m.max(x))
}

/// One run; `hovering` puts the focal plane above the section so the tip does not cut.
fn track_square(seed: u64, focus_offset_um: f64, hovering: bool) -> Run {
    let mut config = SimConfig::for_scene(Scene::Tissue);
    config.camera.width_px = WIDTH_PX;
    config.camera.height_px = HEIGHT_PX;
    config.camera.fps = FPS;
    config.manipulator.start_focus_offset_um = focus_offset_um;
    if hovering {
        config.optics.focal_plane_z_um = config.specimen.thickness_um + HOVER_UM;
    }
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
    let mut frame = Frame::new(1, 1, PixelFormat::Rgb8).unwrap();
    let mut luma = Vec::new();
    let mut cue = MotionCueDetector::new(MotionCueConfig::for_pixel_size(sim.um_per_px()).unwrap()).unwrap();
    let mut darkening = Darkening::new(DarkeningParams::default()).unwrap();
    let params = TrackerParams::default();
    let mut tracker: Option<Tracker> = None;
    let mut run = Run::default();
    let mut previous_tip: Option<Point2<Px>> = None;
    let mut disagreements = 0u32;
    for index in 0..FRAMES {
        let status = arm.status().unwrap();
        if let Some(c) = script.next(index, FPS, &status) {
            arm.send(c).unwrap();
        }
        camera.grab(&mut frame).unwrap();
        frame.luma8_into(&mut luma);
        let time = frame.info.timestamp;
        let view = ImageView::from_slice(&luma, frame.width(), frame.height(), 1).unwrap();
        let report = cue.push(&view, time).unwrap();
        let dark = darkening.push(&view).unwrap();
        // Evaluation only: the true apex in this frame.
        let tip = truth.last_frame_tip().unwrap();
        assert!(tip.in_view, "seed {seed}: the tip left the view at frame {index}");
        let tip = tip.tip_px;
        run.pairs += usize::from(previous_tip.is_some());
        previous_tip = Some(tip);
        if let Some(e) = report.estimate {
            run.estimates.push(e.position.distance(&tip));
        }
        if let Some(c) = report.consensus {
            run.consensus.push(c.position.distance(&tip));
        }
        let Some(t) = tracker.as_mut() else {
            if let Some(c) = report.consensus {
                tracker = Some(Tracker::start(dark, time, c.position, params).unwrap());
                run.started_at = Some(index);
            }
            continue;
        };
        let update = t.step(dark, time).unwrap();
        match (update.state, update.measured) {
            (TrackState::Tracking, Some(m)) => run.tracking.push(m.distance(&tip)),
            _ => run.lost += 1,
        }
        let Some(estimate) = report.estimate else {
            continue;
        };
        t.anchor_to(estimate.position).unwrap();
        let disagrees = update
            .measured
            .is_none_or(|m| m.distance(&estimate.position) > RESEED_PX);
        disagreements = if disagrees { disagreements + 1 } else { 0 };
        if disagreements >= RESEED_AFTER {
            disagreements = 0;
            run.reseeds += 1;
            let at = report.consensus.map_or(estimate.position, |c| c.position);
            *t = Tracker::start(dark, time, at, params).unwrap();
        }
    }
    run
}

/// The tip cuts the section (the dissection itself): no frame lost, the detector's estimates
/// within 5 px; tracking and consensus means bounded by the measured figures with a margin.
#[test]
fn tracks_the_cutting_tip_over_tissue_at_40x() {
    let mut all = Vec::new();
    for (seed, offset) in RUNS {
        let run = track_square(seed, offset, false);
        eprintln!(
            "cutting, seed {seed}, focus offset {offset} µm: {}",
            run.summary()
        );
        assert_eq!(run.lost, 0, "seed {seed}");
        assert!(
            run.started_at.is_some_and(|f| f < 100),
            "seed {seed}: {}",
            run.summary()
        );
        assert!(run.estimate_share() >= 0.35, "seed {seed}: {}", run.summary());
        assert!(
            run.estimates_within(5.0) >= 0.99,
            "seed {seed}: {}",
            run.summary()
        );
        assert!(mean(&run.consensus) <= 1.0, "seed {seed}: {}", run.summary());
        assert!(mean(&run.tracking) <= 2.5, "seed {seed}: {}", run.summary());
        all.extend(run.tracking);
    }
    let overall = mean(&all);
    eprintln!("cutting: tracking mean {overall:.3} px over three seeds");
    assert!(overall <= 1.8, "tracking mean {overall:.3} px");
}

/// The tip in focus just above the section (approaching a cut): the paper's 0.51 px.
#[test]
fn tracks_the_tip_hovering_over_tissue_to_the_papers_half_pixel() {
    let mut all = Vec::new();
    for (seed, offset) in RUNS {
        let run = track_square(seed, offset, true);
        eprintln!(
            "hovering, seed {seed}, focus offset {offset} µm: {}",
            run.summary()
        );
        assert_eq!(run.lost, 0, "seed {seed}");
        assert!(
            run.estimates_within(5.0) >= 0.995,
            "seed {seed}: {}",
            run.summary()
        );
        assert!(mean(&run.consensus) <= 0.4, "seed {seed}: {}", run.summary());
        assert!(
            mean(&run.tracking) <= PAPER_MEAN_PX,
            "seed {seed}: {}",
            run.summary()
        );
        all.extend(run.tracking);
    }
    let overall = mean(&all);
    eprintln!("hovering: tracking mean {overall:.3} px over three seeds");
    assert!(overall <= 0.35, "tracking mean {overall:.3} px");
}
