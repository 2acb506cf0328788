//! The page's safety rules, kept free of I/O: the software stop's latch as a state machine, and
//! which manual moves must be confirmed first.
//!
//! ## Stop
//! STOP ALL MOTION (software) never asks for a confirmation and works in every state; it trips
//! the rig's [`StopLatch`], which ends a running workflow within one frame through its safe exit
//! and refuses every later move. Only a deliberate reset releases it: confirmed in a dialog,
//! with no run still ending and the tool at rest ([`Safety::reset`]). This is not a
//! safety-rated emergency stop: the rig's own e-stop stays the safety function
//! (docs/reference/ui-and-interop.md A.6).
//!
//! ## Confirmations
//! A manual move is carried out at once when it is small and stays where the calibration holds
//! and above the tool's floor; otherwise the page shows a preview and asks first
//! ([`move_concerns`]).

use mm_core::{Affine2, Point2, Point3, Px, Um};
use mm_workflow::StopLatch;
use serde::Serialize;

/// A manual move farther than this from where the tool is asks for a confirmation, µm.
pub const FAR_MOVE_UM: f64 = 25.0;

/// The stop's state as the page shows it (in words as well as colour).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum StopState {
    /// Motion is allowed.
    Armed,
    /// STOPPED (latched): nothing moves until a deliberate reset.
    Latched {
        /// Who stopped it, and how.
        reason: String,
    },
}

/// Why a reset of the stop was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ResetRefused {
    /// The reset was not confirmed.
    #[error("a reset must be confirmed (the page asks first)")]
    NotConfirmed,
    /// The stop is not latched.
    #[error("the stop is not latched")]
    NotLatched,
    /// A run is still going through its safe exit.
    #[error("the run is still ending (stop, lift); reset once it has ended")]
    RunEnding,
    /// The tool still moves.
    #[error("the tool still moves; reset once it is at rest")]
    StillMoving,
}

/// The stop latch with the page's rules around it.
#[derive(Clone, Debug)]
pub struct Safety {
    latch: StopLatch,
}

impl Safety {
    /// Around the rig's latch.
    pub fn new(latch: StopLatch) -> Self {
        Self { latch }
    }

    /// The latch (the worker and the run see the same one).
    pub fn latch(&self) -> &StopLatch {
        &self.latch
    }

    /// STOP: trips the latch (from any state; the first reason is kept). Returns whether it
    /// was armed before.
    pub fn stop(&self, reason: &str) -> bool {
        let was_armed = !self.latch.is_tripped();
        self.latch.trip(reason);
        was_armed
    }

    /// The state now.
    pub fn state(&self) -> StopState {
        if self.latch.is_tripped() {
            StopState::Latched {
                reason: self.latch.reason().unwrap_or_else(|| "stopped".into()),
            }
        } else {
            StopState::Armed
        }
    }

    /// Whether a move may start now.
    pub fn check_motion(&self) -> Result<(), String> {
        match self.state() {
            StopState::Armed => Ok(()),
            StopState::Latched { reason } => Err(format!(
                "STOPPED (latched: {reason}): nothing moves until the stop is reset"
            )),
        }
    }

    /// Releases the latch: only when confirmed, with no run ending and the tool at rest.
    pub fn reset(&self, confirmed: bool, run_active: bool, moving: bool) -> Result<(), ResetRefused> {
        if !self.latch.is_tripped() {
            return Err(ResetRefused::NotLatched);
        }
        if !confirmed {
            return Err(ResetRefused::NotConfirmed);
        }
        if run_active {
            return Err(ResetRefused::RunEnding);
        }
        if moving {
            return Err(ResetRefused::StillMoving);
        }
        self.latch.reset();
        Ok(())
    }
}

/// What a manual move is judged against.
#[derive(Clone, Copy, Debug)]
pub struct MoveContext {
    /// Where the tool is, robot µm.
    pub tool_um: Point3<Um>,
    /// The calibration, when there is one.
    pub image_from_robot: Option<Affine2<Px, Um>>,
    /// The image size, px (the calibrated region is the field of view).
    pub view_px: (u32, u32),
    /// Moves whose end is below this robot z ask first, µm.
    pub floor_z_um: Option<f64>,
}

/// Why a move asks for a confirmation.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Concern {
    /// Farther than [`FAR_MOVE_UM`] from the tool.
    Far {
        /// The move's length, µm.
        distance_um: f64,
        /// The limit, µm.
        limit_um: f64,
    },
    /// The end maps outside the field of view, where the calibration was not measured.
    OutsideCalibrated {
        /// Where the end maps, image px.
        at_px: [f64; 2],
    },
    /// The end is below the tool's floor.
    BelowFloor {
        /// The end's z, µm.
        z_um: f64,
        /// The floor, µm.
        floor_z_um: f64,
    },
}

impl Concern {
    /// A sentence for the dialog.
    pub fn sentence(&self) -> String {
        match self {
            Concern::Far {
                distance_um,
                limit_um,
            } => format!("the move is {distance_um:.1} µm long (more than {limit_um:.0} µm)"),
            Concern::OutsideCalibrated { at_px } => format!(
                "it ends outside the calibrated field of view (at {:.0}, {:.0} px)",
                at_px[0], at_px[1]
            ),
            Concern::BelowFloor { z_um, floor_z_um } => {
                format!("it ends at z {z_um:.1} µm, below the floor at {floor_z_um:.1} µm")
            }
        }
    }
}

