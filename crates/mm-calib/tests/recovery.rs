//! The solvers recover known transforms: exactly from noise-free points, within a multiple of
//! `σ·√(parameters / n)` from noisy ones, and through 20 % gross outliers with RANSAC; degenerate
//! input is an error. Plus a simulator-like rig (rotation, tilt, per-axis scale) end to end.
#![allow(clippy::unwrap_used)]

use mm_calib::*;
use mm_core::{Affine2, Affine3, Point2, Point3, Px, Rigid2, Rigid3, Similarity2, Similarity3, Space, Um};
use mm_core::{Vector2, Vector3};
use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3 as NVector3};
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;

/// Noise-free recovery: predictions agree to this fraction of the coordinates' magnitude.
const EXACT: f64 = 1e-9;
/// Noisy recovery: RMS prediction error over the points is at most this × σ·√(p/n). For a linear
/// least-squares fit the sum of squared prediction errors is σ²·χ²_p; 4² = 16 times its mean is
/// exceeded with probability < 1e-9 for p ≥ 3.
const NOISE_FACTOR: f64 = 4.0;

fn points2<S: Space>(seed: u64, n: usize, centre: (f64, f64), half_width: f64) -> Vec<Point2<S>> {
    let mut rng = XorShift64Star::new(seed);
    (0..n)
        .map(|_| {
            Point2::new(
                centre.0 + rng.range(-half_width, half_width),
                centre.1 + rng.range(-half_width, half_width),
            )
        })
        .collect()
}

fn points3<S: Space>(seed: u64, n: usize, centre: [f64; 3], half: [f64; 3]) -> Vec<Point3<S>> {
    let mut rng = XorShift64Star::new(seed);
    (0..n)
        .map(|_| {
            Point3::new(
                centre[0] + rng.range(-half[0], half[0]),
                centre[1] + rng.range(-half[1], half[1]),
                centre[2] + rng.range(-half[2], half[2]),
            )
        })
        .collect()
}

fn add_noise2<S: Space>(points: &[Point2<S>], sigma: f64, seed: u64) -> Vec<Point2<S>> {
    let mut rng = XorShift64Star::new(seed);
    points
        .iter()
        .map(|p| Point2::new(p.x + sigma * rng.normal(), p.y + sigma * rng.normal()))
        .collect()
}

fn add_noise3<S: Space>(points: &[Point3<S>], sigma: f64, seed: u64) -> Vec<Point3<S>> {
    let mut rng = XorShift64Star::new(seed);
    points
        .iter()
        .map(|p| {
            Point3::new(
                p.x + sigma * rng.normal(),
                p.y + sigma * rng.normal(),
                p.z + sigma * rng.normal(),
            )
        })
        .collect()
}

/// Max and RMS distance between two maps' predictions over `points`.
fn disagreement2<To: Space, Src: Space>(
    a: &impl PointTransform2<To, Src>,
    b: &impl PointTransform2<To, Src>,
    points: &[Point2<Src>],
) -> (f64, f64) {
    let d: Vec<f64> = points.iter().map(|&p| a.apply(p).distance(&b.apply(p))).collect();
    let max = d.iter().cloned().fold(0.0, f64::max);
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    (max, rms)
}

fn disagreement3<To: Space, Src: Space>(
    a: &impl PointTransform3<To, Src>,
    b: &impl PointTransform3<To, Src>,
    points: &[Point3<Src>],
) -> (f64, f64) {
    let d: Vec<f64> = points.iter().map(|&p| a.apply(p).distance(&b.apply(p))).collect();
    let max = d.iter().cloned().fold(0.0, f64::max);
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    (max, rms)
}

fn magnitude2<S: Space>(points: &[Point2<S>]) -> f64 {
    points.iter().map(|p| p.to_vector().norm()).fold(1.0, f64::max)
}

fn magnitude3<S: Space>(points: &[Point3<S>]) -> f64 {
    points.iter().map(|p| p.to_vector().norm()).fold(1.0, f64::max)
}

fn map2<To: Space, Src: Space>(t: &impl PointTransform2<To, Src>, points: &[Point2<Src>]) -> Vec<Point2<To>> {
    points.iter().map(|&p| t.apply(p)).collect()
}

fn map3<To: Space, Src: Space>(t: &impl PointTransform3<To, Src>, points: &[Point3<Src>]) -> Vec<Point3<To>> {
    points.iter().map(|&p| t.apply(p)).collect()
}

/// A well-conditioned random affine map: `R(θ)·[[sx, k], [0, sy]]`, optionally mirrored.
fn affine_from(theta: f64, sx: f64, sy: f64, shear: f64, mirrored: bool, t: (f64, f64)) -> Affine2<Um, Px> {
    let (s, c) = theta.sin_cos();
    let sy = if mirrored { -sy } else { sy };
    let upper = [[sx, shear], [0.0, sy]];
    let r = [[c, -s], [s, c]];
    let mut m = [[0.0; 2]; 2];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, out) in row.iter_mut().enumerate() {
            *out = r[i][0] * upper[0][j] + r[i][1] * upper[1][j];
        }
    }
    Affine2::new(m, Vector2::new(t.0, t.1))
}

