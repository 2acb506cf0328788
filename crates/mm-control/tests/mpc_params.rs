//! Bad parameters and inputs give errors naming the culprit; bounds hold when the reference
//! asks for more than they allow.
#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

use mm_control::{ControlError, Mpc, MpcParams};
use mm_core::{Point2, Um, Vector2};

fn params() -> MpcParams {
    MpcParams {
        horizon: 10,
        dt_s: 0.02,
        rho: 0.05,
        x_min: Point2::new(-10.0, -10.0),
        x_max: Point2::new(10.0, 10.0),
        u_max_um_per_s: Vector2::new(50.0, 30.0),
    }
}

fn bad_name(p: MpcParams) -> &'static str {
    match Mpc::new(p) {
        Err(ControlError::InvalidParameter { name, .. }) => name,
        Err(ControlError::EmptyRange { name, .. }) => name,
        other => panic!("expected an error, got {other:?}"),
    }
}

#[test]
fn degenerate_parameters_are_rejected_by_name() {
    assert_eq!(
        bad_name(MpcParams {
            horizon: 0,
            ..params()
        }),
        "horizon"
    );
    assert_eq!(
        bad_name(MpcParams {
            horizon: 10_000,
            ..params()
        }),
        "horizon"
    );
    assert_eq!(
        bad_name(MpcParams {
            dt_s: 0.0,
            ..params()
        }),
        "dt_s"
    );
    assert_eq!(
        bad_name(MpcParams {
            dt_s: f64::NAN,
            ..params()
        }),
        "dt_s"
    );
    assert_eq!(bad_name(MpcParams { rho: 0.0, ..params() }), "rho");
    assert_eq!(
        bad_name(MpcParams {
            rho: -1.0,
            ..params()
        }),
        "rho"
    );
    assert_eq!(
        bad_name(MpcParams {
            x_min: Point2::new(f64::INFINITY, 0.0),
            ..params()
        }),
        "x_min.x"
    );
    assert_eq!(
        bad_name(MpcParams {
            x_max: Point2::new(10.0, -20.0),
            ..params()
        }),
        "workspace y"
    );
    assert_eq!(
        bad_name(MpcParams {
            u_max_um_per_s: Vector2::new(1.0, 0.0),
            ..params()
        }),
        "u_max_um_per_s.y"
    );
}

#[test]
fn bad_step_inputs_are_errors() {
    let mut mpc = Mpc::new(params()).unwrap();
    let window = vec![Point2::<Um>::new(1.0, 1.0); 10];
    let err = |r: Result<_, ControlError>| match r {
        Err(ControlError::InvalidParameter { name, .. }) => name,
        other => panic!("expected an error, got {other:?}"),
    };
    assert_eq!(
        err(mpc.step(Point2::new(0.0, 0.0), &window[..9]).map(|s| s.u)),
        "reference.len()"
    );
    assert_eq!(
        err(mpc.step(Point2::new(f64::NAN, 0.0), &window).map(|s| s.u)),
        "x_now.x"
    );
    let mut bad = window.clone();
    bad[3].y = f64::NAN;
    assert_eq!(
        err(mpc.step(Point2::new(0.0, 0.0), &bad).map(|s| s.u)),
        "reference"
    );
    // 30 µm/s · 0.02 s = 0.6 µm: a tip 1 µm above the box cannot re-enter in one period.
    assert_eq!(
        err(mpc.step(Point2::new(0.0, 11.0), &window).map(|s| s.u)),
        "x_now.y"
    );
    // 0.5 µm outside is recoverable: X_1 is put back on the boundary.
    let step = mpc.step(Point2::new(0.0, 10.5), &window).unwrap();
    assert!(step.predicted.iter().all(|x| x.y <= 10.0 + 1e-9));
}

#[test]
fn bounds_hold_against_an_unreachable_reference() {
    let p = params();
    let mut mpc = Mpc::new(p).unwrap();
    let far = vec![Point2::<Um>::new(1000.0, -1000.0); p.horizon];
    let mut x = Point2::<Um>::new(0.0, 0.0);
    for _ in 0..50 {
        let step = mpc.step(x, &far).unwrap();
        assert!(step.converged);
        for u in step.planned {
            assert!(u.x.abs() <= 50.0 + 1e-9 && u.y.abs() <= 30.0 + 1e-9, "{u:?}");
        }
        for q in step.predicted {
            assert!(q.x <= 10.0 + 1e-9 && q.y >= -10.0 - 1e-9, "{q:?}");
        }
        x += step.u * p.dt_s;
    }
    // Parked in the corner the reference points at.
    assert!((x.x - 10.0).abs() < 1e-6 && (x.y + 10.0).abs() < 1e-6, "{x:?}");
}
