//! The ask/tell protocol every self-focusing search follows, and what a search costs.
//!
//! A search never touches a device. The caller measures the focus score of the ROI at the
//! tool's current height and [tells](FocusSearch::tell) it; the search answers with the next
//! absolute height to move to, or declares focus. One answer per told score:
//!
//! ```text
//! score at start ─▶ tell ─▶ MoveTo { z_um } ─▶ move, settle, grab, score ─▶ tell ─▶ … ─▶ Done
//! ```

use crate::error::ControlError;

/// One focus score measured at one tool height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FocusSample {
    /// Tool height, µm (the caller's z; up is positive).
    pub z_um: f64,
    /// The focus measure there (larger is sharper for an opaque tool).
    pub score: f64,
}

/// Moves made by a search, to compare strategies: each move costs time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotionCost {
    /// Moves commanded (each followed by a settle and a frame).
    pub moves: u32,
    /// Total distance travelled along z, µm.
    pub travel_um: f64,
}

impl MotionCost {
    /// Time spent, s: travel at `speed_um_per_s` plus `overhead_secs_per_move` for each move
    /// (latency, settling, grabbing and scoring a frame). Fails on a speed that is not a
    /// positive number or a negative overhead.
    pub fn time_secs(&self, speed_um_per_s: f64, overhead_secs_per_move: f64) -> Result<f64, ControlError> {
        crate::error::positive("speed_um_per_s", speed_um_per_s)?;
        crate::error::non_negative("overhead_secs_per_move", overhead_secs_per_move)?;
        Ok(self.travel_um / speed_um_per_s + f64::from(self.moves) * overhead_secs_per_move)
    }
}

/// Why a search stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// Its own criterion was met (the peak or dip was located, or the gain fell below tol).
    Converged,
    /// It ran out of moves and went to its best estimate so far.
    MoveLimit,
    /// It met its own criterion, but on a flat curve: the best score sampled is less than
    /// [`MIN_PEAK_PROMINENCE`] times the lowest, so no focus was seen (the tool far beyond the
    /// range searched, or nothing in the region of interest). The tool is at the estimate.
    NoPeak,
}

/// The least ratio of the best score sampled to the lowest for a search to claim focus. On the
/// simulator a seen focus gives 20 to 110 (any scene, any measure tried), a search far from
/// focus 1.0 to 1.3 (scores of noise).
pub const MIN_PEAK_PROMINENCE: f64 = 2.0;

/// The end of a search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FocusOutcome {
    /// Where the tool is now and the search declares focus, µm.
    pub z_um: f64,
    /// The score measured there.
    pub score: f64,
    /// Moves and travel spent.
    pub cost: MotionCost,
    /// Why it stopped.
    pub reason: StopReason,
}

/// What a search wants after being told a score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FocusStep {
    /// Move the tool to this absolute height (µm, the caller's z), let it settle, measure the
    /// ROI's score there and tell it.
    MoveTo {
        /// The target, µm.
        z_um: f64,
    },
    /// Focus declared; the tool is already at [`FocusOutcome::z_um`] (no move).
    Done(FocusOutcome),
}

/// A self-focusing search driven by told scores (see the module docs).
pub trait FocusSearch {
    /// A short, stable name for logs and reports.
    fn name(&self) -> &'static str;

    /// Tells the score measured at the current height (the start height on the first call,
    /// then the last [`FocusStep::MoveTo`] target); returns what to do next. Fails on a
    /// non-finite score or after [`FocusStep::Done`].
    fn tell(&mut self, score: f64) -> Result<FocusStep, ControlError>;

    /// Every sample told so far, in order.
    fn samples(&self) -> &[FocusSample];

    /// Moves and travel so far.
    fn cost(&self) -> MotionCost;
}

/// Where the tool is and what it has cost: the bookkeeping both searches share.
#[derive(Clone, Debug)]
pub(crate) struct Ledger {
    pub z_um: f64,
    pub samples: Vec<FocusSample>,
    pub cost: MotionCost,
    pub done: bool,
    controller: &'static str,
}

impl Ledger {
    pub fn new(controller: &'static str, start_z_um: f64, capacity: usize) -> Self {
        Self {
            z_um: start_z_um,
            samples: Vec::with_capacity(capacity),
            cost: MotionCost::default(),
            done: false,
            controller,
        }
    }

    /// Checks and records a told score at the current height.
    pub fn record(&mut self, score: f64) -> Result<(), ControlError> {
        if self.done {
            return Err(ControlError::Finished {
                controller: self.controller,
            });
        }
        if !score.is_finite() {
            return Err(ControlError::NonFiniteScore {
                controller: self.controller,
                score,
            });
        }
        self.samples.push(FocusSample {
            z_um: self.z_um,
            score,
        });
        Ok(())
    }

    pub fn move_to(&mut self, z_um: f64) -> FocusStep {
        self.cost.moves += 1;
        self.cost.travel_um += (z_um - self.z_um).abs();
        self.z_um = z_um;
        FocusStep::MoveTo { z_um }
    }

    /// Declares focus at the current height (whose score was the last told).
    pub fn finish(&mut self, reason: StopReason) -> FocusStep {
        self.done = true;
        let (lowest, best) = self
            .samples
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
                (lo.min(s.score), hi.max(s.score))
            });
        let flat = !(best > 0.0 && best >= MIN_PEAK_PROMINENCE * lowest.max(0.0));
        let reason = if reason == StopReason::Converged && flat {
            StopReason::NoPeak
        } else {
            reason
        };
        let score = self.samples.last().map_or(f64::NAN, |s| s.score);
        FocusStep::Done(FocusOutcome {
            z_um: self.z_um,
            score,
            cost: self.cost,
            reason,
        })
    }

    /// The best sample so far (the first of equals).
    pub fn best(&self) -> Option<FocusSample> {
        self.samples
            .iter()
            .copied()
            .fold(None, |best: Option<FocusSample>, s| match best {
                Some(b) if b.score >= s.score => Some(b),
                _ => Some(s),
            })
    }
}
