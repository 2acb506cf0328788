//! The calibration proper: robot positions and tip detections in, `robot_from_image` out, by any
//! of the paper's methods (SVDT, QT and their Kalman-filtered K variants) or Umeyama, affine,
//! each optionally robust.

use mm_core::{Affine2, Point2, Px, Rigid2, Similarity2, Um};

use crate::check::{finite2, weights_or_ones};
use crate::error::CalibError;
use crate::robust::{huber_irls, ransac, HuberParams, RansacParams, RobustFit};
use crate::solve_affine::{fit_affine2_weighted, MIN_POINTS_AFFINE2};
use crate::solve_rigid::{fit_rigid2_horn_weighted, fit_rigid2_svd_weighted, MIN_POINTS_RIGID2};
use crate::solve_similarity::fit_similarity2_umeyama_weighted;
use crate::space::{ImageUm, PixelScale};
use crate::stats::ErrorStats;

/// One calibration pair: where the robot was and where the tip was seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TipObservation {
    /// Robot position (x, y in the calibration plane), µm. The reported position after the
    /// move settled, or the commanded target when the robot reports none.
    pub robot: Point2<Um>,
    /// Tip position in the image, px: raw detection, or Kalman-filtered for the K methods.
    pub tip: Point2<Px>,
}

/// Which model and closed form to fit; all give `robot_from_image` in the end.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Solver {
    /// Rigid, Arun's SVD on metric image coordinates (the paper's SVDT).
    RigidSvd,
    /// Rigid, Horn's unit quaternion on metric image coordinates (the paper's QT).
    RigidHorn,
    /// Rotation, uniform scale and translation, Umeyama's SVD, on pixels.
    SimilarityUmeyama,
    /// General 2-D affine least squares, on pixels.
    Affine,
}

impl Solver {
    /// The four solvers, in the order of the report.
    pub const ALL: [Solver; 4] = [
        Solver::RigidSvd,
        Solver::RigidHorn,
        Solver::SimilarityUmeyama,
        Solver::Affine,
    ];

    /// Smallest number of pairs that determines the model (RANSAC's sample size).
    pub fn min_points(self) -> usize {
        match self {
            Solver::RigidSvd | Solver::RigidHorn | Solver::SimilarityUmeyama => MIN_POINTS_RIGID2,
            Solver::Affine => MIN_POINTS_AFFINE2,
        }
    }

    /// Short name: `SVDT`, `QT` (the paper's), `UMEYAMA`, `AFFINE`.
    pub fn label(self) -> &'static str {
        match self {
            Solver::RigidSvd => "SVDT",
            Solver::RigidHorn => "QT",
            Solver::SimilarityUmeyama => "UMEYAMA",
            Solver::Affine => "AFFINE",
        }
    }
}

/// Protection against outlier detections.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Robust {
    /// Plain least squares over all pairs.
    None,
    /// RANSAC, then least squares on the inliers.
    Ransac(RansacParams),
    /// Huber IRLS over all pairs.
    Huber(HuberParams),
}

/// A calibration method: solver, whether the detections were Kalman-filtered, robustness.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Method {
    /// The model and closed form.
    pub solver: Solver,
    /// The tip positions were smoothed by the constant-velocity Kalman filter (paper eq. 8–10)
    /// before fitting. The filtering itself happens upstream (`mm-vision`); this only labels the
    /// result (the paper's K suffix: SVDTK, QTK).
    pub kalman_filtered: bool,
    /// Outlier handling.
    pub robust: Robust,
}

impl Method {
    /// `solver` on raw detections, plain least squares.
    pub fn new(solver: Solver) -> Self {
        Self {
            solver,
            kalman_filtered: false,
            robust: Robust::None,
        }
    }

    /// The paper's four: SVDT, SVDTK, QT, QTK.
    pub fn paper() -> [Method; 4] {
        let k = |solver| Method {
            kalman_filtered: true,
            ..Method::new(solver)
        };
        [
            Method::new(Solver::RigidSvd),
            k(Solver::RigidSvd),
            Method::new(Solver::RigidHorn),
            k(Solver::RigidHorn),
        ]
    }

