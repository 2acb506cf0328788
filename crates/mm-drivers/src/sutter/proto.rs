//! Sutter MPC-200 / MPC-325 / MPC-385 commands and replies: pure functions on bytes.
//!
//! Single-byte commands, little-endian unsigned µstep arguments, no delimiters; a CR (0x0D)
//! closes every reply (`docs/hardware.md` §3.2). Positions are absolute µsteps from the start
//! of travel, 16 per µm, 0 to 400000; negative positions must never be sent.

/// Carriage return: the end of every reply and "task complete".
pub const CR: u8 = 0x0d;
/// Interrupt (the only byte allowed while a move runs).
pub const INTERRUPT: u8 = 0x03;
/// µsteps per µm.
pub const USTEPS_PER_UM: f64 = 16.0;
/// Highest position, µsteps (25 mm).
pub const MAX_USTEPS: u32 = 400_000;
/// Moves shorter than this on every axis are ignored by the controller, with no CR.
pub const MIN_MOVE_USTEPS: u32 = 16;
/// Straight-line speed step: speed index n runs at (n + 1) × 81.25 µm/s.
pub const SPEED_STEP_UM_PER_S: f64 = 81.25;
/// Highest speed index.
pub const MAX_SPEED_INDEX: u8 = 15;
/// Length of the `C` reply: drive, x, y, z, CR.
pub const POSITION_REPLY_LEN: usize = 14;

/// µsteps for `um`, or `None` when it lies outside 0..=400000 µsteps (or is not finite).
pub fn usteps_from_um(um: f64) -> Option<u32> {
    let u = (um * USTEPS_PER_UM).round();
    (u.is_finite() && (0.0..=f64::from(MAX_USTEPS)).contains(&u)).then_some(u as u32)
}

/// µm from µsteps.
pub fn um_from_usteps(u: u32) -> f64 {
    f64::from(u) / USTEPS_PER_UM
}

/// The fastest speed index that does not exceed `um_per_s`, or `None` below the slowest.
pub fn speed_index(um_per_s: f64) -> Option<u8> {
    if um_per_s.is_nan() || um_per_s < SPEED_STEP_UM_PER_S {
        return None;
    }
    let n = (um_per_s / SPEED_STEP_UM_PER_S).floor() - 1.0;
    Some(n.clamp(0.0, f64::from(MAX_SPEED_INDEX)) as u8)
}

/// µm/s of a speed index.
pub fn speed_um_per_s(index: u8) -> f64 {
    (f64::from(index.min(MAX_SPEED_INDEX)) + 1.0) * SPEED_STEP_UM_PER_S
}

/// The 12 position bytes of `M` and `S` (x, y, z as u32 LE).
pub fn position_bytes(usteps: [u32; 3]) -> [u8; 12] {
    let mut out = [0u8; 12];
    for (i, u) in usteps.iter().enumerate() {
        out[4 * i..4 * i + 4].copy_from_slice(&u.to_le_bytes());
    }
    out
}

/// The whole `M` command.
pub fn move_command(usteps: [u32; 3]) -> [u8; 13] {
    let mut out = [0u8; 13];
    out[0] = b'M';
    out[1..].copy_from_slice(&position_bytes(usteps));
    out
}

/// The first part of `S`: command and speed index (the positions follow after a pause).
pub fn straight_move_head(speed_index: u8) -> [u8; 2] {
    [b'S', speed_index.min(MAX_SPEED_INDEX)]
}

/// The `C` reply decoded: active drive and positions in µsteps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PositionReply {
    /// Active drive (1–4).
    pub drive: u8,
    /// x, y, z µsteps.
    pub usteps: [u32; 3],
}

/// Decodes a 14-byte `C` reply; `None` when it is not one (wrong length, no final CR).
pub fn decode_position(reply: &[u8]) -> Option<PositionReply> {
    if reply.len() != POSITION_REPLY_LEN || reply[13] != CR || !(1..=4).contains(&reply[0]) {
        return None;
    }
    let word = |i: usize| u32::from_le_bytes([reply[i], reply[i + 1], reply[i + 2], reply[i + 3]]);
    Some(PositionReply {
        drive: reply[0],
        usteps: [word(1), word(5), word(9)],
    })
}

/// Encodes a `C` reply (for the fake and tests).
pub fn encode_position(p: PositionReply) -> [u8; POSITION_REPLY_LEN] {
    let mut out = [0u8; POSITION_REPLY_LEN];
    out[0] = p.drive;
    out[1..13].copy_from_slice(&position_bytes(p.usteps));
    out[13] = CR;
    out
}

/// True when every axis of a move from `from` to `to` is shorter than 16 µsteps (ignored by
/// the controller, which then never answers).
pub fn is_sub_step_move(from: [u32; 3], to: [u32; 3]) -> bool {
    from.iter().zip(to).all(|(a, b)| a.abs_diff(b) < MIN_MOVE_USTEPS)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Golden bytes from the manual's layout: command byte, then x, y, z u32 little-endian.
    #[test]
    fn move_commands_have_the_documented_bytes() {
        assert_eq!(
            move_command([1, 256, 400_000]),
            [b'M', 1, 0, 0, 0, 0, 1, 0, 0, 0x80, 0x1a, 0x06, 0x00]
        );
        assert_eq!(straight_move_head(7), [0x53, 7]);
        assert_eq!(straight_move_head(99), [0x53, 15]);
    }

    #[test]
    fn position_replies_round_trip_and_bad_ones_are_refused() {
        let p = PositionReply {
            drive: 2,
            usteps: [16, 0, 400_000],
        };
        let bytes = encode_position(p);
        assert_eq!(bytes, [2, 16, 0, 0, 0, 0, 0, 0, 0, 0x80, 0x1a, 0x06, 0, CR]);
        assert_eq!(decode_position(&bytes), Some(p));
        assert_eq!(decode_position(&bytes[..13]), None);
        let mut no_cr = bytes;
        no_cr[13] = 0;
        assert_eq!(decode_position(&no_cr), None);
        let mut stray = vec![b'I'];
        stray.extend_from_slice(&bytes[..13]);
        assert_eq!(decode_position(&stray), None);
    }

    #[test]
    fn units_and_speeds() {
        assert_eq!(usteps_from_um(1.0), Some(16));
        assert_eq!(usteps_from_um(25_000.0), Some(400_000));
        assert_eq!(usteps_from_um(25_000.1), None);
        assert_eq!(usteps_from_um(-0.1), None);
        assert_eq!(usteps_from_um(f64::NAN), None);
        assert_eq!(um_from_usteps(8), 0.5);
        assert_eq!(speed_index(81.25), Some(0));
        assert_eq!(speed_index(200.0), Some(1));
        assert_eq!(speed_index(1300.0), Some(15));
        assert_eq!(speed_index(9000.0), Some(15));
        assert_eq!(speed_index(50.0), None);
        assert_eq!(speed_um_per_s(15), 1300.0);
        assert!(is_sub_step_move([100, 100, 100], [115, 85, 100]));
        assert!(!is_sub_step_move([100, 100, 100], [116, 100, 100]));
    }
}
