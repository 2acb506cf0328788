//! Closed loop on an ideal integrator whose command takes effect one period late, tracking
//! the dissection paper's 50 µm rectangle and circle (Fig. 8 g, h) at 20 µm/s, Δt = 1/60 s:
//! MPC (eq. 14, N = 20, with the delay compensated by predicting one period ahead) against the
//! proportional servo. Errors are measured over the second lap: the distance from the tip to
//! the path (path following) and to the time-indexed reference (tracking).
#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use mm_control::{sample_closed_path, ClosedReference, Mpc, MpcParams, PServo, ReferenceParams};
use mm_core::{Point2, Um, Vector2};

const DT_S: f64 = 1.0 / 60.0;
const SPEED_UM_PER_S: f64 = 20.0;
const SERVO_GAIN_PER_S: f64 = 10.0;

#[derive(Debug, Clone, Copy)]
struct Errors {
    path_mean_um: f64,
    path_max_um: f64,
    tracking_mean_um: f64,
}

fn params() -> MpcParams {
    MpcParams {
        horizon: 20,
        dt_s: DT_S,
        rho: 0.05,
        x_min: Point2::new(-500.0, -500.0),
        x_max: Point2::new(500.0, 500.0),
        u_max_um_per_s: Vector2::new(100.0, 100.0),
    }
}

/// Runs two laps; `controller(x_measured, u_pending, k)` returns the next command.
fn run(
    path: &[Point2<Um>],
    reference: &ClosedReference,
    mut controller: impl FnMut(Point2<Um>, Vector2<Um>, usize) -> Vector2<Um>,
) -> Errors {
    let lap = reference.points.len();
    let mut x = reference.at(0);
    let mut pending = Vector2::<Um>::zero();
    let (mut path_sum, mut path_max, mut track_sum) = (0.0, 0.0f64, 0.0);
    for k in 0..2 * lap {
        if k >= lap {
            let d = mm_core::distance_to_polygon(x, path);
            path_sum += d;
            path_max = path_max.max(d);
            track_sum += x.distance(&reference.at(k));
        }
        let command = controller(x, pending, k);
        // The pending command moves the tip during this period; the new one waits a period.
        x += pending * DT_S;
        pending = command;
    }
    Errors {
        path_mean_um: path_sum / lap as f64,
        path_max_um: path_max,
        tracking_mean_um: track_sum / lap as f64,
    }
}

fn compare(name: &str, path: &[Point2<Um>]) -> (Errors, Errors) {
    let reference = sample_closed_path(
        path,
        &ReferenceParams {
            speed_um_per_s: SPEED_UM_PER_S,
            accel_um_per_s2: 200.0,
            dt_s: DT_S,
            resample_um: 0.25,
        },
    )
    .unwrap();
    let p = params();
    let mut mpc = Mpc::new(p).unwrap();
    let mut window = vec![Point2::<Um>::zero(); p.horizon];
    let mut iterations_max = 0;
    let mpc_errors = run(path, &reference, |x, pending, k| {
        // Compensate the latency: plan from where the pending command will leave the tip.
        let x_next = x + pending * DT_S;
        reference.window_into(k + 2, &mut window);
        mpc.set_previous_input(pending);
        let step = mpc.step(x_next, &window).unwrap();
        assert!(step.converged);
        iterations_max = iterations_max.max(step.iterations);
        step.u
    });
    let servo = PServo::new(SERVO_GAIN_PER_S, p.u_max_um_per_s).unwrap();
    let servo_errors = run(path, &reference, |x, _, k| servo.command(x, reference.at(k)));
    eprintln!(
        "{name}: MPC {mpc_errors:?} (max iterations {iterations_max}); P-servo K = {SERVO_GAIN_PER_S}/s {servo_errors:?}"
    );
    (mpc_errors, servo_errors)
}

#[test]
fn mpc_follows_a_50um_rectangle_far_better_than_the_servo() {
    let path = [
        Point2::new(0.0, 0.0),
        Point2::new(50.0, 0.0),
        Point2::new(50.0, 50.0),
        Point2::new(0.0, 50.0),
    ];
    let (mpc, servo) = compare("rectangle", &path);
    assert!(mpc.path_mean_um < 0.3, "{mpc:?}");
    assert!(mpc.path_max_um < 0.5, "{mpc:?}");
    assert!(mpc.tracking_mean_um < 0.3, "{mpc:?}");
    assert!(mpc.path_mean_um < servo.path_mean_um, "{mpc:?} vs {servo:?}");
    assert!(
        mpc.tracking_mean_um < 0.25 * servo.tracking_mean_um,
        "{mpc:?} vs {servo:?}"
    );
}

#[test]
fn mpc_follows_a_50um_circle_far_better_than_the_servo() {
    let path: Vec<Point2<Um>> = (0..400)
        .map(|i| {
            let a = i as f64 / 400.0 * std::f64::consts::TAU;
            Point2::new(25.0 * a.cos(), 25.0 * a.sin())
        })
        .collect();
    let (mpc, servo) = compare("circle", &path);
    assert!(mpc.path_mean_um < 0.3, "{mpc:?}");
    assert!(mpc.path_max_um < 0.5, "{mpc:?}");
    assert!(mpc.tracking_mean_um < 0.3, "{mpc:?}");
    assert!(mpc.path_mean_um < servo.path_mean_um, "{mpc:?} vs {servo:?}");
    assert!(
        mpc.tracking_mean_um < 0.25 * servo.tracking_mean_um,
        "{mpc:?} vs {servo:?}"
    );
}
