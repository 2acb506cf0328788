//! # mm-calib: marker-free camera-robot calibration
//!
//! ## Overview
//! The dissection paper's §III-B: move the needle tip through known robot positions in the plane
//! of focus, detect it in each image, and fit the transform between camera and robot. This
//! crate holds the solvers (Arun's SVD — SVDT, Horn's quaternion — QT, Umeyama's similarity, and
//! least-squares affine maps, in 2-D and 3-D), robust wrappers (RANSAC, Huber IRLS), the paper's
//! eq. 15 error and its statistics (Table II, Fig. 9), the calibration file, a drift monitor and
//! the calibration/validation trajectories. It depends on `mm-core` only: no devices, no
//! simulator, no clock, no Kalman filter (see *Conventions*).
//!
//! ## Entry points
//! Solvers, `a_from_b = fit(a_points, b_points)` (each has a `_weighted` twin for IRLS):
//! - [`fit_rigid2_svd`], [`fit_rigid3_svd`]: Arun's SVD rigid fit with the reflection fix (SVDT).
//! - [`fit_rigid2_horn`], [`fit_rigid3_horn`]: Horn's closed-form unit-quaternion rigid fit (QT).
//! - [`fit_similarity2_umeyama`], [`fit_similarity3_umeyama`]: rotation + uniform scale +
//!   translation (Umeyama 1991).
//! - [`fit_affine2`], [`fit_affine3`]: least-squares affine maps.
//!
//! Robustness, errors:
//! - [`ransac`]: seeded RANSAC around any solver, with a fixed threshold (MSAC scoring) or an
//!   automatic one (least median of squares and its robust scale), then an inlier refit.
//! - [`huber_irls`]: Huber-weighted iteratively reweighted least squares, around any solver.
//! - [`point_errors2`], [`point_errors3`]: eq. 15 per point; [`ErrorStats::from_errors`]: mean,
//!   median, quartiles, min, max, RMS.
//!
//! The workflow:
//! - [`generate`] with a [`TrajectorySpec`]: robot targets (cross, rectangle, circle, grid at
//!   50 µm steps, shrunk to fit the view; the paper's 50 µm validation rectangle and circle).
//! - [`calibrate`]: [`TipObservation`]s and a [`Method`] (SVDT, SVDTK, QT, QTK, UMEYAMA, AFFINE;
//!   plain, `+RANSAC` or `+HUBER`) → a [`Calibration`] (`robot_from_image`, its inverse, eq. 15
//!   errors); [`Calibration::validate`] scores it on a fresh trajectory.
//! - [`CalibrationFile::new`], [`CalibrationFile::save`], [`CalibrationFile::load`]: the TOML file,
//!   validated field by field on load; typed accessors
//!   [`CalibrationFile::robot_from_image`] and [`CalibrationFile::image_from_robot`].
//! - [`DriftMonitor::check`]: flags when the observed tip departs from the calibration by more
//!   than a threshold in most of the last few checks.
//! - [`PixelScale`]: the typed px → µm step into the metric image space [`ImageUm`].
//! - [`XorShift64Star`]: the seedable generator behind RANSAC (also handy for test noise).
//!
//! ## Conventions
//! - Frames: image [`mm_core::Px`] (x right, y down), robot [`mm_core::Um`] (the manipulator's
//!   axes, µm), and the metric image [`ImageUm`] = image px × nominal µm/px. Transforms are
//!   named `a_from_b`; solvers take their arguments in the order of the name and minimise the
//!   error in the destination frame, so `robot_from_image` fitted this way minimises eq. 15 in
//!   robot µm, as the paper does.
//! - **Well-posedness.** The camera measures only x, y in the focal plane; z comes from focus.
//!   The calibration trajectory keeps the robot at one z (the plane in focus), so the problem
//!   solved is robot (x, y) ↦ image (x, y) in that plane, a 2-D map:
//!   * In general it is *affine* (6 parameters): the robot axes are rotated, tilted by up to a
//!     few degrees and have per-axis scale errors, and the plane's image is an affine
//!     projection of them. [`fit_affine2`] fits it exactly and needs ≥ 3 non-collinear points.
//!   * A *similarity* ([`fit_similarity2_umeyama`], ≥ 2 distinct points; collinear is fine in
//!     2-D) assumes equal scales on both axes; its scale is the measured µm/px.
//!   * A *rigid* fit (SVDT, QT; ≥ 2 distinct points) compares lengths, so both sides must be in
//!     µm: image px × the nominal µm/px ([`PixelScale::to_image_um`], a typed step into
//!     [`ImageUm`]). Any scale error (nominal µm/px, robot step calibration, tilt foreshortening)
//!     is then not absorbed but left in the residual: a rigid fit's eq. 15 error *reveals* the
//!     scale error, roughly `|s − 1| ×` the distance from the trajectory's centre.
//!   * The 3-D fits need z on both sides: the robot's z, and for the image the focus position at
//!     which the tip is sharp ([`PixelScale::to_image_um3`]). Rigid and similarity fits are
//!     determined by one plane of non-collinear points (Arun's coplanar case); a 3-D affine fit
//!     needs points at two or more heights ([`CalibError::Coplanar`] otherwise).
//!
//!   The 2-D calibration holds in the calibration plane; off it, the axes' tilt moves the tip by
//!   about `sin(tilt) × Δz` (≤ 3.5 % of Δz at 2°).
//! - Mirrors: rigid and similarity fits return proper rotations (Arun/Umeyama's reflection fix).
//!   A camera path that mirrors the image gives them large residuals; the affine fit's negative
//!   determinant shows it.
//! - Kalman filtering (the paper's K variants) happens upstream: the tip tracker in `mm-vision`
//!   already runs the paper's constant-velocity filter (eq. 8–10), so the caller fits the same
//!   solver to raw and to filtered detections and labels the latter with
//!   [`Method::kalman_filtered`]. Keeping the filter out of this crate keeps one implementation
//!   and keeps `mm-calib` free of time and frame rates.
//! - Degenerate input (too few points, coincident, collinear or coplanar sets, NaN, mismatched
//!   lengths) is a [`CalibError`], never a panic.
//!
//! ## Example
//! ```
//! use mm_calib::{calibrate, generate, Method, PixelScale, Shape, Solver, TipObservation, TrajectorySpec};
//! use mm_core::{Affine2, Point2, Px, Um, Vector2};
//!
//! // A rig whose camera sees the robot rotated by 30° with 0.5 µm/px and 2 % more scale on y.
//! let (s, c) = 30f64.to_radians().sin_cos();
//! let image_from_robot = Affine2::<Px, Um>::new(
//!     [[2.0 * c, -2.0 * s], [2.0 * s / 1.02, 2.0 * c / 1.02]],
//!     Vector2::new(-900.0, -1800.0),
//! );
//! let spec = TrajectorySpec::new(Shape::rectangle(), Point2::new(1000.0, 1000.0), 50.0);
//! let targets = generate(&spec).unwrap().targets_xy();
//! let observations: Vec<TipObservation> = targets
//!     .iter()
//!     .map(|&robot| TipObservation { robot, tip: image_from_robot * robot })
//!     .collect();
//! let scale = PixelScale::new(0.5).unwrap();
//!
//! let affine = calibrate(&observations, &Method::new(Solver::Affine), scale).unwrap();
//! assert!(affine.stats.max < 1e-9);
//! // The rigid fit cannot absorb the 2 % scale error; its residual shows it.
//! let qt = calibrate(&observations, &Method::new(Solver::RigidHorn), scale).unwrap();
//! assert!(qt.stats.mean > 0.5);
//! let tip_in_robot = affine.robot_from_image * Point2::<Px>::new(640.0, 480.0);
//! assert!(tip_in_robot.is_finite());
//! ```
#![deny(missing_docs)]

