//! The path followers `dissect` and `dfts` choose between: eq. 14 MPC, or the proportional
//! visual servo of the DFTS paper, behind one type.

use mm_control::{ControlError, Mpc, MpcParams, PServo};
use mm_core::{Point2, Um, Vector2};
use serde::{Deserialize, Serialize};

/// Which path follower a workflow uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PathController {
    /// Eq. 14 model-predictive following (condensed active-set QP).
    Mpc,
    /// The proportional visual servo `u = K·(r − x̂)` (the DFTS paper's baseline).
    Pservo,
}

impl PathController {
    /// The name used in reports and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            PathController::Mpc => "mpc",
            PathController::Pservo => "pservo",
        }
    }
}

/// A path follower in use.
#[derive(Debug)]
pub enum Servo {
    /// The proportional servo.
    Proportional(PServo),
    /// The MPC.
    Predictive(Box<Mpc>),
}

impl Servo {
    /// The MPC with `params`, or the proportional servo with `gain_per_s` and the MPC's speed
    /// limit.
    pub fn new(controller: PathController, gain_per_s: f64, params: MpcParams) -> Result<Self, ControlError> {
        Ok(match controller {
            PathController::Mpc => Servo::Predictive(Box::new(Mpc::new(params)?)),
            PathController::Pservo => Servo::Proportional(PServo::new(gain_per_s, params.u_max_um_per_s)?),
        })
    }

    /// Whether [`Servo::command`] reads the reference window (the MPC's horizon).
    pub fn needs_window(&self) -> bool {
        matches!(self, Servo::Predictive(_))
    }

    /// The velocity for the predicted tip `predicted`, given the velocity still pending
    /// (`pending`), the proportional servo's target and the MPC's reference window.
    pub fn command(
        &mut self,
        predicted: Point2<Um>,
        pending: Vector2<Um>,
        target: Point2<Um>,
        window: &[Point2<Um>],
    ) -> Result<Vector2<Um>, ControlError> {
        match self {
            Servo::Proportional(p) => Ok(p.command(predicted, target)),
            Servo::Predictive(mpc) => {
                mpc.set_previous_input(pending);
                Ok(mpc.step(predicted, window)?.u)
            }
        }
    }
}
