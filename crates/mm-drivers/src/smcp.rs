//! Sensapex SMCP v1 frames: pure encode/decode on byte slices.
//!
//! Layout (every multi-byte field big-endian, `docs/hardware.md` §2):
//!
//! ```text
//! 0  version u8 = 0x10 | extra u8 = 0 | receiver id u16
//! 4  sender id u16                    | message id u16
//! 8  options u32
//! 12 type u16                         | sub-block count u16
//! 16 sub-blocks: data type u16 | element count u16 | elements (padded to 4 bytes)
//! ```
//!
//! Only INT32 (type 6) and UINT32 (type 5) sub-blocks carry what the drivers use; other types
//! are kept as opaque bytes. Elements narrower than 4 bytes are padded to a 4-byte boundary
//! (`smcp1.h` draws an INT8 right-justified in a 32-bit word); that padding rule is taken from
//! the header's drawing, not from a capture.

use thiserror::Error;

/// Protocol version byte of SMCP v1.
pub const VERSION: u8 = 0x10;
/// Bytes in a frame header.
pub const HEADER_LEN: usize = 16;
/// Largest frame on the wire.
pub const MAX_FRAME_LEN: usize = 1502;
/// Default UDP port (group 0); group g uses `DEFAULT_PORT + g`.
pub const DEFAULT_PORT: u16 = 55555;
/// An argument meaning "not given": an axis left where it is.
pub const ARG_UNDEF: i32 = i32::MAX;

/// Special receiver ids.
pub mod ids {
    /// Every device (manipulators, stages).
    pub const ALL_DEVICES: u16 = 0x00ff;
    /// Every touch-screen control unit.
    pub const ALL_CUS: u16 = 0x01ff;
    /// Every PC.
    pub const ALL_PCS: u16 = 0x02ff;
    /// Everyone.
    pub const ALL: u16 = 0x07ff;
}

/// Option bits of the header.
pub mod options {
    /// The frame is a request (clear: a response).
    pub const REQ: u32 = 0x01;
    /// The frame is an ACK.
    pub const ACK: u32 = 0x02;
    /// The frame is a notification.
    pub const NOTIFY: u32 = 0x04;
    /// The frame reports an error.
    pub const ERROR: u32 = 0x08;
    /// The sender wants an ACK.
    pub const REQ_ACK: u32 = 0x10;
    /// The sender wants a response with data.
    pub const REQ_RESP: u32 = 0x20;
    /// The sender wants a completion notification.
    pub const REQ_NOTIFY: u32 = 0x40;
    /// Send the answer to the broadcast address (never set by these drivers).
    pub const REQ_BCAST: u32 = 0x80;
    /// Priority message.
    pub const PRIORITY: u32 = 0x100;
}

/// Message types used here.
pub mod msg {
    /// Ping: ACK (and echo if a response is asked).
    pub const PING: u16 = 0;
    /// Stop all motion.
    pub const STOP: u16 = 1;
    /// Read positions: 1, 3 or 4 INT32 nm.
    pub const GET_POSITIONS: u16 = 14;
    /// Set a parameter: id, value.
    pub const SET_PARAMETER: u16 = 15;
    /// Read a parameter: id → id, value.
    pub const GET_PARAMETER: u16 = 16;
    /// Absolute move.
    pub const GOTO_POS: u16 = 33;
    /// Relative move.
    pub const TAKE_STEP: u16 = 34;
    /// Device hello.
    pub const NOTIFY_HELLO: u16 = 100;
    /// Positions changed: 1, 3 or 4 INT32 nm.
    pub const NOTIFY_POSITION_CHANGED: u16 = 101;
    /// Status changed: UINT32 status bits.
    pub const NOTIFY_STATUS_CHANGED: u16 = 102;
    /// Zero drive done: UINT32 code.
    pub const NOTIFY_GOTO_ZERO_COMPLETED: u16 = 103;
    /// Absolute move done: UINT32 code, 0 (or 2 after a memory drive) = OK.
    pub const NOTIFY_GOTO_POS_COMPLETED: u16 = 104;
}

