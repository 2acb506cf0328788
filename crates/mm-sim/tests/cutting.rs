//! Cutting on the simulated tissue: a closed groove around a cell frees it; grooves show.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::small;
use mm_core::{Frame, PixelFormat, Point2, Point3, Px, Um};
use mm_rig::{Camera, Manipulator};
use mm_sim::{Outcome, Scene, Simulator};

/// Robot-frame point that images at `p` at height `z_stage_um` (inverting the true mounting;
/// test code may use ground truth, the algorithms never do).
fn robot_at(sim: &Simulator, p: Point2<Px>, z_stage_um: f64) -> Point3<Um> {
    let t = sim.ground_truth().stage_from_robot();
    let upp = sim.um_per_px();
    let inv = t.try_inverse().unwrap();
    inv * Point3::new(p.x * upp, p.y * upp, z_stage_um)
}

#[test]
fn a_closed_cut_around_a_cell_frees_it_and_leaves_a_visible_groove() {
    let mut c = small(Scene::Tissue, 480, 400);
    c.manipulator.position_noise_um = 0.0;
    let sim = Simulator::new(c, 21).unwrap();
    let truth = sim.ground_truth();
    let cells = truth.cells();
    let labels = truth.labels();
    let w = 480usize;
    // Pick the cell whose enclosing circle (radius: farthest mask pixel + margin) sits
    // deepest inside the view.
    let enclosing = |id: u32, cx: f64, cy: f64| {
        labels
            .iter()
            .enumerate()
            .filter(|&(_, &l)| l == id)
            .map(|(i, _)| (((i % w) as f64 - cx).powi(2) + ((i / w) as f64 - cy).powi(2)).sqrt())
            .fold(0.0f64, f64::max)
            + 15.0
    };
    let (cell, r) = cells
        .iter()
        .filter(|c| !c.touches_border)
        .map(|c| (c, enclosing(c.id, c.centroid_px.0, c.centroid_px.1)))
        .max_by(|(a, ra), (b, rb)| {
            let room = |c: &mm_sim::specimen::CellTruth, r: f64| {
                let (x, y) = c.centroid_px;
                x.min(y).min(479.0 - x).min(399.0 - y) - r
            };
            room(a, *ra).total_cmp(&room(b, *rb))
        })
        .expect("an interior cell");
    let (cx, cy) = cell.centroid_px;
    assert!(
        cx - r > 2.0 && cy - r > 2.0 && cx + r < 477.0 && cy + r < 397.0,
        "no cell fits: {cell:?} r {r}"
    );
    let mut arm = sim.manipulator();
    let mut cam = sim.camera();
    let mut f = Frame::new(1, 1, PixelFormat::Rgb8).unwrap();
    let mut before = Frame::new(1, 1, PixelFormat::Rgb8).unwrap();
    cam.grab(&mut before).unwrap();
    // Lift, go above the start, lower into the section, go round, lift.
    let above = |a: f64, z: f64| robot_at(&sim, Point2::new(cx + r * a.cos(), cy + r * a.sin()), z);
    let home = sim
        .ground_truth()
        .last_frame_tip()
        .map(|t| t.tip_px)
        .unwrap_or(Point2::new(240.0, 200.0));
    let lift = robot_at(&sim, home, 20.0);
    let plan: Vec<Point3<Um>> = [lift, above(0.0, 20.0)]
        .into_iter()
        .chain((0..=72).map(|k| above(k as f64 / 72.0 * std::f64::consts::TAU, 4.0)))
        .chain(std::iter::once(above(0.0, 20.0)))
        .collect();
    for target in plan {
        arm.move_to(target, 200.0).unwrap();
        for _ in 0..200 {
            cam.grab(&mut f).unwrap();
            if !arm.status().unwrap().moving {
                break;
            }
        }
    }
    let cuts = truth.cell_cuts();
    let this = &cuts[cell.id as usize - 1];
    assert!(this.freed, "{this:?}");
    // The cut stays outside the cell, 1 µm deep: freed intact; no neighbour is freed.
    assert_eq!(this.outcome(), Outcome::Intact, "{this:?}");
    assert_eq!(cuts.iter().filter(|c| c.id != cell.id && c.freed).count(), 0);
    // The groove is visible: pixels on the circle are brighter than before cutting.
    let luma = |fr: &Frame| common::luma(fr);
    let (lb, la) = (luma(&before), luma(&f));
    let on_ring: Vec<usize> = (0..36)
        .map(|k| {
            let a = k as f64 / 36.0 * std::f64::consts::TAU;
            let (x, y) = (
                (cx + r * a.cos()).round() as usize,
                (cy + r * a.sin()).round() as usize,
            );
            y * w + x
        })
        .collect();
    let brighter = on_ring.iter().filter(|&&i| la[i] > lb[i] + 5.0).count();
    assert!(brighter > on_ring.len() / 2, "{brighter}/{}", on_ring.len());
}
