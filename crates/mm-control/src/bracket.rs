//! A self-focusing search that needs few moves: bracket the peak with coarse steps, fit a
//! parabola to the log-scores around it, refine with two fine probes, and go to the fitted
//! peak. For a transparent glass pipette ([`ToolOptics::Phase`]) the fine stage scans around
//! the best coarse sample instead and goes to the dip between the two halo peaks.
//!
//! ## Algorithm ([`BracketFitSearch`])
//! 1. **Bracket.** From the start, step `coarse_step_um` in `first_direction`; keep stepping
//!    while the score rises; on a fall with the other side unexplored, step to the other side
//!    of the best height. Stop when the best coarse sample has a lower sample (or the end of the
//!    search range) on both sides: the peak lies between its neighbours.
//! 2. **Coarse fit.** The vertex `z*` of the parabola through `(z, ln score)` of the best and
//!    its two neighbours, clamped between them. A focus curve is close to a Gaussian near its
//!    peak, so its logarithm is close to a parabola; the logarithm also tames the long tails.
//! 3. **Opaque tool: fine fit.** Probe `z* ± fine_step_um` (the nearer first); if the best
//!    local sample is at an end of the local samples, step on by `fine_step_um` until it is
//!    not. Go to the vertex of the log-parabola through the best local sample and its two
//!    neighbours.
//! 4. **Phase object: dip.** The best coarse sample sits on or beside one halo peak, the dip
//!    on one side of it (or a coarse sample already lies in the dip: then around that one).
//!    Scan outward from it at `fine_step_um`, alternating sides, `z*`'s side first, up to
//!    `phase_scan_half_width_um`; stop as soon as a dip is *resolved*: a local minimum whose
//!    neighbours are fine samples and which lies below `depth_ratio` of the highest sample
//!    within a coarse step on each side (each at least `partner_ratio` of the highest overall,
//!    [`DipParams`]). Unresolved at the scan's end: extend an end that is not yet in the tail,
//!    the higher first, up to twice the half-width. Go to the trough of the parabola through
//!    the dip and its neighbours; without a dip, to the best peak as in 3.
//! 5. **Check.** An opaque tool's final score below `return_ratio` × the best sample's sends the
//!    tool back to the best sample (one more move).
//!
//! Targets are absolute heights, clamped into `[z_min_um, z_max_um]`. With one move left of
//! `max_moves` the search goes to its best estimate so far, so it never makes more.
//!
//! ## Cost
//! DFTS trial (5x/0.12, depth of field 67 µm, start ±375 µm = 5.6 DOF): the bracket takes 3–5
//! coarse moves of 2.5 DOF (one wasted when the first step goes away from focus), the fine fit
//! 2–3: 6.3 moves on average, 8 at most, all 50 trials within DOF/2. A glass pipette costs more:
//! 10–13 moves from 3–6 DOF (`tests/self_focus_sim.rs` has the figures).

use crate::curve::{find_dip, log_score, parabola_vertex, DipParams, ToolOptics};
use crate::error::{finite, positive, ControlError};
use crate::search::{FocusSample, FocusSearch, FocusStep, Ledger, MotionCost, StopReason};

/// Which way a search takes its first step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Towards +z (up, away from the slide).
    Up,
    /// Towards −z.
    Down,
}

impl Direction {
    fn sign(self) -> f64 {
        match self {
            Direction::Up => 1.0,
            Direction::Down => -1.0,
        }
    }
}

/// Parameters of [`BracketFitSearch`]. [`BracketFitParams::for_depth_of_field`] scales them to
/// the objective.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BracketFitParams {
    /// Lowest height the search may visit, µm.
    pub z_min_um: f64,
    /// Highest height the search may visit, µm.
    pub z_max_um: f64,
    /// Step of the bracketing stage, µm: about the width of the focus curve (so a step from
    /// the tail changes the score clearly, and the peak cannot hide between two samples).
    pub coarse_step_um: f64,
    /// Step of the fine stage, µm (below `coarse_step_um`).
    pub fine_step_um: f64,
    /// Opaque (peak) or phase object (dip between two peaks).
    pub optics: ToolOptics,
    /// Phase object: half-width of the scan around the envelope peak, µm (about 1.5 × the
    /// distance from focus to either halo peak).
    pub phase_scan_half_width_um: f64,
    /// Direction of the first coarse step.
    pub first_direction: Direction,
    /// Most moves the search makes (≥ 3).
    pub max_moves: u32,
    /// Opaque tool: return to the best sample when the final score is below this fraction of
    /// it (0 disables the check; at most 1).
    pub return_ratio: f64,
}

