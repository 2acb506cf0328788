//! A camera that follows a folder another program is writing frames into.
//!
//! Any camera software that saves frames (µManager, a vendor viewer, a script) can feed
//! micromanip: point [`FolderCamera`] at the folder it saves into. Each [`Camera::grab`]
//! delivers the next *complete* `.png`, `.tif` or `.tiff` file whose name comes after the last
//! delivered one in natural name order (`frame_9` before `frame_10`), waiting for it to appear.
//!
//! ## When a file is complete
//! A file being written must not be read half-way. Two conventions are supported, and either
//! is enough:
//! - **Rename when done** (preferred, atomic): the writer saves under a name micromanip does
//!   not read — hidden (`.frame_12.png`) or with another extension (`frame_12.png.part`,
//!   `frame_12.tmp`) — and renames it to its final name once written. Such files are never
//!   looked at; with [`FolderConfig::settle`] set to zero, a renamed file is read at once.
//! - **Stable size**: otherwise a file counts as complete once its size (non-zero) and
//!   modification time have not changed for [`FolderConfig::settle`] (100 ms by default).
//!   A file that still fails to decode after that (a writer that paused mid-file) is waited
//!   for again while it grows, and given up with [`RigError::UnreadableFrame`] after
//!   [`DECODE_ATTEMPTS`] failures at one size: a writer may pause mid-file for up to about
//!   `DECODE_ATTEMPTS × settle`.
//!
//! ## Order, time and the end
//! Files are taken strictly in name order: a file that appears with a name before the last
//! delivered one is skipped (and counted, [`FolderCamera::skipped`]), so frames never go back
//! in time. Each frame is stamped by the injected clock when it is picked up (the folder does
//! not say when the exposure was). A grab that sees no new complete file within
//! [`FolderConfig::timeout`] fails with [`RigErrorKind::Timeout`]: the writer stopped.
//! [`FolderCamera::open`] waits (the same timeout) for the first frame, which fixes the size
//! and pixel format every later frame must have.
//!
//! ## Example
//! ```
//! use std::sync::Arc;
//! use std::time::Duration;
//! use mm_core::{Frame, PixelFormat, RealClock};
//! use mm_rig::{Camera, FolderCamera, FolderConfig};
//!
//! let dir = tempfile::tempdir().unwrap();
//! // Another program writes a frame under a temporary name and renames it when done.
//! let image = image::GrayImage::from_pixel(4, 2, image::Luma([7]));
//! image.save_with_format(dir.path().join("f_1.png.part"), image::ImageFormat::Png).unwrap();
//! std::fs::rename(dir.path().join("f_1.png.part"), dir.path().join("f_1.png")).unwrap();
//!
//! let config = FolderConfig { settle: Duration::ZERO, ..FolderConfig::default() };
//! let mut camera = FolderCamera::open(dir.path(), config, Arc::new(RealClock::new())).unwrap();
//! let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
//! camera.grab(&mut frame).unwrap();
//! assert_eq!(frame.gray8().unwrap().row(0), &[7, 7, 7, 7]);
//! ```

use std::cmp::Ordering;
use std::collections::BTreeSet;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, SystemTime};

use image::ImageDecoder;
use mm_core::{Clock, Frame, PixelFormat, PixelSize, Timestamp};

use crate::camera::{Camera, CameraFormat};
use crate::error::{RigError, RigErrorKind};
use crate::replay::{
    bit_depth_of, decode_frame, natural_cmp, open_decoder, pixel_format_of, FRAME_EXTENSIONS,
};

/// Decode failures of one file at one size before it is given up.
pub const DECODE_ATTEMPTS: u32 = 3;

/// How a [`FolderCamera`] watches its folder.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FolderConfig {
    /// How often the folder is listed while waiting.
    pub poll: Duration,
    /// A file is complete once its size and modification time have not changed for this long
    /// (zero: as soon as it is seen, for writers that rename when done).
    pub settle: Duration,
    /// A grab (and opening) fails with [`RigErrorKind::Timeout`] when no new complete frame
    /// came within this.
    pub timeout: Duration,
    /// The writer's frame rate, for [`CameraFormat::fps`] (frames are stamped when picked up).
    pub fps: f64,
    /// Play the files already in the folder first (`true`), or only those that appear after
    /// opening (`false`: a live feed; the newest existing file still fixes the format).
    pub include_existing: bool,
}

