//! `micromanip bench control`: the MPC step (eq. 14) on the problem of `bench/baselines/`
//! (`make_inputs.py`'s `mpc` entry in `manifest.json`, reference `mpc_ref.csv`), timed as
//! `baseline_cv.py` times OSQP: a warm-up pass, then passes of the 300-step closed loop
//! `x ← x + Δt·u₀`, each step (update + solve) timed on its own.
//!
//! Lines: `mpc/N20/update+solve` (ours; `baseline_op` names the OSQP line it compares with,
//! `mpc/osqp_N20/update+solve`, size `80var_120con`), `servo/p/command` (the proportional
//! visual-servo baseline), and one `accuracy/...` line each with the mean tracking error
//! `‖x_{k+1} − r_{k+1}‖` over the warm-up pass, as the baseline reports it.

use crate::bench_cmd::read_manifest;
use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use mm_control::{Mpc, MpcParams, PServo};
use mm_core::{Clock, Point2, RealClock, Um, Vector2};
use serde_json::{json, Value};

use crate::cli::BenchControlArgs;

/// Passes of the closed loop timed (after one warm-up pass).
const MIN_PASSES: usize = 3;
/// The proportional servo's gain, 1/s (a time constant of 0.1 s).
const SERVO_GAIN_PER_S: f64 = 10.0;
/// The size label of the benchmark's QP (4N variables, 6N rows for N = 20).
const SIZE: &str = "80var_120con";

struct Problem {
    params: MpcParams,
    x0: Point2<Um>,
    u_prev0: Vector2<Um>,
    steps: usize,
    reference: Vec<Point2<Um>>,
}

fn pair(v: &Value, key: &str, path: &Path) -> Result<[f64; 2]> {
    let a = v[key].as_array().filter(|a| a.len() == 2);
    let a = a.with_context(|| format!("manifest mpc.{key} is not a pair of numbers: {}", path.display()))?;
    let num = |i: usize| {
        a[i].as_f64()
            .with_context(|| format!("manifest mpc.{key}[{i}] is not a number: {}", path.display()))
    };
    Ok([num(0)?, num(1)?])
}

fn load(dir: &Path) -> Result<Problem> {
    let manifest_path = dir.join("manifest.json");
    let manifest = read_manifest(dir)?;
    let m = &manifest["mpc"];
    let number = |key: &str| {
        m[key].as_f64().with_context(|| {
            format!(
                "manifest mpc.{key} is missing or not a number: {}",
                manifest_path.display()
            )
        })
    };
    let horizon = number("N")? as usize;
    let steps = number("steps")? as usize;
    let (x_min, x_max, u_max) = (
        pair(m, "x_min", &manifest_path)?,
        pair(m, "x_max", &manifest_path)?,
        pair(m, "u_max", &manifest_path)?,
    );
    let u_min = pair(m, "u_min", &manifest_path)?;
    if u_min != [-u_max[0], -u_max[1]] {
        bail!(
            "manifest mpc.u_min must be -u_max (the MPC's speed limit is symmetric): {}",
            manifest_path.display()
        );
    }
    let params = MpcParams {
        horizon,
        dt_s: number("dt")?,
        rho: number("rho")?,
        x_min: Point2::new(x_min[0], x_min[1]),
        x_max: Point2::new(x_max[0], x_max[1]),
        u_max_um_per_s: Vector2::new(u_max[0], u_max[1]),
    };
    let file = m["file"].as_str().unwrap_or("mpc_ref.csv");
    let ref_path = dir.join(file);
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(&ref_path)
        .with_context(|| format!("cannot read {}", ref_path.display()))?;
    let mut reference = Vec::new();
    for record in reader.records() {
        let record = record.with_context(|| format!("cannot read {}", ref_path.display()))?;
        let line = record.position().map_or(0, csv::Position::line);
        let value = |i: usize| -> Result<f64> {
            record.get(i).and_then(|v| v.parse().ok()).with_context(|| {
                format!(
                    "line {line}: column {} is not a number: {}",
                    i + 1,
                    ref_path.display()
                )
            })
        };
        reference.push(Point2::new(value(1)?, value(2)?));
    }
    if reference.len() < steps + horizon + 1 {
        bail!(
            "{} holds {} reference points; {steps} steps with horizon {horizon} need {}",
            ref_path.display(),
            reference.len(),
            steps + horizon + 1
        );
    }
    let x0 = pair(m, "x0", &manifest_path)?;
    let u0 = pair(m, "u_prev0", &manifest_path)?;
    Ok(Problem {
        params,
        x0: Point2::new(x0[0], x0[1]),
        u_prev0: Vector2::new(u0[0], u0[1]),
        steps,
        reference,
    })
}

