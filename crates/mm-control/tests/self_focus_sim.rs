//! Self-focusing the tool tip on the simulator (DFTS §III-C, §IV-D): the tip starts ±375 µm
//! from the focal plane (5.6 depths of field on the 5x/0.12 DFTS rig), is detected, and a
//! search moves the tool's z until it declares focus. Success: the apex ends within half the
//! depth of field (33.6 µm).
//!
//! The flow is DFTS's: detection first (the motion cue: the tool is moved sideways until the
//! detector's estimates agree; when the defocused needle gives no consensus, the geometric
//! detector on the frame at rest), then the ROI: a 24×24 px square placed a quarter of its side
//! ahead of the detected tip along the detected tip direction, kept for the whole search (a
//! robot-z move shifts the tip by ≤ 4 px over 375 µm: the robot axes tilt ≤ 2°). Each move goes
//! through `Guarded`, the arm settles, a frame is grabbed, the ROI scored, the score told.
//! Ground truth only evaluates.
//!
//! Measured (2026-12-15, 640×512, seeds 0–24 × both signs = 50 trials; times are travel at the
//! paper's 125 µm/s plus 0.1 s a move for latency and settling; `--nocapture` prints them):
//!
//! | search (measure, ROI) | within DOF/2 | moves mean / max | travel | time | final \|dz\| mean / max | closer |
//! |---|---|---|---|---|---|---|
//! | bracket-fit (Tenengrad, 24 px) | **50/50** | **6.3 / 8** | 900 µm | 7.8 s | 12.0 / 24.4 µm | 97 % |
//! | bracket-fit (σ_hist, 24 px) | 50/50 | 6.5 / 8 | 919 µm | 8.0 s | 13.9 / 26.5 µm | 96 % |
//! | DFTS Table I, \|Δσ\| ≥ tol (σ_hist, 24 px) | 23/50 | 18.0 / 60 | 450 µm | 5.4 s | 194 / 407 µm | 48 % |
//! | DFTS Table I, literal Δσ ≥ tol (σ_hist, 24 px) | 16/50 | 5.9 / 16 | 148 µm | 1.8 s | 259 / 407 µm | 31 % |
//! | DFTS Table I, \|Δσ\| ≥ tol (σ_hist, 64 px) | 11/50 | 22.4 / 41 | 561 µm | 6.7 s | 45.6 / 78.9 µm | 88 % |
//!
//! DFTS: Δz = 25 µm, tol = 3 grey levels², at most 60 iterations. (The paper: 12.5 iterations,
//! 18.8 s at 125 µm/s, 75 % closer, from −375 µm only.) Its weaknesses show: the first step is
//! always +z, and from the side where the tails are flat the change per step is below tol, so
//! it stops at once (the literal signed test also stops at the first loss); near the peak the
//! |Δσ| reading steps back and forth until the cap; with a 64 px ROI it gets closer (88 %) but
//! ends where the shank, not the tip, is in focus. The bracket-fit search travels more than the
//! DFTS runs that give up, but reaches focus every time in at most 8 moves. From other starts
//! (five seeds, both signs): ±0 / 100 / 250 / 600 µm → 10/10 each, 5.0 / 5.1 / 5.8 / 7.9 moves.
//! Centring the ROI on the tip instead of ahead of it: still 50/50, but final |dz| 19.8 µm mean
//! (24 px) and 25.6 µm (32 px): the shank rises away from the tip and pulls the ROI's focus up.
//! The Laplacian variance is too noisy on the defocused tails for bracketing (25/50).
//!
//! Glass pipette (pipette scene, 40x/0.65, depth of field 1.6 µm, seeds 0–9 × both signs,
//! phase mode, 24×24 ROI centred on the geometric detection): from ±10 µm 19/20 within DOF/2
//! in 10.1 moves (max 12); from ±5 µm 18/20 in 13.2 moves (max 15); final |dz| 0.1–0.5 µm.
//! Every miss is a geometric detection 100+ px off the tip (the ROI holds no tool).
//!
//! In the ci profile the 50-trial bracket-fit test takes ≈ 10 s, the baseline comparison
//! (4 × 50 trials) ≈ 55 s; the file runs in ≈ 60 s on two cores.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use mm_control::{
    BracketFitParams, BracketFitSearch, DftsLoop, DftsParams, DftsSearch, FocusSearch, FocusStep, ToolOptics,
};
use mm_core::{Frame, PixelFormat, Point2, Point3, Px, Vector2, Vector3};
use mm_rig::{Camera, Guarded, Manipulator};
use mm_sim::{Scene, SimCamera, SimConfig, SimManipulator, Simulator};
use mm_vision::focus::FocusMeasureKind;
use mm_vision::geometric::{GeometricDetector, GeometricParams};
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector};

