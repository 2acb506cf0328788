//! `micromanip calibrate`: marker-free camera↔robot calibration (dissection paper §III-B).
//!
//! The steps, as the paper's: find the tip (motion cue while the tool makes a small seeking
//! square), then move it through the calibration trajectory; after each move let it settle,
//! measure the tip (every point approached from the same side, so backlash is taken up alike;
//! the tracker's sub-pixel NCC measurement averaged over a few still frames;
//! the Kalman filter's estimate for the K methods), and pair it with the robot's reported
//! position. Every solver is fitted (SVDT, QT, Umeyama, affine; with and without the Kalman
//! filter; affine also with RANSAC and Huber) and validated on two fresh 50 µm trajectories, a
//! rectangle and a circle (the paper's #3 and #4). The best method by validation error is
//! written to `calib.toml`; `report.json` has every method's eq. 15 errors.
//!
//! On the simulator the report also gives each method's *true* error: the fitted map applied
//! to where the tip really appears (ground truth) against the robot position. That separates
//! the model's error from the detector's noise; the algorithm never sees it.

use std::fs;
use std::path::Path;

use anyhow::{bail, Context, Result};
use mm_calib::{
    calibrate, generate, Calibration, CalibrationFile, CalibrationMeta, ErrorStats, FieldOfView, HuberParams,
    Method, PixelScale, RansacParams, Robust, Shape, Solver, TipObservation, Trajectory, TrajectorySpec,
};
use mm_core::{utc_now_iso8601, Frame, PixelFormat, Point2, Point3, Px, Um};
use mm_rig::{Camera, Command, Guarded, Manipulator};
use mm_sim::{GroundTruth, SimCamera, SimManipulator, Simulator};
use mm_vision::tracker::TrackState;
use serde_json::json;

use crate::cli::{CalibrateArgs, SceneArgs};
use crate::detect_cmd::detector_by_name;
use crate::follow::{follower_for, FollowStep, TipFollower};
use crate::metrics::boxplot_svg;
use crate::output::prepare_dir;
use crate::sim_cmd::{load_config, positive};

/// The seeking square's side, as a share of the smaller side of the view.
pub(crate) const SEEK_SQUARE_SHARE_OF_VIEW: f64 = 0.08;
/// Seconds per side of the seeking square.
const SEEK_SECONDS_PER_SIDE: f64 = 0.5;
/// Give up seeking after this many seeking squares.
const MAX_SEEK_SQUARES: usize = 6;
/// Frames allowed for one move before it counts as stuck.
const MAX_MOVE_FRAMES: u64 = 3000;

/// One settled point: the robot's reported position, the measured and the filtered tip, and
/// (simulator) where the tip really was in the image.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Settled {
    robot: Point3<Um>,
    measured: Point2<Px>,
    filtered: Point2<Px>,
    truth: Point2<Px>,
}

pub(crate) struct Rig {
    pub(crate) camera: SimCamera,
    pub(crate) arm: Guarded<SimManipulator>,
    pub(crate) truth: GroundTruth,
    pub(crate) follower: TipFollower,
    pub(crate) frame: Frame,
    pub(crate) frames: u64,
    pub(crate) lost: u64,
    pub(crate) speed_um_per_s: f64,
    pub(crate) approach_um: f64,
}

impl Rig {
    /// Grabs and follows one frame.
    pub(crate) fn step(&mut self) -> Result<FollowStep> {
        self.camera.grab(&mut self.frame)?;
        self.frames += 1;
        let step = self.follower.observe(&self.frame)?;
        if let FollowStep::Tracked(u) = step {
            if u.state == TrackState::Lost {
                self.lost += 1;
            }
        }
        Ok(step)
    }

    /// Moves to `target` and follows the tip until the move has ended.
    pub(crate) fn move_to(&mut self, target: Point3<Um>) -> Result<()> {
        self.arm.send(Command::MoveTo {
            target,
            speed_um_per_s: self.speed_um_per_s,
        })?;
        for _ in 0..MAX_MOVE_FRAMES {
            self.step()?;
            let status = self.arm.status()?;
            if let Some(fault) = status.fault {
                self.arm.send(Command::Stop)?;
                bail!("the manipulator reported a fault ({fault:?}); motion stopped");
            }
            if !status.moving {
                return Ok(());
            }
        }
        self.arm.send(Command::Stop)?;
        bail!("the move to {target:?} did not finish in {MAX_MOVE_FRAMES} frames; motion stopped")
    }