/// Coarse step in depths of field: the DFTS steel needle's focus curve (Tenengrad, 32×32 ROI)
/// has a full width at half maximum of ≈ 2 DOF; 2.5 DOF keeps the bracket to a few moves from
/// 5.6 DOF out.
const COARSE_STEP_DOF: f64 = 2.5;
/// Fine step in depths of field: small enough for the log-parabola, large against the score
/// noise near the peak.
const FINE_STEP_DOF: f64 = 0.6;
/// Phase object: fine step and scan half-width in depths of field (the simulated glass
/// pipette's halo peaks sit ≈ 1.7 DOF either side of focus, holypipette's ≈ 2 planes).
const PHASE_FINE_STEP_DOF: f64 = 0.7;
const PHASE_SCAN_HALF_WIDTH_DOF: f64 = 2.5;
/// Default most moves: opaque (6–8 needed from 5.6 DOF), phase object (the scan adds 3–8).
const DEFAULT_MAX_MOVES: u32 = 12;
const DEFAULT_PHASE_MAX_MOVES: u32 = 20;
/// Default return ratio.
const DEFAULT_RETURN_RATIO: f64 = 0.7;

impl BracketFitParams {
    /// Steps scaled to the objective's depth of field (µm) over the range `[z_min_um, z_max_um]`.
    pub fn for_depth_of_field(
        depth_of_field_um: f64,
        z_min_um: f64,
        z_max_um: f64,
        optics: ToolOptics,
    ) -> Result<Self, ControlError> {
        positive("depth_of_field_um", depth_of_field_um)?;
        let (fine, half_width, max_moves) = match optics {
            ToolOptics::Opaque => (FINE_STEP_DOF, 0.0, DEFAULT_MAX_MOVES),
            ToolOptics::Phase => (
                PHASE_FINE_STEP_DOF,
                PHASE_SCAN_HALF_WIDTH_DOF,
                DEFAULT_PHASE_MAX_MOVES,
            ),
        };
        let params = Self {
            z_min_um,
            z_max_um,
            coarse_step_um: COARSE_STEP_DOF * depth_of_field_um,
            fine_step_um: fine * depth_of_field_um,
            optics,
            phase_scan_half_width_um: half_width * depth_of_field_um,
            first_direction: Direction::Up,
            max_moves,
            return_ratio: DEFAULT_RETURN_RATIO,
        };
        params.validate()?;
        Ok(params)
    }

    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), ControlError> {
        finite("z_min_um", self.z_min_um)?;
        finite("z_max_um", self.z_max_um)?;
        if self.z_min_um >= self.z_max_um {
            return Err(ControlError::EmptyRange {
                name: "z_min_um..z_max_um",
                min_um: self.z_min_um,
                max_um: self.z_max_um,
            });
        }
        positive("coarse_step_um", self.coarse_step_um)?;
        positive("fine_step_um", self.fine_step_um)?;
        if self.fine_step_um >= self.coarse_step_um {
            return Err(ControlError::InvalidParameter {
                name: "fine_step_um",
                value: self.fine_step_um,
                reason: "must be below coarse_step_um",
            });
        }
        if self.optics == ToolOptics::Phase {
            positive("phase_scan_half_width_um", self.phase_scan_half_width_um)?;
        }
        if self.max_moves < 3 {
            return Err(ControlError::InvalidParameter {
                name: "max_moves",
                value: f64::from(self.max_moves),
                reason: "must be at least 3",
            });
        }
        if !(self.return_ratio.is_finite() && (0.0..=1.0).contains(&self.return_ratio)) {
            return Err(ControlError::InvalidParameter {
                name: "return_ratio",
                value: self.return_ratio,
                reason: "must lie in [0, 1]",
            });
        }
        Ok(())
    }
}

