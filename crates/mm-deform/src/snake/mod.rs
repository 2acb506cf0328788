//! Active contour (Snake) of Kass, Witkin & Terzopoulos (1988), semi-implicit scheme.
//!
//! Each iteration solves `(A + γI) xₜ₊₁ = γ xₜ + f(xₜ)` (KWT eq. 17; [`cyclic`] for `A`), where
//! `f` is the external force, the gradient of the image energy `E = w_line·I + w_edge·|∇I|`
//! (the snake climbs `E`; negative weights repel). The move of each coordinate is then capped
//! smoothly, `Δ = max_px_move · tanh(xₜ₊₁ − xₜ)`, and the contour is closed (periodic).
//!
//! Convergence follows scikit-image's `active_contour` exactly: positions are saved on the 10
//! iterations before every 11th; on the 11th (`i mod 11 = 10`) the snake stops when, for one
//! of the saved positions, the largest `|Δx| + |Δy|` over the points is below `convergence`.
//! With the same force field ([`skimage::SkimageField`]) the iteration is therefore the same
//! as scikit-image's; [`field::GradientField`] is the fast tracking field (bilinear).

pub mod cyclic;
pub mod field;
pub mod skimage;

use mm_core::{Point2, Px};

use crate::error::{check_range, DeformError};
use cyclic::CyclicPentadiagonal;

/// Positions saved for the convergence test (scikit-image's `convergence_order`).
const CONVERGENCE_ORDER: usize = 10;

/// A force field the snake moves in: the gradient of the image energy at a point.
pub trait ExternalForce {
    /// `(∂E/∂x, ∂E/∂y)` at column `x`, row `y` (image frame, px).
    fn force(&self, x: f64, y: f64) -> (f64, f64);
}

/// Shape and step parameters of the Snake (names and meaning as scikit-image's).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SnakeParams {
    /// Elasticity (length) weight `α`, ≥ 0.
    pub alpha: f64,
    /// Rigidity (curvature) weight `β`, ≥ 0.
    pub beta: f64,
    /// Step parameter `γ` (> 0): larger is a smaller step.
    pub gamma: f64,
    /// Largest move of a coordinate in one iteration, px (> 0).
    pub max_px_move: f64,
    /// Iterations at most (≥ 1).
    pub max_iterations: usize,
    /// Convergence threshold on `max |Δx| + |Δy|`, px (≥ 0; 0 runs every iteration).
    pub convergence: f64,
}

impl Default for SnakeParams {
    /// scikit-image's defaults: `α = 0.01, β = 0.1, γ = 0.01`, 1 px, 2500 iterations, 0.1.
    fn default() -> Self {
        Self {
            alpha: 0.01,
            beta: 0.1,
            gamma: 0.01,
            max_px_move: 1.0,
            max_iterations: 2500,
            convergence: 0.1,
        }
    }
}

impl SnakeParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), DeformError> {
        check_range("snake.alpha", self.alpha, 0.0, 1e6)?;
        check_range("snake.beta", self.beta, 0.0, 1e6)?;
        check_range("snake.gamma", self.gamma, 1e-9, 1e6)?;
        check_range("snake.max_px_move", self.max_px_move, 1e-6, 1e3)?;
        check_range("snake.max_iterations", self.max_iterations as f64, 1.0, 1e7)?;
        check_range("snake.convergence", self.convergence, 0.0, 1e6)
    }
}

/// How a run of [`Snake::evolve`] ended.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SnakeOutcome {
    /// Iterations run.
    pub iterations: usize,
    /// True when the convergence test stopped it (not the iteration limit).
    pub converged: bool,
}

/// The Snake with its factored matrix and buffers, reused from call to call: evolving a
/// snake of the same length with the same parameters does not allocate.
#[derive(Clone, Debug)]
pub struct Snake {
    params: SnakeParams,
    matrix: CyclicPentadiagonal,
    x: Vec<f64>,
    y: Vec<f64>,
    x_next: Vec<f64>,
    y_next: Vec<f64>,
    x_saved: Vec<f64>,
    y_saved: Vec<f64>,
}

