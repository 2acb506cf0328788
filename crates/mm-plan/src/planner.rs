//! Algorithm 1 over a label image: select, outline, smooth, verify, order.

use std::collections::BTreeMap;

use mm_core::{LabelImage, LabelStats, Point2, Px};
use serde::{Deserialize, Serialize};

use crate::error::PlanError;
use crate::offset::{cell_outline, CellInput, Geometry, Workspace};
use crate::order::{cut_order, travel_length, Step, Transit};
use crate::params::PlanParams;
use crate::path::{path_from_outline, CellPath, PathSource};
use crate::refusal::{Refusal, RefusalReason};
use crate::serde_px;
use crate::verify::{close_pairs, Verifier};

/// Which cells of a label image to cut around.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// Every label present.
    All,
    /// These labels (order and repeats do not matter).
    Cells(Vec<u32>),
}

/// The cuts for a set of selected cells, in cutting order, with the transits between them and
/// every selected cell that got no cut, with the reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The parameters planned with.
    pub params: PlanParams,
    /// Width of the label image.
    pub image_width: u32,
    /// Height of the label image.
    pub image_height: u32,
    /// Selected labels, ascending: every one is in `cuts` or in `refused`.
    pub selected: Vec<u32>,
    /// Where the needle starts, if given.
    #[serde(with = "serde_px::option_point")]
    pub start_px: Option<Point2<Px>>,
    /// The cuts, in the order to make them.
    pub cuts: Vec<CellPath>,
    /// From the start position to the first cut (when a start was given).
    pub approach: Option<Transit>,
    /// `transits[i]` leads from the end of `cuts[i]` to the start of `cuts[i + 1]`.
    pub transits: Vec<Transit>,
    /// Selected cells without a cut, ascending by label.
    pub refused: Vec<Refusal>,
    /// Length of all transits, approach included.
    pub travel_px: f64,
}

impl Plan {
    /// Orders `paths` into a plan ([`cut_order`] from `start_px`) and records the
    /// refusals; for combining mask and manual paths. `selected` is completed with the cells of
    /// `paths` and `refused`.
    pub fn assemble(
        params: PlanParams,
        image_size: (u32, u32),
        selected: Vec<u32>,
        paths: Vec<CellPath>,
        mut refused: Vec<Refusal>,
        start_px: Option<Point2<Px>>,
    ) -> Plan {
        let starts: Vec<Point2<Px>> = paths.iter().map(|p| p.start).collect();
        let order = cut_order(&starts, start_px);
        let travel_px = travel_length(&starts, &order, start_px);
        let mut slots: Vec<Option<CellPath>> = paths.into_iter().map(Some).collect();
        let cuts: Vec<CellPath> = order.iter().filter_map(|&i| slots[i].take()).collect();
        let transit = |from_cell: Option<u32>, from: Point2<Px>, to: &CellPath| Transit {
            from_cell,
            to_cell: to.cell,
            from,
            to: to.start,
            distance_px: from.distance(&to.start),
        };
        let approach = start_px
            .zip(cuts.first())
            .map(|(s, first)| transit(None, s, first));
        let transits = cuts
            .windows(2)
            .map(|w| transit(Some(w[0].cell), w[0].start, &w[1]))
            .collect();
        let mut selected = selected;
        selected.extend(cuts.iter().map(|c| c.cell).chain(refused.iter().map(|r| r.cell)));
        selected.sort_unstable();
        selected.dedup();
        refused.sort_by_key(|r| r.cell);
        Plan {
            params,
            image_width: image_size.0,
            image_height: image_size.1,
            selected,
            start_px,
            cuts,
            approach,
            transits,
            refused,
            travel_px,
        }
    }

    /// Share of the selected cells that got a cut, in `[0, 1]`.
    pub fn planned_share(&self) -> f64 {
        if self.selected.is_empty() {
            0.0
        } else {
            self.cuts.len() as f64 / self.selected.len() as f64
        }
    }

    /// The plan as a sequence of steps: for each cut, move above (from the start position or
    /// the previous cut), lower, cut, lift.
    pub fn steps(&self) -> Vec<Step> {
        let mut steps = Vec::with_capacity(4 * self.cuts.len());
        for (index, cut) in self.cuts.iter().enumerate() {
            let arrival = if index == 0 {
                self.approach
            } else {
                self.transits.get(index - 1).copied()
            };
            if let Some(t) = arrival {
                steps.push(Step::MoveAbove {
                    from: t.from,
                    to: t.to,
                });
            }
            steps.push(Step::Lower {
                at: cut.start,
                cell: cut.cell,
            });
            steps.push(Step::Cut {
                cell: cut.cell,
                index,
            });
            steps.push(Step::Lift {
                at: cut.start,
                cell: cut.cell,
            });
        }
        steps
    }
}