/// The DFTS trial's start offsets, µm.
const DFTS_OFFSET_UM: f64 = 375.0;
/// Seeds per sign.
const SEEDS: u64 = 25;
/// Speed of the simulated z moves, µm/s (fast, to keep the test short; the reported times
/// are computed at the paper's 125 µm/s).
const SIM_SPEED_UM_PER_S: f64 = 1000.0;
/// The paper's actuation speed, µm/s.
const PAPER_SPEED_UM_PER_S: f64 = 125.0;
/// Latency and settling per move (20 ms latency, two frames at 30 fps), s.
const OVERHEAD_SECS_PER_MOVE: f64 = 0.1;
/// Motion cue: each leg of the sideways square, µm, and its speed (≈ 2 px a frame).
const CUE_LEG_UM: f64 = 300.0;
const CUE_SPEED_UM_PER_S: f64 = 200.0;
/// The ROI's side, px, and how far ahead of the tip its centre sits, in sides.
const ROI_SIDE_PX: u32 = 24;
const ROI_AHEAD_SIDES: f64 = 0.25;
/// Search range either side of the start, in depths of field.
const RANGE_DOF: f64 = 12.0;

struct Rig {
    sim: Simulator,
    camera: SimCamera,
    arm: Guarded<SimManipulator>,
    frame: Frame,
    dof_um: f64,
    glass: bool,
}

impl Rig {
    fn new(scene: Scene, seed: u64, offset_um: f64) -> Self {
        let mut config = SimConfig::for_scene(scene);
        config.camera.width_px = 640;
        config.camera.height_px = 512;
        config.manipulator.start_focus_offset_um = offset_um;
        let dof_um = config.depth_of_field_um();
        let glass = scene == Scene::Pipette;
        let sim = Simulator::new(config, seed).unwrap();
        let camera = sim.camera();
        let device = sim.manipulator();
        let limits = device.limits();
        let arm = Guarded::new(device, limits).unwrap();
        Self {
            sim,
            camera,
            arm,
            frame: Frame::new(1, 1, PixelFormat::Gray8).unwrap(),
            dof_um,
            glass,
        }
    }

    fn grab(&mut self) {
        self.camera.grab(&mut self.frame).unwrap();
    }

    /// Grabs until the arm has stopped, then one more frame, exposed at rest.
    fn settle(&mut self) {
        self.grab();
        while self.arm.status().unwrap().moving {
            self.grab();
        }
        self.grab();
    }

    /// The DFTS motion cue: a sideways square until the estimates agree. Returns the tip and
    /// the direction from the shank to the tip.
    fn motion_cue(&mut self) -> Option<(Point2<Px>, Option<Vector2<Px>>)> {
        let mut detector = MotionCueDetector::new(MotionCueConfig::default()).unwrap();
        self.grab();
        detector.push_frame(&self.frame).unwrap();
        let legs = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)];
        let mut found = None;
        'legs: for (x, y) in legs {
            self.arm
                .move_by(
                    Vector3::new(x * CUE_LEG_UM, y * CUE_LEG_UM, 0.0),
                    CUE_SPEED_UM_PER_S,
                )
                .unwrap();
            self.grab();
            loop {
                self.grab();
                if let Some(d) = detector.push_frame(&self.frame).unwrap().consensus {
                    found = Some((d.position, detector.diagnostics().tip_direction));
                    break 'legs;
                }
                if !self.arm.status().unwrap().moving {
                    break;
                }
            }
        }
        self.arm.stop().unwrap();
        self.settle();
        found
    }

    /// Detection: the motion cue, else the geometric detector on the frame at rest. The ROI
    /// (x, y, side) a quarter side ahead of the tip.
    fn detect_roi(&mut self) -> Option<(u32, u32)> {
        let (tip, towards_tip) = match self.motion_cue() {
            Some(found) => found,
            None => {
                let params = if self.glass {
                    GeometricParams::glass_pipette()
                } else {
                    GeometricParams::default()
                };
                let d = GeometricDetector::new(params)
                    .unwrap()
                    .detect(&self.frame)
                    .unwrap()?;
                (d.tip, Some(Vector2::new(-d.axis.x, -d.axis.y)))
            }
        };
        let side = f64::from(ROI_SIDE_PX);
        let ahead = if self.glass { 0.0 } else { ROI_AHEAD_SIDES * side };
        let (dx, dy) = towards_tip.map_or((0.0, 0.0), |d| (ahead * d.x, ahead * d.y));
        let (w, h) = (f64::from(self.frame.width()), f64::from(self.frame.height()));
        let x = (tip.x + dx - side / 2.0).round().clamp(0.0, w - side) as u32;
        let y = (tip.y + dy - side / 2.0).round().clamp(0.0, h - side) as u32;
        Some((x, y))
    }

    fn truth_tip(&self) -> mm_sim::TipTruth {
        self.sim.ground_truth().last_frame_tip().unwrap()
    }
}