/// Where the search is.
#[derive(Clone, Debug, PartialEq)]
enum Stage {
    /// Waiting for the score at a coarse probe (or the start).
    Coarse { direction: f64 },
    /// Waiting for the score at a fine probe around the coarse estimate.
    Fine { centre_um: f64 },
    /// Phase object: scanning around the envelope estimate.
    Scan {
        centre_um: f64,
        /// The side scanned (and extended) first: towards the envelope's centre.
        first_side: f64,
        low_um: f64,
        high_um: f64,
    },
    /// Waiting for the score at the final estimate; `checked` skips the return check.
    Final { checked: bool, reason: StopReason },
}

/// The bracket-and-fit search (see the module docs).
#[derive(Clone, Debug)]
pub struct BracketFitSearch {
    params: BracketFitParams,
    ledger: Ledger,
    stage: Stage,
    /// Samples of the bracketing stage (the first ones told).
    coarse_count: usize,
    /// Phase object: the scan's planned heights, popped from the back.
    queue: Vec<f64>,
    /// Scratch for sorted samples.
    sorted: Vec<FocusSample>,
    scratch_scores: Vec<f64>,
}

/// A dip counts as resolved when its neighbours lie within this many fine steps.
const RESOLVED_DIP_STEPS: f64 = 1.5;
/// Phase scan: an end counts as tail below this fraction of the best score.
const TAIL_RATIO: f64 = 0.25;
/// Phase scan: an end is in the tail when this many end samples are.
const TAIL_SAMPLES: usize = 3;
/// Phase scan: extended at most this many half-widths from its centre.
const EXTEND_HALF_WIDTHS: f64 = 2.0;
/// The halo peaks of a resolved dip are looked for within this many coarse steps of it.
const PEAK_REACH_COARSE_STEPS: f64 = 1.2;

/// Heights closer than this fraction of the fine step count as the same sample.
const SAME_HEIGHT_FRACTION: f64 = 0.25;

impl BracketFitSearch {
    /// A search starting at `start_z_um` (where the first told score is measured), which must
    /// lie in the search range.
    pub fn new(params: BracketFitParams, start_z_um: f64) -> Result<Self, ControlError> {
        params.validate()?;
        finite("start_z_um", start_z_um)?;
        if !(params.z_min_um..=params.z_max_um).contains(&start_z_um) {
            return Err(ControlError::StartOutsideRange {
                z_um: start_z_um,
                min_um: params.z_min_um,
                max_um: params.z_max_um,
            });
        }
        let capacity = params.max_moves as usize + 1;
        Ok(Self {
            params,
            ledger: Ledger::new("bracket-fit search", start_z_um, capacity),
            stage: Stage::Coarse {
                direction: params.first_direction.sign(),
            },
            coarse_count: 0,
            queue: Vec::new(),
            sorted: Vec::with_capacity(capacity),
            scratch_scores: Vec::with_capacity(capacity),
        })
    }

    fn clamp(&self, z_um: f64) -> f64 {
        z_um.clamp(self.params.z_min_um, self.params.z_max_um)
    }

    fn same_height(&self, a: f64, b: f64) -> bool {
        (a - b).abs() <= SAME_HEIGHT_FRACTION * self.params.fine_step_um
    }

    fn sampled(&self, z_um: f64) -> bool {
        self.ledger.samples.iter().any(|s| self.same_height(s.z_um, z_um))
    }

    /// Fills `self.sorted` with the samples (all, or the coarse ones) in `[low, high]`, by height.
    fn sort_samples(&mut self, coarse_only: bool, low_um: f64, high_um: f64) {
        let count = if coarse_only {
            self.coarse_count
        } else {
            self.ledger.samples.len()
        };
        self.sorted.clear();
        self.sorted.extend(
            self.ledger.samples[..count]
                .iter()
                .filter(|s| (low_um..=high_um).contains(&s.z_um)),
        );
        self.sorted.sort_by(|a, b| a.z_um.total_cmp(&b.z_um));
    }

    /// Index in `self.sorted` of the highest score.
    fn sorted_best(&self) -> Option<usize> {
        (0..self.sorted.len()).fold(None, |best, i| match best {
            Some(b) if self.sorted[b].score >= self.sorted[i].score => Some(b),
            _ => Some(i),
        })
    }