fn angle() -> impl Strategy<Value = f64> {
    -std::f64::consts::PI..std::f64::consts::PI
}

fn coord() -> impl Strategy<Value = f64> {
    -1e4..1e4f64
}

proptest! {
    // Integration tests have no lib.rs beside them for proptest's default persistence; failing
    // cases go to the crate's proptest-regressions/ directory (committed).
    #![proptest_config(ProptestConfig {
        cases: 128,
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct("proptest-regressions/recovery.txt"))),
        ..ProptestConfig::default()
    })]

    #[test]
    fn rigid2_solvers_recover_exactly(th in angle(), tx in coord(), ty in coord(),
                                      cx in coord(), cy in coord(), n in 2usize..40, seed in any::<u64>()) {
        let truth = Rigid2::<Um, ImageUm>::new(th, Vector2::new(tx, ty));
        let from = points2::<ImageUm>(seed, n, (cx, cy), 300.0);
        let to = map2(&truth, &from);
        let tol = EXACT * (magnitude2(&to) + magnitude2(&from));
        for fit in [fit_rigid2_svd(&to, &from).unwrap(), fit_rigid2_horn(&to, &from).unwrap()] {
            let (max, _) = disagreement2(&fit, &truth, &from);
            prop_assert!(max <= tol, "max {max:e} > {tol:e}");
            let dtheta = (fit.rotation_rad - th + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            prop_assert!(dtheta.abs() < 1e-9);
        }
    }

    #[test]
    fn similarity2_recovers_exactly(th in angle(), s in 0.05..20.0f64, tx in coord(), ty in coord(),
                                    cx in coord(), cy in coord(), n in 2usize..40, seed in any::<u64>()) {
        let truth = Similarity2::<Um, Px>::new(s, th, Vector2::new(tx, ty));
        let from = points2::<Px>(seed, n, (cx, cy), 300.0);
        let to = map2(&truth, &from);
        let fit = fit_similarity2_umeyama(&to, &from).unwrap();
        let tol = EXACT * (magnitude2(&to) + s * magnitude2(&from));
        let (max, _) = disagreement2(&fit, &truth, &from);
        prop_assert!(max <= tol, "max {max:e} > {tol:e}");
        prop_assert!((fit.scale / s - 1.0).abs() < 1e-9);
    }

    #[test]
    fn affine2_recovers_exactly(th in angle(), sx in 0.1..10.0f64, sy in 0.1..10.0f64, k in -1.0..1.0f64,
                                mirrored in any::<bool>(), tx in coord(), ty in coord(),
                                cx in coord(), cy in coord(), n in 3usize..40, seed in any::<u64>()) {
        let truth = affine_from(th, sx, sy, k, mirrored, (tx, ty));
        let from = points2::<Px>(seed, n, (cx, cy), 300.0);
        let to = map2(&truth, &from);
        let fit = fit_affine2(&to, &from).unwrap();
        let tol = EXACT * (magnitude2(&to) + 10.0 * magnitude2(&from));
        let (max, _) = disagreement2(&fit, &truth, &from);
        prop_assert!(max <= tol, "max {max:e} > {tol:e}");
    }

    #[test]
    fn solvers3_recover_exactly(r in prop::array::uniform3(angle()), s in 0.05..20.0f64,
                                t in prop::array::uniform3(coord()), c in prop::array::uniform3(coord()),
                                planar in any::<bool>(), n in 4usize..40, seed in any::<u64>()) {
        let rotation = UnitQuaternion::from_euler_angles(r[0], r[1], r[2]);
        // The calibration case: every point at one z (Arun's coplanar case), or spread in 3-D.
        let half = [300.0, 300.0, if planar { 0.0 } else { 100.0 }];
        let from = points3::<ImageUm>(seed, n, c, half);
        let rigid = Rigid3::<Um, ImageUm>::new(rotation, Vector3::new(t[0], t[1], t[2]));
        let to = map3(&rigid, &from);
        let tol = EXACT * (magnitude3(&to) + magnitude3(&from));
        for fit in [fit_rigid3_svd(&to, &from).unwrap(), fit_rigid3_horn(&to, &from).unwrap()] {
            let (max, _) = disagreement3(&fit, &rigid, &from);
            prop_assert!(max <= tol, "max {max:e} > {tol:e}");
            prop_assert!(fit.rotation.angle_to(&rotation) < 1e-9);
        }
        let sim = Similarity3::<Um, ImageUm>::new(s, rotation, Vector3::new(t[0], t[1], t[2]));
        let to = map3(&sim, &from);
        let fit = fit_similarity3_umeyama(&to, &from).unwrap();
        let tol = EXACT * (magnitude3(&to) + s * magnitude3(&from));
        prop_assert!(disagreement3(&fit, &sim, &from).0 <= tol);
        if !planar {
            let a = Affine3::<Um, ImageUm>::new(
                rotation.to_rotation_matrix().matrix() * Matrix3::new(1.02, 0.05, 0.0, 0.0, 0.97, 0.01, 0.0, 0.0, 1.01),
                Vector3::new(t[0], t[1], t[2]),
            );
            let to = map3(&a, &from);
            let fit = fit_affine3(&to, &from).unwrap();
            let tol = EXACT * (magnitude3(&to) + magnitude3(&from));
            prop_assert!(disagreement3(&fit, &a, &from).0 <= tol);
        } else {
            prop_assert!(
                matches!(fit_affine3(&to, &from), Err(CalibError::Coplanar { set: "from", .. })),
                "{:?}", fit_affine3(&to, &from)
            );
        }
    }

    #[test]
    fn noisy_fits_degrade_gracefully(th in angle(), sx in 0.5..2.0f64, sy in 0.5..2.0f64,
                                     sigma in 0.01..2.0f64, n in 8usize..80, seed in any::<u64>()) {
        let from = points2::<Px>(seed, n, (500.0, -300.0), 200.0);
        let bound = |p: f64| NOISE_FACTOR * sigma * (p / n as f64).sqrt();

        let rigid = Rigid2::<Um, Px>::new(th, Vector2::new(40.0, 70.0));
        let to = add_noise2(&map2(&rigid, &from), sigma, seed ^ 1);
        for fit in [fit_rigid2_svd(&to, &from).unwrap(), fit_rigid2_horn(&to, &from).unwrap()] {
            let (_, rms) = disagreement2(&fit, &rigid, &from);
            prop_assert!(rms <= bound(3.0), "rigid rms {rms} > {}", bound(3.0));
        }
        let sim = Similarity2::<Um, Px>::new(sx, th, Vector2::new(40.0, 70.0));
        let to = add_noise2(&map2(&sim, &from), sigma, seed ^ 2);
        let (_, rms) = disagreement2(&fit_similarity2_umeyama(&to, &from).unwrap(), &sim, &from);
        prop_assert!(rms <= bound(4.0), "similarity rms {rms} > {}", bound(4.0));
        let affine = affine_from(th, sx, sy, 0.2, false, (40.0, 70.0));
        let to = add_noise2(&map2(&affine, &from), sigma, seed ^ 3);
        let (_, rms) = disagreement2(&fit_affine2(&to, &from).unwrap(), &affine, &from);
        prop_assert!(rms <= bound(6.0), "affine rms {rms} > {}", bound(6.0));

        let from3 = points3::<ImageUm>(seed, n, [0.0, 0.0, 0.0], [200.0, 200.0, 50.0]);
        let rigid3 = Rigid3::<Um, ImageUm>::new(UnitQuaternion::from_euler_angles(0.1, -0.2, th), Vector3::new(1.0, 2.0, 3.0));
        let to3 = add_noise3(&map3(&rigid3, &from3), sigma, seed ^ 4);
        for fit in [fit_rigid3_svd(&to3, &from3).unwrap(), fit_rigid3_horn(&to3, &from3).unwrap()] {
            let (_, rms) = disagreement3(&fit, &rigid3, &from3);
            prop_assert!(rms <= bound(6.0), "rigid3 rms {rms} > {}", bound(6.0));
        }
        let (_, rms) = disagreement3(&fit_affine3(&to3, &from3).unwrap(), &rigid3, &from3);
        prop_assert!(rms <= bound(12.0), "affine3 rms {rms} > {}", bound(12.0));
    }

    #[test]
    fn ransac_recovers_through_20_percent_gross_outliers(th in angle(), sx in 0.1..0.5f64, sy in 0.1..0.5f64,
                                                         seed in any::<u64>()) {
        // 30 detections of a tip, 6 of them 20–200 µm off (a detector locking onto debris).
        let n = 30;
        let outliers = 6;
        let image = points2::<Px>(seed, n, (640.0, 480.0), 450.0);
        let truth = affine_from(th, sx, sy, 0.01, false, (12_000.0, 9_000.0));
        let sigma = 0.05;
        let mut robot = add_noise2(&map2(&truth, &image), sigma, seed ^ 5);
        let mut rng = XorShift64Star::new(seed ^ 6);
        for p in robot.iter_mut().take(outliers) {
            let (d, a) = (rng.range(20.0, 200.0), rng.range(0.0, std::f64::consts::TAU));
            *p = Point2::new(p.x + d * a.cos(), p.y + d * a.sin());
        }
        let observations: Vec<TipObservation> = robot.iter().zip(&image).map(|(&robot, &tip)| TipObservation { robot, tip }).collect();
        let bound = NOISE_FACTOR * sigma * (6.0 / (n - outliers) as f64).sqrt();
        for threshold in [InlierThreshold::Fixed(1.0), InlierThreshold::AUTO] {
            let params = RansacParams { seed, inlier_threshold: threshold, ..RansacParams::default() };
            let method = Method { robust: Robust::Ransac(params), ..Method::new(Solver::Affine) };
            let calib = calibrate(&observations, &method, PixelScale::new(0.3).unwrap()).unwrap();
            prop_assert_eq!(&calib.inliers[..outliers], &[false; 6][..], "{:?}", threshold);
            // A fixed 1 µm threshold is 20σ: every clean point passes. The automatic one is 3σ̂,
            // which a 2-D Gaussian residual exceeds with probability 1.1 %: allow two of 24.
            let rejected = calib.inliers[outliers..].iter().filter(|&&b| !b).count();
            let allowed = if threshold == InlierThreshold::AUTO { 2 } else { 0 };
            prop_assert!(rejected <= allowed, "{threshold:?}: {rejected} clean points rejected");
            let (_, rms) = disagreement2(&calib.robot_from_image, &truth, &image[outliers..]);
            prop_assert!(rms <= bound, "{threshold:?}: rms {rms} > {bound}");
            prop_assert_eq!(calib.stats.count, n - outliers - rejected);
        }
        // Without RANSAC the same data are off by micrometres.
        let plain = calibrate(&observations, &Method::new(Solver::Affine), PixelScale::new(0.3).unwrap()).unwrap();
        prop_assert!(disagreement2(&plain.robot_from_image, &truth, &image[outliers..]).1 > 10.0 * bound);
    }
}

