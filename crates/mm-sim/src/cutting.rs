//! The cutting model: grooves the tip leaves in the section, and which cells they free.
//!
//! While the tip is below the section's top surface, the part of the needle inside the section
//! ploughs a groove along its path. A cell counts as *freed* when grooves close around it, so
//! that it no longer connects to the rest of the section (the view's border stands for the
//! rest), and as *damaged* when a groove runs through its interior (more than the damage
//! tolerance inside its mask).

use serde::{Deserialize, Serialize};

/// One swept segment of groove, in image pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stroke {
    /// Start of the swept segment.
    pub from_px: (f64, f64),
    /// End of the swept segment.
    pub to_px: (f64, f64),
    /// Half the groove width.
    pub half_width_px: f64,
}

/// Groove coverage per pixel, with the strokes that made it (for saving and restoring).
#[derive(Clone, Debug)]
pub struct GrooveLayer {
    width: usize,
    height: usize,
    coverage: Vec<f32>,
    strokes: Vec<Stroke>,
    /// Bounding box `(x0, y0, x1, y1)` changed since the last [`GrooveLayer::take_dirty`].
    dirty: Option<(usize, usize, usize, usize)>,
}

/// Coverage at or above this counts as cut through.
const CUT_THROUGH: f32 = 0.5;
/// A freed piece must hold this share of a cell's remaining pixels for the cell to count as freed.
const FREED_SHARE: f64 = 0.99;
/// Another cell sharing a freed piece with at least this share of its area is listed with it.
const COMPANION_SHARE: f64 = 0.10;

/// What the cuts did to one cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellCut {
    /// Cell id.
    pub id: u32,
    /// Grooves close around the cell.
    pub freed: bool,
    /// A groove crosses the cell's interior.
    pub damaged: bool,
    /// Pixels of groove inside the cell's interior.
    pub groove_px_inside: usize,
    /// Other cells freed in the same piece (a share ≥ 10 % of their area).
    pub freed_with: Vec<u32>,
}

/// The outcome in the words of the dissection workflow.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Freed and not damaged.
    Intact,
    /// A groove crossed it.
    Damaged,
    /// Still attached.
    NotFreed,
}

impl CellCut {
    /// The outcome: damage wins over freeing.
    pub fn outcome(&self) -> Outcome {
        if self.damaged {
            Outcome::Damaged
        } else if self.freed {
            Outcome::Intact
        } else {
            Outcome::NotFreed
        }
    }
}

