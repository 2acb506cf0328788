//! The order of the cuts and the transits between them.
//!
//! A closed path ends where it starts, so going from cut `a` to cut `b` costs the straight
//! distance between their start points (lift, move above the section, lower). The order is an
//! open travelling-salesman tour over those points, from an optional first position: nearest
//! neighbour, then 2-opt (reversing a stretch of the tour) and Or-opt (moving a run of up to
//! three cuts elsewhere, either way round) in turn until neither shortens it, each trying only
//! moves that join a cut to one of its ten nearest.

use mm_core::{Point2, Px};
use serde::{Deserialize, Serialize};

use crate::serde_px;

/// Rounds of 2-opt and Or-opt at most (a round that improves nothing ends the search).
const MAX_IMPROVEMENT_ROUNDS: usize = 64;
/// Longest run of cuts Or-opt moves.
const MAX_OR_OPT_RUN: usize = 3;
/// Nearest cuts each cut's moves are tried against.
const CANDIDATES: usize = 10;
/// Improvements smaller than this (px) are not worth a pass.
const MIN_IMPROVEMENT_PX: f64 = 1e-9;

/// A move between two cuts with the needle lifted: lift at `from`, move above the section to
/// above `to`, lower at `to`. Heights and speeds are the controller's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transit {
    /// The cut just finished (`None` for the approach from the start position).
    pub from_cell: Option<u32>,
    /// The cut to begin.
    pub to_cell: u32,
    /// Where to lift.
    #[serde(with = "serde_px::point")]
    pub from: Point2<Px>,
    /// Where to lower.
    #[serde(with = "serde_px::point")]
    pub to: Point2<Px>,
    /// Straight distance travelled above the section.
    pub distance_px: f64,
}

/// One step of executing a plan, in order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "step", rename_all = "snake_case")]
pub enum Step {
    /// Move above the section (needle lifted) from one point to another.
    MoveAbove {
        /// From.
        #[serde(with = "serde_px::point")]
        from: Point2<Px>,
        /// To.
        #[serde(with = "serde_px::point")]
        to: Point2<Px>,
    },
    /// Lower the needle into the section at the start of a cut.
    Lower {
        /// Where.
        #[serde(with = "serde_px::point")]
        at: Point2<Px>,
        /// The cut's cell.
        cell: u32,
    },
    /// Follow the cut's points (`Plan::cuts[index]`).
    Cut {
        /// The cut's cell.
        cell: u32,
        /// Index into the plan's cuts.
        index: usize,
    },
    /// Lift the needle out of the section at the end of a cut.
    Lift {
        /// Where.
        #[serde(with = "serde_px::point")]
        at: Point2<Px>,
        /// The cut's cell.
        cell: u32,
    },
}

/// The visiting order of `starts` (indices into it) that keeps the travel short, beginning
/// near `from` when given.
pub fn cut_order(starts: &[Point2<Px>], from: Option<Point2<Px>>) -> Vec<usize> {
    if starts.is_empty() {
        return Vec::new();
    }
    let mut tour = Tour::new(starts, from);
    for _ in 0..MAX_IMPROVEMENT_ROUNDS {
        let reversed = tour.two_opt();
        let moved = tour.or_opt();
        if !(reversed || moved) {
            break;
        }
    }
    tour.order
}

/// Length of travelling `order` from `from` (if given) through `starts`.
pub fn travel_length(starts: &[Point2<Px>], order: &[usize], from: Option<Point2<Px>>) -> f64 {
    let approach = match (from, order.first()) {
        (Some(f), Some(&i)) => f.distance(&starts[i]),
        _ => 0.0,
    };
    approach
        + order
            .windows(2)
            .map(|w| starts[w[0]].distance(&starts[w[1]]))
            .sum::<f64>()
}