/// Plans a cut around every selected cell of `labels` (Algorithm 1), verifies each with
/// [`Verifier`] and drops none silently: a cell that cannot be enclosed safely is in
/// [`Plan::refused`] with its reason. Every selected cell, cut or refused, is kept clear of by
/// the other cuts; unselected cells are not obstacles (a cut may cross them). The cuts are
/// ordered from `start_px` (or from the cut nearest the image origin).
///
/// Errors only on bad input: invalid parameters, a non-finite start, an empty selection, or a
/// selected label absent from the image.
pub fn plan(
    labels: &LabelImage,
    selection: &Selection,
    params: &PlanParams,
    start_px: Option<Point2<Px>>,
) -> Result<Plan, PlanError> {
    params.validate()?;
    if let Some(s) = start_px {
        if !s.is_finite() {
            return Err(PlanError::InvalidParameter {
                name: "start_px",
                value: if s.x.is_finite() { s.y } else { s.x },
                allowed: "finite coordinates",
            });
        }
    }
    let stats = labels.stats();
    let selected = resolve(selection, &stats)?;
    let pixels = pixel_lists(labels, &selected);
    let geometry = Geometry::new(params);
    let verifier = Verifier::new(labels, &selected);
    let mut work = Workspace::default();
    let (w, h) = (labels.width(), labels.height());
    let mut paths = Vec::new();
    let mut refused = Vec::new();
    let mut others = Vec::new();
    for (slot, &cell) in selected.iter().enumerate() {
        let s = stats[&cell];
        let outcome = plan_one(
            cell,
            &s,
            &pixels[slot],
            labels,
            &selected,
            &geometry,
            params,
            &verifier,
            &mut work,
            &mut others,
        );
        match outcome {
            Ok(path) => paths.push(path),
            Err(reason) => refused.push(Refusal { cell, reason }),
        }
    }
    // Paths of neighbours keep apart by construction; any pair that does not loses the cut of
    // the higher label.
    for (a, b, distance_px) in close_pairs(&paths, params.separation_px) {
        let (keep, drop) = if paths[a].cell < paths[b].cell {
            (a, b)
        } else {
            (b, a)
        };
        if refused
            .iter()
            .any(|r: &Refusal| r.cell == paths[keep].cell || r.cell == paths[drop].cell)
        {
            continue;
        }
        refused.push(Refusal {
            cell: paths[drop].cell,
            reason: RefusalReason::TooCloseToPath {
                other: paths[keep].cell,
                distance_px,
                separation_px: params.separation_px,
            },
        });
    }
    let paths: Vec<CellPath> = paths
        .into_iter()
        .filter(|p| !refused.iter().any(|r| r.cell == p.cell))
        .collect();
    Ok(Plan::assemble(
        *params,
        (w, h),
        selected,
        paths,
        refused,
        start_px,
    ))
}

/// One cell: the refusals decided before any geometry, then outline, smoothing, verification.
#[allow(clippy::too_many_arguments)]
fn plan_one(
    cell: u32,
    stats: &LabelStats,
    pixels: &[(i64, i64)],
    labels: &LabelImage,
    selected: &[u32],
    geometry: &Geometry,
    params: &PlanParams,
    verifier: &Verifier<'_>,
    work: &mut Workspace,
    others: &mut Vec<(i64, i64, u32)>,
) -> Result<CellPath, RefusalReason> {
    let (w, h) = (labels.width(), labels.height());
    if stats.touches_border(w, h) {
        return Err(RefusalReason::TouchesBorder {
            min_x: stats.min_x,
            min_y: stats.min_y,
            max_x: stats.max_x,
            max_y: stats.max_y,
            width: w,
            height: h,
        });
    }
    if stats.area < params.min_cell_area_px {
        return Err(RefusalReason::TooSmall {
            area_px: stats.area,
            min_area_px: params.min_cell_area_px,
        });
    }
    let bbox = (
        stats.min_x as i64,
        stats.min_y as i64,
        stats.max_x as i64,
        stats.max_y as i64,
    );
    collect_others(labels, selected, cell, geometry.window(bbox), others);
    let input = CellInput { pixels, bbox, others };
    let outline = cell_outline(&input, geometry, work)?;
    let path = path_from_outline(
        cell,
        PathSource::Mask,
        &outline,
        geometry.control_spacing_px,
        params.sample_spacing_px,
    )
    .ok_or(RefusalReason::NoOutline)?;
    match verifier.check_path(&path, params).failure(params) {
        Some(reason) => Err(reason),
        None => Ok(path),
    }
}

/// The selected labels, ascending, checked against the image.
fn resolve(selection: &Selection, stats: &BTreeMap<u32, LabelStats>) -> Result<Vec<u32>, PlanError> {
    let selected: Vec<u32> = match selection {
        Selection::All => stats.keys().copied().collect(),
        Selection::Cells(cells) => {
            let mut v = cells.clone();
            v.sort_unstable();
            v.dedup();
            if v.first() == Some(&0) {
                return Err(PlanError::BackgroundSelected);
            }
            if let Some(&label) = v.iter().find(|l| !stats.contains_key(l)) {
                return Err(PlanError::UnknownLabel { label });
            }
            v
        }
    };
    if selected.is_empty() {
        return Err(PlanError::EmptySelection {
            cells_in_image: stats.len(),
        });
    }
    Ok(selected)
}