#[derive(Clone, Copy, Debug)]
enum Strategy {
    BracketFit,
    Dfts { loop_test: DftsLoop, roi_side_px: u32 },
}

/// DFTS baseline: 25 µm steps (20 motor steps, ≈ DOF/2.7), tol 3 grey levels² (about the
/// frame-to-frame noise of σ_hist on the tails), at most 60 iterations.
const DFTS_STEP_UM: f64 = 25.0;
const DFTS_TOL: f64 = 3.0;
const DFTS_MAX_ITERATIONS: u32 = 60;

#[derive(Clone, Copy, Debug)]
struct Trial {
    start_dz_um: f64,
    final_dz_um: f64,
    moves: u32,
    travel_um: f64,
    dof_um: f64,
    /// Detection within 20 px of the true tip (evaluation only).
    detected_near_tip: bool,
}

fn run_trial(
    scene: Scene,
    seed: u64,
    offset_um: f64,
    strategy: Strategy,
    kind: FocusMeasureKind,
) -> Option<Trial> {
    let mut rig = Rig::new(scene, seed, offset_um);
    let (x0, y0) = rig.detect_roi()?;
    let side = match strategy {
        Strategy::Dfts { roi_side_px, .. } => roi_side_px,
        Strategy::BracketFit => ROI_SIDE_PX,
    };
    // A wider ROI keeps the same centre.
    let grow = (side - ROI_SIDE_PX) / 2;
    let (w, h) = (rig.frame.width(), rig.frame.height());
    let (x0, y0) = (
        x0.saturating_sub(grow).min(w - side),
        y0.saturating_sub(grow).min(h - side),
    );
    let truth = rig.truth_tip();
    let roi_centre = Point2::<Px>::new(f64::from(x0 + side / 2), f64::from(y0 + side / 2));
    let detected_near_tip = roi_centre.distance(&truth.tip_px) <= 20.0;
    let start_dz_um = truth.focus_offset_um;
    let start = rig.arm.position().unwrap();
    let mut search: Box<dyn FocusSearch> = match strategy {
        Strategy::BracketFit => {
            let optics = if rig.glass {
                ToolOptics::Phase
            } else {
                ToolOptics::Opaque
            };
            let range_um = RANGE_DOF * rig.dof_um;
            let params = BracketFitParams::for_depth_of_field(
                rig.dof_um,
                start.z - range_um,
                start.z + range_um,
                optics,
            )
            .unwrap();
            Box::new(BracketFitSearch::new(params, start.z).unwrap())
        }
        Strategy::Dfts { loop_test, .. } => {
            let params = DftsParams {
                step_um: DFTS_STEP_UM,
                tol: DFTS_TOL,
                max_iterations: DFTS_MAX_ITERATIONS,
                loop_test,
            };
            Box::new(DftsSearch::new(params, start.z).unwrap())
        }
    };
    let mut measure = kind.build();
    loop {
        let roi = rig.frame.gray8().unwrap().sub(x0, y0, side, side).unwrap();
        match search.tell(measure.score(roi).unwrap()).unwrap() {
            FocusStep::MoveTo { z_um } => {
                let here = rig.arm.position().unwrap();
                rig.arm
                    .move_to(Point3::new(here.x, here.y, z_um), SIM_SPEED_UM_PER_S)
                    .unwrap();
                rig.settle();
            }
            FocusStep::Done(outcome) => {
                return Some(Trial {
                    start_dz_um,
                    final_dz_um: rig.truth_tip().focus_offset_um,
                    moves: outcome.cost.moves,
                    travel_um: outcome.cost.travel_um,
                    dof_um: rig.dof_um,
                    detected_near_tip,
                });
            }
        }
    }
}

