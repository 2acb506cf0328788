//! The validated arguments of `micromanip dfts`.

use anyhow::{bail, Result};
use mm_rig::RigErrorKind;

use super::path::UserPath;
use crate::cli::DftsArgs;
use crate::inject::{parse_defocus, parse_fault};
use crate::sim_cmd::positive;

/// Validated arguments.
#[derive(Debug)]
pub(super) struct Settings {
    pub(super) path: UserPath,
    pub(super) controller: &'static str,
    pub(super) speed_um_per_s: f64,
    pub(super) gain_per_s: f64,
    pub(super) horizon: usize,
    pub(super) start_offset_um: f64,
    pub(super) focus: &'static str,
    /// step, dither or none.
    pub(super) depth: &'static str,
    pub(super) lift_um: f64,
    pub(super) fault: Option<(RigErrorKind, usize)>,
    pub(super) defocus: Option<(f64, usize)>,
}

impl Settings {
    pub(super) fn from_args(args: &DftsArgs) -> Result<Self> {
        let controller = match args.controller.as_str() {
            "pservo" => "pservo",
            "mpc" => "mpc",
            other => bail!("--controller {other:?} is not a servo; choose pservo or mpc"),
        };
        let focus = match args.focus.as_str() {
            "bracket" => "bracket",
            "dfts" => "dfts",
            other => bail!("--focus {other:?} is not a search; choose bracket or dfts"),
        };
        let depth = match args.depth_compensation.as_str() {
            "step" => "step",
            "dither" => "dither",
            "none" => "none",
            other => bail!("--depth-compensation {other:?} is not a method; choose step, dither or none"),
        };
        if args.horizon == 0 || args.horizon > mm_control::mpc::MAX_HORIZON {
            bail!(
                "--horizon must be between 1 and {} steps, not {}",
                mm_control::mpc::MAX_HORIZON,
                args.horizon
            );
        }
        if !args.start_offset_um.is_finite() {
            bail!(
                "--start-offset-um must be a number of µm, not {}",
                args.start_offset_um
            );
        }
        let fault = match &args.sim_fault {
            None => None,
            Some(v) => match parse_fault("--sim-fault", v, mm_workflow::Phase::Servo)? {
                mm_workflow::sim::Scheduled {
                    action: mm_workflow::sim::SimAction::Fault(kind),
                    frame,
                    ..
                } => Some((kind, frame as usize)),
                _ => None,
            },
        };
        let defocus = match &args.sim_defocus_um {
            None => None,
            Some(v) => match parse_defocus("--sim-defocus-um", v, mm_workflow::Phase::Servo)? {
                mm_workflow::sim::Scheduled {
                    action: mm_workflow::sim::SimAction::Defocus(dz),
                    frame,
                    ..
                } => Some((dz, frame as usize)),
                _ => None,
            },
        };
        Ok(Self {
            path: UserPath::read(&args.path)?,
            controller,
            speed_um_per_s: positive("--speed-um-per-s", Some(args.speed_um_per_s))?
                .unwrap_or(args.speed_um_per_s),
            gain_per_s: positive("--gain-per-s", Some(args.gain_per_s))?.unwrap_or(args.gain_per_s),
            horizon: args.horizon,
            start_offset_um: args.start_offset_um,
            focus,
            depth,
            lift_um: positive("--lift-um", Some(args.lift_um))?.unwrap_or(args.lift_um),
            fault,
            defocus,
        })
    }
}