impl Default for FolderConfig {
    fn default() -> Self {
        Self {
            poll: Duration::from_millis(5),
            settle: Duration::from_millis(100),
            timeout: Duration::from_secs(10),
            fps: 30.0,
            include_existing: true,
        }
    }
}

/// A file seen but not yet known to be complete.
#[derive(Clone, Debug, PartialEq)]
struct Candidate {
    path: PathBuf,
    len: u64,
    modified: Option<SystemTime>,
    /// When this size was first seen.
    since: Timestamp,
    /// Decode failures at this size.
    failures: u32,
}

/// A [`Camera`] that follows a folder being written by another program (module docs).
pub struct FolderCamera {
    folder: PathBuf,
    config: FolderConfig,
    clock: Arc<dyn Clock>,
    width: u32,
    height: u32,
    pixel_format: PixelFormat,
    pixel_size: Option<PixelSize>,
    /// Name of the last file delivered (or skipped at opening).
    last_name: Option<String>,
    candidate: Option<Candidate>,
    delivered: u64,
    /// The first frame, found complete by `open`, waits for the first grab.
    first_ready: bool,
    /// Names passed over at opening (a live feed) or given up: not late.
    passed: BTreeSet<String>,
    /// Names that appeared after a later name had been delivered.
    late: BTreeSet<String>,
    scratch: Vec<u8>,
}

impl std::fmt::Debug for FolderCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FolderCamera")
            .field("folder", &self.folder)
            .field("config", &self.config)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("pixel_format", &self.pixel_format)
            .field("last_name", &self.last_name)
            .field("delivered", &self.delivered)
            .finish_non_exhaustive()
    }
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .unwrap_or_default()
        .to_string_lossy()
        .into_owned()
}