/// Worst noise-free disagreement (relative to the coordinates' size) and the mean ratio of noisy
/// RMS error to `σ·√(p/n)`, over 500 random cases per solver. Printed with `--nocapture`.
#[test]
fn recovery_figures_are_measured() {
    let mut rng = XorShift64Star::new(2024);
    let cases = 500;
    let (mut worst_rigid, mut worst_sim, mut worst_affine, mut worst_3d) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let (mut ratio_rigid, mut ratio_sim, mut ratio_affine) = (0.0, 0.0, 0.0);
    for case in 0..cases {
        let th = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
        let (tx, ty) = (rng.range(-1e4, 1e4), rng.range(-1e4, 1e4));
        let n = 8 + rng.below(60);
        let from = points2::<Px>(case, n, (rng.range(-1e4, 1e4), rng.range(-1e4, 1e4)), 300.0);
        let size = magnitude2(&from);
        let rigid = Rigid2::<Um, Px>::new(th, Vector2::new(tx, ty));
        let sim = Similarity2::<Um, Px>::new(rng.range(0.05, 20.0), th, Vector2::new(tx, ty));
        let affine = affine_from(
            th,
            rng.range(0.1, 10.0),
            rng.range(0.1, 10.0),
            rng.range(-1.0, 1.0),
            false,
            (tx, ty),
        );
        let rel = |d: f64, to: &[Point2<Um>]| d / (size + magnitude2(to));
        let to = map2(&rigid, &from);
        worst_rigid = worst_rigid.max(rel(
            disagreement2(&fit_rigid2_svd(&to, &from).unwrap(), &rigid, &from).0,
            &to,
        ));
        worst_rigid = worst_rigid.max(rel(
            disagreement2(&fit_rigid2_horn(&to, &from).unwrap(), &rigid, &from).0,
            &to,
        ));
        let to = map2(&sim, &from);
        worst_sim = worst_sim.max(rel(
            disagreement2(&fit_similarity2_umeyama(&to, &from).unwrap(), &sim, &from).0,
            &to,
        ));
        let to = map2(&affine, &from);
        worst_affine = worst_affine.max(rel(
            disagreement2(&fit_affine2(&to, &from).unwrap(), &affine, &from).0,
            &to,
        ));
        let from3 = points3::<ImageUm>(case, n, [tx, ty, 100.0], [300.0, 300.0, 0.0]);
        let rigid3 = Rigid3::<Um, ImageUm>::new(
            UnitQuaternion::from_euler_angles(th, 0.3, -th),
            Vector3::new(ty, tx, 5.0),
        );
        let to3 = map3(&rigid3, &from3);
        let s3 = magnitude3(&from3) + magnitude3(&to3);
        worst_3d =
            worst_3d.max(disagreement3(&fit_rigid3_svd(&to3, &from3).unwrap(), &rigid3, &from3).0 / s3);
        worst_3d =
            worst_3d.max(disagreement3(&fit_rigid3_horn(&to3, &from3).unwrap(), &rigid3, &from3).0 / s3);

        let sigma = 0.5;
        let norm = |p: f64| sigma * (p / n as f64).sqrt();
        let to = add_noise2(&map2(&rigid, &from), sigma, case + 1);
        ratio_rigid += disagreement2(&fit_rigid2_svd(&to, &from).unwrap(), &rigid, &from).1 / norm(3.0);
        let to = add_noise2(&map2(&sim, &from), sigma, case + 2);
        ratio_sim += disagreement2(&fit_similarity2_umeyama(&to, &from).unwrap(), &sim, &from).1 / norm(4.0);
        let to = add_noise2(&map2(&affine, &from), sigma, case + 3);
        ratio_affine += disagreement2(&fit_affine2(&to, &from).unwrap(), &affine, &from).1 / norm(6.0);
    }
    let cases = cases as f64;
    println!(
        "noise-free worst relative disagreement: rigid2 {worst_rigid:.1e}, similarity2 {worst_sim:.1e}, \
         affine2 {worst_affine:.1e}, rigid3 (planar) {worst_3d:.1e}"
    );
    println!(
        "noisy RMS error / (sigma sqrt(p/n)), mean: rigid2 {:.2}, similarity2 {:.2}, affine2 {:.2}",
        ratio_rigid / cases,
        ratio_sim / cases,
        ratio_affine / cases
    );
    assert!(worst_rigid.max(worst_sim).max(worst_affine).max(worst_3d) < EXACT);
    for ratio in [ratio_rigid, ratio_sim, ratio_affine] {
        assert!((0.7..1.1).contains(&(ratio / cases)), "{}", ratio / cases);
    }
}

