//! Planning on the simulator's true tissue masks: 20 seeded 1280 × 1024 H&E scenes at 40x
//! (0.203 µm/px), margin 10.5 px (needle width in the section + damage tolerance), turning
//! radius 9.85 px (2 µm).
//!
//! Three selections per scene:
//! - **every cell at once**: the cells are packed (power diagram, membranes touching), so no
//!   two neighbours can both keep the margin; each cell must be cut and verified, or refused
//!   with a reason whose values are true (checked against brute-force gaps). Measured on the 20
//!   seeds: 0 of 1337 cells cut; refused 618 `TouchesBorder`, 719 `NeighbourTooClose`.
//! - **every non-border cell on its own** (its neighbours unselected, so the cut may cross
//!   them): measured 694 of 719 cut (96.5 %), min clearance 10.59 px ≥ 10.46 px, curvature
//!   ≤ 0.094/px ≤ 0.1015/px; the 25 refused lie within a path's reach of the border
//!   (`LeavesView`).
//! - **well separated** ([`mm_plan::well_separated_cells`]): 217 of 217 cut, min clearance
//!   10.59 px.
//!
//! Every cut is also checked by the brute-force oracle (clearance at every output point,
//! winding-number enclosure of every cell pixel).
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::{alone, cached_tissue_scene, centre_gap, kind, oracle, tally};
use mm_plan::{plan, verify_path, verify_plan, well_separated_cells, RefusalReason, Selection};

const SEEDS: std::ops::Range<u64> = 0..20;
/// Window around a cell planned alone: more than the path's reach (≈ 23 px).
const ALONE_PAD_PX: u32 = 60;

/// Totals over the seeds a test ran.
#[derive(Default, Debug)]
struct Totals {
    cells: usize,
    cut: usize,
    min_clearance_px: f64,
    max_curvature: f64,
}

fn every_cell_at_once(seeds: std::ops::Range<u64>) {
    let (mut cells, mut cut) = (0, 0);
    let mut kinds = std::collections::BTreeMap::new();
    for seed in seeds {
        let scene = cached_tissue_scene(seed);
        let params = scene.params;
        let planned = plan(&scene.labels, &Selection::All, &params, None).unwrap();
        assert_eq!(
            planned.cuts.len() + planned.refused.len(),
            planned.selected.len(),
            "seed {seed}: a cell went missing"
        );
        let check = verify_plan(&scene.labels, &planned);
        assert!(check.passes(&params), "seed {seed}: {check:?}");
        for refusal in &planned.refused {
            match &refusal.reason {
                RefusalReason::TouchesBorder { .. } => {
                    assert!(scene.labels.stats()[&refusal.cell]
                        .touches_border(scene.labels.width(), scene.labels.height()));
                }
                RefusalReason::NeighbourTooClose {
                    neighbour,
                    gap_px,
                    required_gap_px,
                } => {
                    assert!(gap_px < required_gap_px);
                    let true_gap = centre_gap(&scene.labels, refusal.cell, *neighbour);
                    assert!(
                        (true_gap - gap_px).abs() < 1e-9,
                        "seed {seed} cell {}: {gap_px} vs {true_gap}",
                        refusal.cell
                    );
                }
                RefusalReason::LeavesView { inset_px } => assert!(*inset_px < 0.0),
                RefusalReason::TooSmall { area_px, min_area_px } => assert!(area_px < min_area_px),
                other => panic!("seed {seed} cell {}: unexpected refusal {other:?}", refusal.cell),
            }
        }
        for k in planned.refused.iter().map(|r| kind(&r.reason)) {
            *kinds.entry(k).or_insert(0) += 1;
        }
        cells += planned.selected.len();
        cut += planned.cuts.len();
    }
    println!("every cell at once: {cut} of {cells} cut, refused {kinds:?}");
}

