//! Manual mode: clicked outline points → a smooth closed path around them with the same
//! margin and turning-radius guarantees, verified against the mask the clicks describe.
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use std::f64::consts::TAU;

use common::{oracle, unwound, winding};
use mm_core::{Point2, Px};
use mm_plan::{
    manual_outline_labels, plan_manual, verify_path, PathSource, PlanError, PlanParams, RefusalReason,
};

const VIEW: (u32, u32) = (200, 160);

fn clicks_on_ellipse(n: usize, cx: f64, cy: f64, a: f64, b: f64, jitter: f64) -> Vec<Point2<Px>> {
    (0..n)
        .map(|i| {
            let t = i as f64 / n as f64 * TAU;
            // A deterministic wobble, as a hand would click.
            let wobble = 1.0 + jitter * ((7 * i % 5) as f64 / 4.0 - 0.5);
            Point2::new(cx + a * wobble * t.cos(), cy + b * wobble * t.sin())
        })
        .collect()
}

/// The path keeps the margin from every click and from the interpolated outline, encloses them,
/// and turns within the radius.
fn assert_guarantees(cell: u32, clicks: &[Point2<Px>], params: &PlanParams) {
    let path = plan_manual(cell, clicks, VIEW.0, VIEW.1, params).unwrap();
    assert_eq!(path.source, PathSource::Manual);
    assert_eq!(path.cell, cell);
    let labels = manual_outline_labels(cell, clicks, VIEW.0, VIEW.1).unwrap();
    let check = verify_path(&labels, &[cell], &path, params);
    assert!(check.passes(params), "{check:?}");
    let o = oracle(&labels, &path, &[]);
    assert_eq!(o.pixels_outside, 0);
    assert!(o.min_clearance_px >= params.margin_px, "{o:?}");
    let polygon = &path.points[..path.points.len() - 1];
    for c in clicks {
        assert_ne!(winding(polygon, *c), 0, "click {c:?} outside the path");
        let d = path
            .points
            .iter()
            .map(|p| p.distance(c))
            .fold(f64::INFINITY, f64::min);
        assert!(d >= params.margin_px, "click {c:?} only {d} px from the path");
    }
}

#[test]
fn clicks_around_a_round_cell_give_a_path_around_them() {
    assert_guarantees(
        1,
        &clicks_on_ellipse(12, 100.0, 80.0, 25.0, 18.0, 0.0),
        &PlanParams::new(3.0, 4.0),
    );
}

#[test]
fn irregular_clicks_still_give_a_smooth_enclosing_path() {
    assert_guarantees(
        2,
        &clicks_on_ellipse(9, 90.0, 70.0, 30.0, 22.0, 0.3),
        &PlanParams::new(2.0, 6.0),
    );
}

#[test]
fn three_clicks_are_enough() {
    let clicks = [
        Point2::new(80.0, 60.0),
        Point2::new(120.0, 70.0),
        Point2::new(95.0, 100.0),
    ];
    assert_guarantees(3, &clicks, &PlanParams::new(2.5, 5.0));
}

#[test]
fn repeated_clicks_count_once() {
    let mut clicks = clicks_on_ellipse(8, 100.0, 80.0, 20.0, 20.0, 0.0);
    let first = clicks[0];
    clicks.insert(1, first);
    clicks.push(Point2::new(first.x + 0.1, first.y));
    assert_guarantees(4, &clicks, &PlanParams::new(3.0, 4.0));
}

