//! The condensed per-axis MPC QP and its primal active-set solver.
//!
//! With the states eliminated, `X_{k+1} = x0 + Δt·Σ_{j≤k} u_j`, one axis of eq. 14 is
//!
//! ```text
//! min_u  ½ uᵀH u + gᵀu      H = Δt²·LᵀL + ρ·DᵀD,   g = Δt·Lᵀ(x0·1 − r) − ρ·u₋₁·e₀
//! s.t.   −u_max ≤ u_k ≤ u_max                      (rows 0..N, "U(k)")
//!        (x_min − x0)/Δt ≤ Σ_{j≤k} u_j ≤ (x_max − x0)/Δt   (rows N..2N, "X(k)")
//! ```
//!
//! (`L` lower-triangular ones, `D` first differences; eq. 14's cost is `2·(½uᵀHu + gᵀu) +
//! Σ(x0 − r_k)² + ρ·u₋₁²`). `H` depends on `N`, `Δt` and `ρ` only, so everything that does
//! not depend on the measurement is factorised once: `H⁻¹`, the columns `G = H⁻¹Aᵀ` and the
//! Gram matrix `M = A H⁻¹ Aᵀ` of the 2N constraint rows. For a working set `W` the
//! equality-constrained minimiser is then `u_W = u* − G_W λ`, `M_WW λ = A_W u* − b_W`, with
//! `u* = −H⁻¹g` the unconstrained minimiser: one small Cholesky factor of `M_WW`, grown a row
//! at a time as constraints join.
//!
//! The outer loop is the textbook primal active-set method (Nocedal & Wright, Algorithm 16.3)
//! from a feasible start: step towards `u_W`, stop at the first blocking row and add it (it is
//! independent of `W` by construction), or, at `u_W`, drop the row whose multiplier has the
//! wrong sign. It is warm-started with the previous step's working set shifted by one: when that
//! guess's `u_W` is feasible the solve usually ends at once with a multiplier check.

// Dense index arithmetic over row-major matrices reads clearer with explicit indices.
#![allow(clippy::needless_range_loop)]

/// Relative pivot below which a row is taken as linearly dependent on the working set.
const DEPENDENT_PIVOT: f64 = 1e-10;
/// Relative tolerance on constraint satisfaction (in units of the bounds' magnitude).
const FEASIBILITY_TOL: f64 = 1e-9;
/// Relative multiplier tolerance for optimality.
const MULTIPLIER_TOL: f64 = 1e-12;

/// What does not depend on the measurement: `H⁻¹`, `G = H⁻¹Aᵀ`, `M = A H⁻¹ Aᵀ`.
#[derive(Debug, Clone)]
pub(crate) struct Condensed {
    /// `H⁻¹`, row-major `n × n`.
    h_inv: Vec<f64>,
    /// `G`, row-major `2n × n`: row `i` is `H⁻¹ a_i`.
    g_rows: Vec<f64>,
    /// `M`, row-major `2n × 2n`.
    gram: Vec<f64>,
    /// `H`, row-major `n × n`, for the objective.
    hessian: Vec<f64>,
}

impl Condensed {
    /// Factorises `H = Δt²·LᵀL + ρ·DᵀD` for horizon `n`. `H` is positive definite for ρ > 0
    /// (`D` is unit lower-bidiagonal, so invertible).
    pub(crate) fn new(n: usize, dt: f64, rho: f64) -> Self {
        let mut hessian = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                let ltl = (n - i.max(j)) as f64;
                let dtd = if i == j {
                    if i + 1 < n {
                        2.0
                    } else {
                        1.0
                    }
                } else if i.abs_diff(j) == 1 {
                    -1.0
                } else {
                    0.0
                };
                hessian[i * n + j] = dt * dt * ltl + rho * dtd;
            }
        }
        let chol = cholesky(&hessian, n);
        let mut h_inv = vec![0.0; n * n];
        let mut column = vec![0.0; n];
        for j in 0..n {
            column.iter_mut().for_each(|v| *v = 0.0);
            column[j] = 1.0;
            chol_solve(&chol, n, &mut column);
            for i in 0..n {
                h_inv[i * n + j] = column[i];
            }
        }
        // G row i = H⁻¹ a_i; a_i = e_i (i < n) or ones on 0..=k (i = n + k).
        let mut g_rows = vec![0.0; 2 * n * n];
        for i in 0..n {
            for r in 0..n {
                g_rows[i * n + r] = h_inv[r * n + i];
            }
        }
        for k in 0..n {
            for r in 0..n {
                let mut acc = 0.0;
                for j in 0..=k {
                    acc += h_inv[r * n + j];
                }
                g_rows[(n + k) * n + r] = acc;
            }
        }
        let m = 2 * n;
        let mut gram = vec![0.0; m * m];
        let mut row_buf = vec![0.0; m];
        for i in 0..m {
            rows_times(n, &g_rows[i * n..(i + 1) * n], &mut row_buf);
            gram[i * m..(i + 1) * m].copy_from_slice(&row_buf);
        }
        Self {
            h_inv,
            g_rows,
            gram,
            hessian,
        }
    }
}

