//! Scientifica LinLab command lines and replies: pure functions on strings.
//!
//! ASCII commands end in CR; every command gets one CR-terminated reply line; `E,<n>` is an
//! error (`docs/hardware.md` §4). Positions are integer ticks: 0.1 µm on v2 cards, 0.01 µm on
//! v3 cards. v2 speeds are `µm/s × 2 × axis scale` (the `UUX` value), v3 speeds are µm/s.

use thiserror::Error;

/// The reply to `scientifica` that identifies a LinLab card.
pub const IDENTITY_REPLY: &str = "Y519";
/// The reply to move and set commands.
pub const ACCEPTED: &str = "A";

/// A reply that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("cannot parse {what} from {reply:?}")]
pub struct ParseError {
    /// What was expected.
    pub what: &'static str,
    /// The reply line.
    pub reply: String,
}

fn parse_error(what: &'static str, reply: &str) -> ParseError {
    ParseError {
        what,
        reply: reply.to_owned(),
    }
}

/// Motion-card generation: it sets the tick size and the speed units.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CardVersion {
    /// v2 cards: 0.1 µm ticks, speeds scaled by the axis scale.
    V2,
    /// v3 cards: 0.01 µm ticks, speeds in µm/s.
    V3,
}

impl CardVersion {
    /// From the `ver` reply (a number; ≥ 3 is a v3 card).
    pub fn from_ver_reply(reply: &str) -> Result<Self, ParseError> {
        let v: f64 = reply
            .trim()
            .parse()
            .map_err(|_| parse_error("a version number", reply))?;
        if !v.is_finite() || v < 1.0 {
            return Err(parse_error("a version number", reply));
        }
        Ok(if v >= 3.0 {
            CardVersion::V3
        } else {
            CardVersion::V2
        })
    }

    /// Position ticks per µm.
    pub fn ticks_per_um(self) -> f64 {
        match self {
            CardVersion::V2 => 10.0,
            CardVersion::V3 => 100.0,
        }
    }

    /// The position command (`POS` on v2, `P` on v3).
    pub fn position_command(self) -> &'static str {
        match self {
            CardVersion::V2 => "POS",
            CardVersion::V3 => "P",
        }
    }

    /// The `TOP` speed value for `um_per_s`, given the card's axis scale (v2 only).
    pub fn speed_value(self, um_per_s: f64, axis_scale: f64) -> i64 {
        match self {
            CardVersion::V2 => (um_per_s * 2.0 * axis_scale.abs()).round() as i64,
            CardVersion::V3 => um_per_s.round() as i64,
        }
    }

    /// µm/s from a `TOP` speed value.
    pub fn speed_um_per_s(self, value: f64, axis_scale: f64) -> f64 {
        match self {
            CardVersion::V2 => value / (2.0 * axis_scale.abs()),
            CardVersion::V3 => value,
        }
    }
}

/// Ticks from µm (rounded to the nearest tick).
pub fn ticks_from_um(um: f64, version: CardVersion) -> i64 {
    (um * version.ticks_per_um()).round() as i64
}

/// µm from ticks.
pub fn um_from_ticks(ticks: i64, version: CardVersion) -> f64 {
    ticks as f64 / version.ticks_per_um()
}

/// The error number of an `E,<n>` reply, if it is one.
pub fn error_code(reply: &str) -> Option<i64> {
    let rest = reply.trim().strip_prefix("E,")?;
    rest.trim().parse().ok()
}

/// `x y z` ticks from a `POS`/`P` reply (tab- or space-separated integers).
pub fn parse_position(reply: &str) -> Result<[i64; 3], ParseError> {
    let mut out = [0i64; 3];
    let mut fields = reply.split(['\t', ' ']).filter(|f| !f.is_empty());
    for o in &mut out {
        *o = fields
            .next()
            .and_then(|f| f.parse().ok())
            .ok_or_else(|| parse_error("three integer positions", reply))?;
    }
    if fields.next().is_some() {
        return Err(parse_error("three integer positions", reply));
    }
    Ok(out)
}

/// True while moving, from an `S` reply (`0` = idle, anything else = moving).
pub fn parse_moving(reply: &str) -> Result<bool, ParseError> {
    let v: i64 = reply
        .trim()
        .parse()
        .map_err(|_| parse_error("a status number", reply))?;
    Ok(v != 0)
}

/// A number reply (`TOP`, `UUX`, …).
pub fn parse_number(reply: &str) -> Result<f64, ParseError> {
    let v: f64 = reply.trim().parse().map_err(|_| parse_error("a number", reply))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(parse_error("a number", reply))
    }
}

/// The absolute-move command line (without CR).
pub fn abs_command(ticks: [i64; 3]) -> String {
    format!("ABS {} {} {}", ticks[0], ticks[1], ticks[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_parse_and_bad_ones_are_errors() {
        assert_eq!(parse_position("12\t-340\t5").unwrap(), [12, -340, 5]);
        assert_eq!(parse_position("1 2 3").unwrap(), [1, 2, 3]);
        assert!(parse_position("1\t2").is_err());
        assert!(parse_position("1\t2\t3\t4").is_err());
        assert!(parse_position("A").is_err());
        assert!(parse_moving("0").is_ok_and(|m| !m));
        assert!(parse_moving("3").unwrap());
        assert!(parse_moving("").is_err());
        assert_eq!(error_code("E,3"), Some(3));
        assert_eq!(error_code("A"), None);
        assert_eq!(CardVersion::from_ver_reply("2.1").unwrap(), CardVersion::V2);
        assert_eq!(CardVersion::from_ver_reply("3.45").unwrap(), CardVersion::V3);
        assert!(CardVersion::from_ver_reply("Y519").is_err());
    }

    #[test]
    fn units_follow_the_card_version() {
        assert_eq!(ticks_from_um(12.34, CardVersion::V2), 123);
        assert_eq!(ticks_from_um(12.34, CardVersion::V3), 1234);
        assert_eq!(um_from_ticks(-55, CardVersion::V2), -5.5);
        // v2: µm/s × 2 × axis scale (PatchStar 6.4): 1000 µm/s → 12800.
        assert_eq!(CardVersion::V2.speed_value(1000.0, -6.4), 12_800);
        assert_eq!(CardVersion::V2.speed_um_per_s(12_800.0, 6.4), 1000.0);
        assert_eq!(CardVersion::V3.speed_value(1000.0, 6.4), 1000);
        assert_eq!(abs_command([1, -2, 3]), "ABS 1 -2 3");
    }
}
