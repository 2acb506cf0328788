//! `Mpc::step` agrees with clarabel (interior point, tolerances 1e-12) on the benchmark's
//! stacking of eq. 14: on every step of the benchmark's closed loop along `mpc_ref.csv`, and on
//! seeded random instances with active speed and workspace bounds.
//!
//! Asserted: ‖X − X*‖∞ ≤ 1e-6 µm on the predicted positions (the physical quantity),
//! ‖u − u*‖∞ ≤ 1e-6·u_max on the inputs, and |J − J*| ≤ 1e-9·max(1, |J*|) on eq. 14's cost.
//! The input norm is relative because `u = ΔX/Δt` amplifies clarabel's own ~4e-7 µm error on
//! X by 2/Δt (measured: ‖u − u*‖∞ ≈ 1.5e-5 µm/s for ‖X − X*‖∞ ≈ 9e-7 µm, cost ≈ 2e-10 rel.);
//! the active-set solution is exact up to rounding, so the residual is clarabel's.
#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

#[path = "common/mpc_fixture.rs"]
mod fixture;

use fixture::{bench_params, bench_reference, clarabel_step, Agreement, BENCH_STEPS};
use mm_control::{Mpc, MpcParams};
use mm_core::{Point2, Um, Vector2};

/// Times the speed limit.
const U_TOL_REL: f64 = 1e-6;
const X_TOL_UM: f64 = 1e-6;
const COST_TOL_REL: f64 = 1e-9;

fn assert_within_bounds(p: &MpcParams, planned: &[Vector2<Um>], predicted: &[Point2<Um>]) {
    let eps = 1e-9;
    for u in planned {
        assert!(
            u.x.abs() <= p.u_max_um_per_s.x + eps && u.y.abs() <= p.u_max_um_per_s.y + eps,
            "{u:?}"
        );
    }
    for x in predicted {
        assert!(x.x >= p.x_min.x - eps && x.x <= p.x_max.x + eps, "{x:?}");
        assert!(x.y >= p.x_min.y - eps && x.y <= p.x_max.y + eps, "{x:?}");
    }
}

fn assert_agrees(worst: Agreement, u_max_um_per_s: f64) {
    assert!(worst.u_um_per_s <= U_TOL_REL * u_max_um_per_s, "{worst:?}");
    assert!(worst.x_um <= X_TOL_UM, "{worst:?}");
    assert!(worst.cost_rel <= COST_TOL_REL, "{worst:?}");
}

#[test]
fn closed_loop_along_benchmark_reference_matches_clarabel() {
    let p = bench_params();
    let reference = bench_reference();
    let n = p.horizon;
    let mut mpc = Mpc::new(p).unwrap();
    let mut x = Point2::<Um>::new(0.0, 0.0);
    let mut worst = Agreement::default();
    let mut iterations = Vec::new();
    let mut max_active = 0;
    let mut track_err = 0.0;
    for k in 0..BENCH_STEPS {
        let window = &reference[k + 1..k + n + 1];
        let u_prev = mpc.previous_input();
        let clarabel = clarabel_step(&p, x, u_prev, window);
        let step = mpc.step(x, window).unwrap();
        assert!(step.converged, "step {k}");
        assert_within_bounds(&p, step.planned, step.predicted);
        worst = worst.max(Agreement::of(step.planned, step.predicted, step.cost, &clarabel));
        iterations.push(step.iterations);
        max_active = max_active.max(step.active_constraints);
        x += step.u * p.dt_s;
        track_err += x.distance(&reference[k + 1]);
    }
    iterations.sort_unstable();
    eprintln!(
        "closed loop, {BENCH_STEPS} steps: worst {worst:?}; iterations (both axes) median {} max {}; \
         max active {max_active}; mean tracking error {:.3} µm",
        iterations[iterations.len() / 2],
        iterations[iterations.len() - 1],
        track_err / BENCH_STEPS as f64
    );
    assert!(max_active > 0, "the benchmark run should hit bounds");
    assert_agrees(worst, p.u_max_um_per_s.x.min(p.u_max_um_per_s.y));
}

/// xorshift64*: a seeded generator without a dependency.
struct Rng(u64);
impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
}

#[test]
fn random_instances_match_clarabel() {
    let mut rng = Rng(0x5EED_4D50_C001);
    let mut worst = Agreement::default();
    let mut worst_u_rel: f64 = 0.0;
    let mut active_total = 0;
    let mut max_iterations = 0;
    for horizon in [1usize, 2, 5, 20, 20, 20, 35] {
        let p = MpcParams {
            horizon,
            dt_s: rng.uniform(0.01, 0.05),
            rho: rng.uniform(0.005, 0.5),
            x_min: Point2::new(rng.uniform(-80.0, -20.0), rng.uniform(-80.0, -20.0)),
            x_max: Point2::new(rng.uniform(20.0, 80.0), rng.uniform(20.0, 80.0)),
            u_max_um_per_s: Vector2::new(rng.uniform(20.0, 150.0), rng.uniform(20.0, 150.0)),
        };
        // One solver per horizon, reused across unrelated instances: the warm start must not
        // mislead it.
        let mut mpc = Mpc::new(p).unwrap();
        for _ in 0..40 {
            let x0 = Point2::new(
                rng.uniform(p.x_min.x, p.x_max.x),
                rng.uniform(p.x_min.y, p.x_max.y),
            );
            let u_prev = Vector2::new(
                rng.uniform(-p.u_max_um_per_s.x, p.u_max_um_per_s.x),
                rng.uniform(-p.u_max_um_per_s.y, p.u_max_um_per_s.y),
            );
            // A target beyond the box or far away (bounds active), plus noise.
            let target = Point2::<Um>::new(rng.uniform(-150.0, 150.0), rng.uniform(-150.0, 150.0));
            let window: Vec<Point2<Um>> = (0..horizon)
                .map(|k| {
                    let t = (k + 1) as f64 / horizon as f64;
                    Point2::new(
                        x0.x + (target.x - x0.x) * t + rng.uniform(-5.0, 5.0),
                        x0.y + (target.y - x0.y) * t + rng.uniform(-5.0, 5.0),
                    )
                })
                .collect();
            mpc.set_previous_input(u_prev);
            let clarabel = clarabel_step(&p, x0, u_prev, &window);
            let step = mpc.step(x0, &window).unwrap();
            assert!(step.converged);
            assert_within_bounds(&p, step.planned, step.predicted);
            let agreement = Agreement::of(step.planned, step.predicted, step.cost, &clarabel);
            let u_max = p.u_max_um_per_s.x.min(p.u_max_um_per_s.y);
            worst_u_rel = worst_u_rel.max(agreement.u_um_per_s / u_max);
            worst = worst.max(agreement);
            active_total += step.active_constraints;
            max_iterations = max_iterations.max(step.iterations);
        }
    }
    eprintln!(
        "random: worst {worst:?}, u relative to u_max {worst_u_rel:.2e}; active rows in total \
         {active_total}; max iterations {max_iterations}"
    );
    assert!(active_total > 100, "instances should exercise the bounds");
    assert!(worst_u_rel <= U_TOL_REL, "{worst_u_rel}");
    assert_agrees(
        Agreement {
            u_um_per_s: 0.0,
            ..worst
        },
        1.0,
    );
}
