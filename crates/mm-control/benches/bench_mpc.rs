//! `Mpc::step` (update + solve) on the benchmark's problem (`baseline_cv.py::run_mpc`,
//! N = 20, 80 variables / 120 rows in the stacked form): the closed loop along the
//! benchmark's reference, one step per iteration, warm-started as in the benchmark.
//!
//! `CARGO_TARGET_DIR=/tmp/target-mpc cargo bench -p mm-control --profile ci --bench bench_mpc`

use mm_control::{Mpc, MpcParams};
use mm_core::{Point2, Um, Vector2};

fn main() {
    divan::main();
}

const STEPS: usize = 300;

/// The benchmark's reference (`make_inputs.py::make_mpc`), rebuilt: hold, a step to
/// (60, −30), then a circle of radius 55 that leaves the box.
fn reference(horizon: usize) -> Vec<Point2<Um>> {
    let dt = 1.0 / 30.0;
    (0..STEPS + horizon + 1)
        .map(|k| {
            if k < 60 {
                Point2::new(0.0, 0.0)
            } else if k < 120 {
                Point2::new(60.0, -30.0)
            } else {
                let a = (k - 120) as f64 * dt * std::f64::consts::TAU / 5.0;
                Point2::new(60.0 + 55.0 * a.cos(), -30.0 + 55.0 * a.sin())
            }
        })
        .collect()
}

fn params() -> MpcParams {
    MpcParams {
        horizon: 20,
        dt_s: 1.0 / 30.0,
        rho: 0.05,
        x_min: Point2::new(-100.0, -60.0),
        x_max: Point2::new(100.0, 60.0),
        u_max_um_per_s: Vector2::new(120.0, 120.0),
    }
}

#[divan::bench(sample_count = 3000)]
fn mpc_n20_step(bencher: divan::Bencher) {
    let p = params();
    let r = reference(p.horizon);
    let mut mpc = Mpc::new(p).expect("valid parameters");
    let mut x = Point2::<Um>::new(0.0, 0.0);
    let mut k = 0;
    bencher.bench_local(|| {
        if k == STEPS {
            k = 0;
            x = Point2::new(0.0, 0.0);
            mpc.reset(Vector2::zero());
        }
        let step = mpc
            .step(divan::black_box(x), &r[k + 1..k + 1 + p.horizon])
            .expect("feasible");
        x += step.u * p.dt_s;
        k += 1;
    });
}

#[divan::bench]
fn mpc_n20_new() -> Mpc {
    Mpc::new(params()).expect("valid parameters")
}