impl FolderCamera {
    /// Starts following `folder`, waiting up to [`FolderConfig::timeout`] for a first complete
    /// frame to fix the format.
    ///
    /// # Errors
    /// [`RigError::MissingFolder`] when `folder` is not a folder, [`RigError::InvalidCommand`]
    /// for a configuration out of range, [`RigErrorKind::Timeout`] (a [`RigError::Device`])
    /// when no frame came, and the decoder's errors for an unusable first frame.
    pub fn open(
        folder: impl AsRef<Path>,
        config: FolderConfig,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, RigError> {
        let folder = folder.as_ref().to_path_buf();
        if !folder.is_dir() {
            return Err(RigError::MissingFolder { path: folder });
        }
        if !(config.fps.is_finite() && config.fps > 0.0) || config.poll.is_zero() || config.timeout.is_zero()
        {
            return Err(RigError::InvalidCommand {
                command: format!("{config:?}"),
                reason: format!(
                    "fps must be positive, poll and timeout longer than zero, for {}",
                    folder.display()
                ),
            });
        }
        let mut camera = Self {
            folder,
            config,
            clock,
            width: 0,
            height: 0,
            pixel_format: PixelFormat::Gray8,
            pixel_size: None,
            last_name: None,
            candidate: None,
            delivered: 0,
            first_ready: false,
            passed: BTreeSet::new(),
            late: BTreeSet::new(),
            scratch: Vec::new(),
        };
        if !config.include_existing {
            // Live feed: skip what is there, but let the newest file fix the format.
            let existing = camera.frame_files()?;
            camera.passed = existing.iter().map(|p| file_name(p)).collect();
            if let Some(newest) = existing.last() {
                camera.last_name = Some(file_name(newest));
                if camera.fix_format(newest).is_ok() {
                    return Ok(camera);
                }
            }
        }
        let first = loop {
            let next = camera.wait_for_complete()?;
            match camera.fix_format(&next.path) {
                Ok(()) => break next,
                // Perhaps still being written: wait for it to settle again.
                Err(RigError::UnreadableFrame { .. }) if next.failures + 1 < DECODE_ATTEMPTS => {
                    camera.candidate = Some(Candidate {
                        failures: next.failures + 1,
                        since: camera.clock.now(),
                        ..next
                    });
                    std::thread::sleep(camera.config.poll.max(camera.config.settle));
                }
                Err(e) => return Err(e),
            }
        };
        // The first frame is delivered by the first grab, not consumed here.
        camera.candidate = Some(first);
        camera.first_ready = true;
        Ok(camera)
    }

    /// Sets the pixel size written into every frame (none by default).
    pub fn with_pixel_size(mut self, pixel_size: PixelSize) -> Self {
        self.pixel_size = Some(pixel_size);
        self
    }

    /// The folder followed.
    pub fn folder(&self) -> &Path {
        &self.folder
    }

    /// Frames delivered so far.
    pub fn delivered(&self) -> u64 {
        self.delivered
    }

    /// Files skipped because they appeared with a name before the last delivered one.
    pub fn skipped(&self) -> u64 {
        self.late.len() as u64
    }

    fn device(&self) -> String {
        format!("folder camera {}", self.folder.display())
    }

    fn fix_format(&mut self, path: &Path) -> Result<(), RigError> {
        let decoder = open_decoder(path)?;
        let (width, height) = decoder.dimensions();
        let pixel_format = pixel_format_of(decoder.color_type(), path)?;
        if width == 0 || height == 0 {
            return Err(RigError::UnreadableFrame {
                reason: format!("the image is {width}x{height} pixels"),
                path: path.to_path_buf(),
            });
        }
        (self.width, self.height, self.pixel_format) = (width, height, pixel_format);
        Ok(())
    }

    /// The frame files of the folder after the last delivered name, in natural name order;
    /// counts (and forgets) files that sort before it.
    fn frame_files(&mut self) -> Result<Vec<PathBuf>, RigError> {
        let unlistable = |e: std::io::Error| RigError::UnreadableFrame {
            reason: format!("cannot list the folder: {e}"),
            path: self.folder.clone(),
        };
        let mut paths = Vec::new();
        for entry in std::fs::read_dir(&self.folder).map_err(unlistable)? {
            let Ok(entry) = entry else {
                // A file removed while listing: not ours to worry about.
                continue;
            };
            let path = entry.path();
            let name = file_name(&path);
            let is_frame = !name.starts_with('.')
                && path.extension().and_then(OsStr::to_str).is_some_and(|ext| {
                    FRAME_EXTENSIONS
                        .iter()
                        .any(|known| ext.eq_ignore_ascii_case(known))
                });
            if is_frame && path.is_file() {
                paths.push((name, path));
            }
        }
        paths.sort_by(|a, b| natural_cmp(&a.0, &b.0));
        if let Some(last) = &self.last_name {
            let before = paths
                .iter()
                .take_while(|(name, _)| natural_cmp(name, last) != Ordering::Greater)
                .count();
            // The last delivered file itself is among them; the others came late.
            for (name, _) in &paths[..before] {
                if name != last && !self.passed.contains(name) {
                    self.late.insert(name.clone());
                }
            }
            paths.drain(..before);
        }
        Ok(paths.into_iter().map(|(_, path)| path).collect())
    }

    /// Waits for the next complete file (module docs), or fails after the timeout.
    fn wait_for_complete(&mut self) -> Result<Candidate, RigError> {
        let started = self.clock.now();
        loop {
            if let Some(done) = self.poll_once()? {
                return Ok(done);
            }
            let waited = self.clock.now().saturating_since(started);
            if waited >= self.config.timeout {
                return Err(RigError::Device {
                    device: self.device(),
                    kind: RigErrorKind::Timeout,
                    message: format!(
                        "no new complete frame after {} in {:.1} s (the writer stopped?)",
                        self.last_name.as_deref().unwrap_or("the start"),
                        waited.as_secs_f64()
                    ),
                });
            }
            std::thread::sleep(self.config.poll);
        }
    }

    /// One look at the folder: the next file if it is complete.
    fn poll_once(&mut self) -> Result<Option<Candidate>, RigError> {
        let Some(next) = self.frame_files()?.into_iter().next() else {
            return Ok(None);
        };
        let Ok(meta) = std::fs::metadata(&next) else {
            return Ok(None);
        };
        let (len, modified) = (meta.len(), meta.modified().ok());
        let now = self.clock.now();
        let same = self
            .candidate
            .as_ref()
            .is_some_and(|c| c.path == next && c.len == len && c.modified == modified);
        if !same {
            let failures = match &self.candidate {
                Some(c) if c.path == next && c.len == len => c.failures,
                _ => 0,
            };
            self.candidate = Some(Candidate {
                path: next,
                len,
                modified,
                since: now,
                failures,
            });
        }
        let Some(c) = &self.candidate else {
            return Ok(None);
        };
        let settled = now.saturating_since(c.since) >= self.config.settle;
        Ok((len > 0 && settled).then(|| c.clone()))
    }
}

impl Camera for FolderCamera {
    type Error = RigError;