    /// The vertex of the log-parabola through sorted sample `i` and its neighbours, clamped
    /// between them; the sample itself at an end or when the fit is not a peak.
    fn peak_around(&self, i: usize) -> f64 {
        let z = self.sorted[i].z_um;
        if i == 0 || i + 1 >= self.sorted.len() {
            return z;
        }
        let pts: [(f64, f64); 3] = std::array::from_fn(|k| {
            (
                self.sorted[i + k - 1].z_um,
                log_score(self.sorted[i + k - 1].score),
            )
        });
        parabola_vertex(&pts, true).map_or(z, |v| v.clamp(pts[0].0, pts[2].0))
    }

    /// The trough of the parabola through sorted sample `i` and its neighbours (linear scores).
    fn trough_around(&self, i: usize) -> f64 {
        let z = self.sorted[i].z_um;
        if i == 0 || i + 1 >= self.sorted.len() {
            return z;
        }
        let pts: [(f64, f64); 3] =
            std::array::from_fn(|k| (self.sorted[i + k - 1].z_um, self.sorted[i + k - 1].score));
        parabola_vertex(&pts, false).map_or(z, |v| v.clamp(pts[0].0, pts[2].0))
    }

    /// Phase object: the dip among the sorted samples, if the two-peak shape is there.
    fn sorted_dip(&mut self) -> Option<usize> {
        self.scratch_scores.clear();
        self.scratch_scores.extend(self.sorted.iter().map(|s| s.score));
        find_dip(&self.scratch_scores, DipParams::default()).map(|d| d.index)
    }

    /// Phase object: a dip resolved among the sorted samples — a local minimum whose two
    /// neighbours lie within [`RESOLVED_DIP_STEPS`] fine steps, below `depth_ratio` of the
    /// highest sample on each side within a coarse step (each at least `partner_ratio` of the
    /// highest overall). The deepest such dip, if any.
    fn resolved_dip(&self) -> Option<usize> {
        let n = self.sorted.len();
        let reach = RESOLVED_DIP_STEPS * self.params.fine_step_um;
        let peak_reach = PEAK_REACH_COARSE_STEPS * self.params.coarse_step_um;
        let top = self
            .sorted
            .iter()
            .map(|s| s.score)
            .fold(f64::NEG_INFINITY, f64::max);
        let dip = DipParams::default();
        let mut best: Option<(f64, usize)> = None;
        for i in 1..n.saturating_sub(1) {
            let (left, mid, right) = (self.sorted[i - 1], self.sorted[i], self.sorted[i + 1]);
            let local_min = mid.score <= left.score && mid.score <= right.score;
            if !local_min || mid.z_um - left.z_um > reach || right.z_um - mid.z_um > reach {
                continue;
            }
            let side_max = |range: &[FocusSample]| {
                range
                    .iter()
                    .filter(|s| (s.z_um - mid.z_um).abs() <= peak_reach)
                    .map(|s| s.score)
                    .fold(f64::NEG_INFINITY, f64::max)
            };
            let lower_peak = side_max(&self.sorted[..i]).min(side_max(&self.sorted[i + 1..]));
            if lower_peak >= dip.partner_ratio * top && mid.score < dip.depth_ratio * lower_peak {
                let depth = mid.score / lower_peak;
                if best.is_none_or(|(d, _)| depth < d) {
                    best = Some((depth, i));
                }
            }
        }
        best.map(|(_, i)| i)
    }

    /// The best estimate of focus from every sample so far (used when moves run out).
    fn estimate(&mut self) -> f64 {
        self.sort_samples(false, f64::NEG_INFINITY, f64::INFINITY);
        if self.params.optics == ToolOptics::Phase {
            if let Some(i) = self.sorted_dip() {
                return self.trough_around(i);
            }
        }
        self.sorted_best()
            .map_or(self.ledger.z_um, |i| self.peak_around(i))
    }

    /// Issues a move, unless only one is left: then the move goes to the best estimate.
    fn go(&mut self, z_um: f64) -> FocusStep {
        let left = self.params.max_moves.saturating_sub(self.ledger.cost.moves);
        if left <= 1 && !matches!(self.stage, Stage::Final { .. }) {
            let estimate = self.estimate();
            self.stage = Stage::Final {
                checked: true,
                reason: StopReason::MoveLimit,
            };
            if self.same_height(estimate, self.ledger.z_um) {
                return self.ledger.finish(StopReason::MoveLimit);
            }
            return self.ledger.move_to(estimate);
        }
        self.ledger.move_to(z_um)
    }