fn each_cell_alone(seeds: std::ops::Range<u64>) -> Totals {
    let mut t = Totals {
        min_clearance_px: f64::INFINITY,
        ..Totals::default()
    };
    let mut refused = Vec::new();
    for seed in seeds {
        let scene = cached_tissue_scene(seed);
        let params = scene.params;
        let (w, h) = (scene.labels.width(), scene.labels.height());
        for (&cell, stats) in &scene.labels.stats() {
            if stats.touches_border(w, h) {
                continue;
            }
            t.cells += 1;
            let (crop, _) = alone(&scene.labels, cell, stats, ALONE_PAD_PX);
            let planned = plan(&crop, &Selection::Cells(vec![cell]), &params, None).unwrap();
            let Some(path) = planned.cuts.first() else {
                refused.push(planned.refused[0].reason.clone());
                continue;
            };
            t.cut += 1;
            let check = verify_path(&crop, &[cell], path, &params);
            assert!(check.passes(&params), "seed {seed} cell {cell}: {check:?}");
            assert!(check.closed && check.self_crossings == 0 && check.cell_pixels_outside == 0);
            let o = oracle(&crop, path, &[]);
            assert_eq!(o.pixels_outside, 0, "seed {seed} cell {cell}");
            assert!(
                o.min_clearance_px >= params.margin_px,
                "seed {seed} cell {cell}: {o:?}"
            );
            assert!(
                o.min_clearance_px >= check.min_clearance_px,
                "the verifier's bound is a lower bound"
            );
            t.min_clearance_px = t.min_clearance_px.min(check.min_clearance_px);
            t.max_curvature = t.max_curvature.max(check.max_curvature_per_px);
        }
    }
    let kinds = tally(&refused);
    println!("each cell alone: {t:?}, refused {kinds:?}");
    assert!(
        kinds.keys().all(|k| ["LeavesView", "TooSmall"].contains(k)),
        "a lone interior cell was refused for another reason: {refused:?}"
    );
    assert!(t.cut as f64 >= 0.93 * t.cells as f64, "{t:?}");
    t
}

fn well_separated(seeds: std::ops::Range<u64>) {
    let (mut cells, mut min_clearance) = (0, f64::INFINITY);
    for seed in seeds {
        let scene = cached_tissue_scene(seed);
        let params = scene.params;
        let selection = well_separated_cells(&scene.labels, &params).unwrap();
        assert!(
            selection.len() >= 5,
            "seed {seed}: only {} separated cells",
            selection.len()
        );
        let planned = plan(&scene.labels, &Selection::Cells(selection.clone()), &params, None).unwrap();
        assert!(planned.refused.is_empty(), "seed {seed}: {:?}", planned.refused);
        assert_eq!(planned.cuts.len(), selection.len());
        let check = verify_plan(&scene.labels, &planned);
        assert!(check.passes(&params), "seed {seed}: {check:?}");
        for path in &planned.cuts {
            let o = oracle(&scene.labels, path, &selection);
            assert_eq!(o.pixels_outside, 0);
            assert!(
                o.min_clearance_px >= params.margin_px && o.min_neighbour_clearance_px >= params.margin_px
            );
        }
        // A transit per gap between cuts, and travel equal to their sum.
        assert_eq!(planned.transits.len(), planned.cuts.len() - 1);
        let sum: f64 = planned.transits.iter().map(|t| t.distance_px).sum();
        assert!((sum - planned.travel_px).abs() < 1e-6);
        cells += selection.len();
        min_clearance = check
            .paths
            .iter()
            .map(|p| p.min_clearance_px)
            .fold(min_clearance, f64::min);
    }
    println!("well separated: {cells} of {cells} cut, min clearance {min_clearance:.3} px");
}

#[test]
fn every_cell_at_once_is_cut_and_verified_or_refused_with_a_true_reason() {
    every_cell_at_once(SEEDS);
}

#[test]
fn every_interior_cell_alone_is_cut_with_margin_and_curvature_seeds_0_to_9() {
    let t = each_cell_alone(SEEDS.start..10);
    assert!(t.max_curvature <= 1.0 / 9.85);
}

#[test]
fn every_interior_cell_alone_is_cut_with_margin_and_curvature_seeds_10_to_19() {
    let t = each_cell_alone(10..SEEDS.end);
    assert!(t.max_curvature <= 1.0 / 9.85);
}

#[test]
fn well_separated_cells_are_all_cut() {
    well_separated(SEEDS);
}