    fn format(&self) -> CameraFormat {
        CameraFormat {
            width: self.width,
            height: self.height,
            pixel_format: self.pixel_format,
            bit_depth: bit_depth_of(self.pixel_format),
            fps: self.config.fps,
        }
    }

    /// Waits for the next complete file, decodes it into `frame` and stamps it with its index,
    /// the clock's time at pick-up, the pixel size and the bit depth.
    fn grab(&mut self, frame: &mut Frame) -> Result<(), RigError> {
        loop {
            let next = match self.candidate.clone() {
                // Opening left the first frame waiting, complete.
                Some(c) if self.first_ready => c,
                _ => self.wait_for_complete()?,
            };
            self.first_ready = false;
            let expected = (self.width, self.height, self.pixel_format);
            match decode_frame(&next.path, expected, &mut self.scratch, frame) {
                Ok(()) => {
                    self.last_name = Some(file_name(&next.path));
                    self.candidate = None;
                    frame.info.index = self.delivered;
                    frame.info.timestamp = self.clock.now();
                    frame.info.pixel_size = self.pixel_size;
                    frame.info.bit_depth = bit_depth_of(self.pixel_format);
                    self.delivered += 1;
                    return Ok(());
                }
                Err(e) => {
                    let failures = next.failures + 1;
                    let unreadable = matches!(e, RigError::UnreadableFrame { .. });
                    if !unreadable || failures >= DECODE_ATTEMPTS {
                        // Give it up and move on, so the next grab takes the next file.
                        let name = file_name(&next.path);
                        self.passed.insert(name.clone());
                        self.last_name = Some(name);
                        self.candidate = None;
                        return Err(e);
                    }
                    // Perhaps still being written: wait for it to settle again.
                    self.candidate = Some(Candidate {
                        failures,
                        since: self.clock.now(),
                        ..next
                    });
                    std::thread::sleep(self.config.poll.max(self.config.settle));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use mm_core::RealClock;

    fn png_bytes(value: u8) -> Vec<u8> {
        let image = image::GrayImage::from_pixel(8, 4, image::Luma([value]));
        let mut bytes = Vec::new();
        image
            .write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
            .unwrap();
        bytes
    }

    fn quick() -> FolderConfig {
        FolderConfig {
            poll: Duration::from_millis(2),
            settle: Duration::from_millis(40),
            timeout: Duration::from_secs(5),
            ..FolderConfig::default()
        }
    }

    fn first_sample(frame: &Frame) -> u8 {
        frame.gray8().unwrap().row(0)[0]
    }

    /// A writer that saves each frame in two halves with a pause between: with `pause` shorter
    /// than the settle time the stable-size rule waits it out; with a longer pause the first
    /// read fails and the file is waited for again. Either way no half file is ever delivered.
    fn frames_written_in_halves_are_read_whole(pause: Duration) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().to_path_buf();
        let writer = std::thread::spawn(move || {
            for value in 1..=4u8 {
                let bytes = png_bytes(value * 10);
                let file = path.join(format!("frame_{value}.png"));
                let (head, tail) = bytes.split_at(bytes.len() / 2);
                std::fs::write(&file, head).unwrap();
                std::thread::sleep(pause);
                let mut f = std::fs::OpenOptions::new().append(true).open(&file).unwrap();
                std::io::Write::write_all(&mut f, tail).unwrap();
                drop(f);
                std::thread::sleep(Duration::from_millis(20));
            }
        });
        let mut camera = FolderCamera::open(dir.path(), quick(), Arc::new(RealClock::new())).unwrap();
        assert_eq!((camera.format().width, camera.format().height), (8, 4));
        let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
        for value in 1..=4u8 {
            camera.grab(&mut frame).unwrap();
            assert_eq!(first_sample(&frame), value * 10);
            assert_eq!(frame.info.index, u64::from(value - 1));
        }
        writer.join().unwrap();
    }

    #[test]
    fn a_short_pause_mid_file_is_waited_out() {
        frames_written_in_halves_are_read_whole(Duration::from_millis(10));
    }

    #[test]
    fn a_pause_longer_than_the_settle_time_is_retried_not_delivered() {
        frames_written_in_halves_are_read_whole(Duration::from_millis(70));
    }

    #[test]
    fn renamed_files_are_read_at_once_and_temporary_names_never() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("a_1.png"), png_bytes(1)).unwrap();
        let config = FolderConfig {
            settle: Duration::ZERO,
            timeout: Duration::from_millis(200),
            ..quick()
        };
        let mut camera = FolderCamera::open(dir.path(), config, Arc::new(RealClock::new())).unwrap();
        let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
        camera.grab(&mut frame).unwrap();
        // Half-written under temporary names: never read.
        let half = &png_bytes(2)[..20];
        std::fs::write(dir.path().join("a_2.png.part"), half).unwrap();
        std::fs::write(dir.path().join(".a_2.png"), half).unwrap();
        let e = camera.grab(&mut frame).unwrap_err();
        assert_eq!(crate::DeviceError::kind(&e), RigErrorKind::Timeout, "{e}");
        assert!(e.to_string().contains("a_1.png"), "{e}");
        std::fs::write(dir.path().join("a_2.png.part"), png_bytes(2)).unwrap();
        std::fs::rename(dir.path().join("a_2.png.part"), dir.path().join("a_2.png")).unwrap();
        camera.grab(&mut frame).unwrap();
        assert_eq!(first_sample(&frame), 2);
    }

    #[test]
    fn files_arriving_out_of_name_order_are_skipped_and_counted() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("f_10.png"), png_bytes(10)).unwrap();
        let mut camera = FolderCamera::open(dir.path(), quick(), Arc::new(RealClock::new())).unwrap();
        let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
        camera.grab(&mut frame).unwrap();
        std::fs::write(dir.path().join("f_9.png"), png_bytes(9)).unwrap();
        std::fs::write(dir.path().join("f_11.png"), png_bytes(11)).unwrap();
        camera.grab(&mut frame).unwrap();
        assert_eq!(first_sample(&frame), 11);
        assert_eq!(camera.skipped(), 1);
    }

