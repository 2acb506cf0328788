//! A camera that plays back a folder of recorded frames.
//!
//! [`ReplayCamera`] lists the `.png`, `.tif`, `.tiff`, `.jpg` and `.jpeg` files of one folder (not its
//! sub-folders; other files such as `truth.csv` or `config.toml` are ignored), sorts them in
//! natural name order (`frame_2` before `frame_10`) and delivers one file per
//! [`Camera::grab`]. The first frame fixes the format: every later frame must have the same
//! size and pixel format; [`ReplayCamera::open`] reads every file's header, so a frame of
//! another size is refused, naming it, before the first grab (a file whose header cannot be
//! read fails at its own grab). A header larger than
//! [`MAX_FRAME_PIXELS`] is refused before decoding.
//!
//! | File pixels                  | Frame pixels                  |
//! |------------------------------|-------------------------------|
//! | 8-bit grey (± alpha)         | [`PixelFormat::Gray8`]        |
//! | 16-bit grey (± alpha)        | [`PixelFormat::Gray16`], 16 significant bits |
//! | 8-bit RGB, 8-bit RGBA        | [`PixelFormat::Rgb8`]         |
//! | anything else (RGB16, float) | [`RigError::UnsupportedPixels`] |
//!
//! Alpha is dropped. A PNG's `sBIT` chunk is ignored, so a 12-bit camera's frames saved as
//! 16-bit PNG report a bit depth of 16.
//!
//! A recording has no clock, so frame `n` is stamped `n / fps` seconds after the epoch
//! (fps from [`ReplayCamera::with_fps`], 30 by default).
//!
//! # Example
//! ```
//! use mm_core::{Frame, PixelFormat};
//! use mm_rig::{Camera, ReplayCamera};
//!
//! let dir = tempfile::tempdir().unwrap();
//! for frame_index in 0..3u8 {
//!     let image = image::GrayImage::from_pixel(4, 2, image::Luma([frame_index * 10]));
//!     image.save(dir.path().join(format!("frame_{frame_index}.png"))).unwrap();
//! }
//!
//! let mut camera = ReplayCamera::open(dir.path()).unwrap().with_fps(10.0).unwrap();
//! let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
//! camera.grab(&mut frame).unwrap();
//! camera.grab(&mut frame).unwrap();
//! assert_eq!((frame.width(), frame.height()), (4, 2));
//! assert_eq!(frame.gray8().unwrap().row(0), &[10, 10, 10, 10]);
//! assert_eq!(frame.info.timestamp.as_secs_f64(), 0.1);
//! ```

use std::cmp::Ordering;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};

use image::error::UnsupportedErrorKind;
use image::{ColorType, ImageDecoder, ImageError, ImageReader};
use mm_core::{Frame, PixelFormat, PixelSize, Pixels, Timestamp};

use crate::camera::{Camera, CameraFormat};
use crate::error::{RigError, RigErrorKind};

/// Frames per second assumed when none is given.
const DEFAULT_FPS: f64 = 30.0;

/// File extensions read, compared without regard to case.
pub(crate) const FRAME_EXTENSIONS: [&str; 5] = ["png", "tif", "tiff", "jpg", "jpeg"];

/// Largest frame decoded, pixels (100 Mpx: a 10k x 10k image, far beyond a microscope camera;
/// a larger header is a corrupt or hostile file that would exhaust memory).
pub const MAX_FRAME_PIXELS: u64 = 100_000_000;