#[derive(Debug)]
struct Summary {
    trials: usize,
    undetected: usize,
    within: usize,
    mean_moves: f64,
    max_moves: u32,
    mean_travel_um: f64,
    mean_secs: f64,
    mean_final_um: f64,
    max_final_um: f64,
    closer_percent: f64,
}

fn summarise(trials: &[Option<Trial>]) -> Summary {
    let done: Vec<Trial> = trials.iter().flatten().copied().collect();
    let n = done.len().max(1) as f64;
    let mean = |f: &dyn Fn(&Trial) -> f64| done.iter().map(f).sum::<f64>() / n;
    let secs = |t: &Trial| {
        mm_control::MotionCost {
            moves: t.moves,
            travel_um: t.travel_um,
        }
        .time_secs(PAPER_SPEED_UM_PER_S, OVERHEAD_SECS_PER_MOVE)
        .unwrap()
    };
    Summary {
        trials: trials.len(),
        undetected: trials.iter().filter(|t| t.is_none()).count(),
        within: done
            .iter()
            .filter(|t| t.final_dz_um.abs() <= t.dof_um / 2.0)
            .count(),
        mean_moves: mean(&|t| f64::from(t.moves)),
        max_moves: done.iter().map(|t| t.moves).max().unwrap_or(0),
        mean_travel_um: mean(&|t| t.travel_um),
        mean_secs: mean(&secs),
        mean_final_um: mean(&|t| t.final_dz_um.abs()),
        max_final_um: done.iter().map(|t| t.final_dz_um.abs()).fold(0.0, f64::max),
        // Only meaningful for starts out of focus.
        closer_percent: 100.0 * mean(&|t| 1.0 - t.final_dz_um.abs() / t.start_dz_um.abs().max(t.dof_um)),
    }
}

fn report(label: &str, s: &Summary) {
    eprintln!(
        "{label}: {}/{} within DOF/2 ({} undetected); moves {:.1} mean, {} max; travel {:.0} µm; \
         {:.1} s at {PAPER_SPEED_UM_PER_S} µm/s; final |dz| {:.1} µm mean, {:.1} max; {:.0} % closer",
        s.within,
        s.trials,
        s.undetected,
        s.mean_moves,
        s.max_moves,
        s.mean_travel_um,
        s.mean_secs,
        s.mean_final_um,
        s.max_final_um,
        s.closer_percent
    );
}

/// The DFTS trial: seeds 0–24 from −375 and +375 µm.
fn dfts_trials(strategy: Strategy, kind: FocusMeasureKind) -> Vec<Option<Trial>> {
    (0..SEEDS)
        .flat_map(|seed| [-DFTS_OFFSET_UM, DFTS_OFFSET_UM].map(|offset| (seed, offset)))
        .map(|(seed, offset)| run_trial(Scene::Dfts, seed, offset, strategy, kind))
        .collect()
}

#[test]
fn bracket_fit_focuses_the_dfts_needle_from_375_um_within_half_the_depth_of_field() {
    let s = summarise(&dfts_trials(Strategy::BracketFit, FocusMeasureKind::Tenengrad));
    report("bracket-fit, Tenengrad", &s);
    assert_eq!(s.undetected, 0, "{s:?}");
    assert!(s.within * 100 >= 95 * s.trials, "{s:?}");
    assert!(s.max_moves <= 8, "{s:?}");
}