    /// Bracketing: the next coarse probe, or `None` once the peak is bracketed.
    fn next_coarse(&mut self, direction: f64) -> Option<(f64, f64)> {
        self.sort_samples(true, f64::NEG_INFINITY, f64::INFINITY);
        let best = self.sorted_best()?;
        let n = self.sorted.len();
        let eps = SAME_HEIGHT_FRACTION * self.params.fine_step_um;
        // A side is closed by a lower sample, or by the end of the range.
        let closed = |count: usize, outermost_z: f64, at_end: bool| {
            let end = if at_end {
                outermost_z >= self.params.z_max_um - eps
            } else {
                outermost_z <= self.params.z_min_um + eps
            };
            end || count > 0
        };
        let below_closed = closed(best, self.sorted[0].z_um, false);
        let above_closed = closed(n - 1 - best, self.sorted[n - 1].z_um, true);
        let side = match (below_closed, above_closed) {
            (true, true) => return None,
            (false, true) => -1.0,
            (true, false) => 1.0,
            (false, false) => direction,
        };
        // Step beyond the outermost sample on that side (the best itself when there is none).
        let from = if side < 0.0 {
            self.sorted[0].z_um
        } else {
            self.sorted[n - 1].z_um
        };
        Some((self.clamp(from + side * self.params.coarse_step_um), side))
    }

    /// The coarse estimate of the peak (or the envelope's peak for a phase object).
    fn coarse_estimate(&mut self) -> f64 {
        self.sort_samples(true, f64::NEG_INFINITY, f64::INFINITY);
        self.sorted_best()
            .map_or(self.ledger.z_um, |i| self.peak_around(i))
    }

    /// Starts the fine stage: around the coarse estimate `centre_um` for an opaque tool; for a
    /// phase object around the best coarse sample `best_um`, towards `centre_um` first.
    fn begin_fine(&mut self, centre_um: f64, best_um: f64) -> FocusStep {
        match self.params.optics {
            ToolOptics::Opaque => {
                self.stage = Stage::Fine { centre_um };
                self.next_fine(centre_um)
            }
            ToolOptics::Phase => {
                // A coarse sample may already sit in the dip between two halo peaks: scan
                // around it; otherwise around the best coarse sample.
                self.sort_samples(true, f64::NEG_INFINITY, f64::INFINITY);
                let best_um = self.sorted_dip().map_or(best_um, |i| self.sorted[i].z_um);
                let half = self.params.phase_scan_half_width_um;
                let f = self.params.fine_step_um;
                let steps = (half / f).round().max(1.0) as i32;
                let reach = f64::from(steps) * f;
                let (low_um, high_um) = (self.clamp(best_um - reach), self.clamp(best_um + reach));
                // The best coarse sample sits on or beside a halo peak, the dip on one side of
                // it: scan outward from it, alternating sides, first towards the coarse
                // estimate (the higher neighbour); the queue is popped from the back.
                let first_side = if centre_um >= best_um { 1.0 } else { -1.0 };
                self.queue.clear();
                for k in 1..=2 * steps {
                    let side = if k % 2 == 1 { first_side } else { -first_side };
                    let z = self.clamp(best_um + side * f64::from((k + 1) / 2) * f);
                    if !self.sampled(z) && !self.queue.iter().any(|&q| self.same_height(q, z)) {
                        self.queue.push(z);
                    }
                }
                let centre_um = best_um;
                self.queue.reverse();
                self.stage = Stage::Scan {
                    centre_um,
                    first_side,
                    low_um,
                    high_um,
                };
                self.next_scan()
            }
        }
    }

