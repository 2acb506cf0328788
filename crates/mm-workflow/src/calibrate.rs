//! `calibrate`: marker-free camera↔robot calibration (dissection paper §III-B).
//!
//! The steps, as the paper's: find the tip (the motion cue while the tool makes a small seeking
//! square), then move it through the calibration trajectory; after each move let it settle,
//! measure the tip (every point approached from the same side, so backlash is taken up alike;
//! the tracker's sub-pixel NCC measurement averaged over a few still frames; the Kalman
//! filter's estimate for the K methods), and pair it with the robot's reported position. Every
//! solver is fitted (SVDT, QT, Umeyama, affine; with and without the Kalman filter; affine also
//! with RANSAC and Huber) and validated on two fresh 50 µm trajectories, a rectangle and a
//! circle (the paper's #3 and #4). The best method by validation error is chosen.
//!
//! With ground truth (the simulator) the report also gives each method's *true* error: the
//! fitted map applied to where the tip really appears against the robot position. That
//! separates the model's error from the detector's noise; the algorithm never sees it.
//!
//! [`affine_calibration`] is the short sequence `dissect` and `dfts` share: seek, the 4x4
//! rectangle, one affine fit, no validation.

use std::collections::BTreeMap;

use mm_calib::{
    calibrate, generate, Calibration, ErrorStats, FieldOfView, HuberParams, Method, PixelScale, RansacParams,
    Robust, Shape, Solver, Trajectory, TrajectorySpec,
};
use mm_core::Point3;
use mm_rig::{Camera, Command, Focus, Manipulator};
use serde::{Deserialize, Serialize};

use crate::config::{non_negative, positive, ConfigError};
use crate::event::{Ending, Phase, ProgressUnit};
use crate::follow::{DetectorKind, FollowerSpec};
use crate::moves::{Settled, Visit, SEEK_SQUARE_SHARE_OF_VIEW};
use crate::run::{Abort, Run};

/// The calibration trajectory's shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrajectoryShape {
    /// 4x4 steps around a rectangle.
    Rectangle,
    /// 16 points on a circle.
    Circle,
    /// A 5x5 grid.
    Grid,
    /// A cross.
    Cross,
}

impl TrajectoryShape {
    /// The name used in reports.
    pub fn name(self) -> &'static str {
        match self {
            TrajectoryShape::Rectangle => "rectangle",
            TrajectoryShape::Circle => "circle",
            TrajectoryShape::Grid => "grid",
            TrajectoryShape::Cross => "cross",
        }
    }

    fn shape(self) -> Shape {
        match self {
            TrajectoryShape::Rectangle => Shape::rectangle(),
            TrajectoryShape::Circle => Shape::circle(),
            TrajectoryShape::Grid => Shape::grid(),
            TrajectoryShape::Cross => Shape::cross(),
        }
    }
}

/// What `calibrate` does; every field has a documented default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrateConfig {
    /// The calibration trajectory (default rectangle).
    pub trajectory: TrajectoryShape,
    /// Step between calibration points, µm; shrunk so the trajectory fits the view (50).
    pub step_um: f64,
    /// Path speed of the moves, µm/s (default: half the view per second).
    pub speed_um_per_s: Option<f64>,
    /// Frames to wait after a move has ended before measuring (15).
    pub settle_frames: u32,
    /// Every point is approached from this far below it in x and y, µm (5; 0: straight there).
    pub approach_um: f64,
    /// Still frames whose tip measurements are averaged per point (5).
    pub average_frames: u32,
    /// How the tip is found first (motion-cue: the tool makes a small seeking square).
    pub detector: DetectorKind,
    /// Seed of the RANSAC variant's sampling.
    pub ransac_seed: u64,
}

impl Default for CalibrateConfig {
    fn default() -> Self {
        Self {
            trajectory: TrajectoryShape::Rectangle,
            step_um: 50.0,
            speed_um_per_s: None,
            settle_frames: 15,
            approach_um: 5.0,
            average_frames: 5,
            detector: DetectorKind::MotionCue,
            ransac_seed: 7,
        }
    }
}

impl CalibrateConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("step_um", self.step_um)?;
        if let Some(s) = self.speed_um_per_s {
            positive("speed_um_per_s", s)?;
        }
        non_negative("approach_um", self.approach_um)?;
        if self.average_frames == 0 {
            return Err(ConfigError::new("average_frames", "must be at least 1"));
        }
        if self.detector == DetectorKind::Template {
            return Err(ConfigError::new(
                "detector",
                "the template detector needs a template image; choose motion-cue or geometric",
            ));
        }
        Ok(())
    }
}