    /// The name written to calibration files: the solver's label, `K` when filtered, then
    /// `+RANSAC` or `+HUBER` (`SVDTK`, `QT`, `AFFINEK+RANSAC`).
    pub fn name(&self) -> String {
        let mut name = self.solver.label().to_owned();
        if self.kalman_filtered {
            name.push('K');
        }
        match self.robust {
            Robust::None => {}
            Robust::Ransac(_) => name.push_str("+RANSAC"),
            Robust::Huber(_) => name.push_str("+HUBER"),
        }
        name
    }
}

/// The model as fitted, before conversion to the common affine form.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FittedModel {
    /// SVDT/QT: rotation and translation between robot µm and metric image µm.
    Rigid(Rigid2<Um, ImageUm>),
    /// Umeyama: its scale is the measured µm per pixel.
    Similarity(Similarity2<Um, Px>),
    /// The affine fit.
    Affine(Affine2<Um, Px>),
}

/// A fitted calibration with its errors on the calibration points.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// The method's name ([`Method::name`]).
    pub method: String,
    /// The model as fitted.
    pub model: FittedModel,
    /// Image px → robot µm in the calibration plane (every model, as an affine map).
    pub robot_from_image: Affine2<Um, Px>,
    /// Robot µm → image px, the inverse.
    pub image_from_robot: Affine2<Px, Um>,
    /// The nominal pixel size the rigid fits used.
    pub pixel_scale: PixelScale,
    /// Eq. 15 for every observation, µm (outliers included).
    pub errors_um: Vec<f64>,
    /// Per observation: an inlier (all true without [`Robust`] handling; RANSAC's inliers, the
    /// only pairs of its final fit; Huber's pairs within [`crate::HUBER_INLIER_FACTOR`] × `k`,
    /// although its fit weighs every pair).
    pub inliers: Vec<bool>,
    /// Statistics of eq. 15 over the inliers.
    pub stats: ErrorStats,
    /// The robust inlier threshold used (fixed or estimated), µm; `None` for plain least squares.
    pub inlier_threshold_um: Option<f64>,
}

impl Calibration {
    /// Number of observations used.
    pub fn inlier_count(&self) -> usize {
        self.inliers.iter().filter(|&&b| b).count()
    }

    /// The pixel size the calibration measured: `√|det A|` of `robot_from_image` (µm/px). With
    /// per-axis scale errors this is their geometric mean.
    pub fn measured_um_per_px(&self) -> f64 {
        self.robot_from_image.determinant().abs().sqrt()
    }

    /// Eq. 15 on fresh observations (the paper's validation trajectories #3, #4): the errors
    /// and their statistics.
    ///
    /// # Errors
    /// [`CalibError::NoErrors`] for no observations, [`CalibError::NonFinitePoint`].
    pub fn validate(&self, observations: &[TipObservation]) -> Result<(Vec<f64>, ErrorStats), CalibError> {
        let errors = observation_errors(&self.robot_from_image, observations)?;
        let stats = ErrorStats::from_errors(&errors)?;
        Ok((errors, stats))
    }
}

fn observation_errors(
    robot_from_image: &Affine2<Um, Px>,
    observations: &[TipObservation],
) -> Result<Vec<f64>, CalibError> {
    let robot: Vec<Point2<Um>> = observations.iter().map(|o| o.robot).collect();
    let image: Vec<Point2<Px>> = observations.iter().map(|o| o.tip).collect();
    finite2("robot", &robot)?;
    finite2("image", &image)?;
    Ok(observations
        .iter()
        .map(|o| o.robot.distance(&(robot_from_image * o.tip)))
        .collect())
}

/// The data one solve needs, split out of the observations once.
struct Pairs {
    robot: Vec<Point2<Um>>,
    image: Vec<Point2<Px>>,
    image_um: Vec<Point2<ImageUm>>,
}

