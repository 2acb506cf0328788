//! The planning step of `dissect`: the slot the needle ploughs, the keep-out it sweeps, the
//! cuts planned and verified; for an automatic selection, a cell the planner refuses gives way
//! to the next candidate. Or, for a trial, the dissection paper's accuracy figures (its
//! Fig. 8 g, h: a 50 µm rectangle and circle) as the one path to follow.

use mm_core::{Affine2, LabelImage, Point2, Px, Um, Vector2};
use mm_plan::{
    path_from_outline, plan, swept_for_slot, verify_plan, well_separated_cells, PathSource, Plan, PlanParams,
    Selection,
};
use mm_vision::tool_axis::ShankDirection;
use serde::{Deserialize, Serialize};

use crate::run::Abort;

type Result<T> = std::result::Result<T, Abort>;

/// Needle width the planner keeps, µm (as `plan`'s default; the clearance is a config key).
pub const NEEDLE_WIDTH_UM: f64 = 1.12;
/// Smallest turn radius the planner keeps, µm.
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
    /// What a person should know about the planning (fragments left out, a blind slot).
    pub notes: Vec<String>,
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
    let mut notes = Vec::new();
    loop {
        let planned = plan_once(labels, &chosen, geometry, shank, tip_px, &mut notes)?;
        if !replace_refused || planned.plan.refused.is_empty() {
            return Ok(PlannedCuts {
                passed_over,
                notes,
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
            notes.push(format!(
                "cell {cell} left out ({reason}); taking cell {next} instead"
            ));
            chosen.retain(|c| *c != cell);
            chosen.push(next);
            passed_over.push((cell, reason));
            replaced = true;
        }
        if !replaced {
            return Ok(PlannedCuts {
                passed_over,
                notes,
                ..planned
            });
        }
    }
}

/// Well-separated labels smaller than this share of the median label are left out: at 40x
/// they are mostly fragments of a cell the segmentation split, and a cut round a fragment
/// crosses the rest of its cell.
pub const MIN_AREA_SHARE_OF_MEDIAN: f64 = 0.4;

/// The cells an automatic selection may cut, largest first: the well-separated labels,
/// fragments (under [`MIN_AREA_SHARE_OF_MEDIAN`] of the median label) left out (said in
/// `notes`).
pub fn automatic_candidates(
    labels: &LabelImage,
    params: &PlanParams,
    notes: &mut Vec<String>,
) -> Result<Vec<u32>> {
    let stats = labels.stats();
    let mut areas: Vec<usize> = stats.values().map(|s| s.area).collect();
    areas.sort_unstable();
    let median_area = areas.get(areas.len() / 2).copied().unwrap_or(0) as f64;
    let mut ids = well_separated_cells(labels, params)?;
    let before = ids.len();
    ids.retain(|id| {
        stats
            .get(id)
            .is_some_and(|s| s.area as f64 >= MIN_AREA_SHARE_OF_MEDIAN * median_area)
    });
    if ids.len() < before {
        notes.push(format!(
            "left out {} well-separated labels under {:.0} % of the median area (fragments)",
            before - ids.len(),
            100.0 * MIN_AREA_SHARE_OF_MEDIAN
        ));
    }
    ids.sort_by_key(|id| std::cmp::Reverse(stats.get(id).map_or(0, |s| s.area)));
    Ok(ids)
}

/// A figure the tool follows instead of cells (the paper's accuracy trials).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Trial {
    /// A square, `size` on a side.
    Rectangle,
    /// A circle, `size` across.
    Circle,
}

