//! Model-predictive path following, dissection paper §III-D, eq. 14.
//!
//! In the plane (robot x, y, µm) the tip is a pure integrator of the commanded velocity,
//! `X_{k+1} = X_k + Δt·u_k`. Each control period [`Mpc::step`] solves
//!
//! ```text
//! min  Σ_{k=1..N} ‖X_k − r(k)‖² + ρ Σ_{k=0..N−1} ‖u_k − u_{k−1}‖²        (eq. 14)
//! s.t. X_{k+1} = X_k + Δt·u_k,  x_min ≤ X_k ≤ x_max (k = 1..N),  |u_k| ≤ u_max per axis
//! ```
//!
//! with `X_0` the measured tip and `u_{−1}` the previously applied input, and returns `u_0`.
//! This is the formulation of the benchmark's `mpc_qp` (80 variables, 2N equality and 4N box
//! rows for N = 20), so both sides time the same problem.
//!
//! ## Solver
//! Cost and constraints separate by axis, so the 4N-variable QP is two N-variable QPs sharing
//! one Hessian. The states are eliminated (`X = X_0 + Δt·L·u`, `L` lower-triangular ones);
//! what remains per axis is a strictly convex dense QP in `u` with box rows on `u_k` and on the
//! cumulative sums `Σ_{j≤k} u_j` (the workspace bounds). Everything independent of the
//! measurement (`H⁻¹`, `H⁻¹Aᵀ`, the 2N×2N Gram matrix `A H⁻¹ Aᵀ`) is computed in
//! [`Mpc::new`]; a step forms the linear term in O(N), the unconstrained minimiser in O(N²),
//! and runs a primal active-set method whose equality-constrained subproblems cost one
//! Cholesky row per added constraint. The solution is exact up to rounding (no ADMM-style
//! tolerance), warm-started from the previous step's working set shifted by one. Details in
//! `qp.rs`.
//!
//! ## Latency
//! The model has none: on a rig whose command takes effect a frame late, predict the tip one
//! period ahead with the pending command (`x_now + Δt·u_pending`), pass that and the reference
//! shifted by one period, as `tests/mpc_closed_loop.rs` does.

mod qp;
pub mod reference;
pub mod servo;

use mm_core::{Point2, Um, Vector2};

use crate::error::{finite, positive, ControlError};
use qp::{AxisProblem, AxisSolver, Condensed};

pub use reference::{sample_closed_path, ClosedReference, ReferenceParams};
pub use servo::PServo;

/// Longest horizon accepted: the solver keeps dense (2N)² matrices and O(N³) set-up.
pub const MAX_HORIZON: usize = 200;

/// Cap on active-set iterations per axis and step, as a multiple of the horizon. The method
/// ends in at most a few passes over the 2N rows; the cap only guards against cycling.
const ITERATIONS_PER_HORIZON: usize = 10;

/// The parameters of eq. 14.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcParams {
    /// Horizon `N`, steps (1..=[`MAX_HORIZON`]).
    pub horizon: usize,
    /// Control period `Δt`, s.
    pub dt_s: f64,
    /// Weight `ρ` of the input increments, (µm/(µm/s))² = s².
    pub rho: f64,
    /// Lower corner of the workspace box on the predicted tip, µm.
    pub x_min: Point2<Um>,
    /// Upper corner of the workspace box, µm.
    pub x_max: Point2<Um>,
    /// Speed limit per axis, µm/s (`|u_x| ≤ u_max.x`, `|u_y| ≤ u_max.y`).
    pub u_max_um_per_s: Vector2<Um>,
}