impl Pairs {
    fn subset(&self, indices: &[usize]) -> Pairs {
        Pairs {
            robot: indices.iter().map(|&i| self.robot[i]).collect(),
            image: indices.iter().map(|&i| self.image[i]).collect(),
            image_um: indices.iter().map(|&i| self.image_um[i]).collect(),
        }
    }
}

fn solve(
    solver: Solver,
    pairs: &Pairs,
    weights: &[f64],
    scale: PixelScale,
) -> Result<(FittedModel, Affine2<Um, Px>), CalibError> {
    let image_um_from_px: Affine2<ImageUm, Px> = scale.image_um_from_px().into();
    Ok(match solver {
        Solver::RigidSvd | Solver::RigidHorn => {
            let rigid = if solver == Solver::RigidSvd {
                fit_rigid2_svd_weighted(&pairs.robot, &pairs.image_um, weights)?
            } else {
                fit_rigid2_horn_weighted(&pairs.robot, &pairs.image_um, weights)?
            };
            let robot_from_image_um: Affine2<Um, ImageUm> = rigid.into();
            (FittedModel::Rigid(rigid), robot_from_image_um * image_um_from_px)
        }
        Solver::SimilarityUmeyama => {
            let s = fit_similarity2_umeyama_weighted(&pairs.robot, &pairs.image, weights)?;
            (FittedModel::Similarity(s), s.into())
        }
        Solver::Affine => {
            let a = fit_affine2_weighted(&pairs.robot, &pairs.image, weights)?;
            (FittedModel::Affine(a), a)
        }
    })
}