/// `out = A v`: `out[i] = v[i]`, `out[n + k] = Σ_{j≤k} v[j]`.
#[inline]
fn rows_times(n: usize, v: &[f64], out: &mut [f64]) {
    let mut acc = 0.0;
    for k in 0..n {
        out[k] = v[k];
        acc += v[k];
        out[n + k] = acc;
    }
}

/// Dense Cholesky `A = L Lᵀ` (row-major, lower triangle returned). `A` must be positive
/// definite (asserted: `H` is by construction).
fn cholesky(a: &[f64], n: usize) -> Vec<f64> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                assert!(s > 0.0, "MPC Hessian is not positive definite");
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    l
}

/// Solves `L Lᵀ x = b` in place.
fn chol_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

/// One axis's problem data for a step: the linear term and the bounds of the 2N rows.
#[derive(Debug, Clone, Copy)]
pub(crate) struct AxisProblem<'a> {
    /// `g`, length n.
    pub(crate) linear: &'a [f64],
    /// Speed bound `u_max` (> 0).
    pub(crate) u_max: f64,
    /// Bounds on the cumulative sums `Σ_{j≤k} u_j`: `(x_min − x0)/Δt`, `(x_max − x0)/Δt`.
    pub(crate) sum_min: f64,
    /// See `sum_min`.
    pub(crate) sum_max: f64,
}

impl AxisProblem<'_> {
    #[inline]
    fn bounds(&self, n: usize, row: usize) -> (f64, f64) {
        if row < n {
            (-self.u_max, self.u_max)
        } else {
            (self.sum_min, self.sum_max)
        }
    }
}

/// Outcome of one axis's solve.
#[derive(Debug, Clone, Copy)]
pub(crate) struct AxisOutcome {
    pub(crate) iterations: usize,
    pub(crate) active: usize,
    pub(crate) converged: bool,
}

/// The per-axis solver state: working set, its Cholesky factor, the solution (warm start),
/// scratch. Sized at construction; `solve` allocates nothing.
#[derive(Debug, Clone)]
pub(crate) struct AxisSolver {
    n: usize,
    /// Working-set rows and the bound each is held at.
    work_rows: Vec<usize>,
    work_bound: Vec<f64>,
    /// Upper side (`true`) or lower side.
    work_upper: Vec<bool>,
    /// Lower-triangular factor of `M_WW`, row-major with stride `2n`.
    chol: Vec<f64>,
    /// The solution, length n.
    pub(crate) u: Vec<f64>,
    /// Whether `u`/`work_*` hold a previous solution to warm-start from.
    warm: bool,
    u_free: Vec<f64>,
    u_target: Vec<f64>,
    step: Vec<f64>,
    lambda: Vec<f64>,
    a_u_free: Vec<f64>,
    a_u: Vec<f64>,
    a_step: Vec<f64>,
    in_work: Vec<bool>,
    saved_rows: Vec<(usize, bool)>,
}

impl AxisSolver {
    pub(crate) fn new(n: usize) -> Self {
        let m = 2 * n;
        Self {
            n,
            work_rows: Vec::with_capacity(n),
            work_bound: Vec::with_capacity(n),
            work_upper: Vec::with_capacity(n),
            chol: vec![0.0; m * m],
            u: vec![0.0; n],
            warm: false,
            u_free: vec![0.0; n],
            u_target: vec![0.0; n],
            step: vec![0.0; n],
            lambda: vec![0.0; n],
            a_u_free: vec![0.0; m],
            a_u: vec![0.0; m],
            a_step: vec![0.0; m],
            in_work: vec![false; m],
            saved_rows: Vec::with_capacity(n),
        }
    }

