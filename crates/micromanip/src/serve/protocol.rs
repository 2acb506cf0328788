//! The wire protocol between the server and a browser: binary frames with a fixed header, and
//! JSON text messages both ways.
//!
//! ## Binary messages (server → client)
//! Every binary message starts with one kind byte and one version byte:
//! - [`FRAME_KIND`]: a live-view frame, [`FRAME_HEADER_LEN`] bytes of header (little-endian:
//!   kind u8, version u8, reserved u16, frame id u64, capture time on the rig's clock ns u64,
//!   wall-clock time when the server got the frame µs since the Unix epoch u64, width u32,
//!   height u32), then the JPEG. The frame id is the camera's frame index, the same id the
//!   run's events carry (`Tip.frame`, `after_frame`), so overlays never drift from the image.
//! - [`LABELS_KIND`]: the segmentation the person picks cells from: a 16-byte header (kind,
//!   version, reserved u16, width u32, height u32, run count u32), then runs of
//!   (label u16, length u32) in row-major order.
//!
//! ## Text messages
//! Client → server: one JSON object per message, `{"cmd": "...", ...}` ([`ClientMsg`]).
//! Server → client: `{"type": "...", ...}` objects built where they are sent (the run's own
//! events go as `{"type": "run", "event": <mm_workflow::Event>}`).

use serde::Deserialize;

/// Kind byte of a frame message.
pub const FRAME_KIND: u8 = b'F';
/// Kind byte of a label-image message.
pub const LABELS_KIND: u8 = b'L';
/// Version of the binary layouts.
pub const BINARY_VERSION: u8 = 1;
/// Bytes before the JPEG in a frame message.
pub const FRAME_HEADER_LEN: usize = 36;
/// Bytes before the runs in a label message.
pub const LABELS_HEADER_LEN: usize = 16;
/// Bytes per run of a label message (label u16, length u32).
const LABEL_RUN_LEN: usize = 6;

/// What precedes the JPEG of a frame message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameHeader {
    /// The camera's frame index (the id overlays refer to).
    pub frame_id: u64,
    /// Exposure start on the rig's clock, ns (simulated time on the simulator).
    pub capture_ns: u64,
    /// When the server got the frame, µs since the Unix epoch (for the frame's age on display).
    pub wall_us: u64,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
}

/// A binary message that could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// Fewer bytes than the header needs.
    #[error("a {kind} message needs at least {need} bytes, got {got}")]
    Short {
        /// Which message.
        kind: &'static str,
        /// Bytes needed.
        need: usize,
        /// Bytes given.
        got: usize,
    },
    /// Another kind or version.
    #[error("expected kind {expected:?} version {BINARY_VERSION}, got kind {kind} version {version}")]
    Kind {
        /// The kind byte expected.
        expected: char,
        /// The kind byte found.
        kind: u8,
        /// The version byte found.
        version: u8,
    },
    /// The runs do not cover the image exactly.
    #[error("the label runs cover {covered} pixels, the image has {pixels}")]
    Coverage {
        /// Pixels the runs cover.
        covered: u64,
        /// Pixels of the image.
        pixels: u64,
    },
}

impl FrameHeader {
    /// Appends the header to `out` (the JPEG follows).
    pub fn write(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&[FRAME_KIND, BINARY_VERSION, 0, 0]);
        out.extend_from_slice(&self.frame_id.to_le_bytes());
        out.extend_from_slice(&self.capture_ns.to_le_bytes());
        out.extend_from_slice(&self.wall_us.to_le_bytes());
        out.extend_from_slice(&self.width.to_le_bytes());
        out.extend_from_slice(&self.height.to_le_bytes());
    }

    /// Reads a frame message: its header and the JPEG bytes.
    pub fn read(message: &[u8]) -> Result<(FrameHeader, &[u8]), ProtocolError> {
        check_kind(message, FRAME_KIND, FRAME_HEADER_LEN, "frame")?;
        let header = FrameHeader {
            frame_id: u64_at(message, 4),
            capture_ns: u64_at(message, 12),
            wall_us: u64_at(message, 20),
            width: u32_at(message, 28),
            height: u32_at(message, 32),
        };
        Ok((header, &message[FRAME_HEADER_LEN..]))
    }
}