/// Parameter ids.
pub mod param {
    /// Device id.
    pub const DEV_ID: i32 = 3;
    /// Serial number.
    pub const SERIAL_NUMBER: i32 = 0x102;
    /// Number of axes (3 on a uMp-3, 4 on a uMp-4).
    pub const AXIS_COUNT: i32 = 0x105;
}

/// Status bits of `NOTIFY_STATUS_CHANGED`.
pub mod status {
    /// Processing (not necessarily moving).
    pub const BUSY: u32 = 0x01;
    /// Error state.
    pub const ERROR: u32 = 0x08;
    /// X moving.
    pub const X_MOVING: u32 = 0x10;
    /// Y moving.
    pub const Y_MOVING: u32 = 0x20;
    /// Z moving.
    pub const Z_MOVING: u32 = 0x40;
    /// W (4th axis) moving.
    pub const W_MOVING: u32 = 0x80;
    /// Bits that mean "busy" (libum's reading of the status word).
    pub const BUSY_MASK: u32 = 0xfff1;
}

/// Sub-block data types.
pub mod data_type {
    /// No data.
    pub const VOID: u16 = 0;
    /// u8.
    pub const UINT8: u16 = 1;
    /// i8.
    pub const INT8: u16 = 2;
    /// u16.
    pub const UINT16: u16 = 3;
    /// i16.
    pub const INT16: u16 = 4;
    /// u32.
    pub const UINT32: u16 = 5;
    /// i32.
    pub const INT32: u16 = 6;
    /// u64.
    pub const UINT64: u16 = 7;
    /// i64.
    pub const INT64: u16 = 8;
    /// UTF-8 text.
    pub const CHAR_STRING: u16 = 9;
}

/// A malformed frame.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum SmcpError {
    /// Fewer bytes than a header or than the sub-blocks announce.
    #[error("frame truncated: {needed} bytes needed, {got} present")]
    Truncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// Not SMCP v1.
    #[error("unsupported SMCP version 0x{version:02x} (expected 0x10)")]
    Version {
        /// The version byte found.
        version: u8,
    },
    /// A sub-block of a type this codec cannot size.
    #[error("unknown sub-block data type {data_type}")]
    DataType {
        /// The type found.
        data_type: u16,
    },
    /// The frame would exceed the protocol's maximum.
    #[error("frame of {len} bytes exceeds the {max}-byte maximum")]
    TooLong {
        /// Its length.
        len: usize,
        /// The maximum.
        max: usize,
    },
}

/// The 16-byte header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    /// Receiver id.
    pub receiver: u16,
    /// Sender id.
    pub sender: u16,
    /// Message id (the sender's counter).
    pub message_id: u16,
    /// Option bits ([`options`]).
    pub options: u32,
    /// Message type ([`msg`]).
    pub message_type: u16,
}

impl Header {
    /// True when `bit` (one of [`options`]) is set.
    pub fn has(&self, bit: u32) -> bool {
        self.options & bit != 0
    }
}

/// One sub-block.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SubBlock {
    /// Signed 32-bit elements.
    Int32(Vec<i32>),
    /// Unsigned 32-bit elements.
    Uint32(Vec<u32>),
    /// Any other type, kept as its padded bytes.
    Other {
        /// Data type.
        data_type: u16,
        /// Element count.
        count: u16,
        /// The elements with their padding.
        bytes: Vec<u8>,
    },
}

impl SubBlock {
    /// The elements as i32 when the block holds 32-bit integers (UINT32 reinterpreted).
    pub fn as_i32(&self) -> Option<Vec<i32>> {
        match self {
            SubBlock::Int32(v) => Some(v.clone()),
            SubBlock::Uint32(v) => Some(v.iter().map(|&x| x as i32).collect()),
            SubBlock::Other { .. } => None,
        }
    }

    /// The first element as u32 when the block holds 32-bit integers.
    pub fn first_u32(&self) -> Option<u32> {
        match self {
            SubBlock::Int32(v) => v.first().map(|&x| x as u32),
            SubBlock::Uint32(v) => v.first().copied(),
            SubBlock::Other { .. } => None,
        }
    }
}

