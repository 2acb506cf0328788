//! Planning on the true nucleus masks of the eight DSB2018 H&E tiles (320 × 256, 295 nuclei;
//! `tests/data/dsb2018_he/README.md`), margin 2 px, turning radius 3 px (pixel size unknown).
//!
//! Measured:
//! - **all nuclei at once**: 48 of 295 cut (16 %; 48 of the 219 not touching the border,
//!   22 %). Refused: 76 `TouchesBorder`, 168 `NeighbourTooClose` (nuclei touching or within
//!   7.4 px of another, centre to centre: two 2 px margins, pixel squares, the 1 px separation
//!   and the safety), 3 `LeavesView`. Every refusal's values are checked against brute force.
//!   Min clearance 2.29 px to the own nucleus, 3.84 px to other selected ones, 1.33 px between
//!   paths (separation 1 px).
//! - **every non-border nucleus on its own**: 201 of 219 cut (91.8 %); the other 18 lie 1–3 px
//!   from the border, so the path would leave the view (`LeavesView`). Min clearance 2.67 px;
//!   curvature ≤ 0.303/px ≤ 1/3.
//! - **well separated** ([`mm_plan::well_separated_cells`]): 86 of 86 cut.
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::{alone, centre_gap, dsb_tiles, oracle, tally};
use mm_plan::{plan, verify_path, verify_plan, well_separated_cells, PlanParams, RefusalReason, Selection};

fn params() -> PlanParams {
    PlanParams::new(2.0, 3.0)
}

#[test]
fn all_nuclei_at_once_are_cut_and_verified_or_refused_with_a_true_reason() {
    let params = params();
    let (mut cells, mut interior, mut cut) = (0, 0, 0);
    let (mut min_clearance, mut min_neighbour, mut min_separation) =
        (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let mut refused = Vec::new();
    for (name, labels) in dsb_tiles() {
        let planned = plan(&labels, &Selection::All, &params, None).unwrap();
        assert_eq!(
            planned.cuts.len() + planned.refused.len(),
            planned.selected.len(),
            "{name}"
        );
        let check = verify_plan(&labels, &planned);
        assert!(check.passes(&params), "{name}: {check:?}");
        for p in &check.paths {
            min_clearance = min_clearance.min(p.min_clearance_px);
            if let Some(n) = p.nearest_neighbour {
                min_neighbour = min_neighbour.min(n.clearance_px);
            }
        }
        if let Some(s) = check.closest_paths {
            min_separation = min_separation.min(s.distance_px);
        }
        for path in &planned.cuts {
            let o = oracle(&labels, path, &planned.selected);
            assert_eq!(o.pixels_outside, 0, "{name} cell {}", path.cell);
            assert!(
                o.min_clearance_px >= params.margin_px,
                "{name} cell {}: {o:?}",
                path.cell
            );
            assert!(
                o.min_neighbour_clearance_px >= params.margin_px,
                "{name} cell {}: {o:?}",
                path.cell
            );
        }
        for r in &planned.refused {
            match &r.reason {
                RefusalReason::TouchesBorder { .. } => {}
                RefusalReason::NeighbourTooClose {
                    neighbour,
                    gap_px,
                    required_gap_px,
                } => {
                    assert!(gap_px < required_gap_px);
                    assert!(
                        (centre_gap(&labels, r.cell, *neighbour) - gap_px).abs() < 1e-9,
                        "{name} {r:?}"
                    );
                }
                RefusalReason::LeavesView { inset_px } => assert!(*inset_px < 0.0),
                other => panic!("{name} cell {}: unexpected refusal {other:?}", r.cell),
            }
        }
        cells += planned.selected.len();
        interior += planned.selected.len()
            - planned
                .refused
                .iter()
                .filter(|r| matches!(r.reason, RefusalReason::TouchesBorder { .. }))
                .count();
        cut += planned.cuts.len();
        refused.extend(planned.refused.into_iter().map(|r| r.reason));
    }
    println!(
        "all at once: {cut} of {cells} cut ({interior} interior), refused {:?}; min clearance {min_clearance:.3}, \
         to other selected {min_neighbour:.3}, between paths {min_separation:.3}",
        tally(&refused)
    );
    assert_eq!(cells, 295);
    // Packed nuclei: about a fifth of the interior ones can be cut without entering a neighbour.
    assert!(cut as f64 >= 0.15 * interior as f64, "{cut} of {interior}");
}

#[test]
fn every_interior_nucleus_alone_is_cut_with_margin_and_curvature() {
    let params = params();
    let (mut cells, mut cut) = (0, 0);
    let (mut min_clearance, mut max_curvature) = (f64::INFINITY, 0.0f64);
    let mut refused = Vec::new();
    for (name, labels) in dsb_tiles() {
        let (w, h) = (labels.width(), labels.height());
        for (&cell, stats) in &labels.stats() {
            if stats.touches_border(w, h) {
                continue;
            }
            cells += 1;
            let (crop, _) = alone(&labels, cell, stats, 20);
            let planned = plan(&crop, &Selection::Cells(vec![cell]), &params, None).unwrap();
            let Some(path) = planned.cuts.first() else {
                refused.push(planned.refused[0].reason.clone());
                continue;
            };
            cut += 1;
            let check = verify_path(&crop, &[cell], path, &params);
            assert!(check.passes(&params), "{name} cell {cell}: {check:?}");
            let o = oracle(&crop, path, &[]);
            assert_eq!(o.pixels_outside, 0, "{name} cell {cell}");
            assert!(
                o.min_clearance_px >= params.margin_px,
                "{name} cell {cell}: {o:?}"
            );
            // The output points are 1 px apart on a curve of radius ≥ 3 px: their turning
            // angles agree with the curvature bound to within the chord approximation.
            assert!(
                o.max_discrete_curvature <= 1.05 / params.min_turn_radius_px,
                "{name} cell {cell}: {o:?}"
            );
            min_clearance = min_clearance.min(check.min_clearance_px);
            max_curvature = max_curvature.max(check.max_curvature_per_px);
        }
    }
    let kinds = tally(&refused);
    println!("alone: {cut} of {cells} cut, refused {kinds:?}, min clearance {min_clearance:.3}, max curvature {max_curvature:.4}");
    assert!(
        kinds.keys().all(|k| ["LeavesView", "TooSmall"].contains(k)),
        "{refused:?}"
    );
    // Nuclei 1–3 px from the border cannot keep the margin inside the view.
    assert!(cut as f64 >= 0.9 * cells as f64, "{cut} of {cells}");
}

#[test]
fn well_separated_nuclei_are_all_cut() {
    let params = params();
    let mut total = 0;
    for (name, labels) in dsb_tiles() {
        let selection = well_separated_cells(&labels, &params).unwrap();
        if selection.is_empty() {
            continue;
        }
        let planned = plan(&labels, &Selection::Cells(selection.clone()), &params, None).unwrap();
        assert!(planned.refused.is_empty(), "{name}: {:?}", planned.refused);
        assert!(verify_plan(&labels, &planned).passes(&params), "{name}");
        total += selection.len();
    }
    println!("well separated: {total} cut");
    assert!(total >= 40, "{total}");
}
