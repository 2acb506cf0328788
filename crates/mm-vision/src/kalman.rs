//! The 2-D constant-velocity Kalman filter of the dissection paper (eq. 8–10), smoothing tip
//! detections in the image.
//!
//! State `P = [x, y, vx, vy]ᵀ` (px, px/s), covariance `M`. With `dt` the time between frames,
//!
//! ```text
//! F = [1 0 dt 0; 0 1 0 dt; 0 0 1 0; 0 0 0 1],   H = [1 0 0 0; 0 1 0 0]          (eq. 10)
//! predict:  P⁻ = F P,   M⁻ = F M Fᵀ + Q(dt)                                     (eq. 8)
//! update:   K = M⁻ Hᵀ (H M⁻ Hᵀ + R)⁻¹,   P = P⁻ + K (z − H P⁻),
//!           M = (I − K H) M⁻ (I − K H)ᵀ + K R Kᵀ                                (eq. 9)
//! ```
//!
//! Eq. 9 in the paper omits the inverse on `(H M⁻ Hᵀ + R)`; the gain needs it. The covariance
//! update uses Joseph's form, which equals `(I − K H) M⁻` in exact arithmetic and stays
//! symmetric and positive semi-definite under rounding.
//!
//! All matrices are fixed-size arrays: a predict + update is a few hundred flops, no allocation.

use mm_core::{Point2, Px, Timestamp, Vector2};

use crate::error::VisionError;

/// 99 % quantile of the χ² distribution with 2 degrees of freedom: a measurement whose squared
/// Mahalanobis distance exceeds this is an outlier at the 1 % level.
pub const CHI2_2DOF_99: f64 = 9.210_340_371_976_184;
/// 95 % quantile of χ² with 2 degrees of freedom.
pub const CHI2_2DOF_95: f64 = 5.991_464_547_107_979;

type Mat4 = [[f64; 4]; 4];

/// How the unknown acceleration of the tip enters the covariance, per image axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ProcessNoise {
    /// Continuous white-noise acceleration with spectral density `q` (px²/s³): per axis
    /// `Q = q · [dt³/3, dt²/2; dt²/2, dt]` (Bar-Shalom, "continuous white noise acceleration").
    /// Independent of how often the filter is stepped.
    ContinuousWhiteAcceleration {
        /// Spectral density `q`, px²/s³.
        spectral_density_px2_per_s3: f64,
    },
    /// Piecewise-constant white acceleration of standard deviation `σa` (px/s²) per step: per
    /// axis `Q = σa² · [dt⁴/4, dt³/2; dt³/2, dt²]` (the "discrete white noise" of filterpy).
    DiscreteWhiteAcceleration {
        /// Standard deviation of the acceleration, px/s².
        acceleration_std_px_per_s2: f64,
    },
}

impl ProcessNoise {
    /// The per-axis blocks `(q_pp, q_pv, q_vv)` for a step of `dt` seconds.
    fn blocks(&self, dt: f64) -> (f64, f64, f64) {
        match *self {
            ProcessNoise::ContinuousWhiteAcceleration {
                spectral_density_px2_per_s3: q,
            } => (q * dt * dt * dt / 3.0, q * dt * dt / 2.0, q * dt),
            ProcessNoise::DiscreteWhiteAcceleration {
                acceleration_std_px_per_s2: s,
            } => {
                let v = s * s;
                (v * dt.powi(4) / 4.0, v * dt.powi(3) / 2.0, v * dt * dt)
            }
        }
    }

    fn value(&self) -> (&'static str, f64) {
        match *self {
            ProcessNoise::ContinuousWhiteAcceleration {
                spectral_density_px2_per_s3,
            } => ("spectral_density_px2_per_s3", spectral_density_px2_per_s3),
            ProcessNoise::DiscreteWhiteAcceleration {
                acceleration_std_px_per_s2,
            } => ("acceleration_std_px_per_s2", acceleration_std_px_per_s2),
        }
    }
}

/// Parameters of the filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KalmanParams {
    /// Process noise `Q` (eq. 8).
    pub process_noise: ProcessNoise,
    /// Measurement noise `R = r · I` (eq. 9), px²: the variance of one detection per axis.
    pub measurement_noise_px2: f64,
    /// Variance of the velocity when the filter starts from a first measurement, (px/s)².
    pub initial_velocity_variance_px2_per_s2: f64,
}