#[test]
fn ransac_is_deterministic_and_works_for_every_solver() {
    let image = points2::<Px>(11, 40, (640.0, 480.0), 400.0);
    let scale = PixelScale::new(0.25).unwrap();
    let truth: Affine2<Um, Px> = (Similarity2::<Um, Px>::new(0.25, 0.7, Vector2::new(5000.0, 4000.0))).into();
    let mut robot = add_noise2(&map2(&truth, &image), 0.05, 12);
    for p in robot.iter_mut().step_by(5) {
        *p = Point2::new(p.x + 50.0, p.y - 30.0);
    }
    let observations: Vec<TipObservation> = robot
        .iter()
        .zip(&image)
        .map(|(&robot, &tip)| TipObservation { robot, tip })
        .collect();
    for solver in Solver::ALL {
        for threshold in [InlierThreshold::Fixed(1.0), InlierThreshold::AUTO] {
            let method = Method {
                robust: Robust::Ransac(RansacParams {
                    seed: 42,
                    inlier_threshold: threshold,
                    ..RansacParams::default()
                }),
                ..Method::new(solver)
            };
            let a = calibrate(&observations, &method, scale).unwrap();
            let b = calibrate(&observations, &method, scale).unwrap();
            assert_eq!(a, b, "{solver:?} {threshold:?}: same seed, same result");
            assert_eq!(a.inlier_count(), 32, "{solver:?} {threshold:?}");
            assert!(a.stats.max < 0.3, "{solver:?} {threshold:?}: {:?}", a.stats);
            assert_eq!(a.method, format!("{}+RANSAC", solver.label()));
            assert!(a.inlier_threshold_um.is_some());
        }
    }
}