/// An open tour under improvement, with candidate lists: moves are only tried that join a cut to
/// one of its [`CANDIDATES`] nearest cuts (the usual restriction that makes 2-opt and Or-opt
/// scale linearly).
struct Tour {
    points: Vec<(f64, f64)>,
    from: Option<(f64, f64)>,
    /// For each cut, its nearest cuts, nearest first.
    near: Vec<Vec<usize>>,
    /// Cuts nearest the start position.
    near_from: Vec<usize>,
    /// Visiting order.
    order: Vec<usize>,
    /// Position of each cut in `order`.
    position: Vec<usize>,
}

impl Tour {
    fn new(starts: &[Point2<Px>], from: Option<Point2<Px>>) -> Self {
        let points: Vec<(f64, f64)> = starts.iter().map(|p| (p.x, p.y)).collect();
        let from = from.map(|p| (p.x, p.y));
        let nearest = |q: (f64, f64), skip: Option<usize>| {
            let mut all: Vec<(f64, usize)> = points
                .iter()
                .enumerate()
                .filter(|&(i, _)| Some(i) != skip)
                .map(|(i, &p)| ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2), i))
                .collect();
            let k = CANDIDATES.min(all.len());
            if k < all.len() {
                all.select_nth_unstable_by(k, |a, b| a.0.total_cmp(&b.0));
                all.truncate(k);
            }
            all.sort_by(|a, b| a.0.total_cmp(&b.0));
            all.into_iter().map(|(_, i)| i).collect::<Vec<usize>>()
        };
        let near = (0..points.len()).map(|i| nearest(points[i], Some(i))).collect();
        let near_from = from.map_or_else(Vec::new, |f| nearest(f, None));
        let order = nearest_neighbour(&points, from);
        let mut position = vec![0; points.len()];
        for (k, &c) in order.iter().enumerate() {
            position[c] = k;
        }
        Self {
            points,
            from,
            near,
            near_from,
            order,
            position,
        }
    }

    /// The point at tour position `k`; `None` before the start (when there is no start
    /// position) and after the end.
    fn at(&self, k: isize) -> Option<(f64, f64)> {
        if k < 0 {
            self.from
        } else {
            self.order.get(k as usize).map(|&c| self.points[c])
        }
    }

    fn reindex(&mut self, from: usize, to: usize) {
        for k in from..to.min(self.order.len()) {
            self.position[self.order[k]] = k;
        }
    }

    /// One pass of 2-opt (reverse `order[i..=j]`) over candidate moves; whether it improved.
    fn two_opt(&mut self) -> bool {
        let n = self.order.len();
        let mut improved = false;
        for i in 0..n {
            // Moves that join the point before i, or cut i itself, to a near cut.
            let mut candidates: Vec<usize> = Vec::with_capacity(2 * CANDIDATES);
            let before_near = if i == 0 {
                &self.near_from
            } else {
                &self.near[self.order[i - 1]]
            };
            candidates.extend(before_near.iter().map(|&c| self.position[c]));
            candidates.extend(
                self.near[self.order[i]]
                    .iter()
                    .filter_map(|&c| self.position[c].checked_sub(1)),
            );
            for j in candidates {
                if j <= i || j >= n {
                    continue;
                }
                let (before, after) = (self.at(i as isize - 1), self.at(j as isize + 1));
                let (first, last) = (self.at(i as isize), self.at(j as isize));
                let delta = gap(before, last) + gap(first, after) - gap(before, first) - gap(last, after);
                if delta < -MIN_IMPROVEMENT_PX {
                    self.order[i..=j].reverse();
                    self.reindex(i, j + 1);
                    improved = true;
                }
            }
        }
        improved
    }

    /// One pass of Or-opt: every run of up to [`MAX_OR_OPT_RUN`] cuts moves to the gap (and
    /// orientation) next to a near cut that shortens the tour most, if any.
    fn or_opt(&mut self) -> bool {
        let n = self.order.len();
        let mut improved = false;
        for run in 1..=MAX_OR_OPT_RUN.min(n.saturating_sub(1)) {
            let mut i = 0;
            while i + run <= n {
                let (first, last) = (self.at(i as isize), self.at((i + run - 1) as isize));
                let (before, after) = (self.at(i as isize - 1), self.at((i + run) as isize));
                let saved = gap(before, first) + gap(last, after) - gap(before, after);
                // Gap k of the tour without the run lies between its positions k − 1 and k.
                let rest = |k: isize| -> Option<(f64, f64)> {
                    if k < 0 {
                        self.from
                    } else if (k as usize) < i {
                        self.at(k)
                    } else {
                        self.at(k + run as isize)
                    }
                };
                let mut gaps: Vec<usize> = vec![0, n - run];
                for &end in &[self.order[i], self.order[i + run - 1]] {
                    for &c in &self.near[end] {
                        let p = self.position[c];
                        if p >= i && p < i + run {
                            continue;
                        }
                        let q = if p < i { p } else { p - run };
                        gaps.extend([q, q + 1]);
                    }
                }
                let mut best: Option<(f64, usize, bool)> = None;
                for k in gaps {
                    if k == i || k > n - run {
                        continue;
                    }
                    let (a, b) = (rest(k as isize - 1), rest(k as isize));
                    let base = gap(a, b);
                    for reversed in [false, true] {
                        let (head, tail) = if reversed { (last, first) } else { (first, last) };
                        let cost = gap(a, head) + gap(tail, b) - base;
                        if cost < saved - MIN_IMPROVEMENT_PX && best.is_none_or(|(c, _, _)| cost < c) {
                            best = Some((cost, k, reversed));
                        }
                    }
                }
                if let Some((_, k, reversed)) = best {
                    let mut moved: Vec<usize> = self.order.drain(i..i + run).collect();
                    if reversed {
                        moved.reverse();
                    }
                    self.order.splice(k..k, moved);
                    self.reindex(i.min(k), i.max(k) + run);
                    improved = true;
                }
                i += 1;
            }
        }
        improved
    }
}

