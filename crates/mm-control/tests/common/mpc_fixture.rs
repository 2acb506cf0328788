//! Shared by the MPC tests: the benchmark's problem (`make_inputs.py::make_mpc`), its
//! reference, and clarabel on the benchmark's own stacking (`baseline_cv.py::mpc_qp`).
#![allow(dead_code, clippy::unwrap_used, clippy::needless_range_loop)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT};
use mm_control::MpcParams;
use mm_core::{Point2, Um, Vector2};

/// The benchmark's manifest `mpc` entry.
pub fn bench_params() -> MpcParams {
    MpcParams {
        horizon: 20,
        dt_s: 1.0 / 30.0,
        rho: 0.05,
        x_min: Point2::new(-100.0, -60.0),
        x_max: Point2::new(100.0, 60.0),
        u_max_um_per_s: Vector2::new(120.0, 120.0),
    }
}

/// Closed-loop steps of the benchmark.
pub const BENCH_STEPS: usize = 300;

/// `mpc_ref.csv` (k, rx, ry), copied from the shared bench inputs (`make_mpc`: hold, a step,
/// a circle leaving the box).
pub fn bench_reference() -> Vec<Point2<Um>> {
    let text = include_str!("../data/mpc_ref.csv");
    text.lines()
        .skip(1)
        .map(|line| {
            let mut cols = line.split(',').skip(1).map(|v| v.parse::<f64>().unwrap());
            Point2::new(cols.next().unwrap(), cols.next().unwrap())
        })
        .collect()
}

/// Clarabel's solution of one step.
pub struct Reference {
    /// `u_0 .. u_{N−1}`.
    pub u: Vec<Vector2<Um>>,
    /// `X_1 ..= X_N`.
    pub x: Vec<Point2<Um>>,
    /// Eq. 14's cost, constants included.
    pub cost: f64,
}

/// Solves the step with clarabel on `z = [x_1..x_N, u_0..u_{N−1}]` (interleaved x, y), the
/// benchmark's P, q, equality and box rows, to tight tolerances.
pub fn clarabel_step(
    p: &MpcParams,
    x0: Point2<Um>,
    u_prev: Vector2<Um>,
    reference: &[Point2<Um>],
) -> Reference {
    let n = p.horizon;
    let nx = 2 * n;
    let nz = 2 * nx;
    // P = 2 blkdiag(I_2N, ρ DᵀD ⊗ I_2), upper triangle, dense then CSC.
    let mut dense_p = vec![vec![0.0; nz]; nz];
    for i in 0..nx {
        dense_p[i][i] = 2.0;
    }
    for k in 0..n {
        for axis in 0..2 {
            let i = nx + 2 * k + axis;
            dense_p[i][i] = 2.0 * p.rho * if k + 1 < n { 2.0 } else { 1.0 };
            if k + 1 < n {
                dense_p[i][i + 2] = -2.0 * p.rho;
            }
        }
    }
    let mut q = vec![0.0; nz];
    for k in 0..n {
        q[2 * k] = -2.0 * reference[k].x;
        q[2 * k + 1] = -2.0 * reference[k].y;
    }
    q[nx] = -2.0 * p.rho * u_prev.x;
    q[nx + 1] = -2.0 * p.rho * u_prev.y;
    // Rows: 2N equalities, then z ≤ ub (nz), then −z ≤ −lb (nz).
    let rows = nx + 2 * nz;
    let mut dense_a = vec![vec![0.0; nz]; rows];
    let mut b = vec![0.0; rows];
    for k in 0..n {
        for axis in 0..2 {
            let r = 2 * k + axis;
            dense_a[r][2 * k + axis] = 1.0;
            if k > 0 {
                dense_a[r][2 * (k - 1) + axis] = -1.0;
            }
            dense_a[r][nx + 2 * k + axis] = -p.dt_s;
            if k == 0 {
                b[r] = if axis == 0 { x0.x } else { x0.y };
            }
        }
    }
    for i in 0..nz {
        let axis = i % 2;
        let (lo, hi) = if i < nx {
            if axis == 0 {
                (p.x_min.x, p.x_max.x)
            } else {
                (p.x_min.y, p.x_max.y)
            }
        } else {
            let u = if axis == 0 {
                p.u_max_um_per_s.x
            } else {
                p.u_max_um_per_s.y
            };
            (-u, u)
        };
        dense_a[nx + i][i] = 1.0;
        b[nx + i] = hi;
        dense_a[nx + nz + i][i] = -1.0;
        b[nx + nz + i] = -lo;
    }
    let p_csc = csc_from_dense(&dense_p);
    let a_csc = csc_from_dense(&dense_a);
    let cones = [ZeroConeT(nx), NonnegativeConeT(2 * nz)];
    let settings = DefaultSettings::<f64> {
        verbose: false,
        tol_gap_abs: 1e-12,
        tol_gap_rel: 1e-12,
        tol_feas: 1e-12,
        tol_ktratio: 1e-10,
        max_iter: 400,
        ..Default::default()
    };
    let mut solver = DefaultSolver::new(&p_csc, &q, &a_csc, &b, &cones, settings).unwrap();
    solver.solve();
    assert!(
        matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ),
        "clarabel: {:?}",
        solver.solution.status
    );
    let z = &solver.solution.x;
    let constant: f64 = reference.iter().map(|r| r.x * r.x + r.y * r.y).sum::<f64>()
        + p.rho * (u_prev.x * u_prev.x + u_prev.y * u_prev.y);
    Reference {
        u: (0..n)
            .map(|k| Vector2::new(z[nx + 2 * k], z[nx + 2 * k + 1]))
            .collect(),
        x: (0..n).map(|k| Point2::new(z[2 * k], z[2 * k + 1])).collect(),
        cost: solver.solution.obj_val + constant,
    }
}

fn csc_from_dense(dense: &[Vec<f64>]) -> CscMatrix<f64> {
    let m = dense.len();
    let n = dense[0].len();
    let mut colptr = vec![0];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for j in 0..n {
        for (i, row) in dense.iter().enumerate() {
            if row[j] != 0.0 {
                rowval.push(i);
                nzval.push(row[j]);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

/// Largest differences between a step and clarabel's solution.
#[derive(Debug, Default, Clone, Copy)]
pub struct Agreement {
    /// max_k ‖u_k − u*_k‖∞, µm/s.
    pub u_um_per_s: f64,
    /// max_k ‖X_k − X*_k‖∞, µm.
    pub x_um: f64,
    /// |J − J*| / max(1, |J*|).
    pub cost_rel: f64,
}

impl Agreement {
    pub fn of(planned: &[Vector2<Um>], predicted: &[Point2<Um>], cost: f64, r: &Reference) -> Self {
        let u_um_per_s = planned
            .iter()
            .zip(&r.u)
            .map(|(a, b)| (a.x - b.x).abs().max((a.y - b.y).abs()))
            .fold(0.0, f64::max);
        let x_um = predicted
            .iter()
            .zip(&r.x)
            .map(|(a, b)| (a.x - b.x).abs().max((a.y - b.y).abs()))
            .fold(0.0, f64::max);
        Self {
            u_um_per_s,
            x_um,
            cost_rel: (cost - r.cost).abs() / r.cost.abs().max(1.0),
        }
    }

    pub fn max(self, other: Self) -> Self {
        Self {
            u_um_per_s: self.u_um_per_s.max(other.u_um_per_s),
            x_um: self.x_um.max(other.x_um),
            cost_rel: self.cost_rel.max(other.cost_rel),
        }
    }
}
