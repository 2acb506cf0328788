//! Simulator disturbances given on the command line (`--sim-fault KIND@[PHASE:]FRAME`,
//! `--sim-defocus-um DZ@[PHASE:]FRAME`), so the safety stops of the workflows can be
//! exercised. FRAME counts the frames grabbed in PHASE (over every visit of it), from 0; each
//! command has its default phase (dissect: cutting; dfts: servo).

use anyhow::{bail, Context, Result};
use mm_rig::RigErrorKind;
use mm_workflow::sim::{Scheduled, SimAction};
use mm_workflow::Phase;

/// Splits `VALUE@[PHASE:]FRAME`.
fn at_frame<'a>(
    flag: &str,
    value: &'a str,
    what: &str,
    default_phase: Phase,
) -> Result<(&'a str, Phase, u64)> {
    let Some((head, at)) = value.rsplit_once('@') else {
        bail!(
            "{flag} {value:?} must be {what}@FRAME or {what}@PHASE:FRAME (FRAME: frames into the phase, from 0; \
             the default phase is {})",
            default_phase.name()
        );
    };
    let (phase, frame) = match at.split_once(':') {
        Some((p, f)) => {
            let phase = Phase::from_name(p.trim()).with_context(|| {
                format!(
                    "{flag} {value:?}: {p:?} is not a phase; choose one of {}",
                    Phase::ALL.map(Phase::name).join(", ")
                )
            })?;
            (phase, f)
        }
        None => (default_phase, at),
    };
    let frame = frame
        .trim()
        .parse::<u64>()
        .with_context(|| format!("{flag} {value:?}: {frame:?} is not a frame number"))?;
    Ok((head.trim(), phase, frame))
}

/// `KIND@[PHASE:]FRAME`: a manipulator fault (timeout, disconnected, limit-switch, other) to
/// latch at that frame.
pub fn parse_fault(flag: &str, value: &str, default_phase: Phase) -> Result<Scheduled> {
    let (kind, phase, frame) = at_frame(flag, value, "KIND", default_phase)?;
    let kind = match kind {
        "timeout" => RigErrorKind::Timeout,
        "disconnected" => RigErrorKind::Disconnected,
        "limit-switch" => RigErrorKind::LimitSwitch,
        "other" => RigErrorKind::Other,
        other => {
            bail!("{flag}: {other:?} is not a fault; choose timeout, disconnected, limit-switch or other")
        }
    };
    Ok(Scheduled {
        phase,
        frame,
        action: SimAction::Fault(kind),
    })
}

/// `DZ@[PHASE:]FRAME`: move the focal plane by DZ µm at that frame (a bumped focus knob).
pub fn parse_defocus(flag: &str, value: &str, default_phase: Phase) -> Result<Scheduled> {
    let (dz, phase, frame) = at_frame(flag, value, "DZ", default_phase)?;
    let dz = dz
        .parse::<f64>()
        .ok()
        .filter(|d| d.is_finite())
        .with_context(|| format!("{flag} {value:?}: {dz:?} is not a number of µm"))?;
    Ok(Scheduled {
        phase,
        frame,
        action: SimAction::Defocus(dz),
    })
}

/// The schedule from the two optional flags.
pub fn schedule(fault: Option<&str>, defocus: Option<&str>, default_phase: Phase) -> Result<Vec<Scheduled>> {
    let mut all = Vec::new();
    if let Some(v) = fault {
        all.push(parse_fault("--sim-fault", v, default_phase)?);
    }
    if let Some(v) = defocus {
        all.push(parse_defocus("--sim-defocus-um", v, default_phase)?);
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn faults_name_their_phase_or_take_the_default() {
        let s = parse_fault("--sim-fault", "timeout@lowering:3", Phase::Cutting).unwrap();
        assert_eq!((s.phase, s.frame), (Phase::Lowering, 3));
        let s = parse_fault("--sim-fault", "limit-switch@40", Phase::Cutting).unwrap();
        assert_eq!((s.phase, s.frame), (Phase::Cutting, 40));
        assert!(parse_fault("--sim-fault", "timeout@nowhere:3", Phase::Cutting)
            .unwrap_err()
            .to_string()
            .contains("not a phase"));
        let d = parse_defocus("--sim-defocus-um", "-1500@servo:7", Phase::Cutting).unwrap();
        assert_eq!(d.action, SimAction::Defocus(-1500.0));
    }
}