    /// Forgets the warm start.
    pub(crate) fn reset(&mut self) {
        self.warm = false;
        self.clear_work();
    }

    fn clear_work(&mut self) {
        for &r in &self.work_rows {
            self.in_work[r] = false;
        }
        self.work_rows.clear();
        self.work_bound.clear();
        self.work_upper.clear();
    }

    /// Appends `row` at its `upper`/lower bound to the working set, growing the factor of
    /// `M_WW`. Returns `false` (and leaves the set unchanged) when the row depends on it.
    fn push_row(&mut self, c: &Condensed, p: &AxisProblem, row: usize, upper: bool) -> bool {
        let m = 2 * self.n;
        let w = self.work_rows.len();
        if w >= self.n || self.in_work[row] {
            return false;
        }
        // l = L⁻¹ M[W, row]; d² = M[row,row] − lᵀl.
        let mut d2 = c.gram[row * m + row];
        for i in 0..w {
            let mut s = c.gram[self.work_rows[i] * m + row];
            for k in 0..i {
                s -= self.chol[i * m + k] * self.chol[w * m + k];
            }
            let l = s / self.chol[i * m + i];
            self.chol[w * m + i] = l;
            d2 -= l * l;
        }
        if d2 <= DEPENDENT_PIVOT * c.gram[row * m + row] {
            return false;
        }
        self.chol[w * m + w] = d2.sqrt();
        let (lo, hi) = p.bounds(self.n, row);
        self.work_rows.push(row);
        self.work_bound.push(if upper { hi } else { lo });
        self.work_upper.push(upper);
        self.in_work[row] = true;
        true
    }

    /// Removes working-set entry `index` and refactors.
    fn remove_at(&mut self, c: &Condensed, p: &AxisProblem, index: usize) {
        self.saved_rows.clear();
        for i in 0..self.work_rows.len() {
            if i != index {
                self.saved_rows.push((self.work_rows[i], self.work_upper[i]));
            }
        }
        self.clear_work();
        for i in 0..self.saved_rows.len() {
            let (row, upper) = self.saved_rows[i];
            let pushed = self.push_row(c, p, row, upper);
            debug_assert!(pushed, "a subset of an independent set is independent");
        }
    }

    /// `u_target = u* − G_W λ` with `M_WW λ = A_W u* − b_W`.
    fn solve_eqp(&mut self, c: &Condensed) {
        let n = self.n;
        let m = 2 * n;
        let w = self.work_rows.len();
        for i in 0..w {
            let mut s = self.a_u_free[self.work_rows[i]] - self.work_bound[i];
            for k in 0..i {
                s -= self.chol[i * m + k] * self.lambda[k];
            }
            self.lambda[i] = s / self.chol[i * m + i];
        }
        for i in (0..w).rev() {
            let mut s = self.lambda[i];
            for k in i + 1..w {
                s -= self.chol[k * m + i] * self.lambda[k];
            }
            self.lambda[i] = s / self.chol[i * m + i];
        }
        self.u_target.copy_from_slice(&self.u_free);
        for i in 0..w {
            let g = &c.g_rows[self.work_rows[i] * n..(self.work_rows[i] + 1) * n];
            let l = self.lambda[i];
            for (t, gv) in self.u_target.iter_mut().zip(g) {
                *t -= l * gv;
            }
        }
    }

    fn feasible(&self, p: &AxisProblem, a_v: &[f64]) -> bool {
        let tol = FEASIBILITY_TOL * (1.0 + p.u_max.max(p.sum_max.abs()).max(p.sum_min.abs()));
        (0..2 * self.n).all(|row| {
            let (lo, hi) = p.bounds(self.n, row);
            a_v[row] >= lo - tol && a_v[row] <= hi + tol
        })
    }

