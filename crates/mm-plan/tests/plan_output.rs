//! The plan as data: neighbours split apart, pieces and holes enclosed whole, order and
//! transits, steps, the robot frame, JSON.
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::{oracle, pixels_of, unwound};
use mm_core::{Affine2, LabelImage, Point2, Px, Um, Vector2};
use mm_plan::{
    cut_order, plan, plan_manual, travel_length, verify_plan, Plan, PlanParams, RefusalReason, Selection,
    Step,
};
use proptest::prelude::*;

fn paint_disc(labels: &mut LabelImage, label: u32, cx: i64, cy: i64, r: f64) {
    let reach = r.ceil() as i64;
    for y in cy - reach..=cy + reach {
        for x in cx - reach..=cx + reach {
            if (((x - cx).pow(2) + (y - cy).pow(2)) as f64) <= r * r && x >= 0 && y >= 0 {
                labels.set(x as u32, y as u32, label);
            }
        }
    }
}

fn paint_ring(labels: &mut LabelImage, label: u32, cx: i64, cy: i64, inner: f64, outer: f64) {
    let reach = outer.ceil() as i64;
    for y in cy - reach..=cy + reach {
        for x in cx - reach..=cx + reach {
            let d = (((x - cx).pow(2) + (y - cy).pow(2)) as f64).sqrt();
            if d <= outer && d > inner {
                labels.set(x as u32, y as u32, label);
            }
        }
    }
}

#[test]
fn close_selected_neighbours_are_split_between_them() {
    // Gap 8 px between pixel centres: more than the 7.4 px two margins need, less than the
    // 8.7 px two unsplit offsets and the separation would, so both regions are cut back to
    // their side of the bisector and the two paths run close together between the cells.
    let params = PlanParams::new(2.0, 3.0);
    let mut labels = LabelImage::zeros(120, 80).unwrap();
    paint_disc(&mut labels, 1, 40, 40, 10.0);
    paint_disc(&mut labels, 2, 68, 40, 10.0);
    paint_disc(&mut labels, 3, 54, 62, 4.0);
    let planned = plan(&labels, &Selection::All, &params, None).unwrap();
    assert!(planned.refused.is_empty(), "{:?}", planned.refused);
    let check = verify_plan(&labels, &planned);
    assert!(check.passes(&params), "{check:?}");
    let closest = check.closest_paths.unwrap();
    assert!(
        closest.distance_px >= params.separation_px && closest.distance_px < 2.5,
        "{closest:?}"
    );
    for p in &check.paths {
        let n = p.nearest_neighbour.unwrap();
        assert!(n.clearance_px >= params.margin_px, "{p:?}");
    }
    for path in &planned.cuts {
        let o = oracle(&labels, path, &planned.selected);
        assert!(o.min_neighbour_clearance_px >= params.margin_px, "{o:?}");
    }
}

#[test]
fn unselected_neighbours_do_not_constrain_the_cut() {
    let params = PlanParams::new(2.0, 3.0);
    let mut labels = LabelImage::zeros(100, 80).unwrap();
    paint_disc(&mut labels, 1, 40, 40, 10.0);
    paint_disc(&mut labels, 2, 58, 40, 8.0); // touching cell 1
    let together = plan(&labels, &Selection::All, &params, None).unwrap();
    assert_eq!(together.cuts.len(), 0);
    assert!(together
        .refused
        .iter()
        .all(|r| matches!(r.reason, RefusalReason::NeighbourTooClose { gap_px, .. } if gap_px == 1.0)));
    let alone = plan(&labels, &Selection::Cells(vec![1]), &params, None).unwrap();
    assert_eq!(alone.cuts.len(), 1);
    assert!(verify_plan(&labels, &alone).passes(&params));
}

#[test]
fn a_cell_around_a_selected_cell_is_refused_and_the_inner_one_cut() {
    let params = PlanParams::new(2.0, 3.0);
    let mut labels = LabelImage::zeros(100, 100).unwrap();
    paint_ring(&mut labels, 1, 50, 50, 13.0, 22.0);
    paint_disc(&mut labels, 2, 50, 50, 4.0);
    let planned = plan(&labels, &Selection::All, &params, None).unwrap();
    assert_eq!(planned.cuts.iter().map(|c| c.cell).collect::<Vec<_>>(), vec![2]);
    assert!(
        matches!(
            planned.refused[0].reason,
            RefusalReason::EnclosesNeighbour { neighbour: 2, .. }
        ),
        "{:?}",
        planned.refused
    );
    assert!(verify_plan(&labels, &planned).passes(&params));
    // Alone, the ring is enclosed whole, hole and all.
    let ring = plan(&labels, &Selection::Cells(vec![1]), &params, None).unwrap();
    let o = oracle(&labels, &ring.cuts[0], &[]);
    assert_eq!(o.pixels_outside, 0);
    assert!(o.min_clearance_px >= params.margin_px);
}