/// Distance between two optional points; a missing end (no start position, past the tour's
/// end) costs nothing.
fn gap(a: Option<(f64, f64)>, b: Option<(f64, f64)>) -> f64 {
    match (a, b) {
        (Some(a), Some(b)) => ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt(),
        _ => 0.0,
    }
}

fn nearest_neighbour(points: &[(f64, f64)], from: Option<(f64, f64)>) -> Vec<usize> {
    let n = points.len();
    let mut visited = vec![false; n];
    let mut tour = Vec::with_capacity(n);
    // Without a start position, begin at the cut nearest the image origin.
    let mut at = from.unwrap_or((0.0, 0.0));
    for _ in 0..n {
        let next = (0..n)
            .filter(|&i| !visited[i])
            .min_by(|&a, &b| {
                let da = (points[a].0 - at.0).powi(2) + (points[a].1 - at.1).powi(2);
                let db = (points[b].0 - at.0).powi(2) + (points[b].1 - at.1).powi(2);
                da.total_cmp(&db)
            })
            .unwrap_or(0);
        visited[next] = true;
        tour.push(next);
        at = points[next];
    }
    tour
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_on_a_line_are_visited_in_order() {
        let starts: Vec<Point2<Px>> = [5.0, 1.0, 9.0, 3.0, 7.0]
            .iter()
            .map(|&x| Point2::new(x * 10.0, 0.0))
            .collect();
        let order = cut_order(&starts, Some(Point2::new(0.0, 0.0)));
        assert_eq!(order, vec![1, 3, 0, 4, 2]);
        assert_eq!(travel_length(&starts, &order, Some(Point2::new(0.0, 0.0))), 90.0);
        assert!(cut_order(&[], None).is_empty());
    }

    #[test]
    fn two_opt_removes_a_crossing() {
        // A square's corners; nearest neighbour from the left can cross, 2-opt must not.
        let starts = vec![
            Point2::new(0.0, 0.0),
            Point2::new(10.0, 10.0),
            Point2::new(10.0, 0.0),
            Point2::new(0.0, 10.0),
            Point2::new(20.0, 5.0),
        ];
        let order = cut_order(&starts, None);
        let length = travel_length(&starts, &order, None);
        assert!(
            length <= 10.0 + 10.0 + 10.0 + 5f64.hypot(10.0) + 1e-9,
            "{order:?} {length}"
        );
    }
}
