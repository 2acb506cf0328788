//! The planning step of `dissect`: the slot the needle ploughs, the keep-out it sweeps, the
//! cuts planned and verified; for an automatic selection, a cell the planner refuses gives way
//! to the next candidate.

use anyhow::{bail, Result};
use mm_core::{LabelImage, Point2, Px, Vector2};
use mm_plan::{plan, swept_for_slot, verify_plan, Plan, PlanParams, Selection};
use mm_vision::tool_axis::ShankDirection;

/// Needle width and smallest turn radius the planner keeps, µm (as `plan`'s defaults; the
/// clearance is `--clearance-um`).
pub const NEEDLE_WIDTH_UM: f64 = 1.12;
pub const MIN_TURN_RADIUS_UM: f64 = 2.0;
/// The robot's xy plane may be tilted against the slide by up to this, degrees (manipulator
/// mounting), so the depth along a path drifts from the start's; the slot is planned for the
/// deepest.
pub const MAX_MOUNT_TILT_DEG: f64 = 2.0;

/// What the cut geometry is made of.
#[derive(Clone, Debug)]
pub struct CutGeometry {
    /// Measured pixel size, µm per px.
    pub um_per_px: f64,
    /// Cutting depth below the section top, µm.
    pub depth_um: f64,
    /// Clearance around each cell asked for, µm.
    pub clearance_um: f64,
    /// The needle's elevation above the section, degrees.
    pub elevation_deg: f64,
}

/// The planned cuts and what they were planned with.
#[derive(Debug)]
pub struct PlannedCuts {
    /// The plan, verified.
    pub plan: Plan,
    /// Length of the slot behind the apex at the deepest point, µm.
    pub slot_um: f64,
    /// Clearance planned with, µm (grown by the slot all round without a shank direction).
    pub clearance_um: f64,
    /// Candidates the planner refused and the next ones replaced (automatic selection).
    pub passed_over: Vec<(u32, String)>,
}

/// Plans up to `max_cells` of `candidates` (in order of preference). With `replace_refused`
/// (the cells were chosen automatically), a refused cell is replaced by the next candidate
/// until `max_cells` are planned or the candidates run out; otherwise refusals stand.
pub fn plan_cuts(
    labels: &LabelImage,
    mut candidates: Vec<u32>,
    max_cells: usize,
    replace_refused: bool,
    geometry: &CutGeometry,
    shank: Option<&ShankDirection>,
    tip_px: Option<Point2<Px>>,
) -> Result<PlannedCuts> {
    let rest = candidates.split_off(max_cells.min(candidates.len()));
    let mut chosen = candidates;
    let mut rest = rest.into_iter();
    let mut passed_over = Vec::new();
    let mut warned = false;
    loop {
        let planned = plan_once(labels, &chosen, geometry, shank, tip_px, &mut warned)?;
        if !replace_refused || planned.plan.refused.is_empty() {
            return Ok(PlannedCuts {
                passed_over,
                ..planned
            });
        }
        let refused: Vec<(u32, String)> = planned
            .plan
            .refused
            .iter()
            .map(|r| (r.cell, r.reason.to_string()))
            .collect();
        let mut replaced = false;
        for (cell, reason) in refused {
            let Some(next) = rest.next() else { break };
            eprintln!("cell {cell} left out ({reason}); taking cell {next} instead");
            chosen.retain(|c| *c != cell);
            chosen.push(next);
            passed_over.push((cell, reason));
            replaced = true;
        }
        if !replaced {
            return Ok(PlannedCuts {
                passed_over,
                ..planned
            });
        }
    }
}