#[test]
fn a_cell_in_pieces_far_apart_is_enclosed_as_a_whole() {
    let params = PlanParams::new(2.0, 3.0);
    let mut labels = LabelImage::zeros(140, 90).unwrap();
    paint_disc(&mut labels, 4, 30, 40, 6.0);
    paint_disc(&mut labels, 4, 100, 50, 5.0);
    paint_disc(&mut labels, 4, 60, 70, 3.0);
    let planned = plan(&labels, &Selection::All, &params, None).unwrap();
    assert_eq!(planned.cuts.len(), 1, "{:?}", planned.refused);
    let path = &planned.cuts[0];
    assert_eq!(unwound(&path.points, &pixels_of(&labels, 4)), 0);
    assert!(verify_plan(&labels, &planned).passes(&params));
}

/// A field of separated discs on a grid.
fn field_of_discs(columns: i64, rows: i64) -> LabelImage {
    let mut labels = LabelImage::zeros((columns * 30 + 30) as u32, (rows * 30 + 30) as u32).unwrap();
    for j in 0..rows {
        for i in 0..columns {
            let label = (j * columns + i + 1) as u32;
            paint_disc(
                &mut labels,
                label,
                30 + 30 * i,
                30 + 30 * j,
                3.0 + ((i + j) % 4) as f64,
            );
        }
    }
    labels
}

#[test]
fn cuts_are_ordered_with_transits_and_steps() {
    let params = PlanParams::new(2.0, 3.0);
    let labels = field_of_discs(5, 4);
    let start = Point2::new(0.0, 0.0);
    let planned = plan(&labels, &Selection::All, &params, Some(start)).unwrap();
    assert_eq!(planned.cuts.len(), 20);
    let approach = planned.approach.unwrap();
    assert_eq!(approach.from, start);
    assert_eq!(approach.to, planned.cuts[0].start);
    assert_eq!(planned.transits.len(), 19);
    for (i, t) in planned.transits.iter().enumerate() {
        assert_eq!(t.from, planned.cuts[i].start);
        assert_eq!(t.to, planned.cuts[i + 1].start);
        assert_eq!(
            (t.from_cell, t.to_cell),
            (Some(planned.cuts[i].cell), planned.cuts[i + 1].cell)
        );
    }
    // A serpentine over the 5 × 4 grid is 19 steps of 30 px, plus the approach.
    let serpentine = 19.0 * 30.0 + approach.distance_px;
    assert!(
        planned.travel_px <= 1.1 * serpentine,
        "{} vs {serpentine}",
        planned.travel_px
    );
    let steps = planned.steps();
    assert_eq!(steps.len(), 4 * 20);
    assert!(matches!(steps[0], Step::MoveAbove { from, .. } if from == start));
    assert!(matches!(steps[1], Step::Lower { cell, .. } if cell == planned.cuts[0].cell));
    assert!(matches!(steps[2], Step::Cut { index: 0, .. }));
    assert!(matches!(steps[3], Step::Lift { at, .. } if at == planned.cuts[0].start));
    // Every path starts at its topmost point heading +x, and ends where it starts.
    for cut in &planned.cuts {
        assert!(cut.points.iter().all(|p| p.y >= cut.start.y - 1e-9));
        assert!(cut.start_direction.x > 0.99);
        assert_eq!(cut.points.first(), cut.points.last());
    }
}

#[test]
fn a_plan_round_trips_through_json() {
    let params = PlanParams::new(2.0, 3.0);
    let mut labels = field_of_discs(3, 2);
    labels.set(0, 5, 99); // a border speck
    let planned = plan(&labels, &Selection::All, &params, Some(Point2::new(3.0, 4.0))).unwrap();
    assert_eq!(planned.refused.len(), 1);
    let json = serde_json::to_string(&planned).unwrap();
    assert!(json.contains("\"kind\":\"touches_border\""), "{json}");
    let back: Plan = serde_json::from_str(&json).unwrap();
    assert_eq!(back, planned);
    let check = serde_json::to_string(&verify_plan(&labels, &planned)).unwrap();
    assert!(check.contains("min_clearance_px"));
    let steps = serde_json::to_string(&planned.steps()).unwrap();
    assert!(steps.starts_with("[{\"step\":\"move_above\""), "{steps}");
}