/// A [`Camera`] that plays a folder of PNG/TIFF frames in natural name order.
///
/// Built with [`ReplayCamera::open`] and configured with the `with_*` builder methods. Each
/// [`Camera::grab`] decodes the next file straight into the caller's [`Frame`]; the only
/// buffer the camera owns (for files whose layout differs from the frame's, such as 16-bit
/// or RGBA) is kept between grabs, so a loop that reuses its frame does not allocate beyond
/// what the decoder itself needs.
///
/// `grab` moves on to the next file even when the current one fails, so a caller that wants
/// to skip a bad frame simply grabs again.
///
/// With [`ReplayCamera::looping`] on, indices and timestamps keep increasing from one pass to
/// the next (frame `index` is file `index % len()`), so a tracker never sees time run
/// backwards.
pub struct ReplayCamera {
    folder: PathBuf,
    paths: Vec<PathBuf>,
    width: u32,
    height: u32,
    pixel_format: PixelFormat,
    fps: f64,
    pixel_size: Option<PixelSize>,
    looping: bool,
    /// Index into `paths` of the file the next grab reads.
    next_file: usize,
    /// Completed passes through the recording (only ever non-zero when looping).
    passes: u64,
    /// Decoder output for files whose sample layout differs from the frame's.
    scratch: Vec<u8>,
}

// By hand so that the scratch buffer (megabytes of samples) stays out of debug output.
impl std::fmt::Debug for ReplayCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReplayCamera")
            .field("folder", &self.folder)
            .field("frames", &self.paths.len())
            .field("width", &self.width)
            .field("height", &self.height)
            .field("pixel_format", &self.pixel_format)
            .field("fps", &self.fps)
            .field("pixel_size", &self.pixel_size)
            .field("looping", &self.looping)
            .field("next_file", &self.next_file)
            .field("passes", &self.passes)
            .finish_non_exhaustive()
    }
}

impl ReplayCamera {
    /// Lists the frames of `folder` and decodes the first one to fix the format.
    ///
    /// Hidden files (names starting with `.`, such as the `._frame.png` files macOS leaves on
    /// shared drives) are skipped.
    ///
    /// # Errors
    /// [`RigError::MissingFolder`] when `folder` does not exist or is not a folder,
    /// [`RigError::EmptyFolder`] when it holds no frames, and [`RigError::UnreadableFrame`]
    /// or [`RigError::UnsupportedPixels`] when the first frame cannot be used (or is larger
    /// than [`MAX_FRAME_PIXELS`]), [`RigError::SizeMismatch`] naming the first later frame
    /// of another size.
    pub fn open(folder: impl AsRef<Path>) -> Result<Self, RigError> {
        let folder = folder.as_ref().to_path_buf();
        if !folder.is_dir() {
            return Err(RigError::MissingFolder { path: folder });
        }
        let paths = list_frames(&folder)?;
        let Some(first) = paths.first() else {
            return Err(RigError::EmptyFolder { path: folder });
        };

        let decoder = open_decoder(first)?;
        let (width, height) = decoder.dimensions();
        let pixel_format = pixel_format_of(decoder.color_type(), first)?;
        if width == 0 || height == 0 {
            return Err(RigError::UnreadableFrame {
                reason: format!("the image is {width}x{height} pixels"),
                path: first.clone(),
            });
        }

        let mut camera = Self {
            folder,
            paths,
            width,
            height,
            pixel_format,
            fps: DEFAULT_FPS,
            pixel_size: None,
            looping: false,
            next_file: 0,
            passes: 0,
            scratch: Vec::new(),
        };
        // Every header now, so a sequence of mixed sizes is refused before any work. A file
        // whose header cannot be read is left to its grab, which fails and moves on (a caller
        // may skip a bad frame).
        for path in &camera.paths[1..] {
            let Ok(decoder) = open_decoder(path) else {
                continue;
            };
            let (w, h) = decoder.dimensions();
            if (w, h) != (width, height) {
                return Err(RigError::SizeMismatch {
                    width: w,
                    height: h,
                    expected_width: width,
                    expected_height: height,
                    path: path.clone(),
                });
            }
        }
        // Decode the whole first frame, not just its header, so a truncated file fails here
        // rather than on the first grab.
        let mut probe = Frame::new(width, height, pixel_format).map_err(|e| RigError::UnreadableFrame {
            reason: e.to_string(),
            path: camera.paths[0].clone(),
        })?;
        camera.decode_into(0, &mut probe)?;
        Ok(camera)
    }

