//! Simulator disturbances given on the command line (`--sim-fault KIND@FRAME`,
//! `--sim-defocus-um DZ@FRAME`), so the safety stops of the workflows can be exercised.

use anyhow::{bail, Context, Result};
use mm_rig::RigErrorKind;

/// Splits `VALUE@FRAME`.
pub fn at_frame<'a>(flag: &str, value: &'a str, what: &str) -> Result<(&'a str, usize)> {
    let Some((head, frame)) = value.rsplit_once('@') else {
        bail!("{flag} {value:?} must be {what}@FRAME (FRAME: the servo frame, from 0)");
    };
    let frame = frame
        .trim()
        .parse::<usize>()
        .with_context(|| format!("{flag} {value:?}: {frame:?} is not a frame number"))?;
    Ok((head.trim(), frame))
}

/// `KIND@FRAME`: a manipulator fault (timeout, disconnected, limit-switch, other) to latch at
/// that frame.
pub fn parse_fault(flag: &str, value: &str) -> Result<(RigErrorKind, usize)> {
    let (kind, frame) = at_frame(flag, value, "KIND")?;
    let kind = match kind {
        "timeout" => RigErrorKind::Timeout,
        "disconnected" => RigErrorKind::Disconnected,
        "limit-switch" => RigErrorKind::LimitSwitch,
        "other" => RigErrorKind::Other,
        other => {
            bail!("{flag}: {other:?} is not a fault; choose timeout, disconnected, limit-switch or other")
        }
    };
    Ok((kind, frame))
}

/// `DZ@FRAME`: move the focal plane by DZ µm at that frame (a bumped focus knob).
pub fn parse_defocus(flag: &str, value: &str) -> Result<(f64, usize)> {
    let (dz, frame) = at_frame(flag, value, "DZ")?;
    let dz = dz
        .parse::<f64>()
        .ok()
        .filter(|d| d.is_finite())
        .with_context(|| format!("{flag} {value:?}: {dz:?} is not a number of µm"))?;
    Ok((dz, frame))
}