impl MpcParams {
    /// Checks every field; the error names the offending one.
    pub fn validate(&self) -> Result<(), ControlError> {
        if self.horizon == 0 || self.horizon > MAX_HORIZON {
            return Err(ControlError::InvalidParameter {
                name: "horizon",
                value: self.horizon as f64,
                reason: "must be between 1 and MAX_HORIZON = 200 steps",
            });
        }
        positive("dt_s", self.dt_s)?;
        positive("rho", self.rho)?;
        finite("x_min.x", self.x_min.x)?;
        finite("x_min.y", self.x_min.y)?;
        finite("x_max.x", self.x_max.x)?;
        finite("x_max.y", self.x_max.y)?;
        if self.x_min.x >= self.x_max.x {
            return Err(ControlError::EmptyRange {
                name: "workspace x",
                min_um: self.x_min.x,
                max_um: self.x_max.x,
            });
        }
        if self.x_min.y >= self.x_max.y {
            return Err(ControlError::EmptyRange {
                name: "workspace y",
                min_um: self.x_min.y,
                max_um: self.x_max.y,
            });
        }
        positive("u_max_um_per_s.x", self.u_max_um_per_s.x)?;
        positive("u_max_um_per_s.y", self.u_max_um_per_s.y)?;
        Ok(())
    }
}

/// The answer of one [`Mpc::step`].
#[derive(Debug, Clone, Copy)]
pub struct MpcStep<'a> {
    /// The input to apply now, `u_0`, µm/s.
    pub u: Vector2<Um>,
    /// Predicted tip positions `X_1 ..= X_N`, µm.
    pub predicted: &'a [Point2<Um>],
    /// Planned inputs `u_0 .. u_{N−1}`, µm/s.
    pub planned: &'a [Vector2<Um>],
    /// Active-set iterations, summed over both axes (each counts one equality-constrained
    /// solve; the warm-start guess counts one).
    pub iterations: usize,
    /// Constraints active at the solution, both axes.
    pub active_constraints: usize,
    /// Value of eq. 14's cost at the solution (both axes, all constant terms included).
    pub cost: f64,
    /// `false` when the iteration cap was hit (the plan is feasible but may be suboptimal).
    pub converged: bool,
}

/// Eq. 14 solved every control period; see the module docs.
#[derive(Debug, Clone)]
pub struct Mpc {
    params: MpcParams,
    condensed: Condensed,
    axes: [AxisSolver; 2],
    u_prev: Vector2<Um>,
    linear: Vec<f64>,
    start: Vec<f64>,
    predicted: Vec<Point2<Um>>,
    planned: Vec<Vector2<Um>>,
}

impl Mpc {
    /// Validates `params` and factorises the horizon's fixed matrices. The previous input
    /// starts at zero (tip at rest).
    pub fn new(params: MpcParams) -> Result<Self, ControlError> {
        params.validate()?;
        let n = params.horizon;
        Ok(Self {
            params,
            condensed: Condensed::new(n, params.dt_s, params.rho),
            axes: [AxisSolver::new(n), AxisSolver::new(n)],
            u_prev: Vector2::zero(),
            linear: vec![0.0; n],
            start: vec![0.0; n],
            predicted: vec![Point2::zero(); n],
            planned: vec![Vector2::zero(); n],
        })
    }

    /// The parameters.
    pub fn params(&self) -> &MpcParams {
        &self.params
    }

    /// The input `u_{−1}` the next step penalises changes from: by default the last step's
    /// `u_0`. Set it when the applied command differed (clamped by a guard, a stop).
    pub fn set_previous_input(&mut self, u: Vector2<Um>) {
        self.u_prev = u;
    }

    /// The previous input `u_{−1}`, µm/s.
    pub fn previous_input(&self) -> Vector2<Um> {
        self.u_prev
    }

    /// Forgets the warm start and sets `u_{−1}` (e.g. after a transit or a stop).
    pub fn reset(&mut self, u_prev: Vector2<Um>) {
        self.u_prev = u_prev;
        self.axes.iter_mut().for_each(AxisSolver::reset);
    }