/// How many points a validation trajectory measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValidationPoints {
    /// The trajectory.
    pub name: String,
    /// Points measured.
    pub points: usize,
    /// Points lost.
    pub lost: usize,
}

/// One method's errors on one validation trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValidationErrors {
    /// Eq. 15 per point, against the detected tips, µm.
    pub errors_um: Vec<f64>,
    /// Their statistics.
    pub stats_um: ErrorStats,
    /// The same map applied to the true tips (ground truth), µm.
    pub true_errors_um: Option<Vec<f64>>,
    /// Their statistics.
    pub true_stats_um: Option<ErrorStats>,
}

/// One method's fit and validation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodResult {
    /// The paper's name (SVDT, QTK, AFFINE+RANSAC, …).
    pub method: String,
    /// Why it could not be fitted, when it could not.
    pub error: Option<String>,
    /// Residual on the calibration points.
    pub calibration_residual_um: Option<ErrorStats>,
    /// Per calibration point, µm.
    pub calibration_errors_um: Vec<f64>,
    /// Inliers (robust methods).
    pub inliers: Option<usize>,
    /// The pixel size the map implies, µm.
    pub measured_um_per_px: Option<f64>,
    /// Over both validation trajectories, against the detected tips.
    pub validation_um: Option<ErrorStats>,
    /// Over both, against the true tips (ground truth).
    pub validation_true_um: Option<ErrorStats>,
    /// Per validation trajectory.
    pub validations: BTreeMap<String, ValidationErrors>,
}

/// What `calibrate` measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrateReport {
    /// Where the frames came from.
    pub source: String,
    /// The config run.
    pub config: CalibrateConfig,
    /// The trajectory's shape.
    pub trajectory: TrajectoryShape,
    /// The step actually used, µm (shrunk to fit the view).
    pub step_um: Option<f64>,
    /// Calibration points measured.
    pub points: usize,
    /// Calibration points lost.
    pub points_lost: usize,
    /// The validation trajectories.
    pub validation_points: Vec<ValidationPoints>,
    /// Nominal pixel size, µm.
    pub um_per_px_nominal: f64,
    /// Frames grabbed.
    pub frames: u64,
    /// Frames where the tracker had lost the tip.
    pub frames_lost: u64,
    /// The best method by validation mean.
    pub chosen_method: Option<String>,
    /// Its validation mean, µm.
    pub chosen_validation_mean_um: Option<f64>,
    /// Every method.
    pub methods: Vec<MethodResult>,
    /// How the run ended.
    pub ending: Ending,
    /// What the figures mean.
    pub notes: &'static str,
    /// The chosen calibration (for the calibration file).
    #[serde(skip)]
    pub chosen: Option<(Calibration, Method)>,
    /// The validation visits, per trajectory (for the calibration file).
    #[serde(skip)]
    pub validation_visits: Vec<(String, Visit)>,
    /// The robot z the calibration was made at, µm.
    pub robot_z_um: Option<f64>,
}

const NOTES: &str = "errors are the dissection paper's eq. 15 in µm: |robot_from_image · tip − robot| per point. validation_um: on the fresh 50 µm rectangle and circle, against the detected tips (what a rig can measure); validation_true_um: the same map applied to the true tips (simulator ground truth), i.e. the calibration's own error without the detector's noise; calibration_residual_um: on the calibration points themselves";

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

/// The field of view in µm, from the nominal pixel size and the camera's format.
pub fn field_of_view<C: Camera, M: Manipulator, F: Focus>(
    run: &Run<'_, C, M, F>,
) -> Result<(FieldOfView, f64), Abort> {
    let Some(um_per_px) = run.rig().info().um_per_px else {
        return Err(Abort::failed(
            "the rig's pixel size is unknown (give the objective's µm per pixel in the rig file)",
        ));
    };
    let format = run.rig().camera().format();
    Ok((
        FieldOfView {
            width_um: um_per_px * f64::from(format.width),
            height_um: um_per_px * f64::from(format.height),
        },
        um_per_px,
    ))
}

/// The map applied to where the tip really appeared, against the robot's position (ground
/// truth, evaluation only); `None` without ground truth.
fn true_errors(calibration: &Calibration, points: &[Settled]) -> Option<Vec<f64>> {
    points
        .iter()
        .map(|p| {
            p.truth
                .map(|t| (calibration.robot_from_image * t).distance(&p.robot.xy()))
        })
        .collect()
}

