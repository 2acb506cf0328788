//! Property tests: the construction keeps closed simple curves with the guarantees on random
//! masks; resampling and smoothing keep the enclosed area; bad input gives a clear result.
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use std::f64::consts::TAU;

use common::{kind, oracle};
use mm_core::{LabelImage, Point2, Px};
use mm_plan::geometry::{closed_length, resample_closed, signed_area};
use mm_plan::{plan, verify_path, ClosedBSpline, PlanError, PlanParams, RefusalReason, Selection};
use proptest::prelude::*;

/// An ellipse: centre, semi-axes, rotation.
#[derive(Debug, Clone, Copy)]
struct Ellipse {
    cx: f64,
    cy: f64,
    a: f64,
    b: f64,
    angle: f64,
}

impl Ellipse {
    fn contains(&self, x: f64, y: f64) -> bool {
        let (s, c) = self.angle.sin_cos();
        let (dx, dy) = (x - self.cx, y - self.cy);
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        (u / self.a).powi(2) + (v / self.b).powi(2) <= 1.0
    }
}

fn ellipse(centre: std::ops::Range<f64>, axes: std::ops::Range<f64>) -> impl Strategy<Value = Ellipse> {
    (centre.clone(), centre, axes.clone(), axes, 0.0..TAU).prop_map(|(cx, cy, a, b, angle)| Ellipse {
        cx,
        cy,
        a,
        b,
        angle,
    })
}