    /// Sets the nominal frame rate, which spaces the timestamps (frame `n` is stamped
    /// `n / fps` seconds). Default 30.
    ///
    /// # Errors
    /// [`RigError::InvalidCommand`] when `fps` is not a finite positive number.
    pub fn with_fps(mut self, fps: f64) -> Result<Self, RigError> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(RigError::InvalidCommand {
                command: format!("frame rate {fps} frames/s"),
                reason: format!(
                    "a replay's frame rate must be above 0, for {}",
                    self.folder.display()
                ),
            });
        }
        self.fps = fps;
        Ok(self)
    }

    /// Sets the pixel size written into every frame's [`mm_core::FrameInfo::pixel_size`]
    /// (none by default: a folder of images does not say what optics recorded it).
    pub fn with_pixel_size(mut self, pixel_size: PixelSize) -> Self {
        self.pixel_size = Some(pixel_size);
        self
    }

    /// Whether to start again from the first frame after the last (default `false`: grabbing
    /// past the end returns [`RigError::EndOfStream`]).
    pub fn looping(mut self, looping: bool) -> Self {
        self.looping = looping;
        self
    }

    /// Number of frames in the recording.
    pub fn len(&self) -> usize {
        self.paths.len()
    }

    /// Whether the recording has no frames (never true for an opened camera; here for
    /// symmetry with [`ReplayCamera::len`]).
    pub fn is_empty(&self) -> bool {
        self.paths.is_empty()
    }

    /// The frame files, in playing order.
    pub fn paths(&self) -> &[PathBuf] {
        &self.paths
    }

    /// The folder the frames come from.
    pub fn folder(&self) -> &Path {
        &self.folder
    }

    /// Index (into [`ReplayCamera::paths`]) of the file the next grab reads. Equals
    /// [`ReplayCamera::len`] after the last frame; the next grab then starts over when
    /// looping and returns [`RigError::EndOfStream`] otherwise.
    pub fn position(&self) -> usize {
        self.next_file
    }

    /// Makes the next grab read file `file_index` (into [`ReplayCamera::paths`]).
    ///
    /// # Errors
    /// [`RigError::InvalidCommand`] when `file_index >= len()`.
    pub fn seek(&mut self, file_index: usize) -> Result<(), RigError> {
        if file_index >= self.paths.len() {
            return Err(RigError::InvalidCommand {
                command: format!("seek({file_index})"),
                reason: format!(
                    "the recording has {} frames (indices 0 to {}) in {}",
                    self.paths.len(),
                    self.paths.len().saturating_sub(1),
                    self.folder.display()
                ),
            });
        }
        self.next_file = file_index;
        Ok(())
    }

    /// Decodes file `file_index` into `frame`, reshaped to the sequence's format.
    fn decode_into(&mut self, file_index: usize, frame: &mut Frame) -> Result<(), RigError> {
        let expected = (self.width, self.height, self.pixel_format);
        decode_frame(&self.paths[file_index], expected, &mut self.scratch, frame)
    }

    fn timestamp_of(&self, index: u64) -> Result<Timestamp, RigError> {
        Timestamp::try_from_secs(index as f64 / self.fps).map_err(|e| RigError::Device {
            device: format!("replay camera {}", self.folder.display()),
            kind: RigErrorKind::OutOfRange,
            message: e.to_string(),
        })
    }
}

impl Camera for ReplayCamera {
    type Error = RigError;

    fn format(&self) -> CameraFormat {
        CameraFormat {
            width: self.width,
            height: self.height,
            pixel_format: self.pixel_format,
            bit_depth: bit_depth_of(self.pixel_format),
            fps: self.fps,
        }
    }