    /// Moves the tool around a small square until the detector has found the tip.
    pub(crate) fn seek(&mut self, centre: Point3<Um>, side_um: f64) -> Result<()> {
        let h = side_um / 2.0;
        let corners = [(-h, -h), (h, -h), (h, h), (-h, h), (0.0, 0.0)];
        // Slow enough for the motion cue's consensus, a few px per frame.
        let travel_speed = std::mem::replace(&mut self.speed_um_per_s, side_um / SEEK_SECONDS_PER_SIDE);
        for _ in 0..MAX_SEEK_SQUARES {
            for (dx, dy) in corners {
                self.move_to(Point3::new(centre.x + dx, centre.y + dy, centre.z))?;
                if self.follower.is_tracking() {
                    self.speed_um_per_s = travel_speed;
                    return self.move_to(centre);
                }
            }
        }
        bail!(
            "the {} detector did not find the tip while the tool moved around a {side_um:.1} µm \
             square {MAX_SEEK_SQUARES} times",
            self.follower.detector_name()
        )
    }

    /// Visits each target, lets it settle and measures the tip; points where the tracker lost
    /// the tip are counted and left out.
    pub(crate) fn visit(
        &mut self,
        targets: &[Point3<Um>],
        settle_frames: u32,
        average_frames: u32,
    ) -> Result<Visit> {
        let mut visit = Visit::default();
        for &target in targets {
            // Always arrive from the same side, so the backlash is taken up the same way at
            // every point.
            let a = self.approach_um;
            self.move_to(Point3::new(target.x - a, target.y - a, target.z))?;
            self.move_to(target)?;
            for _ in 0..settle_frames {
                self.step()?;
            }
            let (mut measured_sum, mut truth_sum) = ((0.0, 0.0), (0.0, 0.0));
            let (mut n, mut filtered, mut lost) = (0u32, None, false);
            for _ in 0..average_frames {
                match self.step()? {
                    FollowStep::Tracked(u) if u.state == TrackState::Tracking => {
                        if let Some(m) = u.measured {
                            measured_sum = (measured_sum.0 + m.x, measured_sum.1 + m.y);
                            n += 1;
                        }
                        filtered = Some(u.filtered);
                    }
                    _ => lost = true,
                }
                let t = self.truth.last_frame_tip().map(|t| t.tip_px).unwrap_or_default();
                truth_sum = (truth_sum.0 + t.x, truth_sum.1 + t.y);
            }
            match (lost, filtered) {
                (false, Some(filtered)) if n > 0 => {
                    let robot = self.arm.status()?.position;
                    let (k, a) = (f64::from(n), f64::from(average_frames));
                    visit.points.push(Settled {
                        robot,
                        measured: Point2::new(measured_sum.0 / k, measured_sum.1 / k),
                        filtered,
                        truth: Point2::new(truth_sum.0 / a, truth_sum.1 / a),
                    });
                }
                _ => visit.lost_points += 1,
            }
        }
        Ok(visit)
    }
}

#[derive(Debug, Default)]
pub(crate) struct Visit {
    pub(crate) points: Vec<Settled>,
    pub(crate) lost_points: usize,
}

impl Visit {
    pub(crate) fn observations(&self, filtered: bool) -> Vec<TipObservation> {
        self.points
            .iter()
            .map(|p| TipObservation {
                robot: p.robot.xy(),
                tip: if filtered { p.filtered } else { p.measured },
            })
            .collect()
    }
}

/// The methods compared: the paper's four, Umeyama and affine with and without the filter, and
/// affine with each robust option.
fn methods(seed: u64) -> Vec<Method> {
    let mut all = Vec::new();
    for solver in Solver::ALL {
        for kalman_filtered in [false, true] {
            all.push(Method {
                kalman_filtered,
                ..Method::new(solver)
            });
        }
    }
    all.push(Method {
        robust: Robust::Ransac(RansacParams {
            seed,
            ..RansacParams::default()
        }),
        ..Method::new(Solver::Affine)
    });
    all.push(Method {
        robust: Robust::Huber(HuberParams::default()),
        ..Method::new(Solver::Affine)
    });
    all
}

fn shape_by_name(name: &str) -> Result<Shape> {
    Ok(match name {
        "rectangle" => Shape::rectangle(),
        "circle" => Shape::circle(),
        "grid" => Shape::grid(),
        "cross" => Shape::cross(),
        other => bail!("--trajectory {other:?} is not a trajectory; choose rectangle, circle, grid or cross"),
    })
}

/// The method's true error on the validation points: the map applied to where the tip really
/// appeared, against the robot's position (simulator ground truth, evaluation only).
fn true_errors(calibration: &Calibration, points: &[Settled]) -> Vec<f64> {
    points
        .iter()
        .map(|p| (calibration.robot_from_image * p.truth).distance(&p.robot.xy()))
        .collect()
}