/// Success rate of robust affine calibration against the fraction of gross outliers (20–200 µm),
/// 40 points, 20 seeds each: RANSAC with a fixed 1 µm threshold (`min_inlier_fraction` 0.2),
/// RANSAC with the automatic threshold (defaults), Huber IRLS (defaults). Success: RMS error on
/// the clean points below 0.1 µm (noise 0.05 µm). Printed with `--nocapture`.
#[test]
fn outlier_tolerance_is_measured() {
    let n = 40;
    let scale = PixelScale::new(0.3).unwrap();
    let truth = affine_from(0.4, 0.31, 0.29, 0.005, false, (12_000.0, 9_000.0));
    let methods = [
        Robust::Ransac(RansacParams {
            min_inlier_fraction: 0.2,
            ..RansacParams::fixed(1.0)
        }),
        Robust::Ransac(RansacParams::default()),
        Robust::Huber(HuberParams::default()),
    ];
    let mut table = Vec::new();
    for percent in [0usize, 10, 20, 30, 40, 45, 50, 60, 70] {
        let outliers = n * percent / 100;
        let mut ok = [0usize; 3];
        let mut worst = [0.0f64; 3];
        let mut clean_rejected = [0usize; 3];
        for seed in 0..20u64 {
            let image = points2::<Px>(seed, n, (640.0, 480.0), 450.0);
            let mut robot = add_noise2(&map2(&truth, &image), 0.05, seed + 100);
            let mut rng = XorShift64Star::new(seed + 200);
            for p in robot.iter_mut().take(outliers) {
                let (d, a) = (rng.range(20.0, 200.0), rng.range(0.0, std::f64::consts::TAU));
                *p = Point2::new(p.x + d * a.cos(), p.y + d * a.sin());
            }
            let observations: Vec<TipObservation> = robot
                .iter()
                .zip(&image)
                .map(|(&robot, &tip)| TipObservation { robot, tip })
                .collect();
            let clean = &image[outliers..];
            for (k, robust) in methods.iter().enumerate() {
                let robust = match *robust {
                    Robust::Ransac(p) => Robust::Ransac(RansacParams { seed, ..p }),
                    other => other,
                };
                let method = Method {
                    robust,
                    ..Method::new(Solver::Affine)
                };
                match calibrate(&observations, &method, scale) {
                    Ok(c) => {
                        let rms = disagreement2(&c.robot_from_image, &truth, clean).1;
                        worst[k] = worst[k].max(rms);
                        ok[k] += usize::from(rms < 0.1);
                        clean_rejected[k] += c.inliers[outliers..].iter().filter(|&&b| !b).count();
                    }
                    Err(_) => worst[k] = f64::INFINITY,
                }
            }
        }
        let clean_total = (20 * (n - outliers)) as f64;
        println!(
            "outliers {percent:>2} %: RANSAC 1 um {:>2}/20 (worst rms {:.3} um, clean rejected {:.1} %), \
             RANSAC auto {:>2}/20 ({:.3}, {:.1} %), Huber {:>2}/20 ({:.3}, {:.1} %)",
            ok[0],
            worst[0],
            100.0 * clean_rejected[0] as f64 / clean_total,
            ok[1],
            worst[1],
            100.0 * clean_rejected[1] as f64 / clean_total,
            ok[2],
            worst[2],
            100.0 * clean_rejected[2] as f64 / clean_total,
        );
        table.push((percent, ok));
    }
    for &(percent, ok) in &table {
        assert_eq!(ok[0], 20, "RANSAC, fixed threshold, at {percent} % outliers");
        if percent <= 40 {
            assert_eq!(ok[1], 20, "RANSAC, automatic threshold, at {percent} % outliers");
        }
        if percent <= 30 {
            assert_eq!(ok[2], 20, "Huber at {percent} % outliers");
        }
    }
}