/// A cell as the union of ellipses minus an optional hole, in a 128 × 128 image.
fn mask(parts: &[Ellipse], hole: Option<Ellipse>) -> LabelImage {
    let mut labels = LabelImage::zeros(128, 128).unwrap();
    for y in 0..128 {
        for x in 0..128 {
            let (xf, yf) = (x as f64, y as f64);
            let inside =
                parts.iter().any(|e| e.contains(xf, yf)) && !hole.is_some_and(|h| h.contains(xf, yf));
            if inside {
                labels.set(x, y, 1);
            }
        }
    }
    labels
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Any cell (several pieces, holes, thin parts) alone in the view: the cut is a closed
    /// simple curve that encloses it with the margin and keeps the curvature, or the cell is
    /// refused for being too small; never another refusal, never a panic.
    #[test]
    fn offsetting_keeps_a_closed_simple_curve(
        parts in prop::collection::vec(ellipse(40.0..88.0, 0.8..14.0), 1..4),
        hole in prop::option::of(ellipse(50.0..78.0, 1.0..6.0)),
        margin in 0.5f64..4.0,
        radius in 1.0f64..6.0,
    ) {
        let labels = mask(&parts, hole);
        let params = PlanParams::new(margin, radius);
        match plan(&labels, &Selection::All, &params, None) {
            Err(PlanError::EmptySelection { .. }) => {} // the ellipses hit no pixel centre
            Err(e) => prop_assert!(false, "{e}"),
            Ok(planned) => {
                prop_assert_eq!(planned.selected.clone(), vec![1]);
                if let Some(r) = planned.refused.first() {
                    prop_assert!(matches!(r.reason, RefusalReason::TooSmall { .. }), "{:?}", r.reason);
                } else {
                    let path = &planned.cuts[0];
                    let check = verify_path(&labels, &[1], path, &params);
                    prop_assert!(check.closed && check.self_crossings == 0, "{:?}", check);
                    prop_assert!(check.passes(&params), "{:?}", check);
                    prop_assert!(signed_area(&path.points) > 0.0, "clockwise on screen");
                    let o = oracle(&labels, path, &[]);
                    prop_assert_eq!(o.pixels_outside, 0);
                    prop_assert!(o.min_clearance_px >= margin, "{:?}", o);
                }
            }
        }
    }

    /// Uniform resampling of a smooth closed curve (Algorithm 1, `Sample`) keeps its area
    /// within 1 %, and the smoothing spline through the samples within 2.5 % (it sits inside
    /// convex arcs by ≈ h²/(6R)).
    #[test]
    fn resampling_keeps_the_enclosed_area(
        radius in 10.0f64..40.0,
        c2 in -0.02f64..0.02,
        c3 in -0.02f64..0.02,
        phase in 0.0..TAU,
        spacing_fraction in 0.02f64..0.125,
    ) {
        let star: Vec<Point2<Px>> = (0..4000)
            .map(|i| {
                let t = i as f64 / 4000.0 * TAU;
                let r = radius * (1.0 + c2 * (2.0 * t + phase).cos() + c3 * (3.0 * t).cos());
                Point2::new(60.0 + r * t.cos(), 60.0 + r * t.sin())
            })
            .collect();
        let area = signed_area(&star);
        let spacing = spacing_fraction * radius;
        let count = (closed_length(&star) / spacing).round() as usize;
        let samples = resample_closed(&star, count);
        prop_assert_eq!(samples.len(), count);
        let resampled = signed_area(&samples);
        prop_assert!((resampled - area).abs() <= 0.01 * area, "{} vs {}", resampled, area);
        let spline = ClosedBSpline::new(samples).unwrap();
        let dense: Vec<Point2<Px>> = (0..count * 16).map(|k| spline.point(k as f64 / 16.0)).collect();
        let smoothed = signed_area(&dense);
        prop_assert!((smoothed - area).abs() <= 0.025 * area, "{} vs {}", smoothed, area);
    }

    /// An all-background mask of any size is a clear error, not an empty success.
    #[test]
    fn an_empty_mask_is_an_empty_selection(width in 1u32..200, height in 1u32..200) {
        let labels = LabelImage::zeros(width, height).unwrap();
        let result = plan(&labels, &Selection::All, &PlanParams::new(2.0, 3.0), None);
        prop_assert_eq!(result.unwrap_err(), PlanError::EmptySelection { cells_in_image: 0 });
    }

    /// A cell touching any side of the image is refused with its box and the image size.
    #[test]
    fn a_cell_touching_the_border_is_refused_with_its_extent(
        side in 0usize..4,
        along in 5u32..50,
        length in 3u32..10,
        depth in 1u32..10,
    ) {
        let (w, h) = (64u32, 60u32);
        let mut labels = LabelImage::zeros(w, h).unwrap();
        let (x0, y0, x1, y1) = match side {
            0 => (0, along, depth - 1, along + length),
            1 => (w - depth, along, w - 1, along + length),
            2 => (along, 0, along + length, depth - 1),
            _ => (along, h - depth, along + length, h - 1),
        };
        for y in y0..=y1 {
            for x in x0..=x1 {
                labels.set(x, y, 5);
            }
        }
        let planned = plan(&labels, &Selection::All, &PlanParams::new(2.0, 3.0), None).unwrap();
        prop_assert!(planned.cuts.is_empty());
        prop_assert_eq!(
            planned.refused[0].reason.clone(),
            RefusalReason::TouchesBorder { min_x: x0, min_y: y0, max_x: x1, max_y: y1, width: w, height: h }
        );
    }

    /// A one-pixel cell is refused as too small by default; allowed, it gets a round cut.
    #[test]
    fn a_one_pixel_cell_is_refused_or_circled(x in 12u32..52, y in 12u32..48) {
        let mut labels = LabelImage::zeros(64, 60).unwrap();
        labels.set(x, y, 3);
        let mut params = PlanParams::new(2.0, 3.0);
        let planned = plan(&labels, &Selection::All, &params, None).unwrap();
        prop_assert_eq!(
            planned.refused[0].reason.clone(),
            RefusalReason::TooSmall { area_px: 1, min_area_px: params.min_cell_area_px }
        );
        params.min_cell_area_px = 1;
        let planned = plan(&labels, &Selection::All, &params, None).unwrap();
        prop_assert_eq!(planned.cuts.len(), 1, "{:?}", planned.refused);
        prop_assert!(verify_path(&labels, &[3], &planned.cuts[0], &params).passes(&params));
    }

    /// NaN, infinite, zero or negative parameters are refused naming the field and the value.
    #[test]
    fn bad_parameters_are_named(field in 0usize..5, bad in prop_oneof![
        Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), Just(-1.0), Just(-1e-9), Just(1e9)
    ]) {
        let mut params = PlanParams::new(2.0, 3.0);
        let name = match field {
            0 => { params.margin_px = bad; "margin_px" }
            1 => { params.min_turn_radius_px = bad; params.control_spacing_px = 1.0; "min_turn_radius_px" }
            2 => { params.separation_px = bad; "separation_px" }
            3 => { params.control_spacing_px = bad; "control_spacing_px" }
            _ => { params.sample_spacing_px = bad; "sample_spacing_px" }
        };
        let mut labels = LabelImage::zeros(40, 40).unwrap();
        labels.set(20, 20, 1);
        match plan(&labels, &Selection::All, &params, None) {
            Err(PlanError::InvalidParameter { name: got, value, .. }) => {
                prop_assert_eq!(got, name);
                prop_assert!(value.to_bits() == bad.to_bits(), "{} vs {}", value, bad);
            }
            other => prop_assert!(false, "{:?}", other),
        }
    }
}

#[test]
fn a_non_finite_start_and_unknown_or_background_labels_are_errors() {
    let mut labels = LabelImage::zeros(40, 40).unwrap();
    labels.set(20, 20, 1);
    let params = PlanParams::new(2.0, 3.0);
    assert!(matches!(
        plan(
            &labels,
            &Selection::All,
            &params,
            Some(Point2::new(f64::NAN, 0.0))
        ),
        Err(PlanError::InvalidParameter { name: "start_px", .. })
    ));
    assert_eq!(
        plan(&labels, &Selection::Cells(vec![1, 7]), &params, None).unwrap_err(),
        PlanError::UnknownLabel { label: 7 }
    );
    assert_eq!(
        plan(&labels, &Selection::Cells(vec![0]), &params, None).unwrap_err(),
        PlanError::BackgroundSelected
    );
    assert_eq!(
        plan(&labels, &Selection::Cells(vec![]), &params, None).unwrap_err(),
        PlanError::EmptySelection { cells_in_image: 1 }
    );
    // Every error reads as a sentence naming the value.
    let message = PlanError::UnknownLabel { label: 7 }.to_string();
    assert!(message.contains('7'), "{message}");
    let _ = kind(&RefusalReason::NoOutline);
}