/// One planning pass over `cells`.
fn plan_once(
    labels: &LabelImage,
    cells: &[u32],
    geometry: &CutGeometry,
    shank: Option<&ShankDirection>,
    tip_px: Option<Point2<Px>>,
    warned: &mut bool,
) -> Result<PlannedCuts> {
    let upp = geometry.um_per_px;
    // The slot at the deepest point of the largest selected cell's path (MAX_MOUNT_TILT_DEG).
    let stats = labels.stats();
    let widest_um = cells
        .iter()
        .filter_map(|id| stats.get(id))
        .map(|s| {
            let (w, h) = (f64::from(s.max_x - s.min_x + 1), f64::from(s.max_y - s.min_y + 1));
            upp * w.hypot(h)
        })
        .fold(0.0, f64::max);
    let deepest_um =
        geometry.depth_um + MAX_MOUNT_TILT_DEG.to_radians().tan() * (widest_um + 2.0 * geometry.clearance_um);
    let slot_um = deepest_um / geometry.elevation_deg.to_radians().tan();
    // Without a measured shank direction the slot could lie anywhere: keep it out all round.
    let clearance_um = match shank {
        Some(_) => geometry.clearance_um,
        None => {
            if !*warned {
                eprintln!(
                    "warning: the shank direction could not be measured; the clearance grows by the \
                     {slot_um:.2} µm slot on every side"
                );
                *warned = true;
            }
            geometry.clearance_um + slot_um
        }
    };
    let params = PlanParams::for_needle(
        NEEDLE_WIDTH_UM / upp,
        clearance_um / upp,
        MIN_TURN_RADIUS_UM / upp,
    );
    let slot_px = shank.map_or(Vector2::zero(), |s| s.axis * (slot_um / upp));
    let keep_out = swept_for_slot(labels, cells, slot_px);
    let the_plan = plan(&keep_out, &Selection::Cells(cells.to_vec()), &params, tip_px)?;
    let check = verify_plan(&keep_out, &the_plan);
    if !check.passes(&the_plan.params) {
        bail!("a planned path failed verification (a bug, please report it): {check:?}");
    }
    Ok(PlannedCuts {
        plan: the_plan,
        slot_um,
        clearance_um,
        passed_over: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn disc(labels: &mut LabelImage, label: u32, cx: i64, cy: i64, r: f64) {
        for y in 0..i64::from(labels.height()) {
            for x in 0..i64::from(labels.width()) {
                if (((x - cx).pow(2) + (y - cy).pow(2)) as f64) <= r * r {
                    labels.set(x as u32, y as u32, label);
                }
            }
        }
    }

    /// Three cells 60 px across at 0.2 µm/px; cell 1 sits 7 px from the left border, so its
    /// path (5 px of clearance and half the needle out) would leave the image.
    fn scene() -> (LabelImage, CutGeometry) {
        let mut labels = LabelImage::zeros(400, 200).unwrap();
        disc(&mut labels, 1, 37, 100, 30.0);
        disc(&mut labels, 2, 150, 100, 30.0);
        disc(&mut labels, 3, 300, 100, 30.0);
        let geometry = CutGeometry {
            um_per_px: 0.2,
            depth_um: 1.5,
            clearance_um: 1.0,
            elevation_deg: 35.0,
        };
        (labels, geometry)
    }

    #[test]
    fn an_automatic_selection_replaces_a_refused_cell() {
        let (labels, geometry) = scene();
        let shank = ShankDirection {
            axis: Vector2::new(0.0, 1.0),
            contrast: 50.0,
        };
        let planned = plan_cuts(&labels, vec![1, 2, 3], 2, true, &geometry, Some(&shank), None).unwrap();
        let mut cut: Vec<u32> = planned.plan.cuts.iter().map(|c| c.cell).collect();
        cut.sort_unstable();
        assert_eq!(cut, vec![2, 3]);
        assert!(planned.plan.refused.is_empty());
        assert_eq!(planned.passed_over.len(), 1);
        assert_eq!(planned.passed_over[0].0, 1);
        assert!(
            planned.passed_over[0].1.contains("leave the image"),
            "{:?}",
            planned.passed_over
        );
    }

    #[test]
    fn cells_the_user_chose_keep_their_refusal() {
        let (labels, geometry) = scene();
        let shank = ShankDirection {
            axis: Vector2::new(0.0, 1.0),
            contrast: 50.0,
        };
        let planned = plan_cuts(&labels, vec![1, 2, 3], 2, false, &geometry, Some(&shank), None).unwrap();
        let cut: Vec<u32> = planned.plan.cuts.iter().map(|c| c.cell).collect();
        assert_eq!(cut, vec![2]);
        assert_eq!(planned.plan.refused.len(), 1);
        assert!(planned.passed_over.is_empty());
        assert_eq!(planned.clearance_um, geometry.clearance_um);
        // Without a shank direction the slot is kept out all round.
        let blind = plan_cuts(&labels, vec![2], 1, false, &geometry, None, None).unwrap();
        assert!((blind.clearance_um - geometry.clearance_um - blind.slot_um).abs() < 1e-12);
        assert!(blind.slot_um > 2.0, "{}", blind.slot_um);
    }
}