    /// Solves eq. 14 from the tip at `x_now` for the reference `reference[k] = r(k + 1)`, the
    /// targets of `X_1 ..= X_N` (exactly `horizon` points), and records `u_0` as the next
    /// step's `u_{−1}`. Allocates nothing.
    ///
    /// Errors: a reference of the wrong length or with non-finite points, a non-finite
    /// `x_now`, or a tip so far outside the workspace that no input within the speed limit
    /// brings `X_1` back into it (the QP is infeasible).
    pub fn step(&mut self, x_now: Point2<Um>, reference: &[Point2<Um>]) -> Result<MpcStep<'_>, ControlError> {
        let n = self.params.horizon;
        if reference.len() != n {
            return Err(ControlError::InvalidParameter {
                name: "reference.len()",
                value: reference.len() as f64,
                reason: "must equal the horizon",
            });
        }
        finite("x_now.x", x_now.x)?;
        finite("x_now.y", x_now.y)?;
        if let Some(bad) = reference.iter().find(|r| !(r.x.is_finite() && r.y.is_finite())) {
            let value = if bad.x.is_finite() { bad.y } else { bad.x };
            return Err(ControlError::InvalidParameter {
                name: "reference",
                value,
                reason: "points must be finite",
            });
        }
        let dt = self.params.dt_s;
        let rho = self.params.rho;
        let max_iterations = ITERATIONS_PER_HORIZON * n;
        let mut iterations = 0;
        let mut active_constraints = 0;
        let mut converged = true;
        let mut cost = 0.0;
        for axis in 0..2 {
            let (x0, lo, hi, u_max, u_prev) = if axis == 0 {
                (
                    x_now.x,
                    self.params.x_min.x,
                    self.params.x_max.x,
                    self.params.u_max_um_per_s.x,
                    self.u_prev.x,
                )
            } else {
                (
                    x_now.y,
                    self.params.x_min.y,
                    self.params.x_max.y,
                    self.params.u_max_um_per_s.y,
                    self.u_prev.y,
                )
            };
            // A feasible start: the input that brings X_1 into the box, then rest.
            let first = (x0.clamp(lo, hi) - x0) / dt;
            if first.abs() > u_max * (1.0 + 1e-12) {
                return Err(ControlError::InvalidParameter {
                    name: if axis == 0 { "x_now.x" } else { "x_now.y" },
                    value: x0,
                    reason: "lies farther outside the workspace than one period at the speed limit: eq. 14 is infeasible",
                });
            }
            self.start.iter_mut().for_each(|v| *v = 0.0);
            self.start[0] = first.clamp(-u_max, u_max);
            // g = Δt·Lᵀ(x0·1 − r) − ρ·u₋₁·e₀; Lᵀ is a suffix sum.
            let mut suffix = 0.0;
            let mut constant = rho * u_prev * u_prev;
            for k in (0..n).rev() {
                let r = if axis == 0 { reference[k].x } else { reference[k].y };
                suffix += x0 - r;
                constant += (x0 - r) * (x0 - r);
                self.linear[k] = dt * suffix;
            }
            self.linear[0] -= rho * u_prev;
            let problem = AxisProblem {
                linear: &self.linear,
                u_max,
                sum_min: (lo - x0) / dt,
                sum_max: (hi - x0) / dt,
            };
            let solver = &mut self.axes[axis];
            let outcome = solver.solve(&self.condensed, &problem, &self.start, max_iterations);
            iterations += outcome.iterations;
            active_constraints += outcome.active;
            converged &= outcome.converged;
            cost += 2.0 * solver.half_objective(&self.condensed, &self.linear) + constant;
            let mut x = x0;
            for k in 0..n {
                let u = solver.u[k];
                x += dt * u;
                if axis == 0 {
                    self.planned[k].x = u;
                    self.predicted[k].x = x;
                } else {
                    self.planned[k].y = u;
                    self.predicted[k].y = x;
                }
            }
        }
        let u = self.planned[0];
        self.u_prev = u;
        Ok(MpcStep {
            u,
            predicted: &self.predicted,
            planned: &self.planned,
            iterations,
            active_constraints,
            cost,
            converged,
        })
    }
}
