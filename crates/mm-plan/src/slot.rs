//! Keep-out for a tilted tool: the slot it ploughs behind its apex.
//!
//! A needle tilted at elevation θ to the slide, its apex `depth` below the section's top,
//! ploughs the section from the apex back along its axis for `depth / tan θ` (the shank is
//! still inside the section there). A path point `p` therefore removes tissue on the whole
//! segment `p + t · slot`, `t ∈ [0, 1]`, where `slot` runs from the apex towards the shank in
//! the image. The cell is safe from the slot when no path point lies in the cell swept by
//! `−slot`: planning around that swept mask, with the usual margin, keeps the slot clear of the
//! cell on the side the needle points away from, where the margin alone would not.

use mm_core::{LabelImage, Px, Vector2};

/// Sampling step along the slot, px: half a pixel, so the swept mask has no gaps.
const STEP_PX: f64 = 0.5;

/// `labels` with each cell of `cells` extended by the pixels its mask covers when swept by
/// `−slot_px` (see the module docs). The extension takes background and unselected cells'
/// pixels (the planner cuts through those anyway) but not another selected cell's, so the
/// planner still keeps the two apart. A zero `slot_px` returns the labels unchanged.
pub fn swept_for_slot(labels: &LabelImage, cells: &[u32], slot_px: Vector2<Px>) -> LabelImage {
    let mut out = labels.clone();
    let length = slot_px.norm();
    if !(length.is_finite() && length > 0.0) || cells.is_empty() {
        return out;
    }
    let steps = (length / STEP_PX).ceil() as usize;
    let offsets: Vec<(i64, i64)> = (1..=steps)
        .map(|k| {
            let t = k as f64 / steps as f64;
            ((-slot_px.x * t).round() as i64, (-slot_px.y * t).round() as i64)
        })
        .collect();
    let (w, h) = (i64::from(labels.width()), i64::from(labels.height()));
    for y in 0..h {
        for x in 0..w {
            let Some(label) = labels.get(x as u32, y as u32) else {
                continue;
            };
            if label == 0 || !cells.contains(&label) {
                continue;
            }
            for &(dx, dy) in &offsets {
                let (qx, qy) = (x + dx, y + dy);
                if !((0..w).contains(&qx) && (0..h).contains(&qy)) {
                    continue;
                }
                let (qx, qy) = (qx as u32, qy as u32);
                if labels
                    .get(qx, qy)
                    .is_some_and(|l| l == label || !cells.contains(&l))
                {
                    out.set(qx, qy, label);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn square(labels: &mut LabelImage, label: u32, x0: u32, y0: u32, side: u32) {
        for y in y0..y0 + side {
            for x in x0..x0 + side {
                labels.set(x, y, label);
            }
        }
    }

    #[test]
    fn the_cell_grows_against_the_slot_only() {
        let mut labels = LabelImage::zeros(40, 30).unwrap();
        square(&mut labels, 1, 15, 10, 6);
        // The slot runs 4 px towards +x from the apex: the keep-out grows towards −x.
        let out = swept_for_slot(&labels, &[1], Vector2::new(4.0, 0.0));
        assert_eq!(out.get(11, 12), Some(1));
        assert_eq!(out.get(10, 12), Some(0));
        assert_eq!(out.get(21, 12), Some(0), "no growth towards the slot");
        assert_eq!(out.get(15, 9), Some(0), "no growth across the slot");
        let area = out.as_slice().iter().filter(|&&l| l == 1).count();
        assert_eq!(area, 6 * 10);
    }

    #[test]
    fn selected_neighbours_keep_their_pixels_unselected_ones_do_not() {
        let mut labels = LabelImage::zeros(40, 30).unwrap();
        square(&mut labels, 1, 20, 10, 5);
        square(&mut labels, 2, 14, 10, 4);
        let out = swept_for_slot(&labels, &[1, 2], Vector2::new(6.0, 0.0));
        assert_eq!(out.get(17, 11), Some(2), "a selected neighbour stays itself");
        assert_eq!(out.get(18, 11), Some(1));
        let out = swept_for_slot(&labels, &[1], Vector2::new(6.0, 0.0));
        assert_eq!(
            out.get(17, 11),
            Some(1),
            "an unselected cell is cut through anyway"
        );
        assert_eq!(out.get(13, 11), Some(0));
        let unchanged = swept_for_slot(&labels, &[2], Vector2::new(0.0, 0.0));
        assert_eq!(unchanged.as_slice(), labels.as_slice());
    }

    #[test]
    fn a_diagonal_slot_leaves_no_gaps() {
        let mut labels = LabelImage::zeros(60, 60).unwrap();
        labels.set(40, 40, 3);
        let out = swept_for_slot(&labels, &[3], Vector2::new(7.0, 7.0));
        for k in 0..=7 {
            assert_eq!(out.get(40 - k, 40 - k), Some(3), "k = {k}");
        }
    }
}
