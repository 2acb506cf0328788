//! Score-based depth compensation (DFTS §III-D, after its reference 15): while the tip moves in the plane,
//! nudge z to keep the tracked template's NCC score at its maximum.
//!
//! The template was cut in focus, so its match score falls as the tip drifts out of the focal
//! plane (an in-plane path over a tilted stage, a slide that is not flat, a thermal drift). The
//! controller runs concurrently with the motion and compares *means* of `average_ticks` scores
//! (the NCC of a moving tip varies by a few thousandths from frame to frame — on the DFTS 5x rig
//! as much as a depth of field of defocus changes it near focus), with a deadband:
//!
//! - **Holding**: no z motion. When the score falls more than `deadband` below the reference
//!   (the score at the hold's start, raised whenever the score rises), correct:
//! - [`DepthMethod::Step`], DFTS's rule (Table I on `w_ncc` instead of σ_hist): nudge z by
//!   `step_um` in the last direction that helped; after `settle_ticks` frames compare with the
//!   score before the nudge: a gain keeps the direction and nudges again, a loss reverses it
//!   (`Δz := Δz·sgn(Δσ)`: back, then beyond), a change within the deadband holds. Successive
//!   comparisons are taken at different points of the in-plane path, so the path's own effect
//!   on the score (the background under the template) can masquerade as a gain.
//! - [`DepthMethod::Dither`]: visit `centre ± amplitude_um` back to back and compare the two;
//!   move the centre by `step_um` towards the better side and dither again, until the two sides
//!   agree within the deadband; then return to the centre and hold. Both sides are seen at
//!   nearly the same point of the path. On the simulator it does no better than the step
//!   rule (`tests/depth_compensation_sim.rs`), and it keeps the tool `amplitude_um` off focus
//!   while it corrects.
//!
//! Below `min_score` the match is not trusted (occlusion, a lost track): the controller holds
//! and waits. The correction is bounded by `max_offset_um` either way.
//!
//! Nudges are *relative* z moves (µm, + is up), to be added to whatever z the in-plane motion
//! commands; [`DepthCompensator::offset_um`] is their sum. One [`DepthCompensator::tell`] per
//! tracked frame.

use crate::error::{non_negative, positive, ControlError};

/// How a fall of the score is corrected (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DepthMethod {
    /// DFTS's rule: step, compare with before, reverse on a loss.
    Step,
    /// Dither `± amplitude_um` (> 0) around the centre and step the centre towards the better
    /// side.
    Dither {
        /// Half the dither's swing, µm.
        amplitude_um: f64,
    },
}

/// Parameters of [`DepthCompensator`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthCompensationParams {
    /// How a fall of the score is corrected.
    pub method: DepthMethod,
    /// Size of one correction, µm (> 0): a fraction of the depth of field.
    pub step_um: f64,
    /// Score changes up to this are noise (≥ 0, NCC units, between means).
    pub deadband: f64,
    /// Scores skipped after a nudge (frames in flight, latency).
    pub settle_ticks: u32,
    /// Scores averaged into each compared value (≥ 1).
    pub average_ticks: u32,
    /// Largest correction either way, µm (> 0).
    pub max_offset_um: f64,
    /// Scores below this are not trusted: hold (NCC, in [−1, 1]).
    pub min_score: f64,
}

impl DepthCompensationParams {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), ControlError> {
        if let DepthMethod::Dither { amplitude_um } = self.method {
            positive("amplitude_um", amplitude_um)?;
        }
        positive("step_um", self.step_um)?;
        non_negative("deadband", self.deadband)?;
        positive("max_offset_um", self.max_offset_um)?;
        if self.average_ticks == 0 {
            return Err(ControlError::InvalidParameter {
                name: "average_ticks",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        if !(self.min_score.is_finite() && (-1.0..=1.0).contains(&self.min_score)) {
            return Err(ControlError::InvalidParameter {
                name: "min_score",
                value: self.min_score,
                reason: "must lie in [-1, 1]",
            });
        }
        Ok(())
    }
}

/// What the compensator is doing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DepthState {
    /// Averaging the first scores (or the first after a correction or an untrusted stretch).
    Starting,
    /// No z motion; `reference` is the score to keep.
    Holding {
        /// The mean score at the hold's start (raised when the score rises).
        reference: f64,
    },
    /// [`DepthMethod::Step`]: a nudge was made; the next mean is compared with `before`.
    Probing {
        /// The mean score before the last nudge.
        before: f64,
    },
    /// [`DepthMethod::Dither`]: at the centre + amplitude.
    DitherHigh,
    /// [`DepthMethod::Dither`]: at the centre − amplitude, `high` measured.
    DitherLow {
        /// The mean score at the centre + amplitude.
        high: f64,
    },
    /// The score is below `min_score`: the match is not trusted.
    Untrusted,
}

/// The score-based depth compensator (see the module docs).
#[derive(Clone, Debug)]
pub struct DepthCompensator {
    params: DepthCompensationParams,
    state: DepthState,
    /// Sum and count of the scores averaged so far.
    block_sum: f64,
    block_len: u32,
    /// Scores still to skip after the last nudge.
    settle_left: u32,
    /// +1 or −1: the direction of the last correction that helped (up at first).
    direction: f64,
    /// Where the tool is, relative to the start, µm.
    offset_um: f64,
    /// Dither: the centre, relative to the start, µm.
    centre_um: f64,
}

impl DepthCompensator {
    /// A compensator that starts by averaging a reference.
    pub fn new(params: DepthCompensationParams) -> Result<Self, ControlError> {
        params.validate()?;
        Ok(Self {
            params,
            state: DepthState::Starting,
            block_sum: 0.0,
            block_len: 0,
            settle_left: 0,
            direction: 1.0,
            offset_um: 0.0,
            centre_um: 0.0,
        })
    }