fn median_min_us(times: &mut [Duration]) -> (f64, f64) {
    times.sort_unstable();
    let us = |d: Duration| d.as_nanos() as f64 / 1000.0;
    let mid = times.len() / 2;
    let median = if times.len().is_multiple_of(2) {
        0.5 * (us(times[mid - 1]) + us(times[mid]))
    } else {
        us(times[mid])
    };
    (median, us(times[0]))
}

/// Runs `bench control`.
pub fn run(args: &BenchControlArgs) -> Result<()> {
    if args.threads != 1 {
        bail!(
            "--threads {}: the controller is single-threaded; only 1 is timed",
            args.threads
        );
    }
    let p = load(&args.inputs)?;
    let clock = RealClock::new();
    let n = p.params.horizon;
    let passes = MIN_PASSES.max(args.passes);

    let mut mpc = Mpc::new(p.params).context("manifest mpc parameters")?;
    let (mut times, mut iterations, mut errors) = (Vec::new(), Vec::new(), Vec::new());
    for pass in 0..=passes {
        let mut x = p.x0;
        mpc.reset(p.u_prev0);
        for k in 0..p.steps {
            let window = &p.reference[k + 1..k + 1 + n];
            let start = clock.now();
            let step = mpc.step(x, window).with_context(|| format!("MPC step {k}"))?;
            let u = black_box(step.u);
            let elapsed = clock.now().saturating_since(start);
            let its = step.iterations;
            x += u * p.params.dt_s;
            if pass == 0 {
                errors.push(x.distance(&p.reference[k + 1]));
            } else {
                times.push(elapsed);
                iterations.push(its);
            }
        }
    }
    let (median, min) = median_min_us(&mut times);
    println!(
        "{}",
        json!({"op": "mpc/N20/update+solve", "baseline_op": "mpc/osqp_N20/update+solve", "size": SIZE,
               "median_us": median, "min_us": min, "reps": times.len(), "threads": 1})
    );
    iterations.sort_unstable();
    println!(
        "{}",
        json!({"op": "accuracy/mpc_N20", "size": SIZE, "steps": p.steps, "passes": passes,
               "median_iter": iterations[iterations.len() / 2], "max_iter": iterations.last(),
               "mean_track_err_um": errors.iter().sum::<f64>() / errors.len() as f64,
               "solver": "condensed per-axis primal active set, exact (no tolerance)"})
    );

    let servo = PServo::new(SERVO_GAIN_PER_S, p.params.u_max_um_per_s)?;
    let (mut times, mut errors) = (Vec::new(), Vec::new());
    for pass in 0..=passes {
        let mut x = p.x0;
        for k in 0..p.steps {
            let start = clock.now();
            let u = black_box(servo.command(x, p.reference[k + 1]));
            let elapsed = clock.now().saturating_since(start);
            x = Point2::new(
                (x.x + u.x * p.params.dt_s).clamp(p.params.x_min.x, p.params.x_max.x),
                (x.y + u.y * p.params.dt_s).clamp(p.params.x_min.y, p.params.x_max.y),
            );
            if pass == 0 {
                errors.push(x.distance(&p.reference[k + 1]));
            } else {
                times.push(elapsed);
            }
        }
    }
    let (median, min) = median_min_us(&mut times);
    println!(
        "{}",
        json!({"op": "servo/p/command", "size": "2var", "median_us": median, "min_us": min,
               "reps": times.len(), "threads": 1})
    );
    println!(
        "{}",
        json!({"op": "accuracy/servo_p", "size": "2var", "steps": p.steps, "gain_per_s": SERVO_GAIN_PER_S,
               "mean_track_err_um": errors.iter().sum::<f64>() / errors.len() as f64})
    );
    Ok(())
}