#[test]
fn bad_clicks_are_clear_errors() {
    let params = PlanParams::new(3.0, 4.0);
    let two = [Point2::new(10.0, 10.0), Point2::new(30.0, 10.0)];
    assert_eq!(
        plan_manual(1, &two, VIEW.0, VIEW.1, &params).unwrap_err(),
        PlanError::TooFewPoints { count: 2, min: 3 }
    );
    let with_nan = [
        Point2::new(10.0, 10.0),
        Point2::new(f64::NAN, 10.0),
        Point2::new(20.0, 30.0),
    ];
    assert!(matches!(
        plan_manual(1, &with_nan, VIEW.0, VIEW.1, &params),
        Err(PlanError::NonFinitePoint { index: 1, .. })
    ));
    let collinear = [
        Point2::new(10.0, 10.0),
        Point2::new(20.0, 20.0),
        Point2::new(30.0, 30.0),
        Point2::new(40.0, 40.0),
    ];
    assert!(matches!(
        plan_manual(1, &collinear, VIEW.0, VIEW.1, &params),
        Err(PlanError::DegenerateOutline { .. })
    ));
    assert_eq!(
        plan_manual(
            0,
            &clicks_on_ellipse(6, 50.0, 50.0, 10.0, 10.0, 0.0),
            VIEW.0,
            VIEW.1,
            &params
        )
        .unwrap_err(),
        PlanError::BackgroundSelected
    );
    assert_eq!(
        plan_manual(
            1,
            &clicks_on_ellipse(6, 50.0, 50.0, 10.0, 10.0, 0.0),
            0,
            10,
            &params
        )
        .unwrap_err(),
        PlanError::InvalidView { width: 0, height: 10 }
    );
    let far = [
        Point2::new(10.0, 10.0),
        Point2::new(1e12, 10.0),
        Point2::new(20.0, 30.0),
    ];
    assert!(matches!(
        plan_manual(1, &far, VIEW.0, VIEW.1, &params),
        Err(PlanError::ClickOutsideView {
            index: 1,
            width: 200,
            height: 160,
            ..
        })
    ));
    let mut bad = params;
    bad.margin_px = -1.0;
    assert!(matches!(
        plan_manual(
            1,
            &clicks_on_ellipse(6, 50.0, 50.0, 10.0, 10.0, 0.0),
            VIEW.0,
            VIEW.1,
            &bad
        ),
        Err(PlanError::InvalidParameter {
            name: "margin_px",
            ..
        })
    ));
}

#[test]
fn an_outline_at_the_view_border_is_unplannable_with_the_reason() {
    let params = PlanParams::new(3.0, 4.0);
    // Touching the border.
    let clicks = clicks_on_ellipse(10, 20.0, 80.0, 20.0, 15.0, 0.0);
    match plan_manual(7, &clicks, VIEW.0, VIEW.1, &params) {
        Err(PlanError::Unplannable {
            cell: 7,
            reason: RefusalReason::TouchesBorder { min_x: 0, .. },
        }) => {}
        other => panic!("{other:?}"),
    }
    // Inside the view but too close to its edge for the margin.
    let clicks = clicks_on_ellipse(10, 24.0, 80.0, 20.0, 15.0, 0.0);
    match plan_manual(7, &clicks, VIEW.0, VIEW.1, &params) {
        Err(PlanError::Unplannable {
            reason: RefusalReason::LeavesView { inset_px },
            ..
        }) => assert!(inset_px < 0.0),
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_outline_mask_holds_the_clicks_and_its_interior() {
    let clicks = clicks_on_ellipse(10, 100.0, 80.0, 20.0, 12.0, 0.0);
    let labels = manual_outline_labels(5, &clicks, VIEW.0, VIEW.1).unwrap();
    for c in &clicks {
        assert_eq!(
            labels.get(c.x.round() as u32, c.y.round() as u32),
            Some(5),
            "{c:?}"
        );
    }
    assert_eq!(labels.get(100, 80), Some(5));
    assert_eq!(labels.get(100, 100), Some(0));
    let area = labels.stats()[&5].area as f64;
    let ellipse = std::f64::consts::PI * 20.0 * 12.0;
    assert!((area - ellipse).abs() < 0.12 * ellipse, "{area} vs {ellipse}");
    // The test helpers agree with each other on a simple case.
    let square = [
        Point2::new(0.0, 0.0),
        Point2::new(4.0, 0.0),
        Point2::new(4.0, 4.0),
        Point2::new(0.0, 4.0),
    ];
    assert_ne!(winding(&square, Point2::new(2.0, 2.0)), 0);
    assert_eq!(unwound(&square, &[(2, 2), (5, 2), (2, 5)]), 2);
}