impl Snake {
    /// A snake with these parameters (validated).
    pub fn new(params: SnakeParams) -> Result<Self, DeformError> {
        params.validate()?;
        Ok(Self {
            params,
            matrix: CyclicPentadiagonal::new(),
            x: Vec::new(),
            y: Vec::new(),
            x_next: Vec::new(),
            y_next: Vec::new(),
            x_saved: Vec::new(),
            y_saved: Vec::new(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &SnakeParams {
        &self.params
    }

    /// Moves the closed contour `points` (at least 5, not repeating the first at the end) in
    /// `force` until convergence or the iteration limit; `points` is updated in place.
    pub fn evolve<F: ExternalForce + ?Sized>(
        &mut self,
        points: &mut [Point2<Px>],
        force: &F,
    ) -> Result<SnakeOutcome, DeformError> {
        let n = points.len();
        let p = self.params;
        self.matrix.prepare(n, p.alpha, p.beta, p.gamma)?;
        if let Some(bad) = points.iter().find(|q| !q.is_finite()) {
            return Err(DeformError::InvalidParameter {
                name: "snake point",
                value: if bad.x.is_finite() { bad.y } else { bad.x },
                reason: "must be finite",
            });
        }
        for v in [&mut self.x, &mut self.y, &mut self.x_next, &mut self.y_next] {
            v.resize(n, 0.0);
        }
        self.x_saved.resize(CONVERGENCE_ORDER * n, 0.0);
        self.y_saved.resize(CONVERGENCE_ORDER * n, 0.0);
        for (k, q) in points.iter().enumerate() {
            self.x[k] = q.x;
            self.y[k] = q.y;
        }
        let mut outcome = SnakeOutcome {
            iterations: p.max_iterations,
            converged: false,
        };
        for i in 0..p.max_iterations {
            for k in 0..n {
                let (fx, fy) = force.force(self.x[k], self.y[k]);
                self.x_next[k] = p.gamma * self.x[k] + fx;
                self.y_next[k] = p.gamma * self.y[k] + fy;
            }
            self.matrix.solve_in_place(&mut self.x_next);
            self.matrix.solve_in_place(&mut self.y_next);
            for k in 0..n {
                self.x[k] += p.max_px_move * (self.x_next[k] - self.x[k]).tanh();
                self.y[k] += p.max_px_move * (self.y_next[k] - self.y[k]).tanh();
            }
            let slot = i % (CONVERGENCE_ORDER + 1);
            if slot < CONVERGENCE_ORDER {
                self.x_saved[slot * n..(slot + 1) * n].copy_from_slice(&self.x);
                self.y_saved[slot * n..(slot + 1) * n].copy_from_slice(&self.y);
            } else if self.distance_to_saved() < p.convergence {
                outcome = SnakeOutcome {
                    iterations: i + 1,
                    converged: true,
                };
                break;
            }
        }
        for (k, q) in points.iter_mut().enumerate() {
            *q = Point2::new(self.x[k], self.y[k]);
        }
        Ok(outcome)
    }

    /// `min` over the saved positions of `max` over points of `|Δx| + |Δy|`.
    fn distance_to_saved(&self) -> f64 {
        let n = self.x.len();
        (0..CONVERGENCE_ORDER)
            .map(|s| {
                let xs = &self.x_saved[s * n..(s + 1) * n];
                let ys = &self.y_saved[s * n..(s + 1) * n];
                (0..n)
                    .map(|k| (xs[k] - self.x[k]).abs() + (ys[k] - self.y[k]).abs())
                    .fold(0.0, f64::max)
            })
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    struct NoForce;
    impl ExternalForce for NoForce {
        fn force(&self, _x: f64, _y: f64) -> (f64, f64) {
            (0.0, 0.0)
        }
    }

    /// Pulls every point towards the circle of radius 20 around (50, 50).
    struct Ring;
    impl ExternalForce for Ring {
        fn force(&self, x: f64, y: f64) -> (f64, f64) {
            let (dx, dy) = (x - 50.0, y - 50.0);
            let r = dx.hypot(dy);
            let pull = 0.05 * (20.0 - r);
            (pull * dx / r, pull * dy / r)
        }
    }

    fn circle(n: usize, r: f64) -> Vec<Point2<Px>> {
        (0..n)
            .map(|k| {
                let t = k as f64 / n as f64 * std::f64::consts::TAU;
                Point2::new(50.0 + r * t.cos(), 50.0 + r * t.sin())
            })
            .collect()
    }

    #[test]
    fn without_force_a_circle_shrinks_and_stays_round() {
        let mut snake = Snake::new(SnakeParams {
            max_iterations: 10,
            convergence: 0.0,
            ..SnakeParams::default()
        })
        .unwrap();
        let mut pts = circle(40, 20.0);
        let out = snake.evolve(&mut pts, &NoForce).unwrap();
        assert_eq!(
            out,
            SnakeOutcome {
                iterations: 10,
                converged: false
            }
        );
        let radii: Vec<f64> = pts.iter().map(|p| p.distance(&Point2::new(50.0, 50.0))).collect();
        let mean = radii.iter().sum::<f64>() / radii.len() as f64;
        assert!(mean < 20.0 && mean > 10.0, "{mean}");
        // The per-coordinate tanh cap breaks rotational symmetry slightly (as in scikit-image).
        assert!(radii.iter().all(|r| (r - mean).abs() < 0.05));
    }

    #[test]
    fn a_ring_force_holds_the_snake_and_it_converges() {
        let mut snake = Snake::new(SnakeParams::default()).unwrap();
        let mut pts = circle(60, 26.0);
        let out = snake.evolve(&mut pts, &Ring).unwrap();
        assert!(out.converged);
        assert_eq!(out.iterations % 11, 0, "the test fires on every 11th iteration");
        for p in &pts {
            let r = p.distance(&Point2::new(50.0, 50.0));
            assert!((r - 20.0).abs() < 1.5, "{r}");
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(Snake::new(SnakeParams {
            gamma: 0.0,
            ..SnakeParams::default()
        })
        .is_err());
        let mut snake = Snake::new(SnakeParams::default()).unwrap();
        let mut few = circle(4, 5.0);
        assert!(snake.evolve(&mut few, &NoForce).is_err());
        let mut nan = circle(8, 5.0);
        nan[3] = Point2::new(f64::NAN, 0.0);
        assert!(snake.evolve(&mut nan, &NoForce).is_err());
    }
}