#[test]
fn huber_handles_moderate_outliers() {
    let n = 40;
    let image = points2::<Px>(3, n, (640.0, 480.0), 450.0);
    let truth = affine_from(-1.1, 0.5, 0.52, 0.0, false, (100.0, 200.0));
    let mut robot = add_noise2(&map2(&truth, &image), 0.1, 4);
    for p in robot.iter_mut().take(4) {
        *p = Point2::new(p.x + 30.0, p.y + 20.0);
    }
    let observations: Vec<TipObservation> = robot
        .iter()
        .zip(&image)
        .map(|(&robot, &tip)| TipObservation { robot, tip })
        .collect();
    let scale = PixelScale::new(0.5).unwrap();
    let method = Method {
        robust: Robust::Huber(HuberParams::default()),
        ..Method::new(Solver::Affine)
    };
    let huber = calibrate(&observations, &method, scale).unwrap();
    let plain = calibrate(&observations, &Method::new(Solver::Affine), scale).unwrap();
    let clean = &image[4..];
    let huber_rms = disagreement2(&huber.robot_from_image, &truth, clean).1;
    let plain_rms = disagreement2(&plain.robot_from_image, &truth, clean).1;
    println!("10 % outliers of 36 um: Huber rms {huber_rms:.3} um, least squares {plain_rms:.3} um");
    assert!(huber_rms < 0.1, "{huber_rms}");
    assert!(plain_rms > 10.0 * huber_rms);
    assert!(huber.inliers[..4].iter().all(|&b| !b));
    assert_eq!(huber.method, "AFFINE+HUBER");
}