    /// Decodes the next file into `frame` and stamps it with its index, `index / fps`, the
    /// pixel size and the bit depth. The position moves on even when the file fails; the
    /// frame's contents are then unspecified.
    fn grab(&mut self, frame: &mut Frame) -> Result<(), RigError> {
        if self.next_file >= self.paths.len() {
            if !self.looping || self.paths.is_empty() {
                return Err(RigError::EndOfStream {
                    frames: self.paths.len() as u64,
                    path: self.folder.clone(),
                });
            }
            self.next_file = 0;
            self.passes += 1;
        }
        let file_index = self.next_file;
        self.next_file += 1;

        let index = self.passes * self.paths.len() as u64 + file_index as u64;
        let timestamp = self.timestamp_of(index)?;
        self.decode_into(file_index, frame)?;
        frame.info.index = index;
        frame.info.timestamp = timestamp;
        frame.info.pixel_size = self.pixel_size;
        frame.info.bit_depth = bit_depth_of(self.pixel_format);
        Ok(())
    }
}

/// Decodes the image file at `path` into `frame`, which is reshaped to `expected` (width,
/// height, pixel format); a file of another size or format is an error. `scratch` holds the
/// decoder's output for files whose sample layout differs from the frame's.
pub(crate) fn decode_frame(
    path: &Path,
    expected: (u32, u32, PixelFormat),
    scratch: &mut Vec<u8>,
    frame: &mut Frame,
) -> Result<(), RigError> {
    let (expected_width, expected_height, expected_format) = expected;
    let unreadable = |reason: String| RigError::UnreadableFrame {
        reason,
        path: path.to_path_buf(),
    };

    let decoder = open_decoder(path)?;
    let color = decoder.color_type();
    let pixel_format = pixel_format_of(color, path)?;
    let (width, height) = decoder.dimensions();
    if (width, height) != (expected_width, expected_height) {
        return Err(RigError::SizeMismatch {
            width,
            height,
            expected_width,
            expected_height,
            path: path.to_path_buf(),
        });
    }
    if pixel_format != expected_format {
        return Err(unreadable(format!(
            "pixels are {} but the first frame's are {}",
            color_name(color),
            expected_format
        )));
    }

    // The decoder's own limit (512 MiB by default) is only checked when it allocates; we
    // allocate its output, so check before a corrupt header can make us ask for terabytes.
    let total_bytes = decoder.total_bytes();
    image::Limits::default()
        .reserve(total_bytes)
        .map_err(|e| unreadable(e.to_string()))?;
    let total_bytes = usize::try_from(total_bytes).map_err(|e| unreadable(e.to_string()))?;
    frame
        .reshape(width, height, pixel_format)
        .map_err(|e| unreadable(e.to_string()))?;

    match (color, frame.pixels_mut()) {
        // Same layout as the frame: decode in place.
        (ColorType::L8, Pixels::Gray8(samples)) | (ColorType::Rgb8, Pixels::Rgb8(samples)) => {
            // Decoders assert on a wrong buffer length; make that an error, not a panic.
            if samples.len() != total_bytes {
                return Err(unreadable(buffer_mismatch(total_bytes, samples.len())));
            }
            decoder
                .read_image(samples)
                .map_err(|e| unreadable(e.to_string()))?;
        }
        (_, pixels) => {
            scratch.resize(total_bytes, 0);
            decoder
                .read_image(scratch)
                .map_err(|e| unreadable(e.to_string()))?;
            // `read_image` writes multi-byte samples in native byte order.
            let copied = match (color, pixels) {
                (ColorType::La8, Pixels::Gray8(samples)) => {
                    copy_samples(scratch, 2, samples, |bytes, out| *out = bytes[0])
                }
                (ColorType::L16, Pixels::Gray16(samples)) => {
                    copy_samples(scratch, 2, samples, |bytes, out| {
                        *out = u16::from_ne_bytes([bytes[0], bytes[1]]);
                    })
                }
                (ColorType::La16, Pixels::Gray16(samples)) => {
                    copy_samples(scratch, 4, samples, |bytes, out| {
                        *out = u16::from_ne_bytes([bytes[0], bytes[1]]);
                    })
                }
                (ColorType::Rgba8, Pixels::Rgb8(samples)) => {
                    let pixel_count = samples.len() / 3;
                    let fits = scratch.len() == pixel_count * 4;
                    for (rgba, rgb) in scratch.chunks_exact(4).zip(samples.chunks_exact_mut(3)) {
                        rgb.copy_from_slice(&rgba[..3]);
                    }
                    fits
                }
                _ => false,
            };
            if !copied {
                return Err(unreadable(format!(
                    "the decoder's {} output does not fill a {width}x{height} {pixel_format} frame",
                    color_name(color)
                )));
            }
        }
    }
    Ok(())
}