/// Fits `robot_from_image` to the observations by `method`.
///
/// The rigid solvers fit robot µm against metric image coordinates (`tip × um_per_px`, the
/// typed step [`PixelScale::to_image_um`]); Umeyama and affine fit against pixels directly. The
/// result is always expressed as an [`Affine2<Um, Px>`] and its inverse, with eq. 15 errors per
/// observation and their statistics over the inliers.
///
/// # Errors
/// Whatever the solver refuses (too few, non-finite, coincident or collinear points; point sets
/// named `"robot"` and `"image"`), bad robust parameters, [`CalibError::RansacFailed`], and
/// [`CalibError::SingularFit`] when the fitted map cannot be inverted.
pub fn calibrate(
    observations: &[TipObservation],
    method: &Method,
    pixel_scale: PixelScale,
) -> Result<Calibration, CalibError> {
    let pairs = Pairs {
        robot: observations.iter().map(|o| o.robot).collect(),
        image: observations.iter().map(|o| o.tip).collect(),
        image_um: observations
            .iter()
            .map(|o| pixel_scale.to_image_um(o.tip))
            .collect(),
    };
    finite2("robot", &pairs.robot)?;
    finite2("image", &pairs.image)?;
    let n = observations.len();
    let solver = method.solver;
    let named = |e: CalibError| e.with_set_names("robot", "image");
    let residual = |model: &(FittedModel, Affine2<Um, Px>), i: usize| {
        pairs.robot[i].distance(&(model.1 * pairs.image[i]))
    };

    let fit: RobustFit<(FittedModel, Affine2<Um, Px>)> = match method.robust {
        Robust::None => {
            let weights = weights_or_ones(None, n)?;
            let model = solve(solver, &pairs, &weights, pixel_scale).map_err(named)?;
            let residuals = (0..n).map(|i| residual(&model, i)).collect();
            RobustFit {
                model,
                inliers: vec![true; n],
                weights,
                residuals,
                threshold: f64::INFINITY,
                iterations: 1,
            }
        }
        Robust::Ransac(params) => {
            // The full set must be solvable at all; this also gives the clear error for
            // degenerate input instead of "RANSAC found nothing".
            let ones = vec![1.0; n];
            solve(solver, &pairs, &ones, pixel_scale).map_err(named)?;
            ransac(
                n,
                solver.min_points(),
                &params,
                |indices| {
                    let subset = pairs.subset(indices);
                    solve(solver, &subset, &vec![1.0; indices.len()], pixel_scale)
                },
                residual,
            )?
        }
        Robust::Huber(params) => huber_irls(
            n,
            &params,
            |weights| solve(solver, &pairs, weights, pixel_scale).map_err(named),
            residual,
        )?,
    };

    let (model, robot_from_image) = fit.model;
    let image_from_robot = robot_from_image
        .try_inverse()
        .map_err(|_| CalibError::SingularFit {
            method: solver.label(),
            determinant: robot_from_image.determinant(),
        })?;
    let inlier_errors: Vec<f64> = fit
        .residuals
        .iter()
        .zip(&fit.inliers)
        .filter(|(_, &inlier)| inlier)
        .map(|(&e, _)| e)
        .collect();
    let stats = ErrorStats::from_errors(&inlier_errors)?;
    Ok(Calibration {
        method: method.name(),
        model,
        robot_from_image,
        image_from_robot,
        pixel_scale,
        errors_um: fit.residuals,
        inliers: fit.inliers,
        stats,
        inlier_threshold_um: fit.threshold.is_finite().then_some(fit.threshold),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use mm_core::Vector2;

    #[test]
    fn method_names_follow_the_paper() {
        let names: Vec<String> = Method::paper().iter().map(Method::name).collect();
        assert_eq!(names, ["SVDT", "SVDTK", "QT", "QTK"]);
        let robust = Method {
            kalman_filtered: true,
            robust: Robust::Ransac(RansacParams::default()),
            ..Method::new(Solver::Affine)
        };
        assert_eq!(robust.name(), "AFFINEK+RANSAC");
        let huber = Method {
            robust: Robust::Huber(HuberParams::default()),
            ..Method::new(Solver::SimilarityUmeyama)
        };
        assert_eq!(huber.name(), "UMEYAMA+HUBER");
    }

    #[test]
    fn every_solver_gives_the_same_map_on_a_similarity_rig() {
        // 0.4 µm/px, rotated 100°: every model contains the truth.
        let truth = Similarity2::<Um, Px>::new(0.4, 100f64.to_radians(), Vector2::new(3000.0, -700.0));
        let observations: Vec<TipObservation> = [
            (0.0, 0.0),
            (500.0, 0.0),
            (500.0, 400.0),
            (0.0, 400.0),
            (250.0, 100.0),
        ]
        .iter()
        .map(|&(x, y)| {
            let tip = Point2::<Px>::new(x, y);
            TipObservation {
                robot: truth * tip,
                tip,
            }
        })
        .collect();
        let scale = PixelScale::new(0.4).unwrap();
        for solver in Solver::ALL {
            let c = calibrate(&observations, &Method::new(solver), scale).unwrap();
            assert!(c.stats.max < 1e-9, "{solver:?}: {:?}", c.stats);
            assert!((c.measured_um_per_px() - 0.4).abs() < 1e-12, "{solver:?}");
            let p = Point2::<Px>::new(123.0, 456.0);
            assert!((c.robot_from_image * p).distance(&(truth * p)) < 1e-9);
            assert!((c.image_from_robot * (c.robot_from_image * p)).distance(&p) < 1e-9);
            assert!(c.inlier_threshold_um.is_none());
            match (solver, c.model) {
                (Solver::RigidSvd | Solver::RigidHorn, FittedModel::Rigid(r)) => {
                    assert!((r.rotation_rad - 100f64.to_radians()).abs() < 1e-12)
                }
                (Solver::SimilarityUmeyama, FittedModel::Similarity(s)) => {
                    assert!((s.scale - 0.4).abs() < 1e-12)
                }
                (Solver::Affine, FittedModel::Affine(_)) => {}
                other => panic!("unexpected model {other:?}"),
            }
        }
        let c = calibrate(&observations, &Method::new(Solver::Affine), scale).unwrap();
        assert!(matches!(c.validate(&[]), Err(CalibError::NoErrors)));
        let (errors, stats) = c.validate(&observations[..2]).unwrap();
        assert_eq!((errors.len(), stats.count), (2, 2));
    }
}