/// What about a move to `target` needs a confirmation (none: carry it out).
pub fn move_concerns(context: &MoveContext, target: Point3<Um>) -> Vec<Concern> {
    let mut concerns = Vec::new();
    let d = target - context.tool_um;
    let distance_um = (d.x * d.x + d.y * d.y + d.z * d.z).sqrt();
    if distance_um > FAR_MOVE_UM {
        concerns.push(Concern::Far {
            distance_um,
            limit_um: FAR_MOVE_UM,
        });
    }
    if let Some(image_from_robot) = context.image_from_robot {
        let at = image_from_robot * Point2::<Um>::new(target.x, target.y);
        let (w, h) = (f64::from(context.view_px.0), f64::from(context.view_px.1));
        let inside = at.x >= -0.5 && at.y >= -0.5 && at.x <= w - 0.5 && at.y <= h - 0.5;
        if !inside {
            concerns.push(Concern::OutsideCalibrated { at_px: [at.x, at.y] });
        }
    }
    if let Some(floor) = context.floor_z_um {
        if target.z < floor {
            concerns.push(Concern::BelowFloor {
                z_um: target.z,
                floor_z_um: floor,
            });
        }
    }
    concerns
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use mm_core::Vector2;

    use super::*;

    #[test]
    fn stop_latches_from_any_state_and_only_a_confirmed_reset_at_rest_releases_it() {
        let safety = Safety::new(StopLatch::new());
        assert_eq!(safety.state(), StopState::Armed);
        assert!(safety.check_motion().is_ok());
        assert_eq!(safety.reset(true, false, false), Err(ResetRefused::NotLatched));

        assert!(safety.stop("STOP button"), "was armed");
        assert!(!safety.stop("Esc"), "stopping again is harmless");
        assert_eq!(
            safety.state(),
            StopState::Latched {
                reason: "STOP button".into()
            }
        );
        assert!(safety
            .check_motion()
            .unwrap_err()
            .contains("STOPPED (latched: STOP button)"));

        // Every refused reset leaves it latched.
        assert_eq!(safety.reset(false, false, false), Err(ResetRefused::NotConfirmed));
        assert_eq!(safety.reset(true, true, false), Err(ResetRefused::RunEnding));
        assert_eq!(safety.reset(true, false, true), Err(ResetRefused::StillMoving));
        assert!(safety.check_motion().is_err());
        assert!(safety.latch().is_tripped());

        safety.reset(true, false, false).unwrap();
        assert_eq!(safety.state(), StopState::Armed);
        assert!(safety.check_motion().is_ok());
        // A stop after a reset latches again, with its own reason.
        safety.stop("POST /api/stop");
        assert_eq!(
            safety.state(),
            StopState::Latched {
                reason: "POST /api/stop".into()
            }
        );
    }

    #[test]
    fn the_runs_own_latch_sees_the_page_stop() {
        let latch = StopLatch::new();
        let safety = Safety::new(latch.clone());
        safety.stop("Space");
        assert!(latch.is_tripped(), "the rig's latch is the same one");
    }

    fn context() -> MoveContext {
        // 0.2 µm per px, image origin at robot (0, 0).
        let image_from_robot = Affine2::<Px, Um>::new([[5.0, 0.0], [0.0, 5.0]], Vector2::new(0.0, 0.0));
        MoveContext {
            tool_um: Point3::new(100.0, 100.0, 10.0),
            image_from_robot: Some(image_from_robot),
            view_px: (1280, 1024),
            floor_z_um: Some(5.0),
        }
    }

    #[test]
    fn small_moves_in_view_above_the_floor_go_at_once() {
        assert!(move_concerns(&context(), Point3::new(101.0, 99.0, 9.0)).is_empty());
    }

    #[test]
    fn far_outside_and_low_moves_each_ask_first() {
        let c = context();
        let far = move_concerns(&c, Point3::new(130.0, 100.0, 10.0));
        assert!(
            matches!(far.as_slice(), [Concern::Far { distance_um, .. }] if (*distance_um - 30.0).abs() < 1e-9)
        );
        // x = 300 µm maps to 1500 px, outside the 1280 px view; 200 µm away too.
        let outside = move_concerns(&c, Point3::new(300.0, 100.0, 10.0));
        assert!(outside
            .iter()
            .any(|k| matches!(k, Concern::OutsideCalibrated { .. })));
        assert!(outside.iter().any(|k| matches!(k, Concern::Far { .. })));
        let low = move_concerns(&c, Point3::new(100.0, 100.0, 4.0));
        assert_eq!(
            low,
            vec![Concern::BelowFloor {
                z_um: 4.0,
                floor_z_um: 5.0
            }]
        );
        assert!(low[0].sentence().contains("below the floor"));
        // Without a calibration or a floor only the distance counts.
        let bare = MoveContext {
            image_from_robot: None,
            floor_z_um: None,
            ..c
        };
        assert!(move_concerns(&bare, Point3::new(300.0, 100.0, -50.0))
            .iter()
            .all(|k| matches!(k, Concern::Far { .. })));
    }
}
