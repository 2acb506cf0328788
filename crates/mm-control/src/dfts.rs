//! The DFTS variance-maximising self-focus (Table I of the DFTS paper), as published: the
//! baseline the other searches are measured against.
//!
//! Table I reads
//!
//! ```text
//! 1. initialize
//! 2.   Δz := Δσ_hist := tol
//! 3.   σ_hist := variance(H_ROI)
//! 4. loop while Δσ_hist ≥ tol
//! 5.   Δσ_hist := σ_hist − variance(H_ROI)
//! 6.   Δz := Δz · sgn(Δσ_hist)
//! 7.   σ_hist := variance(H_ROI)
//! 8. end loop
//! ```
//!
//! Our reading, line by line:
//! - The move is implicit: each pass of the loop moves the tool by the current `Δz` and then
//!   measures (the text: "adjusting the depth in a gradient ascending manner"). One pass is
//!   one *iteration* of the paper's results, one move here.
//! - Line 2 starts `Δz` and `Δσ` at the same number `tol` only to enter the loop; a step in µm
//!   and a score difference have different units, so they are separate parameters here
//!   ([`DftsParams::step_um`], [`DftsParams::tol`]). The first move is `+step_um` (up): the
//!   algorithm has no notion of which side focus is on.
//! - Line 5 as printed, `old − new`, is positive on a *decrease*, and line 6 would then keep
//!   going downhill: that minimises σ, the opposite of the stated objective ("maximize σ_hist
//!   … gradient ascending"). We read it as the gain `Δσ = new − old`, so line 6 keeps the step
//!   after a gain and reverses it after a loss.
//! - Line 4, with a signed gain, would end the loop at the first loss, and line 6's reversal
//!   would never be used. The reading that keeps every line alive compares the *size* of the
//!   change, `|Δσ| ≥ tol` ([`DftsLoop::ChangeAtLeastTol`], the default): a loss larger than
//!   `tol` reverses the step and goes on, any change smaller than `tol` stops. The literal
//!   signed test is kept as [`DftsLoop::GainAtLeastTol`].
//! - The tool stays where the loop ends (no return to the best height seen), and `tol` is an
//!   absolute score difference, as printed.
//!
//! Weaknesses kept on purpose: the fixed step sets both the speed and the resolution; on the
//! flat tails of a focus curve a step changes the score by less than `tol` and the search stops
//! far from focus; near the peak the |Δσ| reading can step back and forth across it (bounded
//! here by [`DftsParams::max_iterations`]); the signed reading stops one step past the peak,
//! and immediately when the first step goes the wrong way.

use crate::error::{positive, ControlError};
use crate::search::{FocusSample, FocusSearch, FocusStep, Ledger, MotionCost, StopReason};

/// How line 4's loop test is read (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DftsLoop {
    /// Go on while the score changed by at least `tol` either way (`|Δσ| ≥ tol`).
    ChangeAtLeastTol,
    /// Go on while the score rose by at least `tol` (`Δσ ≥ tol`, the literal test).
    GainAtLeastTol,
}

/// Parameters of [`DftsSearch`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DftsParams {
    /// The fixed step Δz, µm (> 0). The first move is up by this.
    pub step_um: f64,
    /// Stop when the score changes by less than this (score units, > 0).
    pub tol: f64,
    /// Moves after which the search stops wherever it is (≥ 1).
    pub max_iterations: u32,
    /// How the loop test is read.
    pub loop_test: DftsLoop,
}