mod calibrate;
mod check;
mod drift;
mod error;
mod file;
mod rng;
mod robust;
mod solve_affine;
mod solve_rigid;
mod solve_similarity;
mod space;
mod stats;
mod trajectory;

pub use calibrate::{calibrate, Calibration, FittedModel, Method, Robust, Solver, TipObservation};
pub use drift::{DriftMonitor, DriftParams, DriftStatus};
pub use error::{CalibError, FieldProblem};
pub use file::{CalibrationFile, CalibrationMeta, ValidationRecord, FORMAT_VERSION};
pub use rng::XorShift64Star;
pub use robust::{
    huber_irls, ransac, HuberParams, InlierThreshold, RansacParams, RobustFit, HUBER_INLIER_FACTOR,
};
pub use solve_affine::{
    fit_affine2, fit_affine2_weighted, fit_affine3, fit_affine3_weighted, MIN_POINTS_AFFINE2,
    MIN_POINTS_AFFINE3,
};
pub use solve_rigid::{
    fit_rigid2_horn, fit_rigid2_horn_weighted, fit_rigid2_svd, fit_rigid2_svd_weighted, fit_rigid3_horn,
    fit_rigid3_horn_weighted, fit_rigid3_svd, fit_rigid3_svd_weighted, MIN_POINTS_RIGID2, MIN_POINTS_RIGID3,
};
pub use solve_similarity::{
    fit_similarity2_umeyama, fit_similarity2_umeyama_weighted, fit_similarity3_umeyama,
    fit_similarity3_umeyama_weighted,
};
pub use space::{ImageUm, PixelScale, PointTransform2, PointTransform3};
pub use stats::{point_errors2, point_errors3, ErrorStats};
pub use trajectory::{
    generate, FieldOfView, Shape, Trajectory, TrajectorySpec, DEFAULT_FOV_FILL, DEFAULT_STEP_UM,
    VALIDATION_CIRCLE_POINTS, VALIDATION_RECTANGLE_STEP_UM, VALIDATION_SIZE_UM,
};