    /// Solves one axis. `feasible_start` is a point known to satisfy every row (the caller
    /// builds it from the clamped state); the warm start is tried first.
    pub(crate) fn solve(
        &mut self,
        c: &Condensed,
        p: &AxisProblem,
        feasible_start: &[f64],
        max_iterations: usize,
    ) -> AxisOutcome {
        let n = self.n;
        // Unconstrained minimiser u* = −H⁻¹ g and A u*.
        for r in 0..n {
            let row = &c.h_inv[r * n..(r + 1) * n];
            self.u_free[r] = -row.iter().zip(p.linear).map(|(h, g)| h * g).sum::<f64>();
        }
        rows_times(n, &self.u_free, &mut self.a_u_free);

        let mut iterations = 0;
        let mut started = false;
        if self.warm {
            // Guess: the previous working set shifted one step earlier.
            self.saved_rows.clear();
            for i in 0..self.work_rows.len() {
                let row = self.work_rows[i];
                let k = if row < n { row } else { row - n };
                if k > 0 {
                    self.saved_rows.push((row - 1, self.work_upper[i]));
                }
            }
            self.clear_work();
            for i in 0..self.saved_rows.len() {
                let (row, upper) = self.saved_rows[i];
                self.push_row(c, p, row, upper);
            }
            self.solve_eqp(c);
            iterations += 1;
            rows_times(n, &self.u_target, &mut self.a_step);
            if self.feasible(p, &self.a_step) {
                self.u.copy_from_slice(&self.u_target);
                started = true;
            } else {
                self.clear_work();
                // The previous plan shifted, when still feasible, is a closer start.
                self.step[..n - 1].copy_from_slice(&self.u[1..]);
                self.step[n - 1] = self.u[n - 1];
                rows_times(n, &self.step, &mut self.a_step);
                if self.feasible(p, &self.a_step) {
                    self.u.copy_from_slice(&self.step);
                    started = true;
                }
            }
        }
        if !started {
            self.clear_work();
            self.u.copy_from_slice(feasible_start);
        }

        let scale = 1.0 + p.u_max;
        let mut converged = false;
        while iterations < max_iterations {
            iterations += 1;
            self.solve_eqp(c);
            let mut step_norm: f64 = 0.0;
            for r in 0..n {
                self.step[r] = self.u_target[r] - self.u[r];
                step_norm = step_norm.max(self.step[r].abs());
            }
            if step_norm <= 1e-12 * scale {
                self.u.copy_from_slice(&self.u_target);
                // Upper-side rows need λ ≥ 0, lower-side λ ≤ 0; drop the worst offender.
                let mut worst = None;
                let mut worst_value = -MULTIPLIER_TOL;
                for i in 0..self.work_rows.len() {
                    let signed = if self.work_upper[i] {
                        self.lambda[i]
                    } else {
                        -self.lambda[i]
                    };
                    if signed < worst_value {
                        worst_value = signed;
                        worst = Some(i);
                    }
                }
                match worst {
                    None => {
                        converged = true;
                        break;
                    }
                    Some(i) => self.remove_at(c, p, i),
                }
                continue;
            }
            rows_times(n, &self.u, &mut self.a_u);
            rows_times(n, &self.step, &mut self.a_step);
            let mut alpha = 1.0;
            let mut blocking = None;
            for row in 0..2 * n {
                if self.in_work[row] {
                    continue;
                }
                let (lo, hi) = p.bounds(n, row);
                let ap = self.a_step[row];
                let (ratio, upper) = if ap > 0.0 {
                    ((hi - self.a_u[row]) / ap, true)
                } else if ap < 0.0 {
                    ((lo - self.a_u[row]) / ap, false)
                } else {
                    continue;
                };
                let ratio = ratio.max(0.0);
                if ratio < alpha {
                    alpha = ratio;
                    blocking = Some((row, upper));
                }
            }
            for r in 0..n {
                self.u[r] += alpha * self.step[r];
            }
            if let Some((row, upper)) = blocking {
                if !self.push_row(c, p, row, upper) {
                    // Numerically dependent: cannot happen in exact arithmetic (A_W p = 0).
                    break;
                }
            }
        }
        self.warm = converged;
        AxisOutcome {
            iterations,
            active: self.work_rows.len(),
            converged,
        }
    }

    /// `½uᵀHu + gᵀu` at the current solution.
    pub(crate) fn half_objective(&self, c: &Condensed, linear: &[f64]) -> f64 {
        let n = self.n;
        let mut quad = 0.0;
        for i in 0..n {
            let row = &c.hessian[i * n..(i + 1) * n];
            quad += self.u[i] * row.iter().zip(&self.u).map(|(h, u)| h * u).sum::<f64>();
        }
        0.5 * quad + linear.iter().zip(&self.u).map(|(g, u)| g * u).sum::<f64>()
    }
}