impl DftsParams {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), ControlError> {
        positive("step_um", self.step_um)?;
        positive("tol", self.tol)?;
        if self.max_iterations == 0 {
            return Err(ControlError::InvalidParameter {
                name: "max_iterations",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        Ok(())
    }
}

/// The DFTS Table I search: fixed steps, reversed on a loss, stopped when the change falls
/// below `tol` (see the module docs for the exact reading).
#[derive(Clone, Debug)]
pub struct DftsSearch {
    params: DftsParams,
    ledger: Ledger,
    /// Δz, signed, µm.
    step_um: f64,
    /// σ_hist at the current height (None before the first score).
    last_score: Option<f64>,
}

impl DftsSearch {
    /// A search starting at `start_z_um` (where the first told score is measured).
    pub fn new(params: DftsParams, start_z_um: f64) -> Result<Self, ControlError> {
        params.validate()?;
        crate::error::finite("start_z_um", start_z_um)?;
        Ok(Self {
            params,
            ledger: Ledger::new("dfts search", start_z_um, params.max_iterations as usize + 1),
            step_um: params.step_um,
            last_score: None,
        })
    }
}

impl FocusSearch for DftsSearch {
    fn name(&self) -> &'static str {
        "dfts"
    }

    fn tell(&mut self, score: f64) -> Result<FocusStep, ControlError> {
        self.ledger.record(score)?;
        let Some(previous) = self.last_score.replace(score) else {
            // Lines 2–3: σ measured at the start, Δσ := tol enters the loop.
            let target = self.ledger.z_um + self.step_um;
            return Ok(self.ledger.move_to(target));
        };
        // Line 5 (read as the gain) and line 6; sgn(0) = 0 stops the steps, as printed.
        let gain = score - previous;
        self.step_um *= if gain > 0.0 {
            1.0
        } else if gain < 0.0 {
            -1.0
        } else {
            0.0
        };
        let go_on = match self.params.loop_test {
            DftsLoop::ChangeAtLeastTol => gain.abs() >= self.params.tol,
            DftsLoop::GainAtLeastTol => gain >= self.params.tol,
        };
        if !go_on {
            return Ok(self.ledger.finish(StopReason::Converged));
        }
        if self.ledger.cost.moves >= self.params.max_iterations {
            return Ok(self.ledger.finish(StopReason::MoveLimit));
        }
        let target = self.ledger.z_um + self.step_um;
        Ok(self.ledger.move_to(target))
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

    fn run(search: &mut DftsSearch, curve: impl Fn(f64) -> f64, start_z_um: f64) -> crate::FocusOutcome {
        let mut z = start_z_um;
        loop {
            match search.tell(curve(z)).unwrap() {
                FocusStep::MoveTo { z_um } => z = z_um,
                FocusStep::Done(outcome) => return outcome,
            }
        }
    }

    fn params(loop_test: DftsLoop) -> DftsParams {
        DftsParams {
            step_um: 10.0,
            tol: 0.05,
            max_iterations: 100,
            loop_test,
        }
    }

    /// A Gaussian focus curve peaking at 0, 1 high, σ = 40 µm.
    fn curve(z: f64) -> f64 {
        (-z * z / (2.0 * 40.0 * 40.0)).exp()
    }

    #[test]
    fn climbs_from_below_and_stops_where_the_gain_is_small() {
        for loop_test in [DftsLoop::ChangeAtLeastTol, DftsLoop::GainAtLeastTol] {
            let mut search = DftsSearch::new(params(loop_test), -60.0).unwrap();
            let outcome = run(&mut search, curve, -60.0);
            // Gains per 10 µm step fall below 0.05 within ~10 µm of the peak.
            assert!(
                outcome.z_um.abs() <= 20.0,
                "{loop_test:?}: ended at {}",
                outcome.z_um
            );
            assert_eq!(outcome.reason, StopReason::Converged);
            assert_eq!(search.samples().len() as u32, outcome.cost.moves + 1);
        }
    }

    #[test]
    fn from_above_the_literal_test_stops_after_one_wrong_step() {
        let mut literal = DftsSearch::new(params(DftsLoop::GainAtLeastTol), 60.0).unwrap();
        let outcome = run(&mut literal, curve, 60.0);
        assert_eq!((outcome.z_um, outcome.cost.moves), (70.0, 1));
        // The |Δσ| reading reverses and climbs.
        let mut change = DftsSearch::new(params(DftsLoop::ChangeAtLeastTol), 60.0).unwrap();
        let outcome = run(&mut change, curve, 60.0);
        assert!(outcome.z_um.abs() <= 20.0, "ended at {}", outcome.z_um);
    }

    #[test]
    fn stops_early_on_a_flat_tail() {
        // 300 µm out the Gaussian changes by < tol per step: the search gives up at once.
        let mut search = DftsSearch::new(params(DftsLoop::ChangeAtLeastTol), -300.0).unwrap();
        let outcome = run(&mut search, curve, -300.0);
        assert_eq!(outcome.cost.moves, 1);
        assert_eq!(outcome.z_um, -290.0);
    }

    #[test]
    fn oscillation_is_bounded_by_max_iterations() {
        // A sharp peak between grid points: |Δσ| stays large, the search steps back and forth.
        let spike = |z: f64| 1.0 / (1.0 + ((z - 3.0) / 2.0).powi(2));
        let p = DftsParams {
            max_iterations: 12,
            tol: 0.001,
            ..params(DftsLoop::ChangeAtLeastTol)
        };
        let mut search = DftsSearch::new(p, -30.0).unwrap();
        let outcome = run(&mut search, spike, -30.0);
        assert_eq!(outcome.reason, StopReason::MoveLimit);
        assert_eq!(outcome.cost.moves, 12);
        assert!(search.tell(1.0).is_err(), "told after done");
    }

    #[test]
    fn rejects_bad_parameters_and_scores() {
        for (step_um, tol) in [
            (0.0, 1.0),
            (-1.0, 1.0),
            (f64::NAN, 1.0),
            (1.0, 0.0),
            (1.0, f64::INFINITY),
        ] {
            let p = DftsParams {
                step_um,
                tol,
                ..params(DftsLoop::ChangeAtLeastTol)
            };
            assert!(DftsSearch::new(p, 0.0).is_err(), "{step_um} {tol}");
        }
        let mut search = DftsSearch::new(params(DftsLoop::ChangeAtLeastTol), 0.0).unwrap();
        assert!(matches!(
            search.tell(f64::NAN),
            Err(ControlError::NonFiniteScore { .. })
        ));
    }
}