pub(crate) fn bit_depth_of(pixel_format: PixelFormat) -> u8 {
    match pixel_format {
        PixelFormat::Gray16 => 16,
        PixelFormat::Gray8 | PixelFormat::Rgb8 => 8,
    }
}

/// Writes one output sample per `bytes_per_pixel` input bytes; false when the counts differ.
fn copy_samples<T>(
    input: &[u8],
    bytes_per_pixel: usize,
    output: &mut [T],
    convert: impl Fn(&[u8], &mut T),
) -> bool {
    if input.len() != output.len() * bytes_per_pixel {
        return false;
    }
    for (bytes, out) in input.chunks_exact(bytes_per_pixel).zip(output) {
        convert(bytes, out);
    }
    true
}

fn buffer_mismatch(expected: usize, actual: usize) -> String {
    format!("the decoder writes {expected} bytes but the frame holds {actual}")
}

/// The frame files of `folder`, in natural name order.
fn list_frames(folder: &Path) -> Result<Vec<PathBuf>, RigError> {
    let unlistable = |e: std::io::Error| RigError::UnreadableFrame {
        reason: format!("cannot list the folder: {e}"),
        path: folder.into(),
    };
    let mut paths = Vec::new();
    for entry in std::fs::read_dir(folder).map_err(unlistable)? {
        let path = entry.map_err(unlistable)?.path();
        let hidden = path
            .file_name()
            .and_then(OsStr::to_str)
            .is_some_and(|name| name.starts_with('.'));
        let is_frame = path.extension().and_then(OsStr::to_str).is_some_and(|ext| {
            FRAME_EXTENSIONS
                .iter()
                .any(|known| ext.eq_ignore_ascii_case(known))
        });
        // `is_file` follows symbolic links, so a folder of links to frames plays too.
        if is_frame && !hidden && path.is_file() {
            paths.push(path);
        }
    }
    paths.sort_by(|a, b| {
        let name_a = a.file_name().unwrap_or_default().to_string_lossy();
        let name_b = b.file_name().unwrap_or_default().to_string_lossy();
        natural_cmp(&name_a, &name_b).then_with(|| a.cmp(b))
    });
    Ok(paths)
}

/// Orders names as people do: runs of ASCII digits compare by value (`frame_2` < `frame_10`),
/// everything else character by character; names equal that way (`frame_01`, `frame_1`) fall
/// back to plain lexicographic order so the order is total.
pub(crate) fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut rest_a, mut rest_b) = (a, b);
    loop {
        match (rest_a.chars().next(), rest_b.chars().next()) {
            (None, None) => return a.cmp(b),
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(char_a), Some(char_b)) if char_a.is_ascii_digit() && char_b.is_ascii_digit() => {
                let (digits_a, after_a) = split_digits(rest_a);
                let (digits_b, after_b) = split_digits(rest_b);
                // Compare by value without parsing, so a run of any length cannot overflow.
                let value_a = digits_a.trim_start_matches('0');
                let value_b = digits_b.trim_start_matches('0');
                let by_value = value_a
                    .len()
                    .cmp(&value_b.len())
                    .then_with(|| value_a.cmp(value_b));
                if by_value != Ordering::Equal {
                    return by_value;
                }
                (rest_a, rest_b) = (after_a, after_b);
            }
            (Some(char_a), Some(char_b)) => {
                if char_a != char_b {
                    return char_a.cmp(&char_b);
                }
                (rest_a, rest_b) = (&rest_a[char_a.len_utf8()..], &rest_b[char_b.len_utf8()..]);
            }
        }
    }
}