/// A whole frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Header.
    pub header: Header,
    /// Sub-blocks in order.
    pub blocks: Vec<SubBlock>,
}

impl Frame {
    /// A frame without sub-blocks.
    pub fn new(header: Header) -> Self {
        Self {
            header,
            blocks: Vec::new(),
        }
    }

    /// Adds an INT32 sub-block.
    pub fn with_i32(mut self, values: &[i32]) -> Self {
        self.blocks.push(SubBlock::Int32(values.to_vec()));
        self
    }

    /// Adds a UINT32 sub-block.
    pub fn with_u32(mut self, values: &[u32]) -> Self {
        self.blocks.push(SubBlock::Uint32(values.to_vec()));
        self
    }

    /// The elements of the first sub-block as i32, if it holds 32-bit integers.
    pub fn first_i32s(&self) -> Option<Vec<i32>> {
        self.blocks.first().and_then(SubBlock::as_i32)
    }

    /// Encodes into `out` (cleared first).
    pub fn encode_into(&self, out: &mut Vec<u8>) -> Result<(), SmcpError> {
        out.clear();
        let h = &self.header;
        out.push(VERSION);
        out.push(0);
        out.extend_from_slice(&h.receiver.to_be_bytes());
        out.extend_from_slice(&h.sender.to_be_bytes());
        out.extend_from_slice(&h.message_id.to_be_bytes());
        out.extend_from_slice(&h.options.to_be_bytes());
        out.extend_from_slice(&h.message_type.to_be_bytes());
        let count = u16::try_from(self.blocks.len()).unwrap_or(u16::MAX);
        out.extend_from_slice(&count.to_be_bytes());
        for block in &self.blocks {
            match block {
                SubBlock::Int32(v) => {
                    push_block_header(out, data_type::INT32, v.len());
                    for x in v {
                        out.extend_from_slice(&x.to_be_bytes());
                    }
                }
                SubBlock::Uint32(v) => {
                    push_block_header(out, data_type::UINT32, v.len());
                    for x in v {
                        out.extend_from_slice(&x.to_be_bytes());
                    }
                }
                SubBlock::Other {
                    data_type,
                    count,
                    bytes,
                } => {
                    out.extend_from_slice(&data_type.to_be_bytes());
                    out.extend_from_slice(&count.to_be_bytes());
                    out.extend_from_slice(bytes);
                }
            }
            if out.len() > MAX_FRAME_LEN {
                return Err(SmcpError::TooLong {
                    len: out.len(),
                    max: MAX_FRAME_LEN,
                });
            }
        }
        Ok(())
    }

    /// Encodes into a new buffer.
    pub fn encode(&self) -> Result<Vec<u8>, SmcpError> {
        let mut out = Vec::with_capacity(HEADER_LEN + 64);
        self.encode_into(&mut out)?;
        Ok(out)
    }
}

fn push_block_header(out: &mut Vec<u8>, data_type: u16, len: usize) {
    out.extend_from_slice(&data_type.to_be_bytes());
    out.extend_from_slice(&u16::try_from(len).unwrap_or(u16::MAX).to_be_bytes());
}

fn be16(b: &[u8], at: usize) -> u16 {
    u16::from_be_bytes([b[at], b[at + 1]])
}