impl Default for KalmanParams {
    /// Detections good to ~1 px (`R` = 1 px²), a tip that may change speed by ~100 px/s within
    /// a second (`q` = 10⁴ px²/s³), velocity unknown at start (σ = 300 px/s).
    fn default() -> Self {
        Self {
            process_noise: ProcessNoise::ContinuousWhiteAcceleration {
                spectral_density_px2_per_s3: 1.0e4,
            },
            measurement_noise_px2: 1.0,
            initial_velocity_variance_px2_per_s2: 9.0e4,
        }
    }
}

fn check_non_negative(name: &'static str, value: f64) -> Result<(), VisionError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(VisionError::InvalidParameter {
            name,
            value,
            reason: "must be a finite, non-negative number",
        })
    }
}

impl KalmanParams {
    /// Checks that every noise figure is finite and non-negative, and `R` positive (a zero `R`
    /// makes the innovation covariance singular on the first update).
    pub fn validate(&self) -> Result<(), VisionError> {
        let (name, value) = self.process_noise.value();
        check_non_negative(name, value)?;
        check_non_negative("measurement_noise_px2", self.measurement_noise_px2)?;
        if self.measurement_noise_px2 == 0.0 {
            return Err(VisionError::InvalidParameter {
                name: "measurement_noise_px2",
                value: 0.0,
                reason: "must be positive",
            });
        }
        check_non_negative(
            "initial_velocity_variance_px2_per_s2",
            self.initial_velocity_variance_px2_per_s2,
        )
    }
}

/// The filter's estimate at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TipState {
    /// Position, image frame.
    pub position: Point2<Px>,
    /// Velocity, px/s.
    pub velocity_px_per_s: Vector2<Px>,
    /// Covariance of `[x, y, vx, vy]` (px², px²/s, px²/s²).
    pub covariance: [[f64; 4]; 4],
}

/// The 2-D constant-velocity Kalman filter (eq. 8–10).
#[derive(Clone, Debug)]
pub struct KalmanFilter {
    params: KalmanParams,
    state: [f64; 4],
    covariance: Mat4,
    initialised: bool,
    last_time: Option<Timestamp>,
}

