//! Telling focus from a real glass-pipette z-stack: holypipette `stack0.{0..16}.jpg`, 17 planes
//! 1 µm apart (±8 µm), plane 8 nominally in focus (GPL data, not shipped: the tests skip when
//! `../shared/data` is absent).
//!
//! The ROI is a square around the tip the geometric detector (glass preset) finds in plane 0,
//! the first plane a sweep sees; it stays put (the focus drive moved, not the pipette).
//!
//! Measured (2026-12-15; `--nocapture` prints the curves). The tip is found at (697.7, 522.9)
//! px in plane 0. A glass pipette is a phase object: on a ROI around its tip every measure has
//! a dip at plane 8 between two halo peaks, so a plain maximum picks a halo:
//!
//! | ROI | histogram var. | normalised var. | Tenengrad | Brenner | Laplacian var. |
//! |---|---|---|---|---|---|
//! | 32×32, maximum | 2 | 2 | 10 | 10 | 7 |
//! | 32×32, [`choose_plane`] phase | **8** | **8** | **8** | **8** | **8** |
//! | 48×48, maximum | 1 | 1 | 10 | 10 | 6 |
//! | 48×48, phase | **8** | **8** | **8** | **8** | **8** |
//! | 64×64, maximum | 10 | 1 | 10 | 10 | 6 |
//! | 64×64, phase | 7 | 7 | 7 | 7 | 8 |
//!
//! (64×64 takes in more of the shank, which is in focus at other heights.) [`BracketFitSearch`]
//! in phase mode with Tenengrad on 32×32, run on the stack as a virtual focus drive (each
//! target snapped to the nearest plane), ends on plane 8 from plane 0 in 7 moves and from
//! plane 16 in 6.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::path::PathBuf;

use mm_control::{
    choose_plane, BracketFitParams, BracketFitSearch, Direction, FocusSearch, FocusStep, ToolOptics,
};
use mm_core::{Frame, Pixels, Point2, Px};
use mm_vision::focus::FocusMeasureKind;
use mm_vision::geometric::{GeometricDetector, GeometricParams};

const PLANES: usize = 17;
/// Plane spacing, µm.
const PLANE_UM: f64 = 1.0;
/// The nominal in-focus plane.
const NOMINAL: usize = 8;

fn holypipette() -> Option<PathBuf> {
    let dir =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/holypipette/stacks_2017-11-02");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "skipped: ../shared/data/holypipette not present (GPL data, not shipped in this repository)"
        );
        None
    }
}

fn load_stack(dir: &std::path::Path) -> Vec<Frame> {
    (0..PLANES)
        .map(|plane| {
            let img = image::open(dir.join(format!("stack0.{plane}.jpg")))
                .unwrap()
                .to_luma8();
            let (w, h) = img.dimensions();
            Frame::from_pixels(w, h, Pixels::Gray8(img.into_raw())).unwrap()
        })
        .collect()
}

/// The focus score of each plane on a `side`-px square centred on `tip`.
fn scores(stack: &[Frame], tip: Point2<Px>, side: u32, kind: FocusMeasureKind) -> Vec<f64> {
    let mut measure = kind.build();
    stack
        .iter()
        .map(|frame| {
            let x = (tip.x - f64::from(side) / 2.0).round() as u32;
            let y = (tip.y - f64::from(side) / 2.0).round() as u32;
            let roi = frame.gray8().unwrap().sub(x, y, side, side).unwrap();
            measure.score(roi).unwrap()
        })
        .collect()
}

fn detected_tip(stack: &[Frame]) -> Point2<Px> {
    let mut detector = GeometricDetector::new(GeometricParams::glass_pipette()).unwrap();
    let tip = detector.detect(&stack[0]).unwrap().unwrap().tip;
    eprintln!("tip detected in plane 0 at ({:.1}, {:.1}) px", tip.x, tip.y);
    tip
}

fn argmax(v: &[f64]) -> usize {
    (0..v.len()).fold(0, |b, i| if v[i] > v[b] { i } else { b })
}

#[test]
fn each_measure_peaks_on_a_halo_and_the_phase_choice_is_the_nominal_plane() {
    let Some(dir) = holypipette() else { return };
    let stack = load_stack(&dir);
    let tip = detected_tip(&stack);
    for side in [32u32, 48, 64] {
        for kind in FocusMeasureKind::ALL {
            let s = scores(&stack, tip, side, kind);
            let top = s.iter().copied().fold(0.0, f64::max);
            let phase = choose_plane(&s, ToolOptics::Phase).unwrap();
            let opaque = choose_plane(&s, ToolOptics::Opaque).unwrap();
            let curve: Vec<String> = s.iter().map(|v| format!("{:.2}", v / top)).collect();
            eprintln!(
                "{side}x{side} {:20} max at plane {:2}, phase choice {:2} ({:?}); {}",
                kind.name(),
                opaque.index,
                phase.index,
                phase.shape,
                curve.join(" ")
            );
            assert_eq!(opaque.index, argmax(&s));
            if side <= 48 {
                assert_eq!(phase.index, NOMINAL, "{side} px, {}: {s:?}", kind.name());
                assert_ne!(opaque.index, NOMINAL, "a halo outscores focus on glass");
            } else {
                assert!(
                    phase.index.abs_diff(NOMINAL) <= 1,
                    "{side} px, {}: {s:?}",
                    kind.name()
                );
            }
        }
    }
}

/// Runs the search on the stack as a virtual focus drive: z in µm from plane 0, each target
/// snapped to the nearest plane. Returns (final plane, moves).
fn search_on_stack(scores: &[f64], start_plane: usize, first: Direction) -> (usize, u32) {
    let top_um = (PLANES - 1) as f64 * PLANE_UM;
    let mut params = BracketFitParams::for_depth_of_field(PLANE_UM, 0.0, top_um, ToolOptics::Phase).unwrap();
    // Whole planes: coarse 3, fine 1, scan ±3 (the halo peaks sit 2 planes from focus).
    params.coarse_step_um = 3.0 * PLANE_UM;
    params.fine_step_um = PLANE_UM;
    params.phase_scan_half_width_um = 3.0 * PLANE_UM;
    params.first_direction = first;
    params.max_moves = 20;
    let plane_of = |z: f64| ((z / PLANE_UM).round().clamp(0.0, top_um)) as usize;
    let mut search = BracketFitSearch::new(params, start_plane as f64 * PLANE_UM).unwrap();
    let mut plane = start_plane;
    loop {
        match search.tell(scores[plane]).unwrap() {
            FocusStep::MoveTo { z_um } => plane = plane_of(z_um),
            FocusStep::Done(outcome) => return (plane_of(outcome.z_um), outcome.cost.moves),
        }
    }
}

#[test]
fn the_glass_aware_search_ends_on_the_nominal_plane() {
    let Some(dir) = holypipette() else { return };
    let stack = load_stack(&dir);
    let tip = detected_tip(&stack);
    let s = scores(&stack, tip, 32, FocusMeasureKind::Tenengrad);
    for (start, first) in [
        (0, Direction::Up),
        (PLANES - 1, Direction::Down),
        (PLANES - 1, Direction::Up),
    ] {
        let (plane, moves) = search_on_stack(&s, start, first);
        eprintln!("search from plane {start} ({first:?} first): plane {plane} after {moves} moves");
        assert!(plane.abs_diff(NOMINAL) <= 1, "from {start}: plane {plane}");
    }
}