/// Runs `calibrate` on the rig. The tip must start in view, in focus, clear of the specimen.
pub fn run_calibrate<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &CalibrateConfig,
) -> Result<CalibrateReport, ConfigError> {
    config.validate()?;
    let mut report = CalibrateReport {
        source: run.rig().info().source.clone(),
        config: config.clone(),
        trajectory: config.trajectory,
        step_um: None,
        points: 0,
        points_lost: 0,
        validation_points: Vec::new(),
        um_per_px_nominal: run.rig().info().um_per_px.unwrap_or(f64::NAN),
        frames: 0,
        frames_lost: 0,
        chosen_method: None,
        chosen_validation_mean_um: None,
        methods: Vec::new(),
        ending: Ending::Completed,
        notes: NOTES,
        chosen: None,
        validation_visits: Vec::new(),
        robot_z_um: None,
    };
    let result = body(run, config, &mut report);
    report.frames = run.frames();
    report.frames_lost = run.frames_lost();
    report.ending = run.finish(result);
    Ok(report)
}

fn body<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &CalibrateConfig,
    report: &mut CalibrateReport,
) -> Result<(), Abort> {
    let (view_um, um_per_px) = field_of_view(run)?;
    let tool = run.rig().info().tool;
    run.start_follower(
        FollowerSpec {
            detector: config.detector,
            tool,
            um_per_px: Some(um_per_px),
            keep_first_template: false,
        },
        None,
    )?;
    run.speed_um_per_s = config
        .speed_um_per_s
        .unwrap_or(view_um.width_um.min(view_um.height_um) / 2.0);
    run.approach_um = config.approach_um;
    let start = run.position()?;
    report.robot_z_um = Some(start.z);
    run.set_phase(Phase::Seek);
    run.seek(
        start,
        SEEK_SQUARE_SHARE_OF_VIEW * view_um.width_um.min(view_um.height_um),
    )?;
    let seek_frames = run.frames();
    run.info(format!("tip found after {seek_frames} frames; calibrating"));

    let spec = TrajectorySpec {
        step_um: config.step_um,
        ..TrajectorySpec::new(config.trajectory.shape(), start.xy(), start.z).fitted_to(view_um)
    };
    let trajectory: Trajectory = generate(&spec).map_err(|e| Abort::failed(format!("trajectory: {e}")))?;
    report.step_um = Some(trajectory.step_um);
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
    let mut validation_targets = Vec::new();
    for (name, spec) in validations {
        let targets =
            generate(&spec).map_err(|e| Abort::failed(format!("validation trajectory {name}: {e}")))?;
        validation_targets.push((name, targets.targets));
    }
    let total =
        (trajectory.targets.len() + validation_targets.iter().map(|v| v.1.len()).sum::<usize>()) as u64;
    run.set_phase(Phase::Calibrate);
    run.progress(0, total, ProgressUnit::Points);
    let calibration_visit = visit_with_progress(run, &trajectory.targets, config, 0, total)?;
    report.points = calibration_visit.points.len();
    report.points_lost = calibration_visit.lost_points;
    run.set_phase(Phase::Validate);
    let mut done = trajectory.targets.len() as u64;
    for (name, targets) in &validation_targets {
        let visit = visit_with_progress(run, targets, config, done, total)?;
        done += targets.len() as u64;
        report.validation_points.push(ValidationPoints {
            name: (*name).to_owned(),
            points: visit.points.len(),
            lost: visit.lost_points,
        });
        report.validation_visits.push(((*name).to_owned(), visit));
    }
    run.send(Command::Stop)?;

    let scale = PixelScale::new(um_per_px)?;
    let mut best: Option<(f64, Calibration, Method)> = None;
    for method in methods(config.ransac_seed) {
        let observations = calibration_visit.observations(method.kalman_filtered);
        let name = method.name();
        let calibration = match calibrate(&observations, &method, scale) {
            Ok(c) => c,
            Err(e) => {
                report.methods.push(MethodResult {
                    method: name,
                    error: Some(e.to_string()),
                    calibration_residual_um: None,
                    calibration_errors_um: Vec::new(),
                    inliers: None,
                    measured_um_per_px: None,
                    validation_um: None,
                    validation_true_um: None,
                    validations: BTreeMap::new(),
                });
                continue;
            }
        };
        let mut validations = BTreeMap::new();
        let (mut all_errors, mut all_true) = (Vec::new(), Some(Vec::new()));
        for (vname, visit) in &report.validation_visits {
            let (errors, stats) = calibration.validate(&visit.observations(method.kalman_filtered))?;
            let truth = true_errors(&calibration, &visit.points);
            let true_stats = truth.as_deref().map(ErrorStats::from_errors).transpose()?;
            all_errors.extend_from_slice(&errors);
            match (&mut all_true, &truth) {
                (Some(all), Some(t)) => all.extend_from_slice(t),
                _ => all_true = None,
            }
            validations.insert(
                vname.clone(),
                ValidationErrors {
                    errors_um: errors,
                    stats_um: stats,
                    true_errors_um: truth,
                    true_stats_um: true_stats,
                },
            );
        }
        let validation = ErrorStats::from_errors(&all_errors)?;
        let true_stats = all_true.as_deref().map(ErrorStats::from_errors).transpose()?;
        report.methods.push(MethodResult {
            method: name,
            error: None,
            calibration_residual_um: Some(calibration.stats),
            calibration_errors_um: calibration.errors_um.clone(),
            inliers: Some(calibration.inlier_count()),
            measured_um_per_px: Some(calibration.measured_um_per_px()),
            validation_um: Some(validation),
            validation_true_um: true_stats,
            validations,
        });
        if best.as_ref().is_none_or(|(m, _, _)| validation.mean < *m) {
            best = Some((validation.mean, calibration, method));
        }
    }
    let Some((mean, chosen, method)) = best else {
        return Err(Abort::failed(
            "no calibration method succeeded; see the reasons in the report",
        ));
    };
    run.set_calibration(
        chosen.robot_from_image,
        chosen.method.clone(),
        chosen.stats.mean,
        calibration_visit.points.len(),
    );
    report.chosen_method = Some(chosen.method.clone());
    report.chosen_validation_mean_um = Some(mean);
    report.chosen = Some((chosen, method));
    Ok(())
}