impl Trial {
    /// The name used in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Rectangle => "rectangle",
            Self::Circle => "circle",
        }
    }

    /// The outline, robot frame, centred on `centre`, vertices at most 0.5 µm apart.
    fn outline_um(self, size_um: f64, centre: Point2<Um>) -> Vec<Point2<Um>> {
        let h = 0.5 * size_um;
        let n = ((4.0 * size_um / 0.5).ceil() as usize).max(16);
        (0..n)
            .map(|k| {
                let t = k as f64 / n as f64;
                let (dx, dy) = match self {
                    Self::Circle => {
                        let a = t * std::f64::consts::TAU;
                        (h * a.cos(), h * a.sin())
                    }
                    Self::Rectangle => {
                        // Perimeter parameter over the four sides, counter-clockwise from (−h, −h).
                        let s = 4.0 * t;
                        let f = 2.0 * h * s.fract();
                        match s as usize {
                            0 => (-h + f, -h),
                            1 => (h, -h + f),
                            2 => (h - f, h),
                            _ => (-h, h - f),
                        }
                    }
                };
                Point2::new(centre.x + dx, centre.y + dy)
            })
            .collect()
    }
}

/// The plan for a trial figure `size_um` across centred on `centre` (robot frame), through
/// the calibrated `image_from_robot`: one path (cell id 1, manual), checked to lie inside the
/// image.
pub fn trial_plan(
    trial: Trial,
    size_um: f64,
    centre: Point2<Um>,
    image_from_robot: &Affine2<Px, Um>,
    params: &PlanParams,
    image_size: (u32, u32),
    tip_px: Option<Point2<Px>>,
) -> Result<Plan> {
    let outline: Vec<Point2<Px>> = trial
        .outline_um(size_um, centre)
        .into_iter()
        .map(|p| *image_from_robot * p)
        .collect();
    let (w, h) = (f64::from(image_size.0), f64::from(image_size.1));
    if let Some(p) = outline
        .iter()
        .find(|p| !(p.x >= 0.0 && p.y >= 0.0 && p.x <= w - 1.0 && p.y <= h - 1.0))
    {
        return Err(Abort::failed(format!(
            "trial_size_um {size_um}: the figure leaves the {}x{} image at ({:.0}, {:.0}) px",
            image_size.0, image_size.1, p.x, p.y
        )));
    }
    let path = path_from_outline(
        1,
        PathSource::Manual,
        &outline,
        params.control_spacing_px,
        params.sample_spacing_px,
    )
    .ok_or_else(|| Abort::failed("the trial figure is too small for a path"))?;
    Ok(Plan::assemble(
        *params,
        image_size,
        vec![1],
        vec![path],
        Vec::new(),
        tip_px,
    ))
}

/// `plan` with every cut started where it runs across the shank `axis` (image), re-ordered
/// from its start: lowered there, the needle does not run along the groove it has just cut
/// at the start and the end of the lap (`CellPath::started_across`).
pub fn started_across_shank(plan: Plan, axis: Vector2<Px>) -> Plan {
    let spacing = plan.params.sample_spacing_px;
    let paths = plan
        .cuts
        .iter()
        .map(|c| c.started_across(axis, spacing).unwrap_or_else(|| c.clone()))
        .collect();
    Plan::assemble(
        plan.params,
        (plan.image_width, plan.image_height),
        plan.selected,
        paths,
        plan.refused,
        plan.start_px,
    )
}

/// One planning pass over `cells`.
fn plan_once(
    labels: &LabelImage,
    cells: &[u32],
    geometry: &CutGeometry,
    shank: Option<&ShankDirection>,
    tip_px: Option<Point2<Px>>,
    notes: &mut Vec<String>,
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
            let note = format!(
                "the shank direction could not be measured; the clearance grows by the {slot_um:.2} µm \
                 slot on every side"
            );
            if !notes.contains(&note) {
                notes.push(note);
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
        return Err(Abort::failed(format!(
            "a planned path failed verification (a bug, please report it): {check:?}"
        )));
    }
    Ok(PlannedCuts {
        plan: the_plan,
        slot_um,
        clearance_um,
        passed_over: Vec::new(),
        notes: Vec::new(),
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
    /// A shank running down the image from the tip.
    fn shank_down() -> ShankDirection {
        ShankDirection {
            axis: Vector2::new(0.0, 1.0),
            contrast: 50.0,
        }
    }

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
        let shank = shank_down();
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
        let shank = shank_down();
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