/// Splits `s` after its leading ASCII digits.
fn split_digits(s: &str) -> (&str, &str) {
    let end = s.find(|c: char| !c.is_ascii_digit()).unwrap_or(s.len());
    s.split_at(end)
}

pub(crate) fn open_decoder(path: &Path) -> Result<impl ImageDecoder, RigError> {
    let unreadable = |reason: String| RigError::UnreadableFrame {
        reason,
        path: path.to_path_buf(),
    };
    // The extension gives a first guess; the file's signature overrides it, so a PNG saved
    // as `.tif` still plays.
    let reader = ImageReader::open(path)
        .and_then(ImageReader::with_guessed_format)
        .map_err(|e| unreadable(e.to_string()))?;
    let decoder = reader.into_decoder().map_err(|e| match e {
        ImageError::Unsupported(unsupported) => match unsupported.kind() {
            UnsupportedErrorKind::Color(color) => RigError::UnsupportedPixels {
                color: format!("{color:?}"),
                path: path.to_path_buf(),
            },
            _ => unreadable(unsupported.to_string()),
        },
        other => unreadable(other.to_string()),
    })?;
    let (width, height) = decoder.dimensions();
    let pixels = u64::from(width) * u64::from(height);
    if pixels > MAX_FRAME_PIXELS {
        return Err(unreadable(format!(
            "the image is {width}x{height} pixels ({:.0} Mpx), more than the {} Mpx limit",
            pixels as f64 / 1e6,
            MAX_FRAME_PIXELS / 1_000_000
        )));
    }
    Ok(decoder)
}

/// The frame format a decoder's output maps to (alpha is dropped).
pub(crate) fn pixel_format_of(color: ColorType, path: &Path) -> Result<PixelFormat, RigError> {
    match color {
        ColorType::L8 | ColorType::La8 => Ok(PixelFormat::Gray8),
        ColorType::L16 | ColorType::La16 => Ok(PixelFormat::Gray16),
        ColorType::Rgb8 | ColorType::Rgba8 => Ok(PixelFormat::Rgb8),
        other => Err(RigError::UnsupportedPixels {
            color: color_name(other),
            path: path.to_path_buf(),
        }),
    }
}

fn color_name(color: ColorType) -> String {
    match color {
        ColorType::L8 => "8-bit grey".into(),
        ColorType::La8 => "8-bit grey with alpha".into(),
        ColorType::Rgb8 => "8-bit RGB".into(),
        ColorType::Rgba8 => "8-bit RGBA".into(),
        ColorType::L16 => "16-bit grey".into(),
        ColorType::La16 => "16-bit grey with alpha".into(),
        ColorType::Rgb16 => "16-bit RGB".into(),
        ColorType::Rgba16 => "16-bit RGBA".into(),
        ColorType::Rgb32F => "32-bit float RGB".into(),
        ColorType::Rgba32F => "32-bit float RGBA".into(),
        // `ColorType` is non-exhaustive: name future variants by their Rust name.
        other => format!("{other:?}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order_compares_digit_runs_by_value() {
        let mut names = vec![
            "frame_10", "frame_2", "frame_1", "frame_01", "a", "frame_1b", "frame_1a", "Frame_3",
        ];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            names,
            ["Frame_3", "a", "frame_01", "frame_1", "frame_1a", "frame_1b", "frame_2", "frame_10"]
        );
        let huge = "x99999999999999999999999999999";
        assert_eq!(
            natural_cmp(huge, "x100000000000000000000000000000"),
            Ordering::Less
        );
        assert_eq!(natural_cmp("t1_9", "t1_10"), Ordering::Less);
        assert_eq!(natural_cmp("same", "same"), Ordering::Equal);
    }

    #[test]
    fn unknown_color_types_are_named() {
        let e = pixel_format_of(ColorType::Rgb16, Path::new("/rec/f.png")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "unsupported pixel type 16-bit RGB: expected 8- or 16-bit grey or 8-bit RGB: /rec/f.png"
        );
    }
}
