//! Device errors and the kinds every driver maps them to.

/// What went wrong with a device, in terms a workflow can act on without knowing the driver
/// (the embedded-hal pattern): a timeout or disconnection stops motion, an out-of-range command
/// is refused, the end of a recording ends the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RigErrorKind {
    /// The device did not answer in time.
    Timeout,
    /// The device is gone (cable, power, USB reset).
    Disconnected,
    /// A command or reading lies outside the device's range.
    OutOfRange,
    /// An axis hit a limit switch.
    LimitSwitch,
    /// A command was malformed (e.g. NaN coordinates, negative speed).
    InvalidCommand,
    /// A recorded sequence has no more frames.
    EndOfStream,
    /// Input data (a file, a frame) could not be read or decoded.
    BadData,
    /// Anything else the driver reports.
    Other,
}

impl std::fmt::Display for RigErrorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RigErrorKind::Timeout => "timeout",
            RigErrorKind::Disconnected => "disconnected",
            RigErrorKind::OutOfRange => "out of range",
            RigErrorKind::LimitSwitch => "limit switch",
            RigErrorKind::InvalidCommand => "invalid command",
            RigErrorKind::EndOfStream => "end of stream",
            RigErrorKind::BadData => "bad data",
            RigErrorKind::Other => "other",
        })
    }
}

/// An error from a device driver, classified by [`RigErrorKind`].
pub trait DeviceError: std::error::Error + Send + Sync + 'static {
    /// The kind of fault, so callers can react without knowing the driver.
    fn kind(&self) -> RigErrorKind;
}

/// The error of the devices in this crate (and of simple drivers that need nothing richer).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigError {
    /// A command was refused before reaching the device.
    #[error("invalid command {command}: {reason}")]
    InvalidCommand {
        /// The command, as the caller gave it.
        command: String,
        /// Why it was refused.
        reason: String,
    },
    /// A device fault.
    #[error("{device}: {kind}: {message}")]
    Device {
        /// Which device.
        device: String,
        /// What kind of fault.
        kind: RigErrorKind,
        /// Details from the device.
        message: String,
    },
    /// A recorded sequence has no more frames.
    #[error("end of the recorded sequence after {frames} frames in {path}")]
    EndOfStream {
        /// Frames played.
        frames: u64,
        /// The folder.
        path: std::path::PathBuf,
    },
    /// The replay folder does not exist or is not a folder.
    #[error("frame folder not found or not a folder: {path}")]
    MissingFolder {
        /// The folder asked for.
        path: std::path::PathBuf,
    },
    /// The replay folder has no PNG or TIFF frames.
    #[error("no .png or .tif/.tiff frames in {path}")]
    EmptyFolder {
        /// The folder.
        path: std::path::PathBuf,
    },
    /// A frame file could not be read or decoded.
    #[error("cannot read frame: {reason}: {path}")]
    UnreadableFrame {
        /// What failed.
        reason: String,
        /// The file.
        path: std::path::PathBuf,
    },
    /// A frame's size differs from the first frame's.
    #[error(
        "frame is {width}x{height} but the sequence started at {expected_width}x{expected_height}: {path}"
    )]
    SizeMismatch {
        /// This frame's width.
        width: u32,
        /// This frame's height.
        height: u32,
        /// The first frame's width.
        expected_width: u32,
        /// The first frame's height.
        expected_height: u32,
        /// The file.
        path: std::path::PathBuf,
    },
    /// A frame's pixel type is not one micromanip reads.
    #[error("unsupported pixel type {color}: expected 8- or 16-bit grey or 8-bit RGB: {path}")]
    UnsupportedPixels {
        /// The pixel type found.
        color: String,
        /// The file.
        path: std::path::PathBuf,
    },
}

impl DeviceError for RigError {
    fn kind(&self) -> RigErrorKind {
        match self {
            RigError::InvalidCommand { .. } => RigErrorKind::InvalidCommand,
            RigError::Device { kind, .. } => *kind,
            RigError::EndOfStream { .. } => RigErrorKind::EndOfStream,
            RigError::MissingFolder { .. }
            | RigError::EmptyFolder { .. }
            | RigError::UnreadableFrame { .. }
            | RigError::SizeMismatch { .. }
            | RigError::UnsupportedPixels { .. } => RigErrorKind::BadData,
        }
    }
}