/// The DFTS Table I baseline on the same 50 trials (σ_hist, Δz = 25 µm, tol = 3 grey levels²),
/// beside the bracket-fit search on σ_hist. Ignored by default (about 35 s on 2 cores); run with
/// `cargo test -p mm-control --profile ci --test self_focus_sim dfts_table_i -- --ignored
/// --nocapture`. Measured 2026-12-14, within DOF/2, moves mean/max, final |dz| mean:
/// bracket-fit σ_hist 50/50, 6.5/8, 13.9 µm; DFTS |Δσ| ≥ tol 24 px ROI 23/50, 18.0/60, 194 µm;
/// DFTS literal Δσ ≥ tol 16/50, 5.9/16, 259 µm; DFTS 64 px ROI 11/50, 22.4/41, 45.6 µm.
#[test]
#[ignore = "slow baseline comparison; figures in the doc comment"]
fn dfts_table_i_on_the_same_trials() {
    let mut bracket_hist = None;
    for (label, strategy) in [
        ("bracket-fit, σ_hist", Strategy::BracketFit),
        (
            "DFTS |Δσ| ≥ tol, σ_hist 24 px",
            Strategy::Dfts {
                loop_test: DftsLoop::ChangeAtLeastTol,
                roi_side_px: ROI_SIDE_PX,
            },
        ),
        (
            "DFTS Δσ ≥ tol (literal), σ_hist 24 px",
            Strategy::Dfts {
                loop_test: DftsLoop::GainAtLeastTol,
                roi_side_px: ROI_SIDE_PX,
            },
        ),
        (
            "DFTS |Δσ| ≥ tol, σ_hist 64 px",
            Strategy::Dfts {
                loop_test: DftsLoop::ChangeAtLeastTol,
                roi_side_px: 64,
            },
        ),
    ] {
        let s = summarise(&dfts_trials(strategy, FocusMeasureKind::HistogramVariance));
        report(label, &s);
        match strategy {
            Strategy::BracketFit => bracket_hist = Some(s),
            Strategy::Dfts { .. } => {
                let better = bracket_hist.as_ref().unwrap();
                // The baseline's weaknesses, as measured: it succeeds less often and, when it
                // does not stop at once, takes more moves.
                assert!(s.within < better.within, "{label}: {s:?}");
                assert!(s.closer_percent < 90.0, "{label}: {s:?}");
            }
        }
    }
    let b = bracket_hist.unwrap();
    assert!(b.within * 100 >= 95 * b.trials, "{b:?}");
}

#[test]
fn bracket_fit_from_other_start_offsets() {
    // 0 to 8.9 depths of field, both signs, five seeds each.
    for offset_um in [0.0, 100.0, 250.0, 600.0] {
        let trials: Vec<Option<Trial>> = (0..5)
            .flat_map(|seed| [-offset_um, offset_um].map(|o| (seed, o)))
            .map(|(seed, o)| {
                run_trial(
                    Scene::Dfts,
                    seed,
                    o,
                    Strategy::BracketFit,
                    FocusMeasureKind::Tenengrad,
                )
            })
            .collect();
        let s = summarise(&trials);
        report(&format!("bracket-fit from ±{offset_um} µm"), &s);
        assert!(s.within + 1 >= s.trials, "±{offset_um} µm: {s:?}");
    }
}

#[test]
fn bracket_fit_finds_the_dip_of_the_simulated_glass_pipette() {
    // 40x/0.65 pipette scene: depth of field 1.6 µm; starts ±5 and ±10 µm (3 and 6 DOF). The
    // motion cue needs a dark tool, so the geometric detector (glass preset) finds the tip.
    for offset_um in [5.0, 10.0] {
        let trials: Vec<Option<Trial>> = (0..10)
            .flat_map(|seed| [-offset_um, offset_um].map(|o| (seed, o)))
            .map(|(seed, o)| {
                run_trial(
                    Scene::Pipette,
                    seed,
                    o,
                    Strategy::BracketFit,
                    FocusMeasureKind::Tenengrad,
                )
            })
            .collect();
        let s = summarise(&trials);
        report(&format!("bracket-fit, glass pipette, ±{offset_um} µm"), &s);
        let detected: Vec<Trial> = trials
            .iter()
            .flatten()
            .filter(|t| t.detected_near_tip)
            .copied()
            .collect();
        let within = detected
            .iter()
            .filter(|t| t.final_dz_um.abs() <= t.dof_um / 2.0)
            .count();
        eprintln!(
            "  {} of {} detected within 20 px of the tip; {within} of those end within DOF/2",
            detected.len(),
            trials.len()
        );
        assert!(
            detected.len() >= 16,
            "±{offset_um} µm: {} detected",
            detected.len()
        );
        assert!(within + 1 >= detected.len(), "±{offset_um} µm: {s:?}");
    }
}