/// Pixel centres of every selected label, in the order of `selected`.
fn pixel_lists(labels: &LabelImage, selected: &[u32]) -> Vec<Vec<(i64, i64)>> {
    let mut lists = vec![Vec::new(); selected.len()];
    let w = labels.width() as usize;
    let mut last: (u32, Option<usize>) = (0, None);
    for (i, &label) in labels.as_slice().iter().enumerate() {
        if label == 0 {
            continue;
        }
        if label != last.0 {
            last = (label, selected.binary_search(&label).ok());
        }
        if let Some(slot) = last.1 {
            lists[slot].push(((i % w) as i64, (i / w) as i64));
        }
    }
    lists
}

/// Pixels of selected cells other than `cell` within the window (clipped to the image).
fn collect_others(
    labels: &LabelImage,
    selected: &[u32],
    cell: u32,
    window: (i64, i64, i64, i64),
    out: &mut Vec<(i64, i64, u32)>,
) {
    out.clear();
    let (w, h) = (labels.width() as i64, labels.height() as i64);
    let (x0, y0) = (window.0.max(0), window.1.max(0));
    let (x1, y1) = (window.2.min(w - 1), window.3.min(h - 1));
    let data = labels.as_slice();
    let mut last: (u32, bool) = (0, false);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let label = data[(y * w + x) as usize];
            if label == 0 || label == cell {
                continue;
            }
            if label != last.0 {
                last = (label, selected.binary_search(&label).is_ok());
            }
            if last.1 {
                out.push((x, y, label));
            }
        }
    }
}

/// A selection of cells far enough from each other and from the image border that each is
/// planned as if alone: every label not touching the border, with at least `min_cell_area_px`
/// pixels, whose pixels keep at least twice the reach of the construction (plus the
/// separation) from every cell taken before it (labels ascending) and the reach from the border.
/// Planning these cells is expected to succeed for all of them.
pub fn well_separated_cells(labels: &LabelImage, params: &PlanParams) -> Result<Vec<u32>, PlanError> {
    params.validate()?;
    let geometry = Geometry::new(params);
    let reach = geometry.offset_px + geometry.radius_px + 1.0;
    let needed_sq = (2.0 * reach + geometry.shift_px).powi(2);
    let (w, h) = (labels.width() as f64, labels.height() as f64);
    let stats = labels.stats();
    let candidates: Vec<u32> = stats
        .iter()
        .filter(|(_, s)| {
            s.area >= params.min_cell_area_px
                && (s.min_x as f64) > reach
                && (s.min_y as f64) > reach
                && (s.max_x as f64) < w - 1.0 - reach
                && (s.max_y as f64) < h - 1.0 - reach
        })
        .map(|(&l, _)| l)
        .collect();
    let boundaries = boundary_lists(labels, &candidates);
    let mut taken: Vec<usize> = Vec::new();
    for (i, &label) in candidates.iter().enumerate() {
        let s = stats[&label];
        let near = |j: usize| {
            let t = stats[&candidates[j]];
            let gap_x = (t.min_x as f64 - s.max_x as f64).max(s.min_x as f64 - t.max_x as f64);
            let gap_y = (t.min_y as f64 - s.max_y as f64).max(s.min_y as f64 - t.max_y as f64);
            gap_x.max(0.0).powi(2) + gap_y.max(0.0).powi(2) < needed_sq
        };
        let clear = taken.iter().filter(|&&j| near(j)).all(|&j| {
            boundaries[i].iter().all(|&(x, y)| {
                boundaries[j]
                    .iter()
                    .all(|&(u, v)| ((x - u).pow(2) + (y - v).pow(2)) as f64 >= needed_sq)
            })
        });
        if clear {
            taken.push(i);
        }
    }
    Ok(taken.into_iter().map(|i| candidates[i]).collect())
}

/// Boundary pixels (a 4-neighbour differs) of each label in `cells` (ascending).
fn boundary_lists(labels: &LabelImage, cells: &[u32]) -> Vec<Vec<(i64, i64)>> {
    let mut lists = vec![Vec::new(); cells.len()];
    let (w, h) = (labels.width() as i64, labels.height() as i64);
    let data = labels.as_slice();
    for y in 0..h {
        for x in 0..w {
            let label = data[(y * w + x) as usize];
            if label == 0 {
                continue;
            }
            let Ok(slot) = cells.binary_search(&label) else {
                continue;
            };
            let same = |qx: i64, qy: i64| {
                qx >= 0 && qy >= 0 && qx < w && qy < h && data[(qy * w + qx) as usize] == label
            };
            if !(same(x - 1, y) && same(x + 1, y) && same(x, y - 1) && same(x, y + 1)) {
                lists[slot].push((x, y));
            }
        }
    }
    lists
}