fn visit_with_progress<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    targets: &[Point3<mm_core::Um>],
    config: &CalibrateConfig,
    done_before: u64,
    total: u64,
) -> Result<Visit, Abort> {
    let mut visit = Visit::default();
    for (i, target) in targets.iter().enumerate() {
        let one = run.visit(
            std::slice::from_ref(target),
            config.settle_frames,
            config.average_frames,
        )?;
        visit.points.extend(one.points);
        visit.lost_points += one.lost_points;
        run.progress(done_before + i as u64 + 1, total, ProgressUnit::Points);
    }
    Ok(visit)
}

/// Frames to settle and to average at each point of the short calibration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AffineCalibrationParams {
    /// Step between the 4x4 rectangle's points, µm.
    pub step_um: f64,
    /// Frames after a move before measuring.
    pub settle_frames: u32,
    /// Frames averaged.
    pub average_frames: u32,
    /// Approach from this far below in x and y, µm.
    pub approach_um: f64,
}

/// The short calibration `dissect` and `dfts` share: seek the tip with a small square about
/// `start`, visit the 4x4 rectangle, fit one affine map (no validation). The follower must be
/// started; the tool ends where the last point left it.
pub fn affine_calibration<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    start: Point3<mm_core::Um>,
    params: AffineCalibrationParams,
) -> Result<(Calibration, Visit), Abort> {
    let (view_um, um_per_px) = field_of_view(run)?;
    let view_min = view_um.width_um.min(view_um.height_um);
    run.speed_um_per_s = view_min / 2.0;
    run.approach_um = params.approach_um;
    run.set_phase(Phase::Seek);
    run.seek(start, SEEK_SQUARE_SHARE_OF_VIEW * view_min)?;
    run.set_phase(Phase::Calibrate);
    let spec = TrajectorySpec {
        step_um: params.step_um,
        ..TrajectorySpec::new(Shape::rectangle(), start.xy(), start.z).fitted_to(view_um)
    };
    let trajectory = generate(&spec).map_err(|e| Abort::failed(format!("calibration trajectory: {e}")))?;
    let visit = run.visit(&trajectory.targets, params.settle_frames, params.average_frames)?;
    let calibration = calibrate(
        &visit.observations(false),
        &Method::new(Solver::Affine),
        PixelScale::new(um_per_px)?,
    )
    .map_err(|e| Abort::failed(format!("affine calibration: {e}")))?;
    run.set_calibration(
        calibration.robot_from_image,
        calibration.method.clone(),
        calibration.stats.mean,
        visit.points.len(),
    );
    Ok((calibration, visit))
}