fn stats_json(stats: &ErrorStats) -> serde_json::Value {
    json!({
        "count": stats.count, "mean": stats.mean, "median": stats.median, "q1": stats.q1,
        "q3": stats.q3, "min": stats.min, "max": stats.max, "rms": stats.rms,
    })
}

/// Runs `calibrate`.
pub fn run(args: &CalibrateArgs) -> Result<()> {
    let shape = shape_by_name(&args.trajectory)?;
    if args.average_frames == 0 {
        bail!("--average-frames must be at least 1");
    }
    let step_um = positive("--step-um", Some(args.step_um))?.unwrap_or(args.step_um);
    if !(args.approach_um.is_finite() && args.approach_um >= 0.0) {
        bail!(
            "--approach-um must be zero or a positive number of µm, not {}",
            args.approach_um
        );
    }
    let scene_args = SceneArgs {
        scene: args.sim.clone(),
        seed: args.seed,
        config: args.config.clone(),
    };
    let (scene, mut config) = load_config(&scene_args)?;
    let above = args.plane_above_specimen_um;
    if !(above.is_finite() && above >= 0.0) {
        bail!("--plane-above-specimen-um must be zero or a positive number of µm, not {above}");
    }
    // Calibrate with the tip in focus just above the specimen, so it does not cut (bringing a
    // tip to focus is `micromanip focus`).
    config.optics.focal_plane_z_um = config.specimen.thickness_um + above;
    config.manipulator.start_focus_offset_um = 0.0;
    let view_um = FieldOfView {
        width_um: config.um_per_px() * f64::from(config.camera.width_px),
        height_um: config.um_per_px() * f64::from(config.camera.height_px),
    };
    let magnification = config.optics.magnification;
    let speed = positive("--speed-um-per-s", args.speed_um_per_s)?
        .unwrap_or(view_um.width_um.min(view_um.height_um) / 2.0);
    prepare_dir(&args.out, args.overwrite)?;

    let sim = Simulator::new(config, args.seed)?;
    let um_per_px = sim.um_per_px();
    let device = sim.manipulator();
    let limits = device.limits();
    let detector = detector_by_name(&args.detector, None, "steel", Some(um_per_px)).context("--detector")?;
    let mut rig = Rig {
        camera: sim.camera(),
        arm: Guarded::new(device, limits)?,
        truth: sim.ground_truth(),
        follower: follower_for(detector, Some(um_per_px))?,
        frame: Frame::new(1, 1, PixelFormat::Gray8)?,
        frames: 0,
        lost: 0,
        speed_um_per_s: speed,
        approach_um: args.approach_um,
    };
    let start = rig.arm.position()?;
    rig.seek(
        start,
        SEEK_SQUARE_SHARE_OF_VIEW * view_um.width_um.min(view_um.height_um),
    )?;
    eprintln!("tip found after {} frames; calibrating", rig.frames);

    let spec = TrajectorySpec {
        step_um,
        ..TrajectorySpec::new(shape, start.xy(), start.z).fitted_to(view_um)
    };
    let trajectory: Trajectory = generate(&spec).context("--trajectory")?;
    let calibration_visit = rig.visit(&trajectory.targets, args.settle_frames, args.average_frames)?;
    let validations = [
        (
            "rectangle-50um",
            TrajectorySpec::validation_rectangle(start.xy(), start.z),
        ),
        (
            "circle-50um",
            TrajectorySpec::validation_circle(start.xy(), start.z),
        ),
    ];
    let mut validation_visits = Vec::new();
    for (name, spec) in validations {
        let targets = generate(&spec).with_context(|| format!("validation trajectory {name}"))?;
        validation_visits.push((
            name,
            rig.visit(&targets.targets, args.settle_frames, args.average_frames)?,
        ));
    }
    rig.arm.send(Command::Stop)?;

    let scale = PixelScale::new(um_per_px)?;
    let mut rows = Vec::new();
    let mut best: Option<(f64, Calibration, Method)> = None;
    for method in methods(args.seed) {
        let observations = calibration_visit.observations(method.kalman_filtered);
        let name = method.name();
        let calibration = match calibrate(&observations, &method, scale) {
            Ok(c) => c,
            Err(e) => {
                rows.push(json!({ "method": name, "error": e.to_string() }));
                continue;
            }
        };
        let mut per_validation = serde_json::Map::new();
        let mut all_errors = Vec::new();
        let mut all_true = Vec::new();
        for (vname, visit) in &validation_visits {
            let (errors, stats) = calibration.validate(&visit.observations(method.kalman_filtered))?;
            let truth = true_errors(&calibration, &visit.points);
            per_validation.insert(
                (*vname).to_owned(),
                json!({
                    "errors_um": errors,
                    "stats_um": stats_json(&stats),
                    "true_errors_um": truth,
                    "true_stats_um": stats_json(&ErrorStats::from_errors(&truth)?),
                }),
            );
            all_errors.extend(errors);
            all_true.extend(truth);
        }
        let validation = ErrorStats::from_errors(&all_errors)?;
        let true_stats = ErrorStats::from_errors(&all_true)?;
        rows.push(json!({
            "method": name,
            "calibration_residual_um": stats_json(&calibration.stats),
            "calibration_errors_um": calibration.errors_um,
            "inliers": calibration.inlier_count(),
            "measured_um_per_px": calibration.measured_um_per_px(),
            "validation_um": stats_json(&validation),
            "validation_true_um": stats_json(&true_stats),
            "validations": per_validation,
        }));
        if best.as_ref().is_none_or(|(m, _, _)| validation.mean < *m) {
            best = Some((validation.mean, calibration, method));
        }
    }
    let Some((chosen_mean_um, chosen, chosen_method)) = best else {
        bail!("no calibration method succeeded; see the reasons in the report");
    };

    let mut file = CalibrationFile::new(
        &chosen,
        CalibrationMeta {
            date: utc_now_iso8601(),
            magnification,
            robot_z_um: start.z,
        },
    )?;
    for (vname, visit) in &validation_visits {
        let (_, stats) = chosen.validate(&visit.observations(chosen_method.kalman_filtered))?;
        file.add_validation(*vname, stats);
    }
    let calib_path = args.out.join("calib.toml");
    file.save(&calib_path)?;

    let report = json!({
        "source": format!("simulator scene {} seed {}", scene.name(), args.seed),
        "trajectory": args.trajectory,
        "step_um": trajectory.step_um,
        "points": calibration_visit.points.len(),
        "points_lost": calibration_visit.lost_points,
        "validation_points": validation_visits.iter().map(|(n, v)| json!({"name": n, "points": v.points.len(), "lost": v.lost_points})).collect::<Vec<_>>(),
        "um_per_px_nominal": um_per_px,
        "frames": rig.frames,
        "frames_lost": rig.lost,
        "chosen_method": chosen.method,
        "methods": rows,
        "notes": "errors are the dissection paper's eq. 15 in µm: |robot_from_image · tip − robot| per point. validation_um: on the fresh 50 µm rectangle and circle, against the detected tips (what a rig can measure); validation_true_um: the same map applied to the true tips (simulator ground truth), i.e. the calibration's own error without the detector's noise; calibration_residual_um: on the calibration points themselves",
    });
    let report_path = args.out.join("report.json");
    fs::write(&report_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", report_path.display()))?;
    write_table_and_plot(&args.out, &report)?;
    eprintln!(
        "calibrated with {} points ({} lost); best method {} (validation mean {:.3} µm); wrote calib.toml, \
         report.json, table.md, boxplot.svg to {}",
        calibration_visit.points.len(),
        calibration_visit.lost_points,
        chosen.method,
        chosen_mean_um,
        args.out.display()
    );
    Ok(())
}

/// `table.md` (the paper's Table II layout: one row per method) and `boxplot.svg` (Fig. 9: the
/// validation errors per method).
fn write_table_and_plot(out: &Path, report: &serde_json::Value) -> Result<()> {
    let mut table = String::from(
        "| method | validation mean (µm) | median | q1 | q3 | max | true mean (µm) | calibration residual mean (µm) |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let mut boxes = Vec::new();
    for row in report["methods"].as_array().into_iter().flatten() {
        let name = row["method"].as_str().unwrap_or_default();
        let v = &row["validation_um"];
        if v.is_null() {
            table.push_str(&format!("| {name} | failed: {} | | | | | | |\n", row["error"]));
            continue;
        }
        let f = |x: &serde_json::Value| x.as_f64().unwrap_or(f64::NAN);
        table.push_str(&format!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
            f(&v["mean"]),
            f(&v["median"]),
            f(&v["q1"]),
            f(&v["q3"]),
            f(&v["max"]),
            f(&row["validation_true_um"]["mean"]),
            f(&row["calibration_residual_um"]["mean"]),
        ));
        boxes.push((
            name.to_owned(),
            [
                f(&v["min"]),
                f(&v["q1"]),
                f(&v["median"]),
                f(&v["q3"]),
                f(&v["max"]),
            ],
        ));
    }
    let table_path = out.join("table.md");
    fs::write(&table_path, table).with_context(|| format!("cannot write {}", table_path.display()))?;
    let svg_path = out.join("boxplot.svg");
    fs::write(
        &svg_path,
        boxplot_svg(&boxes, "validation error per method (eq. 15), µm"),
    )
    .with_context(|| format!("cannot write {}", svg_path.display()))?;
    Ok(())
}