    /// Opaque fine stage: probe `centre ± fine`, walk on while the best is at an end, then fit.
    fn next_fine(&mut self, centre_um: f64) -> FocusStep {
        let f = self.params.fine_step_um;
        let probes = [self.clamp(centre_um - f), self.clamp(centre_um + f)];
        let here = self.ledger.z_um;
        let nearer_first = if (probes[0] - here).abs() <= (probes[1] - here).abs() {
            probes
        } else {
            [probes[1], probes[0]]
        };
        if let Some(z) = nearer_first.into_iter().find(|&z| !self.sampled(z)) {
            return self.go(z);
        }
        let reach = self.params.coarse_step_um;
        self.sort_samples(false, centre_um - reach, centre_um + reach);
        let Some(best) = self.sorted_best() else {
            return self.finalize(centre_um);
        };
        let n = self.sorted.len();
        let z_best = self.sorted[best].z_um;
        let beyond = if best == 0 {
            Some(z_best - f)
        } else if best + 1 == n {
            Some(z_best + f)
        } else {
            None
        };
        if let Some(z) = beyond.map(|z| self.clamp(z)).filter(|&z| !self.sampled(z)) {
            // The peak lies beyond the fine samples: follow it (the centre moves with it).
            self.stage = Stage::Fine { centre_um: z_best };
            return self.go(z);
        }
        let target = self.peak_around(best);
        self.finalize(target)
    }

    /// Phase scan: the next planned height, extended towards a rising end, then the dip.
    fn next_scan(&mut self) -> FocusStep {
        // Done early once a dip is resolved.
        self.sort_samples(false, f64::NEG_INFINITY, f64::INFINITY);
        if let Some(i) = self.resolved_dip() {
            let target = self.trough_around(i);
            self.stage = Stage::Final {
                checked: true,
                reason: StopReason::Converged,
            };
            return self.ledger_go_final(target);
        }
        if let Some(z) = self.queue.pop() {
            return self.go(z);
        }
        let Stage::Scan {
            centre_um,
            first_side,
            low_um,
            high_um,
        } = self.stage.clone()
        else {
            return self.finalize(self.ledger.z_um);
        };
        // Unresolved: the dip or its far halo peak may lie beyond the scan. Extend an end whose
        // last TAIL_SAMPLES samples have not all fallen into the tail (the dip is narrower than
        // that), the higher end first, up to EXTEND_HALF_WIDTHS half-widths from the centre.
        let f = self.params.fine_step_um;
        let slack = SAME_HEIGHT_FRACTION * f;
        self.sort_samples(false, low_um - slack, high_um + slack);
        let top = self.ledger.best().map_or(0.0, |b| b.score);
        let limit = EXTEND_HALF_WIDTHS * self.params.phase_scan_half_width_um;
        let n = self.sorted.len();
        let end_max =
            |from: usize, to: usize| self.sorted[from..to].iter().map(|s| s.score).fold(0.0, f64::max);
        let low_end = end_max(0, TAIL_SAMPLES.min(n));
        let high_end = end_max(n.saturating_sub(TAIL_SAMPLES), n);
        let mut sides = [(-1.0, low_end, low_um), (1.0, high_end, high_um)];
        if high_end > low_end || (high_end == low_end && first_side > 0.0) {
            sides.swap(0, 1);
        }
        for (side, end_score, end_um) in sides {
            let next = self.clamp(end_um + side * f);
            if end_score >= TAIL_RATIO * top
                && (next - centre_um).abs() <= limit + slack
                && !self.sampled(next)
            {
                let (low_um, high_um) = if side < 0.0 {
                    (next, high_um)
                } else {
                    (low_um, next)
                };
                self.stage = Stage::Scan {
                    centre_um,
                    first_side,
                    low_um,
                    high_um,
                };
                return self.go(next);
            }
        }
        // Out of scan: an unresolved dip if there is one, else the best peak.
        if let Some(i) = self.sorted_dip() {
            let target = self.trough_around(i);
            self.stage = Stage::Final {
                checked: true,
                reason: StopReason::Converged,
            };
            return self.ledger_go_final(target);
        }
        match self.sorted_best() {
            Some(best) => {
                let target = self.peak_around(best);
                self.finalize(target)
            }
            None => self.finalize(centre_um),
        }
    }

    fn ledger_go_final(&mut self, target: f64) -> FocusStep {
        if self.same_height(target, self.ledger.z_um) {
            return self.ledger.finish(StopReason::Converged);
        }
        self.go(target)
    }

    /// Goes to the final estimate (or stops here when already there).
    fn finalize(&mut self, target: f64) -> FocusStep {
        self.stage = Stage::Final {
            checked: false,
            reason: StopReason::Converged,
        };
        let target = self.clamp(target);
        self.ledger_go_final(target)
    }
}