    /// Tells this frame's NCC score; returns the z nudge to make now, µm (0.0 for none).
    /// Fails on a non-finite score.
    pub fn tell(&mut self, score: f64) -> Result<f64, ControlError> {
        if !score.is_finite() {
            return Err(ControlError::NonFiniteScore {
                controller: "depth compensator",
                score,
            });
        }
        let p = self.params;
        if score < p.min_score {
            if self.state != DepthState::Untrusted {
                // Back to the centre of any dither, then wait.
                self.state = DepthState::Untrusted;
                self.block_sum = 0.0;
                self.block_len = 0;
                return Ok(self.go_to(self.centre_um));
            }
            return Ok(0.0);
        }
        if self.state == DepthState::Untrusted {
            self.state = DepthState::Starting;
        }
        if self.settle_left > 0 {
            // The last nudge is still reaching the image: this score is not compared.
            self.settle_left -= 1;
            return Ok(0.0);
        }
        self.block_sum += score;
        self.block_len += 1;
        if self.block_len < p.average_ticks {
            return Ok(0.0);
        }
        let mean = self.block_sum / f64::from(self.block_len);
        self.block_sum = 0.0;
        self.block_len = 0;
        let (next, target) = match (self.state, p.method) {
            (DepthState::Starting | DepthState::Untrusted, _) => {
                (DepthState::Holding { reference: mean }, None)
            }
            (DepthState::Holding { reference }, method) if mean < reference - p.deadband => match method {
                DepthMethod::Step => (
                    DepthState::Probing { before: mean },
                    Some(self.centre_um + self.direction * p.step_um),
                ),
                DepthMethod::Dither { amplitude_um } => {
                    (DepthState::DitherHigh, Some(self.centre_um + amplitude_um))
                }
            },
            (DepthState::Holding { reference }, _) => (
                DepthState::Holding {
                    reference: reference.max(mean),
                },
                None,
            ),
            (DepthState::Probing { before }, _) => {
                let gain = mean - before;
                if gain.abs() <= p.deadband {
                    (DepthState::Holding { reference: mean }, None)
                } else {
                    if gain < 0.0 {
                        self.direction = -self.direction;
                    }
                    (
                        DepthState::Probing { before: mean },
                        Some(self.centre_um + self.direction * p.step_um),
                    )
                }
            }
            (DepthState::DitherHigh, DepthMethod::Dither { amplitude_um }) => (
                DepthState::DitherLow { high: mean },
                Some(self.centre_um - amplitude_um),
            ),
            (DepthState::DitherLow { high }, DepthMethod::Dither { amplitude_um }) => {
                let gradient = high - mean;
                if gradient.abs() <= p.deadband {
                    (DepthState::Starting, Some(self.centre_um))
                } else {
                    self.direction = gradient.signum();
                    let centre = self.bounded(self.centre_um + self.direction * p.step_um);
                    self.centre_um = centre;
                    (DepthState::DitherHigh, Some(centre + amplitude_um))
                }
            }
            // Dither states never arise with the step method.
            (DepthState::DitherHigh | DepthState::DitherLow { .. }, DepthMethod::Step) => {
                (DepthState::Starting, None)
            }
        };
        self.state = next;
        Ok(match target {
            Some(z) => {
                if p.method == DepthMethod::Step {
                    self.centre_um = self.bounded(z);
                }
                let nudge = self.go_to(z);
                if nudge == 0.0 && matches!(next, DepthState::Probing { .. }) {
                    // At the bound: nothing more to try this way.
                    self.state = DepthState::Holding { reference: mean };
                }
                nudge
            }
            None => 0.0,
        })
    }

    fn bounded(&self, offset_um: f64) -> f64 {
        offset_um.clamp(-self.params.max_offset_um, self.params.max_offset_um)
    }

    /// Moves the tool to `offset_um` (bounded); returns the nudge and starts the settling.
    fn go_to(&mut self, offset_um: f64) -> f64 {
        let target = self.bounded(offset_um);
        let nudge = target - self.offset_um;
        self.offset_um = target;
        if nudge != 0.0 {
            self.settle_left = self.params.settle_ticks;
        }
        nudge
    }

    /// The summed correction so far (where the tool is, relative to the start), µm.
    pub fn offset_um(&self) -> f64 {
        self.offset_um
    }