fn check_kind(message: &[u8], kind: u8, need: usize, name: &'static str) -> Result<(), ProtocolError> {
    if message.len() < need {
        return Err(ProtocolError::Short {
            kind: name,
            need,
            got: message.len(),
        });
    }
    if message[0] != kind || message[1] != BINARY_VERSION {
        return Err(ProtocolError::Kind {
            expected: char::from(kind),
            kind: message[0],
            version: message[1],
        });
    }
    Ok(())
}

fn u64_at(bytes: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&bytes[at..at + 8]);
    u64::from_le_bytes(b)
}

fn u32_at(bytes: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&bytes[at..at + 4]);
    u32::from_le_bytes(b)
}

/// Encodes a label image (row-major, `width × height`) as a label message. Labels above
/// `u16::MAX` are clamped (a 40x field holds a few hundred cells).
pub fn encode_labels(width: u32, height: u32, labels: &[u32]) -> Vec<u8> {
    let mut runs: Vec<(u16, u32)> = Vec::new();
    for &l in labels {
        let label = u16::try_from(l).unwrap_or(u16::MAX);
        match runs.last_mut() {
            Some((last, n)) if *last == label && *n < u32::MAX => *n += 1,
            _ => runs.push((label, 1)),
        }
    }
    let mut out = Vec::with_capacity(LABELS_HEADER_LEN + LABEL_RUN_LEN * runs.len());
    out.extend_from_slice(&[LABELS_KIND, BINARY_VERSION, 0, 0]);
    out.extend_from_slice(&width.to_le_bytes());
    out.extend_from_slice(&height.to_le_bytes());
    out.extend_from_slice(&(runs.len() as u32).to_le_bytes());
    for (label, n) in runs {
        out.extend_from_slice(&label.to_le_bytes());
        out.extend_from_slice(&n.to_le_bytes());
    }
    out
}

/// Decodes a label message into (width, height, labels).
pub fn decode_labels(message: &[u8]) -> Result<(u32, u32, Vec<u32>), ProtocolError> {
    check_kind(message, LABELS_KIND, LABELS_HEADER_LEN, "labels")?;
    let (width, height) = (u32_at(message, 4), u32_at(message, 8));
    let count = u32_at(message, 12) as usize;
    let need = LABELS_HEADER_LEN + LABEL_RUN_LEN * count;
    if message.len() < need {
        return Err(ProtocolError::Short {
            kind: "labels",
            need,
            got: message.len(),
        });
    }
    let pixels = u64::from(width) * u64::from(height);
    let mut labels = Vec::new();
    let mut covered = 0u64;
    for k in 0..count {
        let at = LABELS_HEADER_LEN + LABEL_RUN_LEN * k;
        let label = u16::from_le_bytes([message[at], message[at + 1]]);
        let n = u32_at(message, at + 2);
        covered += u64::from(n);
        if covered > pixels {
            break;
        }
        labels.extend(std::iter::repeat_n(u32::from(label), n as usize));
    }
    if covered != pixels {
        return Err(ProtocolError::Coverage { covered, pixels });
    }
    Ok((width, height, labels))
}

/// The workflows a browser can start.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UiWorkflow {
    /// `mm_workflow::calibrate`.
    Calibrate,
    /// `mm_workflow::track`.
    Track,
    /// `mm_workflow::dissect` (the cells picked in the browser, or the automatic choice).
    Dissect,
    /// `mm_workflow::dfts` along the path drawn in the browser.
    Dfts,
}