    #[test]
    fn a_live_feed_skips_what_was_there_and_a_size_change_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("f_1.png"), png_bytes(1)).unwrap();
        let config = FolderConfig {
            include_existing: false,
            ..quick()
        };
        let mut camera = FolderCamera::open(dir.path(), config, Arc::new(RealClock::new())).unwrap();
        std::fs::write(dir.path().join("f_2.png"), png_bytes(2)).unwrap();
        let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
        camera.grab(&mut frame).unwrap();
        assert_eq!(first_sample(&frame), 2);
        let big = image::GrayImage::from_pixel(9, 4, image::Luma([3]));
        big.save(dir.path().join("f_3.png")).unwrap();
        std::fs::write(dir.path().join("f_4.png"), png_bytes(4)).unwrap();
        let e = camera.grab(&mut frame).unwrap_err();
        assert!(matches!(e, RigError::SizeMismatch { width: 9, .. }), "{e}");
        camera.grab(&mut frame).unwrap();
        assert_eq!(first_sample(&frame), 4);
    }

    #[test]
    fn an_empty_folder_times_out_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let config = FolderConfig {
            timeout: Duration::from_millis(50),
            ..quick()
        };
        let e = FolderCamera::open(dir.path(), config, Arc::new(RealClock::new())).unwrap_err();
        assert_eq!(crate::DeviceError::kind(&e), RigErrorKind::Timeout);
        assert!(e.to_string().contains(&dir.path().display().to_string()), "{e}");
    }
}