#[test]
fn degenerate_input_is_a_clear_error() {
    let p = |x, y| Point2::<Um>::new(x, y);
    let q = |x, y| Point2::<Px>::new(x, y);
    // Too few.
    assert!(matches!(
        fit_rigid2_svd(&[p(0.0, 0.0)], &[q(0.0, 0.0)]),
        Err(CalibError::TooFewPoints {
            required: 2,
            actual: 1,
            ..
        })
    ));
    assert!(matches!(
        fit_affine2(&[p(0.0, 0.0), p(1.0, 0.0)], &[q(0.0, 0.0), q(1.0, 0.0)]),
        Err(CalibError::TooFewPoints {
            required: 3,
            actual: 2,
            ..
        })
    ));
    // Length mismatch.
    assert!(matches!(
        fit_similarity2_umeyama(&[p(0.0, 0.0), p(1.0, 0.0)], &[q(0.0, 0.0)]),
        Err(CalibError::LengthMismatch {
            expected: 2,
            actual: 1,
            ..
        })
    ));
    // Coincident points, in either set.
    let same_to = [p(5.0, 5.0); 4];
    let spread_from = [q(0.0, 0.0), q(1.0, 0.0), q(0.0, 1.0), q(1.0, 1.0)];
    for result in [
        fit_rigid2_svd(&same_to, &spread_from).map(|_| ()),
        fit_rigid2_horn(&same_to, &spread_from).map(|_| ()),
        fit_similarity2_umeyama(&same_to, &spread_from).map(|_| ()),
        fit_affine2(&same_to, &spread_from).map(|_| ()),
    ] {
        assert!(
            matches!(result, Err(CalibError::Coincident { set: "to", .. })),
            "{result:?}"
        );
    }
    // Collinear: fine for a 2-D similarity, an error for an affine map.
    let line_to = [p(0.0, 0.0), p(1.0, 1.0), p(2.0, 2.0)];
    let line_from = [q(0.0, 0.0), q(2.0, 0.0), q(4.0, 0.0)];
    let s = fit_similarity2_umeyama(&line_to, &line_from).unwrap();
    assert!((s.scale - 2f64.sqrt() / 2.0).abs() < 1e-12);
    assert!(matches!(
        fit_affine2(&line_to, &line_from),
        Err(CalibError::Collinear { set: "from", .. })
    ));
    // Collinear in 3-D: rotation about the line is undetermined.
    let line3 = [
        Point3::<Um>::new(0.0, 0.0, 0.0),
        Point3::new(1.0, 1.0, 1.0),
        Point3::new(2.0, 2.0, 2.0),
    ];
    let line3_from: Vec<Point3<ImageUm>> = line3.iter().map(|p| p.cast_space()).collect();
    assert!(matches!(
        fit_rigid3_svd(&line3, &line3_from),
        Err(CalibError::Collinear { .. })
    ));
    assert!(matches!(
        fit_rigid3_horn(&line3, &line3_from),
        Err(CalibError::Collinear { .. })
    ));
    assert!(matches!(
        fit_similarity3_umeyama(&line3, &line3_from),
        Err(CalibError::Collinear { .. })
    ));
    // NaN, named with its index.
    let nan_from = [q(0.0, 0.0), q(f64::NAN, 1.0), q(1.0, 1.0)];
    let err = fit_affine2(&line_to, &nan_from).unwrap_err();
    assert!(
        matches!(
            err,
            CalibError::NonFinitePoint {
                set: "from",
                index: 1,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("NaN"), "{err}");
    // Weights: negative, NaN, all zero, wrong length.
    let to = [p(0.0, 0.0), p(1.0, 0.0), p(0.0, 1.0)];
    let from = [q(0.0, 0.0), q(1.0, 0.0), q(0.0, 1.0)];
    assert!(matches!(
        fit_affine2_weighted(&to, &from, &[1.0, -1.0, 1.0]),
        Err(CalibError::InvalidWeight { index: 1, .. })
    ));
    assert!(matches!(
        fit_affine2_weighted(&to, &from, &[1.0, f64::NAN, 1.0]),
        Err(CalibError::InvalidWeight { index: 1, .. })
    ));
    assert!(matches!(
        fit_affine2_weighted(&to, &from, &[0.0; 3]),
        Err(CalibError::InvalidWeight { .. })
    ));
    assert!(matches!(
        fit_affine2_weighted(&to, &from, &[1.0; 2]),
        Err(CalibError::LengthMismatch { what: "weights", .. })
    ));
    // A zero weight removes a point from the count.
    assert!(matches!(
        fit_affine2_weighted(&to, &from, &[1.0, 0.0, 1.0]),
        Err(CalibError::TooFewPoints { actual: 2, .. })
    ));
    // Through `calibrate` the sets are named for what they are.
    let observations: Vec<TipObservation> = (0..4)
        .map(|k| TipObservation {
            robot: p(f64::from(k), 0.0),
            tip: q(f64::from(k), 0.0),
        })
        .collect();
    let err = calibrate(
        &observations,
        &Method::new(Solver::Affine),
        PixelScale::new(0.5).unwrap(),
    )
    .unwrap_err();
    assert!(matches!(err, CalibError::Collinear { set: "image", .. }), "{err}");
    let mut bad = observations.clone();
    bad[2].robot = p(f64::INFINITY, 0.0);
    let err = calibrate(
        &bad,
        &Method::new(Solver::RigidSvd),
        PixelScale::new(0.5).unwrap(),
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            CalibError::NonFinitePoint {
                set: "robot",
                index: 2,
                ..
            }
        ),
        "{err}"
    );
    let err = calibrate(
        &[],
        &Method::new(Solver::RigidHorn),
        PixelScale::new(0.5).unwrap(),
    )
    .unwrap_err();
    assert!(matches!(err, CalibError::TooFewPoints { .. }), "{err}");
}

/// The simulator's mounting model (mm-sim `draw_mounting`): `stage = tilt · yaw · diag(scales)
/// · robot + t`, `image px = stage xy / um_per_px`.
fn sim_like_image_from_robot(
    seed: u64,
    um_per_px: f64,
) -> (Affine3<Um, Um>, impl Fn(Point3<Um>) -> Point2<Px>) {
    let mut rng = XorShift64Star::new(seed);
    let yaw = rng.range(-180.0, 180.0f64).to_radians();
    let tilt = rng.range(0.0, 2.0f64).to_radians();
    let tilt_axis = rng.range(0.0, std::f64::consts::TAU);
    let scales = [0, 1, 2].map(|_| 1.0 + rng.range(-0.03, 0.03));
    let yaw_rot = Rotation3::from_axis_angle(&NVector3::z_axis(), yaw);
    let axis = Unit::new_normalize(NVector3::new(tilt_axis.cos(), tilt_axis.sin(), 0.0));
    let tilt_rot = Rotation3::from_axis_angle(&axis, tilt);
    let linear = (tilt_rot * yaw_rot).matrix()
        * Matrix3::from_diagonal(&NVector3::new(scales[0], scales[1], scales[2]));
    let home = NVector3::new(12_500.0, 12_500.0, 12_500.0);
    let start = NVector3::new(128.0, 96.0, 2.5);
    let t = start - linear * home;
    let stage_from_robot = Affine3::<Um, Um>::new(linear, Vector3::new(t.x, t.y, t.z));
    let image = move |robot: Point3<Um>| {
        let s = stage_from_robot * robot;
        Point2::new(s.x / um_per_px, s.y / um_per_px)
    };
    (stage_from_robot, image)
}

/// End to end on a simulator-like rig: every method on a noisy rectangle, validated on the
/// paper's fresh 50 µm rectangle and circle. Prints Table II-like figures with `--nocapture`.
#[test]
fn sim_like_rig_end_to_end() {
    let um_per_px = 0.2;
    let scale = PixelScale::new(um_per_px).unwrap();
    let noise_px = 0.5;
    let fov = FieldOfView {
        width_um: 1280.0 * um_per_px,
        height_um: 960.0 * um_per_px,
    };
    let centre = Point2::<Um>::new(12_500.0, 12_500.0);
    let z = 12_500.0;
    let mut affine_means = Vec::new();
    for seed in 0..5u64 {
        let (_, image_of) = sim_like_image_from_robot(seed, um_per_px);
        let observe = |targets: &[Point3<Um>], noise_seed: u64| -> Vec<TipObservation> {
            let tips: Vec<Point2<Px>> = targets.iter().map(|&t| image_of(t)).collect();
            let noisy = add_noise2(&tips, noise_px, noise_seed);
            targets
                .iter()
                .zip(noisy)
                .map(|(t, tip)| TipObservation { robot: t.xy(), tip })
                .collect()
        };
        let mut line = format!("seed {seed}:");
        for (name, shape) in [
            ("rectangle", Shape::rectangle()),
            ("circle", Shape::circle()),
            ("grid", Shape::grid()),
        ] {
            let spec = TrajectorySpec::new(shape, centre, z).fitted_to(fov);
            let trajectory = generate(&spec).unwrap();
            let observations = observe(&trajectory.targets, seed * 10 + 1);
            let rect = generate(&TrajectorySpec::validation_rectangle(centre, z)).unwrap();
            let circle = generate(&TrajectorySpec::validation_circle(centre, z)).unwrap();
            let rect_obs = observe(&rect.targets, seed * 10 + 2);
            let circle_obs = observe(&circle.targets, seed * 10 + 3);
            line.push_str(&format!(" [{name}, step {:.1} um]", trajectory.step_um));
            for solver in Solver::ALL {
                let c = calibrate(&observations, &Method::new(solver), scale).unwrap();
                let (_, v3) = c.validate(&rect_obs).unwrap();
                let (_, v4) = c.validate(&circle_obs).unwrap();
                line.push_str(&format!(
                    " {} {:.2}/{:.2}/{:.2}",
                    solver.label(),
                    c.stats.mean,
                    v3.mean,
                    v4.mean
                ));
                for robust in [
                    Robust::Ransac(RansacParams {
                        seed,
                        ..RansacParams::fixed(1.0)
                    }),
                    Robust::Ransac(RansacParams {
                        seed,
                        ..RansacParams::default()
                    }),
                    Robust::Huber(HuberParams::default()),
                ] {
                    let method = Method {
                        robust,
                        ..Method::new(solver)
                    };
                    match calibrate(&observations, &method, scale) {
                        Ok(r) => {
                            line.push_str(&format!(
                                " {} {:.2}/{:.2} ({} in, T {:.2})",
                                r.method,
                                r.stats.mean,
                                r.validate(&rect_obs).unwrap().1.mean,
                                r.inlier_count(),
                                r.inlier_threshold_um.unwrap_or(f64::NAN),
                            ));
                            // No outliers in these data: the automatic threshold keeps every point.
                            if matches!(robust, Robust::Ransac(p) if p.inlier_threshold == InlierThreshold::AUTO)
                            {
                                assert_eq!(
                                    r.inlier_count(),
                                    observations.len(),
                                    "{} seed {seed} {name}",
                                    r.method
                                );
                            }
                        }
                        Err(e) => line.push_str(&format!(" {}: {e}", method.name())),
                    }
                }
                if solver == Solver::Affine {
                    affine_means.push(c.stats.mean);
                    // Noise-limited: 0.5 px = 0.1 µm per axis.
                    assert!(c.stats.mean < 0.25, "seed {seed} {name}: {:?}", c.stats);
                    assert!(
                        v3.mean < 0.25 && v4.mean < 0.25,
                        "seed {seed} {name}: {v3:?} {v4:?}"
                    );
                    assert!((c.measured_um_per_px() / um_per_px - 1.0).abs() < 0.05);
                }
            }
        }
        println!("{line}");
    }
    assert_eq!(affine_means.len(), 15);
}

/// The rigid fits' residual grows with the scale error it cannot absorb, roughly
/// `|s − 1| × mean distance from the centre`; the affine fit's does not.
#[test]
fn rigid_residual_reveals_scale_error() {
    let scale = PixelScale::new(0.5).unwrap();
    let targets = generate(&TrajectorySpec::new(
        Shape::rectangle(),
        Point2::new(0.0, 0.0),
        0.0,
    ))
    .unwrap()
    .targets_xy();
    let mut previous = 0.0;
    for error in [0.0, 0.01, 0.02, 0.04] {
        // Robot x steps are (1 + error) µm per commanded µm.
        let image_from_robot =
            Affine2::<Px, Um>::new([[2.0 * (1.0 + error), 0.0], [0.0, 2.0]], Vector2::zero());
        let observations: Vec<TipObservation> = targets
            .iter()
            .map(|&robot| TipObservation {
                robot,
                tip: image_from_robot * robot,
            })
            .collect();
        let svdt = calibrate(&observations, &Method::new(Solver::RigidSvd), scale).unwrap();
        let qt = calibrate(&observations, &Method::new(Solver::RigidHorn), scale).unwrap();
        let affine = calibrate(&observations, &Method::new(Solver::Affine), scale).unwrap();
        println!(
            "x scale error {:>3.0} %: SVDT mean {:.3} um, QT mean {:.3} um, affine {:.1e} um",
            error * 100.0,
            svdt.stats.mean,
            qt.stats.mean,
            affine.stats.mean
        );
        assert!(
            (svdt.stats.mean - qt.stats.mean).abs() < 1e-9,
            "SVDT and QT solve the same problem"
        );
        assert!(svdt.stats.mean >= previous);
        assert!(affine.stats.max < 1e-9);
        previous = svdt.stats.mean;
    }
    assert!(previous > 1.0);
}