fn be32(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Decodes only the header (for quick filtering).
pub fn decode_header(bytes: &[u8]) -> Result<Header, SmcpError> {
    if bytes.len() < HEADER_LEN {
        return Err(SmcpError::Truncated {
            needed: HEADER_LEN,
            got: bytes.len(),
        });
    }
    if bytes[0] != VERSION {
        return Err(SmcpError::Version { version: bytes[0] });
    }
    Ok(Header {
        receiver: be16(bytes, 2),
        sender: be16(bytes, 4),
        message_id: be16(bytes, 6),
        options: be32(bytes, 8),
        message_type: be16(bytes, 12),
    })
}

/// Decodes a frame. Bytes after the announced sub-blocks are ignored.
pub fn decode(bytes: &[u8]) -> Result<Frame, SmcpError> {
    let header = decode_header(bytes)?;
    let count = be16(bytes, 14) as usize;
    let mut at = HEADER_LEN;
    let mut blocks = Vec::with_capacity(count.min(8));
    for _ in 0..count {
        if bytes.len() < at + 4 {
            return Err(SmcpError::Truncated {
                needed: at + 4,
                got: bytes.len(),
            });
        }
        let dtype = be16(bytes, at);
        let n = be16(bytes, at + 2) as usize;
        at += 4;
        let elem = match dtype {
            data_type::VOID => 0,
            data_type::UINT8 | data_type::INT8 | data_type::CHAR_STRING => 1,
            data_type::UINT16 | data_type::INT16 => 2,
            data_type::UINT32 | data_type::INT32 => 4,
            data_type::UINT64 | data_type::INT64 => 8,
            other => return Err(SmcpError::DataType { data_type: other }),
        };
        let len = (n * elem).div_ceil(4) * 4;
        if bytes.len() < at + len {
            return Err(SmcpError::Truncated {
                needed: at + len,
                got: bytes.len(),
            });
        }
        let data = &bytes[at..at + len];
        blocks.push(match dtype {
            data_type::INT32 => SubBlock::Int32((0..n).map(|i| be32(data, 4 * i) as i32).collect()),
            data_type::UINT32 => SubBlock::Uint32((0..n).map(|i| be32(data, 4 * i)).collect()),
            _ => SubBlock::Other {
                data_type: dtype,
                count: n as u16,
                bytes: data.to_vec(),
            },
        });
        at += len;
    }
    Ok(Frame { header, blocks })
}

/// nm on the wire from µm (truncating toward zero, as the vendor API does), saturating at the
/// i32 range short of [`ARG_UNDEF`].
pub fn nm_from_um(um: f64) -> i32 {
    let nm = (um * 1000.0).trunc();
    if nm.is_nan() {
        0
    } else {
        nm.clamp(f64::from(i32::MIN), f64::from(ARG_UNDEF - 1)) as i32
    }
}

/// µm from nm on the wire.
pub fn um_from_nm(nm: i32) -> f64 {
    f64::from(nm) / 1000.0
}

/// The speed argument for `speed_um_per_s`: whole µm/s from 1 µm/s up; below 1 µm/s the
/// protocol takes negative nm/s (`docs/hardware.md` §2). The drivers here refuse speeds below
/// 1 µm/s (they crash a uMp, sensapex-py), so the negative form only appears in tests.
pub fn speed_arg(speed_um_per_s: f64) -> i32 {
    if speed_um_per_s >= 1.0 {
        speed_um_per_s.round().min(f64::from(i32::MAX - 1)) as i32
    } else {
        -((speed_um_per_s * 1000.0).round().max(1.0) as i32)
    }
}

/// µm/s from a speed argument (negative = nm/s).
pub fn speed_from_arg(arg: i32) -> f64 {
    if arg < 0 {
        -f64::from(arg) / 1000.0
    } else {
        f64::from(arg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(message_type: u16, options: u32) -> Header {
        Header {
            receiver: 1,
            sender: 0x029b,
            message_id: 7,
            options,
            message_type,
        }
    }

    /// Golden bytes written out by hand from the layout in `smcp1.h` (§2 of docs/reference/hardware.md).
    #[test]
    fn get_positions_request_has_the_documented_bytes() {
        let f = Frame::new(header(
            msg::GET_POSITIONS,
            options::REQ | options::REQ_ACK | options::REQ_RESP,
        ));
        assert_eq!(
            f.encode().unwrap(),
            [
                0x10, 0x00, 0x00, 0x01, // version, extra, receiver 1
                0x02, 0x9b, 0x00, 0x07, // sender 0x029b, message id 7
                0x00, 0x00, 0x00, 0x31, // REQ | REQ_ACK | REQ_RESP
                0x00, 0x0e, 0x00, 0x00, // type 14, no sub-blocks
            ]
        );
    }

    #[test]
    fn goto_pos_request_has_the_documented_bytes() {
        // x = 1000 nm, y = -2 nm, z = 20_000_000 nm, w held, 500 µm/s, simultaneous.
        let f = Frame::new(header(
            msg::GOTO_POS,
            options::REQ | options::REQ_ACK | options::REQ_NOTIFY,
        ))
        .with_i32(&[1000, -2, 20_000_000, ARG_UNDEF, 500, 1]);
        assert_eq!(
            f.encode().unwrap(),
            [
                0x10, 0x00, 0x00, 0x01, 0x02, 0x9b, 0x00, 0x07, // header
                0x00, 0x00, 0x00, 0x51, 0x00, 0x21, 0x00, 0x01, // options, type 33, 1 block
                0x00, 0x06, 0x00, 0x06, // INT32 x 6
                0x00, 0x00, 0x03, 0xe8, // 1000
                0xff, 0xff, 0xff, 0xfe, // -2
                0x01, 0x31, 0x2d, 0x00, // 20_000_000
                0x7f, 0xff, 0xff, 0xff, // INT32_MAX: axis held
                0x00, 0x00, 0x01, 0xf4, // 500 µm/s
                0x00, 0x00, 0x00, 0x01, // mode 1
            ]
        );
    }

    #[test]
    fn status_notification_decodes() {
        let bytes = [
            0x10, 0x00, 0x02, 0x9b, 0x00, 0x01, 0x12, 0x34, 0x00, 0x00, 0x00, 0x04, 0x00, 0x66, 0x00, 0x01,
            0x00, 0x05, 0x00, 0x01, 0x00, 0x00, 0x00, 0x11,
        ];
        let f = decode(&bytes).unwrap();
        assert_eq!(f.header.sender, 1);
        assert_eq!(f.header.receiver, 0x029b);
        assert_eq!(f.header.message_id, 0x1234);
        assert!(f.header.has(options::NOTIFY));
        assert_eq!(f.header.message_type, msg::NOTIFY_STATUS_CHANGED);
        assert_eq!(f.blocks, vec![SubBlock::Uint32(vec![0x11])]);
    }

    #[test]
    fn frames_round_trip_and_bad_ones_are_errors() {
        let f = Frame::new(header(msg::GET_PARAMETER, options::REQ)).with_i32(&[param::AXIS_COUNT]);
        let bytes = f.encode().unwrap();
        assert_eq!(decode(&bytes).unwrap(), f);
        assert!(matches!(decode(&bytes[..10]), Err(SmcpError::Truncated { .. })));
        assert!(matches!(
            decode(&bytes[..bytes.len() - 1]),
            Err(SmcpError::Truncated { .. })
        ));
        let mut wrong = bytes.clone();
        wrong[0] = 0x02;
        assert_eq!(decode(&wrong), Err(SmcpError::Version { version: 2 }));
        let mut unknown = bytes;
        unknown[17] = 42;
        assert_eq!(decode(&unknown), Err(SmcpError::DataType { data_type: 42 }));
    }

    #[test]
    fn narrow_elements_are_padded_to_four_bytes() {
        let mut bytes = Frame::new(header(msg::PING, 0)).encode().unwrap();
        bytes[15] = 2;
        bytes.extend_from_slice(&[0x00, 0x02, 0x00, 0x01, 0, 0, 0, 0x05]); // INT8 x 1, padded
        bytes.extend_from_slice(&[0x00, 0x06, 0x00, 0x01, 0, 0, 0, 0x09]); // INT32 9
        let f = decode(&bytes).unwrap();
        assert_eq!(f.blocks[1], SubBlock::Int32(vec![9]));
    }

    #[test]
    fn units_convert_like_the_vendor_api() {
        assert_eq!(nm_from_um(1.2345), 1234);
        assert_eq!(nm_from_um(-0.0019), -1);
        assert_eq!(nm_from_um(1e12), ARG_UNDEF - 1);
        assert_eq!(nm_from_um(f64::NAN), 0);
        assert_eq!(um_from_nm(20_000_000), 20_000.0);
        assert_eq!(speed_arg(250.4), 250);
        assert_eq!(speed_arg(0.5), -500);
        assert_eq!(speed_from_arg(-500), 0.5);
        assert_eq!(speed_from_arg(12), 12.0);
    }
}