impl GrooveLayer {
    /// No grooves yet.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            coverage: vec![0.0; width * height],
            strokes: Vec::new(),
            dirty: None,
        }
    }

    /// Coverage in `[0, 1]` per pixel.
    pub fn coverage(&self) -> &[f32] {
        &self.coverage
    }

    /// Every stroke so far.
    pub fn strokes(&self) -> &[Stroke] {
        &self.strokes
    }

    /// The changed box since the last call, if any.
    pub fn take_dirty(&mut self) -> Option<(usize, usize, usize, usize)> {
        self.dirty.take()
    }

    /// Adds a stroke: an anti-aliased capsule around the segment.
    pub fn add(&mut self, stroke: Stroke) {
        self.strokes.push(stroke);
        let (ax, ay) = stroke.from_px;
        let (bx, by) = stroke.to_px;
        let r = stroke.half_width_px.max(0.0);
        let reach = r + 1.0;
        let x0 = (ax.min(bx) - reach).floor().max(0.0) as usize;
        let y0 = (ay.min(by) - reach).floor().max(0.0) as usize;
        let x1 = ((ax.max(bx) + reach).ceil() as i64 + 1).clamp(0, self.width as i64) as usize;
        let y1 = ((ay.max(by) + reach).ceil() as i64 + 1).clamp(0, self.height as i64) as usize;
        if x0 >= x1 || y0 >= y1 {
            return;
        }
        let (dx, dy) = (bx - ax, by - ay);
        let len2 = dx * dx + dy * dy;
        for y in y0..y1 {
            for x in x0..x1 {
                let (px, py) = (x as f64 - ax, y as f64 - ay);
                let t = if len2 > 0.0 {
                    ((px * dx + py * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = ((px - t * dx).powi(2) + (py - t * dy).powi(2)).sqrt();
                let cov = (r + 0.5 - d).clamp(0.0, 1.0) as f32;
                let c = &mut self.coverage[y * self.width + x];
                *c = c.max(cov);
            }
        }
        self.dirty = Some(match self.dirty {
            None => (x0, y0, x1, y1),
            Some((a, b, c, d)) => (a.min(x0), b.min(y0), c.max(x1), d.max(y1)),
        });
    }

    /// What the grooves did to each cell of `labels` (ids `1..=cell_count`).
    pub fn evaluate(&self, labels: &[u32], cell_count: usize, damage_tolerance_px: f64) -> Vec<CellCut> {
        let (w, h) = (self.width, self.height);
        let cut: Vec<bool> = self.coverage.iter().map(|&c| c >= CUT_THROUGH).collect();
        let pieces = label_pieces(&cut, w, h);
        // Pieces touching the view's border stay attached to the rest of the section.
        let piece_count = pieces.iter().copied().max().unwrap_or(0) as usize + 1;
        let mut open = vec![false; piece_count];
        for x in 0..w {
            open[pieces[x] as usize] = true;
            open[pieces[(h - 1) * w + x] as usize] = true;
        }
        for y in 0..h {
            open[pieces[y * w] as usize] = true;
            open[pieces[y * w + w - 1] as usize] = true;
        }
        open[0] = true; // 0 = groove pixels themselves
        let depth = inside_depth(labels, w, h);

        let mut area = vec![0usize; cell_count + 1];
        let mut uncut = vec![0usize; cell_count + 1];
        let mut in_closed = vec![0usize; cell_count + 1];
        let mut groove_inside = vec![0usize; cell_count + 1];
        let mut touches_border = vec![false; cell_count + 1];
        // Per (piece, cell) counts for companions, only for closed pieces.
        let mut closed_counts: std::collections::BTreeMap<(u32, u32), usize> =
            std::collections::BTreeMap::new();
        for i in 0..w * h {
            let id = labels[i] as usize;
            if id == 0 || id > cell_count {
                continue;
            }
            area[id] += 1;
            let (x, y) = (i % w, i / w);
            if x == 0 || y == 0 || x == w - 1 || y == h - 1 {
                touches_border[id] = true;
            }
            if cut[i] {
                if depth[i] as f64 > damage_tolerance_px {
                    groove_inside[id] += 1;
                }
                continue;
            }
            uncut[id] += 1;
            let piece = pieces[i];
            if !open[piece as usize] {
                in_closed[id] += 1;
                *closed_counts.entry((piece, id as u32)).or_default() += 1;
            }
        }
        // Main piece of each cell among closed pieces.
        let mut main_piece = vec![None::<(u32, usize)>; cell_count + 1];
        for (&(piece, id), &n) in &closed_counts {
            let slot = &mut main_piece[id as usize];
            if slot.is_none_or(|(_, m)| n > m) {
                *slot = Some((piece, n));
            }
        }
        (1..=cell_count)
            .map(|id| {
                let freed = !touches_border[id]
                    && uncut[id] > 0
                    && in_closed[id] as f64 >= FREED_SHARE * uncut[id] as f64;
                let freed_with = match (freed, main_piece[id]) {
                    (true, Some((piece, _))) => closed_counts
                        .iter()
                        .filter(|(&(p, other), &n)| {
                            p == piece
                                && other as usize != id
                                && n as f64 >= COMPANION_SHARE * area[other as usize] as f64
                        })
                        .map(|(&(_, other), _)| other)
                        .collect(),
                    _ => Vec::new(),
                };
                CellCut {
                    id: id as u32,
                    freed,
                    damaged: groove_inside[id] > 0,
                    groove_px_inside: groove_inside[id],
                    freed_with,
                }
            })
            .collect()
    }
}

/// 4-connected components of the uncut pixels, numbered from 1; cut pixels get 0.
fn label_pieces(cut: &[bool], w: usize, h: usize) -> Vec<u32> {
    let mut piece = vec![0u32; w * h];
    let mut next = 0u32;
    let mut stack = Vec::new();
    for start in 0..w * h {
        if cut[start] || piece[start] != 0 {
            continue;
        }
        next += 1;
        piece[start] = next;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if !cut[j] && piece[j] == 0 {
                    piece[j] = next;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
    }
    piece
}

/// Chamfer (3-4) distance, in pixels, from each labelled pixel to the nearest pixel of another
/// label: how deep inside its cell it lies.
fn inside_depth(labels: &[u32], w: usize, h: usize) -> Vec<f32> {
    const ORTHO: f32 = 1.0;
    const DIAG: f32 = 4.0 / 3.0;
    let mut d = vec![f32::MAX; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let l = labels[i];
            let edge = (x > 0 && labels[i - 1] != l)
                || (x + 1 < w && labels[i + 1] != l)
                || (y > 0 && labels[i - w] != l)
                || (y + 1 < h && labels[i + w] != l);
            if l == 0 || edge {
                d[i] = 0.0;
            }
        }
    }
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let mut v = d[i];
            if x > 0 {
                v = v.min(d[i - 1] + ORTHO);
            }
            if y > 0 {
                v = v.min(d[i - w] + ORTHO);
                if x > 0 {
                    v = v.min(d[i - w - 1] + DIAG);
                }
                if x + 1 < w {
                    v = v.min(d[i - w + 1] + DIAG);
                }
            }
            d[i] = v;
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let i = y * w + x;
            let mut v = d[i];
            if x + 1 < w {
                v = v.min(d[i + 1] + ORTHO);
            }
            if y + 1 < h {
                v = v.min(d[i + w] + ORTHO);
                if x + 1 < w {
                    v = v.min(d[i + w + 1] + DIAG);
                }
                if x > 0 {
                    v = v.min(d[i + w - 1] + DIAG);
                }
            }
            d[i] = v;
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two square cells side by side in a 60x40 view.
    fn two_cells() -> (Vec<u32>, usize, usize) {
        let (w, h) = (60, 40);
        let mut labels = vec![0u32; w * h];
        for y in 10..30 {
            for x in 10..28 {
                labels[y * w + x] = 1;
            }
            for x in 32..50 {
                labels[y * w + x] = 2;
            }
        }
        (labels, w, h)
    }

    fn ring(layer: &mut GrooveLayer, x0: f64, y0: f64, x1: f64, y1: f64) {
        let hw = 1.0;
        for (a, b) in [
            ((x0, y0), (x1, y0)),
            ((x1, y0), (x1, y1)),
            ((x1, y1), (x0, y1)),
            ((x0, y1), (x0, y0)),
        ] {
            layer.add(Stroke {
                from_px: a,
                to_px: b,
                half_width_px: hw,
            });
        }
    }

    #[test]
    fn a_closed_cut_around_a_cell_frees_it_intact() {
        let (labels, w, h) = two_cells();
        let mut g = GrooveLayer::new(w, h);
        ring(&mut g, 7.0, 7.0, 30.5, 32.0);
        let cuts = g.evaluate(&labels, 2, 1.0);
        assert_eq!(cuts[0].outcome(), Outcome::Intact, "{:?}", cuts[0]);
        assert_eq!(cuts[1].outcome(), Outcome::NotFreed);
    }

    #[test]
    fn an_open_cut_frees_nothing() {
        let (labels, w, h) = two_cells();
        let mut g = GrooveLayer::new(w, h);
        g.add(Stroke {
            from_px: (7.0, 7.0),
            to_px: (30.5, 7.0),
            half_width_px: 1.0,
        });
        g.add(Stroke {
            from_px: (30.5, 7.0),
            to_px: (30.5, 32.0),
            half_width_px: 1.0,
        });
        g.add(Stroke {
            from_px: (30.5, 32.0),
            to_px: (7.0, 32.0),
            half_width_px: 1.0,
        });
        let cuts = g.evaluate(&labels, 2, 1.0);
        assert_eq!(cuts[0].outcome(), Outcome::NotFreed);
    }

    #[test]
    fn a_cut_through_a_cell_damages_it() {
        let (labels, w, h) = two_cells();
        let mut g = GrooveLayer::new(w, h);
        ring(&mut g, 7.0, 7.0, 20.0, 32.0); // right side runs through cell 1
        let cuts = g.evaluate(&labels, 2, 1.0);
        assert_eq!(cuts[0].outcome(), Outcome::Damaged);
        assert!(cuts[0].groove_px_inside > 0);
    }

    #[test]
    fn grazing_the_rim_within_tolerance_is_not_damage() {
        let (labels, w, h) = two_cells();
        let mut g = GrooveLayer::new(w, h);
        ring(&mut g, 7.0, 7.0, 28.0, 32.0); // groove centre on the cell's last column + 1
        let cuts = g.evaluate(&labels, 2, 2.5);
        assert!(!cuts[0].damaged, "{:?}", cuts[0]);
    }

    #[test]
    fn enclosing_both_cells_lists_the_companion() {
        let (labels, w, h) = two_cells();
        let mut g = GrooveLayer::new(w, h);
        ring(&mut g, 6.0, 6.0, 53.0, 34.0);
        let cuts = g.evaluate(&labels, 2, 1.0);
        assert!(cuts[0].freed && cuts[1].freed);
        assert_eq!(cuts[0].freed_with, vec![2]);
    }
}