/// What a browser asks for. Unknown commands and fields are refused with an error message.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMsg {
    /// The client has taken the last frame and takes the next one (its one credit; the page
    /// sends it once that frame is decoded and the one before it drawn).
    Ready,
    /// Heartbeat of a client that has nothing else to say (the deadman of manual moves).
    Ping,
    /// Become the controlling client (the previous one becomes a viewer).
    TakeControl,
    /// STOP ALL MOTION (software): never needs control or a confirmation; latches.
    Stop {
        /// Who pressed what ("button", "Esc", "Space").
        #[serde(default)]
        source: Option<String>,
    },
    /// Release the latched stop (a deliberate act: `confirm` must be true).
    ResetStop {
        /// The person confirmed the reset in a dialog.
        #[serde(default)]
        confirm: bool,
    },
    /// Ends the running workflow through its safe exit without latching.
    Cancel,
    /// A small manual move of the tool by this much along the robot's axes, µm.
    Jog {
        /// Along x, µm.
        #[serde(default)]
        dx_um: f64,
        /// Along y, µm.
        #[serde(default)]
        dy_um: f64,
        /// Along z, µm.
        #[serde(default)]
        dz_um: f64,
    },
    /// Move the tip to an image point (needs a calibration).
    MoveTipTo {
        /// Target, image px.
        x_px: f64,
        /// Target, image px.
        y_px: f64,
    },
    /// Move the focal plane by this much, µm.
    Focus {
        /// Change of the focal height, µm.
        dz_um: f64,
    },
    /// The tool's floor is its height now: moves below ask for a confirmation.
    SetFloor,
    /// The focus drive's floor is its position now: focus moves below ask for a confirmation
    /// (the objective's lowest safe plane, holypipette's focus floor).
    SetFocusFloor,
    /// Carry out the move a confirmation request described.
    Confirm {
        /// The request's id.
        id: u64,
    },
    /// Segment the section for picking cells.
    Segment,
    /// Select or deselect a cell of the segmentation (by label, or the label under a point).
    ToggleCell {
        /// The label.
        #[serde(default)]
        label: Option<u32>,
        /// Or the point, image px.
        #[serde(default)]
        x_px: Option<f64>,
        /// Or the point, image px.
        #[serde(default)]
        y_px: Option<f64>,
    },
    /// Deselect every cell.
    ClearCells,
    /// A path for the DFTS servo, image px; the answer is the checked path or the reason not.
    PlanPath {
        /// The vertices in order, `[x, y]` px.
        points_px: Vec<[f64; 2]>,
    },
    /// Start a workflow with its settings (the workflow's own config keys; unknown keys are
    /// refused).
    Start {
        /// Which.
        workflow: UiWorkflow,
        /// Its config (as the library's `*Config`, every key optional).
        #[serde(default)]
        config: serde_json::Value,
    },
}

impl ClientMsg {
    /// Parses one text message.
    pub fn parse(text: &str) -> Result<ClientMsg, String> {
        serde_json::from_str(text).map_err(|e| format!("not a command ({e}): {}", clip(text)))
    }

    /// Whether it moves something or changes what a run does (viewers may not).
    pub fn needs_control(&self) -> bool {
        !matches!(
            self,
            ClientMsg::Ready | ClientMsg::Ping | ClientMsg::TakeControl | ClientMsg::Stop { .. }
        )
    }
}

/// At most this much of a bad message is quoted back.
const QUOTE_CHARS: usize = 120;