#[test]
fn a_path_far_outside_the_image_fails_on_the_view_without_sampling() {
    let params = PlanParams::new(2.0, 3.0);
    let labels = field_of_discs(1, 1);
    let mut path = plan(&labels, &Selection::All, &params, None)
        .unwrap()
        .cuts
        .remove(0);
    for p in path.control_points.iter_mut() {
        p.x += 1e12;
    }
    let check = mm_plan::verify_path(&labels, &[1], &path, &params);
    assert_eq!(check.samples, 0);
    assert!(!check.passes(&params));
    assert!(check.view_inset_px < -1e11);
}

#[test]
fn the_plan_maps_to_micrometres() {
    let params = PlanParams::new(2.0, 3.0);
    let labels = field_of_discs(2, 2);
    let planned = plan(&labels, &Selection::All, &params, Some(Point2::new(0.0, 0.0))).unwrap();
    let (s, c) = 0.4f64.sin_cos();
    let scale = 0.2;
    let robot_from_image = Affine2::<Um, Px>::new(
        [[scale * c, -scale * s], [scale * s, scale * c]],
        Vector2::new(100.0, -50.0),
    );
    let robot = planned.to_robot(&robot_from_image);
    assert_eq!(robot.cuts.len(), planned.cuts.len());
    for (r, p) in robot.cuts.iter().zip(&planned.cuts) {
        assert_eq!(r.cell, p.cell);
        assert_eq!(r.points.len(), p.points.len());
        assert!(r.start.distance(&(robot_from_image * p.start)) < 1e-9);
        assert!((r.start_direction.norm() - 1.0).abs() < 1e-12);
        let polyline_px: f64 = p.points.windows(2).map(|w| w[0].distance(&w[1])).sum();
        assert!((r.length_um - scale * polyline_px).abs() < 1e-6);
    }
    assert!((robot.travel_um - scale * planned.travel_px).abs() < 1e-6);
    assert_eq!(robot.transits.len(), planned.transits.len());
    let json = serde_json::to_string(&robot).unwrap();
    assert!(json.contains("length_um"));
}

#[test]
fn mask_and_manual_paths_assemble_into_one_plan() {
    let params = PlanParams::new(2.0, 3.0);
    let labels = field_of_discs(2, 2);
    let masks = plan(&labels, &Selection::All, &params, None).unwrap();
    let clicks: Vec<Point2<Px>> = (0..8)
        .map(|i| {
            let t = i as f64 / 8.0 * std::f64::consts::TAU;
            Point2::new(45.0 + 5.0 * t.cos(), 45.0 + 4.0 * t.sin())
        })
        .collect();
    let manual = plan_manual(100, &clicks, labels.width(), labels.height(), &params).unwrap();
    let mut paths = masks.cuts.clone();
    paths.push(manual);
    let all = Plan::assemble(
        params,
        (labels.width(), labels.height()),
        masks.selected.clone(),
        paths,
        vec![],
        None,
    );
    assert_eq!(all.cuts.len(), 5);
    assert_eq!(all.selected, vec![1, 2, 3, 4, 100]);
    assert_eq!(all.transits.len(), 4);
}

/// Length of the best open tour from `start` by brute force over permutations.
fn best_tour(points: &[Point2<Px>], start: Point2<Px>) -> f64 {
    fn permute(rest: &mut Vec<usize>, at: Point2<Px>, points: &[Point2<Px>], sum: f64, best: &mut f64) {
        if sum >= *best {
            return;
        }
        if rest.is_empty() {
            *best = sum;
            return;
        }
        for k in 0..rest.len() {
            let i = rest.remove(k);
            permute(rest, points[i], points, sum + at.distance(&points[i]), best);
            rest.insert(k, i);
        }
    }
    let mut best = f64::INFINITY;
    permute(&mut (0..points.len()).collect(), start, points, 0.0, &mut best);
    best
}

proptest! {
    /// Nearest neighbour + 2-opt stays within 15 % of the best tour over up to 8 cuts, and
    /// visits every cut once.
    #[test]
    fn the_order_is_near_the_best(points in prop::collection::vec((0.0f64..500.0, 0.0f64..400.0), 1..8)) {
        let starts: Vec<Point2<Px>> = points.iter().map(|&(x, y)| Point2::new(x, y)).collect();
        let from = Point2::new(0.0, 0.0);
        let order = cut_order(&starts, Some(from));
        let mut sorted = order.clone();
        sorted.sort_unstable();
        prop_assert_eq!(sorted, (0..starts.len()).collect::<Vec<_>>());
        let length = travel_length(&starts, &order, Some(from));
        let best = best_tour(&starts, from);
        prop_assert!(length <= 1.15 * best + 1e-9, "{} vs best {}", length, best);
    }
}