impl KalmanFilter {
    /// A filter with validated `params`, waiting for its first measurement.
    pub fn new(params: KalmanParams) -> Result<Self, VisionError> {
        params.validate()?;
        Ok(Self {
            params,
            state: [0.0; 4],
            covariance: [[0.0; 4]; 4],
            initialised: false,
            last_time: None,
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> KalmanParams {
        self.params
    }

    /// Forgets the track; the next measurement starts a new one.
    pub fn reset(&mut self) {
        self.initialised = false;
        self.last_time = None;
        self.state = [0.0; 4];
        self.covariance = [[0.0; 4]; 4];
    }

    /// True once a measurement (or [`KalmanFilter::initialise`]) has set the state.
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// Starts the track at `position` with velocity `velocity_px_per_s`, position variance `R`
    /// and the configured initial velocity variance.
    pub fn initialise(
        &mut self,
        position: Point2<Px>,
        velocity_px_per_s: Vector2<Px>,
    ) -> Result<(), VisionError> {
        check_finite_point("initial position", position)?;
        check_finite_point("initial velocity", velocity_px_per_s.to_point())?;
        let r = self.params.measurement_noise_px2;
        let v = self.params.initial_velocity_variance_px2_per_s2;
        self.state = [position.x, position.y, velocity_px_per_s.x, velocity_px_per_s.y];
        self.covariance = [[0.0; 4]; 4];
        for (i, var) in [r, r, v, v].into_iter().enumerate() {
            self.covariance[i][i] = var;
        }
        self.initialised = true;
        Ok(())
    }

    /// Propagates the state by `dt_s` seconds (eq. 8).
    pub fn predict(&mut self, dt_s: f64) -> Result<(), VisionError> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(VisionError::InvalidParameter {
                name: "dt_s",
                value: dt_s,
                reason: "must be a finite, non-negative time step",
            });
        }
        if !self.initialised {
            return Ok(());
        }
        let s = &mut self.state;
        s[0] += dt_s * s[2];
        s[1] += dt_s * s[3];
        // M⁻ = F M Fᵀ with F = [I, dt·I; 0, I]: the position rows and columns pick up dt times
        // the velocity ones.
        let m = self.covariance;
        let mut out = m;
        for (i, row) in out.iter_mut().enumerate() {
            for (j, value) in row.iter_mut().enumerate() {
                let mut v = m[i][j];
                if i < 2 {
                    v += dt_s * m[i + 2][j];
                }
                if j < 2 {
                    v += dt_s * m[i][j + 2];
                }
                if i < 2 && j < 2 {
                    v += dt_s * dt_s * m[i + 2][j + 2];
                }
                *value = v;
            }
        }
        let (qpp, qpv, qvv) = self.params.process_noise.blocks(dt_s);
        for axis in 0..2 {
            out[axis][axis] += qpp;
            out[axis][axis + 2] += qpv;
            out[axis + 2][axis] += qpv;
            out[axis + 2][axis + 2] += qvv;
        }
        self.covariance = out;
        Ok(())
    }

    /// Propagates to `time`, using the time since the last [`KalmanFilter::predict_to`] /
    /// [`KalmanFilter::update_at`]; fails if `time` is earlier than that.
    pub fn predict_to(&mut self, time: Timestamp) -> Result<(), VisionError> {
        if let Some(last) = self.last_time {
            if time < last {
                return Err(VisionError::InvalidParameter {
                    name: "timestamp",
                    value: time.as_secs_f64(),
                    reason: "must not be earlier than the previous one",
                });
            }
            self.predict(time.saturating_since(last).as_secs_f64())?;
        }
        self.last_time = Some(time);
        Ok(())
    }

    /// Innovation `z − H P⁻` and its covariance `S = H M⁻ Hᵀ + R` with `S⁻¹`.
    fn innovation(&self, z: Point2<Px>) -> ([f64; 2], [[f64; 2]; 2], [[f64; 2]; 2]) {
        let m = &self.covariance;
        let r = self.params.measurement_noise_px2;
        let y = [z.x - self.state[0], z.y - self.state[1]];
        let s = [[m[0][0] + r, m[0][1]], [m[1][0], m[1][1] + r]];
        let det = s[0][0] * s[1][1] - s[0][1] * s[1][0];
        // S = H M Hᵀ + R with R positive definite (validated) is positive definite, so det > 0.
        let inv = [[s[1][1] / det, -s[0][1] / det], [-s[1][0] / det, s[0][0] / det]];
        (y, s, inv)
    }

    /// Squared Mahalanobis distance `yᵀ S⁻¹ y` of a measurement from the prediction (0 before
    /// the first measurement). Compare with [`CHI2_2DOF_99`] to gate outliers.
    pub fn mahalanobis_squared(&self, measurement: Point2<Px>) -> f64 {
        if !self.initialised {
            return 0.0;
        }
        let (y, _, inv) = self.innovation(measurement);
        y[0] * (inv[0][0] * y[0] + inv[0][1] * y[1]) + y[1] * (inv[1][0] * y[0] + inv[1][1] * y[1])
    }

    /// True when `measurement` lies within the gate `d² ≤ threshold_squared` (always true
    /// before the first measurement).
    pub fn gate(&self, measurement: Point2<Px>, threshold_squared: f64) -> bool {
        self.mahalanobis_squared(measurement) <= threshold_squared
    }

    /// Corrects the state with a measured tip position (eq. 9); the first measurement starts
    /// the track at zero velocity.
    pub fn update(&mut self, measurement: Point2<Px>) -> Result<(), VisionError> {
        check_finite_point("measurement", measurement)?;
        if !self.initialised {
            return self.initialise(measurement, Vector2::zero());
        }
        let (y, _, inv) = self.innovation(measurement);
        let m = self.covariance;
        // K = M⁻ Hᵀ S⁻¹: Hᵀ picks the first two columns of M⁻.
        let mut gain = [[0.0; 2]; 4];
        for (i, g) in gain.iter_mut().enumerate() {
            for (j, value) in g.iter_mut().enumerate() {
                *value = m[i][0] * inv[0][j] + m[i][1] * inv[1][j];
            }
        }
        for (i, g) in gain.iter().enumerate() {
            self.state[i] += g[0] * y[0] + g[1] * y[1];
        }
        // Joseph form: (I − KH) M⁻ (I − KH)ᵀ + K R Kᵀ.
        let mut a = [[0.0; 4]; 4];
        for (i, row) in a.iter_mut().enumerate() {
            row[i] = 1.0;
            row[0] -= gain[i][0];
            row[1] -= gain[i][1];
        }
        let am = mul4(&a, &m);
        let mut p = mul4_transposed(&am, &a);
        let r = self.params.measurement_noise_px2;
        for (i, row) in p.iter_mut().enumerate() {
            for (j, value) in row.iter_mut().enumerate() {
                *value += r * (gain[i][0] * gain[j][0] + gain[i][1] * gain[j][1]);
            }
        }
        // Symmetrise away the last rounding differences.
        let transposed = transpose4(&p);
        for (row, other) in p.iter_mut().zip(transposed.iter()) {
            for (v, t) in row.iter_mut().zip(other) {
                *v = 0.5 * (*v + t);
            }
        }
        self.covariance = p;
        Ok(())
    }

    /// [`KalmanFilter::predict_to`] `time`, then [`KalmanFilter::update`]: one frame's step.
    pub fn update_at(&mut self, time: Timestamp, measurement: Point2<Px>) -> Result<(), VisionError> {
        check_finite_point("measurement", measurement)?;
        self.predict_to(time)?;
        self.update(measurement)
    }

    /// The current estimate, or `None` before the first measurement.
    pub fn state(&self) -> Option<TipState> {
        self.initialised.then(|| TipState {
            position: Point2::new(self.state[0], self.state[1]),
            velocity_px_per_s: Vector2::new(self.state[2], self.state[3]),
            covariance: self.covariance,
        })
    }
}

fn check_finite_point(name: &'static str, p: Point2<Px>) -> Result<(), VisionError> {
    if p.is_finite() {
        Ok(())
    } else {
        Err(VisionError::InvalidParameter {
            name,
            value: if p.x.is_finite() { p.y } else { p.x },
            reason: "coordinates must be finite",
        })
    }
}

fn transpose4(a: &Mat4) -> Mat4 {
    std::array::from_fn(|i| std::array::from_fn(|j| a[j][i]))
}

fn mul4(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut out = [[0.0; 4]; 4];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, value) in row.iter_mut().enumerate() {
            *value = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// `a · bᵀ`.
fn mul4_transposed(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut out = [[0.0; 4]; 4];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, value) in row.iter_mut().enumerate() {
            *value = (0..4).map(|k| a[i][k] * b[j][k]).sum();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn discrete(sigma: f64, r: f64) -> KalmanParams {
        KalmanParams {
            process_noise: ProcessNoise::DiscreteWhiteAcceleration {
                acceleration_std_px_per_s2: sigma,
            },
            measurement_noise_px2: r,
            initial_velocity_variance_px2_per_s2: 10.0,
        }
    }

    #[test]
    fn invalid_parameters_are_refused() {
        let mut p = KalmanParams {
            measurement_noise_px2: f64::NAN,
            ..KalmanParams::default()
        };
        assert!(KalmanFilter::new(p).is_err());
        p.measurement_noise_px2 = 0.0;
        assert!(KalmanFilter::new(p).is_err());
        p.measurement_noise_px2 = 1.0;
        p.process_noise = ProcessNoise::ContinuousWhiteAcceleration {
            spectral_density_px2_per_s3: -1.0,
        };
        assert!(matches!(
            KalmanFilter::new(p),
            Err(VisionError::InvalidParameter {
                name: "spectral_density_px2_per_s3",
                ..
            })
        ));
        p.process_noise = ProcessNoise::DiscreteWhiteAcceleration {
            acceleration_std_px_per_s2: f64::INFINITY,
        };
        assert!(KalmanFilter::new(p).is_err());
        let mut kf = KalmanFilter::new(KalmanParams::default()).unwrap();
        assert!(kf.predict(-0.1).is_err());
        assert!(kf.predict(f64::NAN).is_err());
        assert!(kf.update(Point2::new(f64::NAN, 0.0)).is_err());
    }

    /// First cycle worked by hand: start at (10, 20) with velocity variance 10, R = 0.25,
    /// discrete acceleration σ = 1 px/s², dt = 1 s, measure (12, 20).
    ///
    /// Predict: x = (10, 20, 0, 0); M_xx = R + 10 + 1/4 = 10.5, M_xv = 10 + 1/2 = 10.5,
    /// M_vv = 10 + 1 = 11. Update: S = 10.75, K_x = 10.5/10.75, K_v = 10.5/10.75, so
    /// x = 10 + 2·0.976 744 = 11.953 488, vx = 1.953 488; M_xx = 10.5·0.25/10.75 = 0.244 186,
    /// M_xv = 0.244 186, M_vv = 11 − 10.5²/10.75 = 0.744 186.
    #[test]
    fn first_step_matches_the_hand_computation() {
        let mut kf = KalmanFilter::new(discrete(1.0, 0.25)).unwrap();
        kf.update(Point2::new(10.0, 20.0)).unwrap();
        kf.predict(1.0).unwrap();
        let m = kf.state().unwrap().covariance;
        assert!((m[0][0] - 10.5).abs() < 1e-12 && (m[0][2] - 10.5).abs() < 1e-12);
        assert!((m[2][2] - 11.0).abs() < 1e-12);
        kf.update(Point2::new(12.0, 20.0)).unwrap();
        let s = kf.state().unwrap();
        assert!((s.position.x - 11.953_488_372).abs() < 1e-8, "{s:?}");
        assert!((s.position.y - 20.0).abs() < 1e-12);
        assert!((s.velocity_px_per_s.x - 1.953_488_372).abs() < 1e-8);
        let m = s.covariance;
        assert!((m[0][0] - 0.244_186_046).abs() < 1e-8);
        assert!((m[0][2] - 0.244_186_046).abs() < 1e-8);
        assert!((m[2][2] - 0.744_186_046).abs() < 1e-8);
        assert_eq!(m[0][1], 0.0);
    }

    /// Deterministic normal samples (Box–Muller on a 64-bit LCG): tests need no RNG crate.
    struct Normal(u64);
    impl Normal {
        fn uniform(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn sample(&mut self) -> f64 {
            let (u, v) = (self.uniform(), self.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
    }

    #[test]
    fn converges_on_a_constant_velocity_track() {
        let dt = 1.0 / 30.0;
        let sigma = 1.5;
        let mut kf = KalmanFilter::new(KalmanParams {
            process_noise: ProcessNoise::ContinuousWhiteAcceleration {
                spectral_density_px2_per_s3: 10.0,
            },
            measurement_noise_px2: sigma * sigma,
            initial_velocity_variance_px2_per_s2: 1.0e4,
        })
        .unwrap();
        let mut noise = Normal(7);
        let (mut raw, mut filtered, mut n) = (0.0, 0.0, 0);
        for step in 0..600u64 {
            let t = step as f64 * dt;
            let truth = Point2::<Px>::new(100.0 + 40.0 * t, 50.0 - 25.0 * t);
            let z = Point2::new(truth.x + sigma * noise.sample(), truth.y + sigma * noise.sample());
            kf.update_at(Timestamp::from_nanos((t * 1e9).round() as u64), z)
                .unwrap();
            if step >= 60 {
                let est = kf.state().unwrap();
                raw += z.distance(&truth).powi(2);
                filtered += est.position.distance(&truth).powi(2);
                n += 1;
            }
        }
        let (raw_rms, filtered_rms) = ((raw / n as f64).sqrt(), (filtered / n as f64).sqrt());
        assert!(
            filtered_rms < 0.5 * raw_rms,
            "filtered {filtered_rms} vs raw {raw_rms}"
        );
        let v = kf.state().unwrap().velocity_px_per_s;
        assert!((v.x - 40.0).abs() < 3.0 && (v.y + 25.0).abs() < 3.0, "{v:?}");
    }

    #[test]
    fn gating_flags_outliers_and_reset_forgets() {
        let mut kf = KalmanFilter::new(discrete(1.0, 1.0)).unwrap();
        assert!(kf.gate(Point2::new(1e6, 1e6), CHI2_2DOF_99));
        for i in 0..20 {
            kf.update_at(Timestamp::from_nanos(i * 33_333_333), Point2::new(10.0, 10.0))
                .unwrap();
        }
        kf.predict(0.0).unwrap();
        assert!(kf.gate(Point2::new(10.5, 9.5), CHI2_2DOF_99));
        assert!(!kf.gate(Point2::new(30.0, 10.0), CHI2_2DOF_99));
        assert!(kf.mahalanobis_squared(Point2::new(30.0, 10.0)) > 100.0);
        assert!(kf.predict_to(Timestamp::from_nanos(1)).is_err());
        kf.reset();
        assert!(kf.state().is_none());
        kf.update(Point2::new(3.0, 4.0)).unwrap();
        assert_eq!(kf.state().unwrap().position, Point2::new(3.0, 4.0));
    }

    /// Symmetric, and positive semi-definite: a Cholesky factorisation of `m + εI` succeeds
    /// (ε a relative rounding allowance).
    #[allow(clippy::needless_range_loop)] // Matrix index arithmetic reads best as indices.
    fn is_symmetric_psd(m: &Mat4) -> bool {
        let scale = m.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs())).max(1e-300);
        let t = transpose4(m);
        if m.iter()
            .flatten()
            .zip(t.iter().flatten())
            .any(|(a, b)| (a - b).abs() > 1e-9 * scale)
        {
            return false;
        }
        let mut l = [[0.0f64; 4]; 4];
        for i in 0..4 {
            for j in 0..=i {
                let mut sum = m[i][j] + if i == j { 1e-9 * scale } else { 0.0 };
                for k in 0..j {
                    sum -= l[i][k] * l[j][k];
                }
                if i == j {
                    if sum <= 0.0 {
                        return false;
                    }
                    l[i][i] = sum.sqrt();
                } else {
                    l[i][j] = sum / l[j][j];
                }
            }
        }
        true
    }

    proptest! {
        #[test]
        fn covariance_stays_symmetric_positive(
            steps in proptest::collection::vec((0.0f64..0.2, -500.0f64..500.0, -500.0f64..500.0), 1..40),
            q in 0.0f64..1e5,
            r in 0.01f64..100.0,
        ) {
            let mut kf = KalmanFilter::new(KalmanParams {
                process_noise: ProcessNoise::ContinuousWhiteAcceleration { spectral_density_px2_per_s3: q },
                measurement_noise_px2: r,
                initial_velocity_variance_px2_per_s2: 100.0,
            }).unwrap();
            for (dt, x, y) in steps {
                kf.predict(dt).unwrap();
                kf.update(Point2::new(x, y)).unwrap();
                let m = kf.state().unwrap().covariance;
                prop_assert!(is_symmetric_psd(&m), "{m:?}");
                // An update never leaves a position variance above the measurement's.
                prop_assert!(m[0][0] <= r * (1.0 + 1e-9) && m[1][1] <= r * (1.0 + 1e-9));
            }
        }

        #[test]
        fn translating_the_measurements_translates_the_estimate(
            zs in proptest::collection::vec((-100.0f64..100.0, -100.0f64..100.0), 1..20),
            dx in -1000.0f64..1000.0,
            dy in -1000.0f64..1000.0,
        ) {
            let mut a = KalmanFilter::new(KalmanParams::default()).unwrap();
            let mut b = KalmanFilter::new(KalmanParams::default()).unwrap();
            for (i, (x, y)) in zs.into_iter().enumerate() {
                let t = Timestamp::from_nanos(i as u64 * 16_666_667);
                a.update_at(t, Point2::new(x, y)).unwrap();
                b.update_at(t, Point2::new(x + dx, y + dy)).unwrap();
            }
            let (sa, sb) = (a.state().unwrap(), b.state().unwrap());
            prop_assert!((sb.position.x - sa.position.x - dx).abs() < 1e-6);
            prop_assert!((sb.position.y - sa.position.y - dy).abs() < 1e-6);
            prop_assert!((sb.velocity_px_per_s.x - sa.velocity_px_per_s.x).abs() < 1e-6);
        }

        #[test]
        fn a_zero_step_prediction_changes_nothing(x in -1e3f64..1e3, y in -1e3f64..1e3) {
            let mut kf = KalmanFilter::new(KalmanParams::default()).unwrap();
            kf.update(Point2::new(x, y)).unwrap();
            let before = kf.state().unwrap();
            kf.predict(0.0).unwrap();
            prop_assert_eq!(kf.state().unwrap(), before);
        }
    }
}