fn clip(text: &str) -> String {
    let mut s: String = text.chars().take(QUOTE_CHARS).collect();
    if text.chars().count() > QUOTE_CHARS {
        s.push('…');
    }
    s
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_frame_header_round_trips_and_the_jpeg_follows_it() {
        let header = FrameHeader {
            frame_id: 0x0102_0304_0506_0708,
            capture_ns: 16_666_667,
            wall_us: 1_766_400_000_000_000,
            width: 1280,
            height: 1024,
        };
        let mut message = Vec::new();
        header.write(&mut message);
        assert_eq!(message.len(), FRAME_HEADER_LEN);
        message.extend_from_slice(&[0xFF, 0xD8, 0xFF, 0xD9]);
        let (read, jpeg) = FrameHeader::read(&message).unwrap();
        assert_eq!(read, header);
        assert_eq!(jpeg, &[0xFF, 0xD8, 0xFF, 0xD9]);
        // Little-endian: the id's lowest byte comes first (the page reads it with DataView).
        assert_eq!(message[4], 0x08);
    }

    #[test]
    fn short_or_foreign_binary_messages_are_errors() {
        assert!(matches!(
            FrameHeader::read(&[FRAME_KIND, BINARY_VERSION]),
            Err(ProtocolError::Short {
                need: FRAME_HEADER_LEN,
                got: 2,
                ..
            })
        ));
        let mut labels = encode_labels(2, 1, &[1, 1]);
        assert!(matches!(
            FrameHeader::read(&labels),
            Err(ProtocolError::Short { .. })
        ));
        labels.resize(FRAME_HEADER_LEN, 0);
        assert!(matches!(
            FrameHeader::read(&labels),
            Err(ProtocolError::Kind { .. })
        ));
    }

    #[test]
    fn labels_round_trip_through_runs() {
        let labels = vec![0, 0, 3, 3, 3, 0, 7, 7, 0, 0, 0, 1];
        let message = encode_labels(4, 3, &labels);
        assert_eq!(message.len(), LABELS_HEADER_LEN + 6 * 6, "six runs");
        assert_eq!(decode_labels(&message).unwrap(), (4, 3, labels));
        let mut short = message.clone();
        short.truncate(message.len() - 6);
        assert!(decode_labels(&short).is_err());
        // Runs that do not cover the image.
        let wrong = encode_labels(5, 3, &[0; 12]);
        assert!(matches!(
            decode_labels(&wrong),
            Err(ProtocolError::Coverage {
                covered: 12,
                pixels: 15
            })
        ));
    }

    #[test]
    fn commands_parse_and_bad_ones_say_why() {
        assert_eq!(ClientMsg::parse(r#"{"cmd":"ready"}"#).unwrap(), ClientMsg::Ready);
        assert_eq!(
            ClientMsg::parse(r#"{"cmd":"jog","dx_um":1.5}"#).unwrap(),
            ClientMsg::Jog {
                dx_um: 1.5,
                dy_um: 0.0,
                dz_um: 0.0
            }
        );
        assert_eq!(
            ClientMsg::parse(r#"{"cmd":"stop"}"#).unwrap(),
            ClientMsg::Stop { source: None }
        );
        let start =
            ClientMsg::parse(r#"{"cmd":"start","workflow":"dissect","config":{"max_cells":2}}"#).unwrap();
        assert!(matches!(
            start,
            ClientMsg::Start {
                workflow: UiWorkflow::Dissect,
                ..
            }
        ));
        for bad in [
            "not json",
            r#"{"cmd":"fly"}"#,
            r#"{"cmd":"jog","dx_um":"far"}"#,
            r#"{"cmd":"jog","speed":3}"#,
            r#"{"nocmd":1}"#,
            "",
        ] {
            let e = ClientMsg::parse(bad).unwrap_err();
            assert!(e.starts_with("not a command"), "{bad}: {e}");
        }
        let long = "x".repeat(1000);
        assert!(ClientMsg::parse(&long).unwrap_err().chars().count() < 300);
    }

    #[test]
    fn only_watching_and_stopping_need_no_control() {
        assert!(!ClientMsg::Stop { source: None }.needs_control());
        assert!(!ClientMsg::Ready.needs_control());
        assert!(ClientMsg::Jog {
            dx_um: 1.0,
            dy_um: 0.0,
            dz_um: 0.0
        }
        .needs_control());
        assert!(ClientMsg::ResetStop { confirm: true }.needs_control());
    }
}