impl FocusSearch for BracketFitSearch {
    fn name(&self) -> &'static str {
        "bracket_fit"
    }

    fn tell(&mut self, score: f64) -> Result<FocusStep, ControlError> {
        self.ledger.record(score)?;
        if self.ledger.cost.moves >= self.params.max_moves {
            return Ok(self.ledger.finish(StopReason::MoveLimit));
        }
        Ok(match self.stage.clone() {
            Stage::Coarse { direction } => {
                self.coarse_count = self.ledger.samples.len();
                match self.next_coarse(direction) {
                    Some((z, side)) => {
                        self.stage = Stage::Coarse { direction: side };
                        self.go(z)
                    }
                    None => {
                        let centre = self.coarse_estimate();
                        let best = self.ledger.samples[..self.coarse_count]
                            .iter()
                            .fold(None, |b: Option<FocusSample>, s| match b {
                                Some(b) if b.score >= s.score => Some(b),
                                _ => Some(*s),
                            })
                            .map_or(centre, |b| b.z_um);
                        self.begin_fine(centre, best)
                    }
                }
            }
            Stage::Fine { centre_um } => self.next_fine(centre_um),
            Stage::Scan { .. } => self.next_scan(),
            Stage::Final { checked, reason } => {
                let best = self.ledger.best();
                let ratio = self.params.return_ratio;
                match best {
                    Some(b)
                        if !checked
                            && self.params.optics == ToolOptics::Opaque
                            && score < ratio * b.score
                            && !self.same_height(b.z_um, self.ledger.z_um) =>
                    {
                        self.stage = Stage::Final {
                            checked: true,
                            reason,
                        };
                        self.ledger.move_to(b.z_um)
                    }
                    _ => self.ledger.finish(reason),
                }
            }
        })
    }

    fn samples(&self) -> &[FocusSample] {
        &self.ledger.samples
    }

    fn cost(&self) -> MotionCost {
        self.ledger.cost
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::search::FocusOutcome;

    const DOF_UM: f64 = 67.0;

    fn run(search: &mut BracketFitSearch, curve: &dyn Fn(f64) -> f64, start_z_um: f64) -> FocusOutcome {
        let mut z = start_z_um;
        loop {
            match search.tell(curve(z)).unwrap() {
                FocusStep::MoveTo { z_um } => {
                    assert!(
                        (-800.0..=800.0).contains(&z_um),
                        "target {z_um} outside the range"
                    );
                    z = z_um;
                }
                FocusStep::Done(outcome) => {
                    assert_eq!(outcome.z_um, z, "done where the tool is");
                    return outcome;
                }
            }
        }
    }

    fn opaque(start_z_um: f64) -> BracketFitSearch {
        let params = BracketFitParams::for_depth_of_field(DOF_UM, -800.0, 800.0, ToolOptics::Opaque).unwrap();
        BracketFitSearch::new(params, start_z_um).unwrap()
    }

    /// A steel needle's focus curve: a Lorentzian of the blur over a background.
    fn steel(focus_um: f64) -> impl Fn(f64) -> f64 {
        move |z| 50.0 + 5000.0 / (1.0 + ((z - focus_um) / 50.0).powi(2))
    }

    #[test]
    fn finds_an_opaque_peak_from_either_side_in_few_moves() {
        for focus in [-375.0, -120.0, 0.0, 90.0, 375.0, 520.0] {
            let mut search = opaque(0.0);
            let outcome = run(&mut search, &steel(focus), 0.0);
            assert!(
                (outcome.z_um - focus).abs() < DOF_UM / 4.0,
                "focus {focus}: ended at {:.1}",
                outcome.z_um
            );
            assert!(
                outcome.cost.moves <= 8,
                "focus {focus}: {} moves",
                outcome.cost.moves
            );
            assert_eq!(outcome.reason, StopReason::Converged);
            assert_eq!(search.samples().len() as u32, outcome.cost.moves + 1);
            assert!(search.tell(1.0).is_err(), "told after done");
        }
    }

    #[test]
    fn a_peak_beyond_the_range_ends_at_the_range_end() {
        let mut search = opaque(600.0);
        let outcome = run(&mut search, &steel(2000.0), 600.0);
        assert_eq!(outcome.z_um, 800.0);
    }

    #[test]
    fn never_makes_more_than_max_moves() {
        let mut params =
            BracketFitParams::for_depth_of_field(DOF_UM, -800.0, 800.0, ToolOptics::Opaque).unwrap();
        params.max_moves = 4;
        let mut search = BracketFitSearch::new(params, -700.0).unwrap();
        let outcome = run(&mut search, &steel(500.0), -700.0);
        assert!(outcome.cost.moves <= 4, "{outcome:?}");
        assert_eq!(outcome.reason, StopReason::MoveLimit);
        // It went to its best estimate: the highest sample, furthest along.
        assert!(outcome.z_um > -700.0);
    }

    #[test]
    fn takes_the_dip_between_the_halo_peaks_of_a_glass_pipette() {
        // Two halo peaks 1.7 DOF either side of focus, a dip to 5 % at focus, long tails.
        let dof = 1.6;
        let glass = move |focus: f64| {
            move |z: f64| {
                let dz = (z - focus) / dof;
                let envelope = 1.0 / (1.0 + (dz / 3.0).powi(2));
                let dip = 1.0 - 0.95 * (-(dz / 0.6).powi(2)).exp();
                100.0 + 40_000.0 * envelope * dip
            }
        };
        for focus in [-10.0, -6.3, -2.0, 0.7, 4.4, 9.1] {
            let params = BracketFitParams::for_depth_of_field(dof, -20.0, 20.0, ToolOptics::Phase).unwrap();
            let mut search = BracketFitSearch::new(params, 0.0).unwrap();
            let curve = glass(focus);
            let mut z = 0.0;
            let outcome = loop {
                match search.tell(curve(z)).unwrap() {
                    FocusStep::MoveTo { z_um } => z = z_um,
                    FocusStep::Done(outcome) => break outcome,
                }
            };
            assert!(
                (outcome.z_um - focus).abs() < dof / 4.0,
                "focus {focus}: ended at {:.2} after {} moves: {:?}",
                outcome.z_um,
                outcome.cost.moves,
                search
                    .samples()
                    .iter()
                    .map(|s| (format!("{:.2}", s.z_um - focus), s.score.round()))
                    .collect::<Vec<_>>()
            );
            // The opaque search climbs a halo instead.
            let params = BracketFitParams::for_depth_of_field(dof, -20.0, 20.0, ToolOptics::Opaque).unwrap();
            let mut peak = BracketFitSearch::new(params, 0.0).unwrap();
            let mut z = 0.0;
            let halo = loop {
                match peak.tell(curve(z)).unwrap() {
                    FocusStep::MoveTo { z_um } => z = z_um,
                    FocusStep::Done(outcome) => break outcome,
                }
            };
            assert!(
                (halo.z_um - focus).abs() > dof,
                "focus {focus}: opaque ended at {:.2}",
                halo.z_um
            );
        }
    }

    #[test]
    fn rejects_bad_parameters() {
        let good = BracketFitParams::for_depth_of_field(DOF_UM, -800.0, 800.0, ToolOptics::Opaque).unwrap();
        let bad = [
            BracketFitParams {
                z_min_um: 900.0,
                ..good
            },
            BracketFitParams {
                z_max_um: f64::NAN,
                ..good
            },
            BracketFitParams {
                coarse_step_um: 0.0,
                ..good
            },
            BracketFitParams {
                fine_step_um: good.coarse_step_um,
                ..good
            },
            BracketFitParams { max_moves: 2, ..good },
            BracketFitParams {
                return_ratio: 1.5,
                ..good
            },
        ];
        for p in bad {
            assert!(BracketFitSearch::new(p, 0.0).is_err(), "{p:?}");
        }
        assert!(matches!(
            BracketFitSearch::new(good, 1000.0),
            Err(ControlError::StartOutsideRange { .. })
        ));
        assert!(matches!(
            BracketFitSearch::new(
                BracketFitParams {
                    z_min_um: 900.0,
                    ..good
                },
                0.0
            ),
            Err(ControlError::EmptyRange { .. })
        ));
        assert!(BracketFitParams::for_depth_of_field(-1.0, 0.0, 1.0, ToolOptics::Opaque).is_err());
        let mut search = opaque(0.0);
        assert!(matches!(
            search.tell(f64::INFINITY),
            Err(ControlError::NonFiniteScore { .. })
        ));
    }
}