    /// The current state.
    pub fn state(&self) -> DepthState {
        self.state
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    fn params(method: DepthMethod) -> DepthCompensationParams {
        DepthCompensationParams {
            method,
            step_um: 5.0,
            deadband: 0.004,
            settle_ticks: 1,
            average_ticks: 1,
            max_offset_um: 200.0,
            min_score: 0.3,
        }
    }

    const STEP: DepthMethod = DepthMethod::Step;
    const DITHER: DepthMethod = DepthMethod::Dither { amplitude_um: 6.0 };

    /// NCC of a template cut in focus against the tip `dz` µm out of focus: 0.97 at focus,
    /// falling over ≈ 40 µm, with a deterministic ±0.002 ripple standing for noise.
    fn ncc(dz: f64, tick: u32) -> f64 {
        let ripple = 0.002 * (f64::from(tick) * 2.399).sin();
        0.97 * (-(dz / 40.0).powi(2)).exp() + ripple
    }

    /// Runs `ticks` frames while the focal plane drifts by `drift(tick)` µm; returns the error
    /// |tip − focal plane| at every tick.
    fn follow(p: DepthCompensationParams, drift: impl Fn(u32) -> f64, ticks: u32) -> Vec<f64> {
        let mut c = DepthCompensator::new(p).unwrap();
        let mut z = 0.0;
        (0..ticks)
            .map(|t| {
                let dz = z - drift(t);
                z += c.tell(ncc(dz, t)).unwrap();
                assert_eq!(z, c.offset_um());
                dz.abs()
            })
            .collect()
    }

    fn stats(errors: &[f64], from: usize) -> (f64, f64) {
        let e = &errors[from..];
        (
            e.iter().copied().fold(0.0, f64::max),
            e.iter().sum::<f64>() / e.len() as f64,
        )
    }

    #[test]
    fn both_methods_follow_a_linear_drift_of_the_focal_plane() {
        // 0.3 µm a frame: 90 µm (1.3 DOF of the 5x rig) over 300 frames.
        for (method, worst_bound, mean_bound) in [(STEP, 12.0, 4.0), (DITHER, 16.0, 8.0)] {
            let errors = follow(params(method), |t| 0.3 * f64::from(t), 300);
            let (worst, mean) = stats(&errors, 0);
            eprintln!("{method:?}, linear drift: worst {worst:.1} µm, mean {mean:.1} µm");
            assert!(
                worst <= worst_bound && mean <= mean_bound,
                "{method:?}: worst {worst:.1}, mean {mean:.1}"
            );
        }
    }

    #[test]
    fn both_methods_follow_a_drift_that_turns_back() {
        let drift = |t: u32| 60.0 * (f64::from(t) / 80.0).sin();
        for method in [STEP, DITHER] {
            let (worst, mean) = stats(&follow(params(method), drift, 400), 20);
            eprintln!("{method:?}, sine drift: worst {worst:.1} µm after 20 frames, mean {mean:.1} µm");
            assert!(worst <= 20.0, "{method:?}: worst {worst:.1} µm");
        }
    }

    #[test]
    fn holds_still_in_focus_when_only_noise_changes_the_score() {
        for method in [STEP, DITHER] {
            let mut c = DepthCompensator::new(params(method)).unwrap();
            for t in 0..200 {
                assert_eq!(c.tell(ncc(0.0, t)).unwrap(), 0.0, "{method:?}, tick {t}");
            }
            assert!(matches!(c.state(), DepthState::Holding { .. }));
        }
    }

    #[test]
    fn holds_on_untrusted_scores_and_bounds_the_offset() {
        for method in [STEP, DITHER] {
            let mut c = DepthCompensator::new(DepthCompensationParams {
                max_offset_um: 12.0,
                ..params(method)
            })
            .unwrap();
            assert_eq!(c.tell(0.1).unwrap(), 0.0);
            assert_eq!(c.state(), DepthState::Untrusted);
            // In focus, then the focal plane jumps 30 µm up: the corrections go up and stop at
            // the bound.
            let mut z = 0.0;
            c.tell(ncc(0.0, 0)).unwrap();
            for t in 1..60 {
                z += c.tell(ncc(z - 30.0, t)).unwrap();
            }
            assert!((6.0 - 1e-9..=12.0 + 1e-9).contains(&z), "{method:?}: {z}");
        }
        let mut c = DepthCompensator::new(params(STEP)).unwrap();
        assert!(c.tell(f64::NAN).is_err());
        for bad in [
            DepthCompensationParams {
                step_um: 0.0,
                ..params(STEP)
            },
            DepthCompensationParams {
                deadband: f64::NAN,
                ..params(STEP)
            },
            DepthCompensationParams {
                min_score: 2.0,
                ..params(STEP)
            },
            DepthCompensationParams {
                average_ticks: 0,
                ..params(STEP)
            },
            params(DepthMethod::Dither { amplitude_um: -1.0 }),
        ] {
            assert!(DepthCompensator::new(bad).is_err(), "{bad:?}");
        }
    }
}
