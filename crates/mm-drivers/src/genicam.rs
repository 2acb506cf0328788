//! GenICam cameras (GigE Vision, USB3 Vision) through the system's Aravis 0.8 library
//! (feature `genicam`; `libaravis-dev` and `libusb-1.0-0-dev` to build).
//!
//! [`GenicamCamera::open`] opens one camera *by its address or id* — never by discovery, which
//! in Aravis broadcasts on every network interface — sets the configured pixel format,
//! exposure, gain, region of interest and frame rate, reads back what the camera took, and
//! starts a continuous acquisition with [`STREAM_BUFFERS`] buffers. Each [`Camera::grab`] pops
//! the next complete buffer (or fails with [`RigErrorKind::Timeout`]) and converts it:
//!
//! | GenICam pixel format | frame |
//! |---|---|
//! | `Mono8` | [`PixelFormat::Gray8`] |
//! | `Mono12` (unpacked, 16-bit LE) | [`PixelFormat::Gray16`], bit depth 12 |
//! | `Mono16` | [`PixelFormat::Gray16`], bit depth 16 |
//! | `BayerRG8`, `BayerGR8`, `BayerGB8`, `BayerBG8` | [`PixelFormat::Rgb8`], bilinear demosaicing |
//!
//! Timestamps: the camera's own (ns, its clock) relative to its first frame, placed on the
//! injected clock's time of that first frame, so frame spacing is the camera's; cameras that
//! stamp 0 get the injected clock's time at the pop. A buffer the camera delivered incomplete
//! (lost packets) is returned to the stream and reported as [`RigErrorKind::BadData`]; the next
//! grab takes the next frame.

use std::sync::Arc;
use std::time::Duration;

use aravis::prelude::*;
use aravis::{AcquisitionMode, Buffer, BufferStatus};
use mm_core::{Clock, Frame, PixelFormat, PixelSize, Pixels, Timestamp};
use mm_rig::{Camera, CameraFormat, DeviceError, RigErrorKind};

/// Buffers queued on the stream (a grab loop that keeps up never waits on a free buffer).
pub const STREAM_BUFFERS: usize = 4;

/// What to open and how to set it.
#[derive(Clone, Debug, PartialEq)]
pub struct GenicamConfig {
    /// The camera's address (GigE Vision, e.g. `192.168.10.20`) or Aravis id (USB3 Vision, or
    /// `Vendor-Model-Serial`). Required: opening "the first camera" would need discovery.
    pub address: Option<String>,
    /// The pixel format to set (`Mono8`, `Mono12`, `Mono16`, `BayerRG8`, …); `None` keeps the
    /// camera's.
    pub pixel_format: Option<String>,
    /// Exposure time, µs.
    pub exposure_us: Option<f64>,
    /// Analogue gain, dB.
    pub gain_db: Option<f64>,
    /// Region of interest `[x, y, width, height]`, px.
    pub roi: Option<[u32; 4]>,
    /// Acquisition frame rate, frames/s.
    pub fps: Option<f64>,
    /// A grab fails after this long without a frame.
    pub timeout: Duration,
    /// Pixel size on the specimen written into every frame, µm/px.
    pub um_per_px: Option<f64>,
}

/// Errors of the GenICam camera.
#[derive(Debug, thiserror::Error)]
pub enum GenicamError {
    /// The camera could not be opened (not there, or busy).
    #[error("cannot open the GenICam camera {address:?}: {message}")]
    Open {
        /// What was asked for.
        address: String,
        /// Aravis's message.
        message: String,
    },
    /// A feature could not be set or read.
    #[error("GenICam camera {address:?}: {feature} = {value}: {message}")]
    Feature {
        /// The camera.
        address: String,
        /// The feature.
        feature: &'static str,
        /// The value asked.
        value: String,
        /// Aravis's message.
        message: String,
    },
    /// No frame in time.
    #[error("GenICam camera {address:?}: no frame within {waited_ms} ms")]
    Timeout {
        /// The camera.
        address: String,
        /// How long it waited.
        waited_ms: u64,
    },
    /// A frame came incomplete (lost packets) or in an unexpected shape.
    #[error("GenICam camera {address:?}: frame {frame_id} unusable: {reason}")]
    BadFrame {
        /// The camera.
        address: String,
        /// The camera's frame id.
        frame_id: u64,
        /// What was wrong.
        reason: String,
    },
    /// The camera delivers a pixel format micromanip does not read.
    #[error("GenICam camera {address:?}: pixel format {format} is not read; set Mono8, Mono12, Mono16 or an 8-bit Bayer format")]
    UnsupportedFormat {
        /// The camera.
        address: String,
        /// The format's name.
        format: String,
    },
}

impl DeviceError for GenicamError {
    fn kind(&self) -> RigErrorKind {
        match self {
            GenicamError::Open { .. } => RigErrorKind::Disconnected,
            GenicamError::Feature { .. } => RigErrorKind::InvalidCommand,
            GenicamError::Timeout { .. } => RigErrorKind::Timeout,
            GenicamError::BadFrame { .. } | GenicamError::UnsupportedFormat { .. } => RigErrorKind::BadData,
        }
    }
}

/// A GenICam camera that Aravis's discovery found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DiscoveredCamera {
    /// Aravis's device id (what `camera.address` may also be set to).
    pub id: String,
    /// Vendor name.
    pub vendor: String,
    /// Model name.
    pub model: String,
    /// `GigEVision` or `USB3Vision`.
    pub protocol: String,
    /// The camera's network address (GigE Vision), empty for USB.
    pub address: String,
}

/// Discovery could not run.
#[derive(Debug, thiserror::Error)]
#[error("cannot run Aravis's camera discovery: it may run once per process")]
pub struct DiscoveryError;

/// Lists the GenICam cameras Aravis finds: USB3 Vision by enumerating the USB bus, GigE Vision
/// by a discovery **broadcast on every network interface**. Only on a user's explicit request
/// (`devices list --discover-cameras`); cameras are opened by address otherwise, and no test
/// calls this. Aravis's global state allows one call per process.
pub fn discover_cameras() -> Result<Vec<DiscoveredCamera>, DiscoveryError> {
    let aravis = aravis::Aravis::initialize().map_err(|_| DiscoveryError)?;
    let text = |c: &std::ffi::CString| c.to_string_lossy().into_owned();
    Ok(aravis
        .get_device_list()
        .iter()
        .map(|d| DiscoveredCamera {
            id: text(&d.id),
            vendor: text(&d.vendor),
            model: text(&d.model),
            protocol: text(&d.protocol),
            address: text(&d.address),
        })
        .collect())
}

/// How a buffer's samples become a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Layout {
    Mono8,
    Mono16 {
        bits: u8,
    },
    /// Colour of the top-left 2x2 cell, in reading order: 0 = R, 1 = G, 2 = B.
    Bayer([usize; 4]),
}

fn layout_of(name: &str) -> Option<Layout> {
    Some(match name {
        "Mono8" => Layout::Mono8,
        "Mono12" => Layout::Mono16 { bits: 12 },
        "Mono16" => Layout::Mono16 { bits: 16 },
        "BayerRG8" => Layout::Bayer([0, 1, 1, 2]),
        "BayerGR8" => Layout::Bayer([1, 0, 2, 1]),
        "BayerGB8" => Layout::Bayer([1, 2, 0, 1]),
        "BayerBG8" => Layout::Bayer([2, 1, 1, 0]),
        _ => return None,
    })
}

/// An open GenICam camera, acquiring.
pub struct GenicamCamera {
    address: String,
    camera: aravis::Camera,
    stream: aravis::Stream,
    layout: Layout,
    format: CameraFormat,
    timeout: Duration,
    pixel_size: Option<PixelSize>,
    clock: Arc<dyn Clock>,
    index: u64,
    /// The camera's timestamp of the first frame, and the clock's time then.
    first: Option<(u64, Timestamp)>,
    description: String,
}

impl std::fmt::Debug for GenicamCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GenicamCamera")
            .field("address", &self.address)
            .field("layout", &self.layout)
            .field("format", &self.format)
            .field("index", &self.index)
            .finish_non_exhaustive()
    }
}

impl GenicamCamera {
    /// Opens the camera, sets it up and starts acquiring (module docs).
    pub fn open(config: GenicamConfig, clock: Arc<dyn Clock>) -> Result<Self, GenicamError> {
        let Some(address) = config.address.clone() else {
            return Err(GenicamError::Open {
                address: String::new(),
                message:
                    "give the camera's address or id (micromanip does not run discovery, which broadcasts)"
                        .into(),
            });
        };
        let camera = aravis::Camera::new(Some(&address)).map_err(|e| GenicamError::Open {
            address: address.clone(),
            message: e.to_string(),
        })?;
        let feature = |feature: &'static str, value: String| {
            let address = address.clone();
            move |e: aravis::glib::Error| GenicamError::Feature {
                address,
                feature,
                value,
                message: e.to_string(),
            }
        };
        if let Some(name) = &config.pixel_format {
            camera
                .set_pixel_format_from_string(name)
                .map_err(feature("PixelFormat", name.clone()))?;
        }
        if let Some([x, y, w, h]) = config.roi {
            let to_i32 = |v: u32| i32::try_from(v).unwrap_or(i32::MAX);
            camera
                .set_region(to_i32(x), to_i32(y), to_i32(w), to_i32(h))
                .map_err(feature("Region", format!("{x},{y},{w},{h}")))?;
        }
        if let Some(us) = config.exposure_us {
            camera
                .set_exposure_time(us)
                .map_err(feature("ExposureTime", us.to_string()))?;
        }
        if let Some(db) = config.gain_db {
            camera.set_gain(db).map_err(feature("Gain", db.to_string()))?;
        }
        if let Some(fps) = config.fps {
            camera
                .set_frame_rate(fps)
                .map_err(feature("AcquisitionFrameRate", fps.to_string()))?;
        }
        let name = camera
            .pixel_format_as_string()
            .map_err(feature("PixelFormat", "read".into()))?
            .to_string();
        let layout = layout_of(&name).ok_or_else(|| GenicamError::UnsupportedFormat {
            address: address.clone(),
            format: name.clone(),
        })?;
        let (_, _, width, height) = camera.region().map_err(feature("Region", "read".into()))?;
        let fps = camera.frame_rate().unwrap_or(config.fps.unwrap_or(0.0));
        let (pixel_format, bit_depth) = match layout {
            Layout::Mono8 => (PixelFormat::Gray8, 8),
            Layout::Mono16 { bits } => (PixelFormat::Gray16, bits),
            Layout::Bayer(_) => (PixelFormat::Rgb8, 8),
        };
        let format = CameraFormat {
            width: u32::try_from(width).unwrap_or(0),
            height: u32::try_from(height).unwrap_or(0),
            pixel_format,
            bit_depth,
            fps,
        };
        let vendor = camera.vendor_name().map(|s| s.to_string()).unwrap_or_default();
        let model = camera.model_name().map(|s| s.to_string()).unwrap_or_default();
        let serial = camera
            .device_serial_number()
            .map(|s| s.to_string())
            .unwrap_or_default();
        let description = format!(
            "GenICam camera {vendor} {model} (serial {serial}) at {address}, {name} {}x{} at {fps:.1} fps",
            format.width, format.height
        );
        let payload = camera.payload().map_err(feature("PayloadSize", "read".into()))?;
        let stream = camera
            .create_stream()
            .map_err(feature("stream", "create".into()))?;
        for _ in 0..STREAM_BUFFERS {
            stream.push_buffer(Buffer::new_allocate(payload as usize));
        }
        camera
            .set_acquisition_mode(AcquisitionMode::Continuous)
            .map_err(feature("AcquisitionMode", "Continuous".into()))?;
        camera
            .start_acquisition()
            .map_err(feature("AcquisitionStart", "execute".into()))?;
        Ok(Self {
            address,
            camera,
            stream,
            layout,
            format,
            timeout: config.timeout,
            pixel_size: config.um_per_px.map(|um_per_px| PixelSize { um_per_px }),
            clock,
            index: 0,
            first: None,
            description,
        })
    }

    /// Vendor, model, serial number, address, pixel format, size and frame rate.
    pub fn describe(&self) -> String {
        self.description.clone()
    }

    fn bad(&self, frame_id: u64, reason: String) -> GenicamError {
        GenicamError::BadFrame {
            address: self.address.clone(),
            frame_id,
            reason,
        }
    }

    fn fill(&self, buffer: &Buffer, frame: &mut Frame) -> Result<(), GenicamError> {
        let frame_id = buffer.frame_id();
        if buffer.status() != BufferStatus::Success {
            return Err(self.bad(frame_id, format!("status {:?} (lost packets?)", buffer.status())));
        }
        let (w, h) = (buffer.image_width(), buffer.image_height());
        let (Ok(width), Ok(height)) = (u32::try_from(w), u32::try_from(h)) else {
            return Err(self.bad(frame_id, format!("size {w}x{h}")));
        };
        let data = buffer.image_data();
        let n = width as usize * height as usize;
        frame
            .reshape(width, height, self.format.pixel_format)
            .map_err(|e| self.bad(frame_id, e.to_string()))?;
        let short = |need: usize| {
            self.bad(
                frame_id,
                format!("{} bytes for a {width}x{height} frame needing {need}", data.len()),
            )
        };
        match (self.layout, frame.pixels_mut()) {
            (Layout::Mono8, Pixels::Gray8(out)) => {
                let src = data.get(..n).ok_or_else(|| short(n))?;
                out.copy_from_slice(src);
            }
            (Layout::Mono16 { .. }, Pixels::Gray16(out)) => {
                let src = data.get(..2 * n).ok_or_else(|| short(2 * n))?;
                for (o, b) in out.iter_mut().zip(src.chunks_exact(2)) {
                    *o = u16::from_le_bytes([b[0], b[1]]);
                }
            }
            (Layout::Bayer(pattern), Pixels::Rgb8(out)) => {
                let src = data.get(..n).ok_or_else(|| short(n))?;
                demosaic_bilinear(src, width as usize, height as usize, pattern, out);
            }
            _ => return Err(self.bad(frame_id, "frame and layout disagree".into())),
        }
        if let Layout::Mono16 { bits } = self.layout {
            frame
                .set_bit_depth(bits)
                .map_err(|e| self.bad(frame_id, e.to_string()))?;
        }
        Ok(())
    }
}

/// Bilinear demosaicing of an 8-bit Bayer mosaic: each output channel is the sample where the
/// filter passes it, else the mean of the 3x3 neighbours (inside the image) that pass it.
/// `pattern`: the colours (0 R, 1 G, 2 B) of the top-left 2x2 cell in reading order.
pub fn demosaic_bilinear(mosaic: &[u8], width: usize, height: usize, pattern: [usize; 4], rgb: &mut [u8]) {
    let colour = |x: usize, y: usize| pattern[(y % 2) * 2 + x % 2];
    for y in 0..height {
        for x in 0..width {
            let mut sum = [0u32; 3];
            let mut count = [0u32; 3];
            let own = colour(x, y);
            for ny in y.saturating_sub(1)..(y + 2).min(height) {
                for nx in x.saturating_sub(1)..(x + 2).min(width) {
                    let c = colour(nx, ny);
                    sum[c] += u32::from(mosaic[ny * width + nx]);
                    count[c] += 1;
                }
            }
            let out = &mut rgb[(y * width + x) * 3..(y * width + x) * 3 + 3];
            for c in 0..3 {
                out[c] = if c == own {
                    mosaic[y * width + x]
                } else {
                    (sum[c] + count[c] / 2)
                        .checked_div(count[c])
                        .map_or(0, |v| v as u8)
                };
            }
        }
    }
}

impl Camera for GenicamCamera {
    type Error = GenicamError;

    fn format(&self) -> CameraFormat {
        self.format
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), GenicamError> {
        let timeout_us = u64::try_from(self.timeout.as_micros()).unwrap_or(u64::MAX);
        let Some(buffer) = self.stream.timeout_pop_buffer(timeout_us) else {
            return Err(GenicamError::Timeout {
                address: self.address.clone(),
                waited_ms: self.timeout.as_millis() as u64,
            });
        };
        let filled = self.fill(&buffer, frame);
        let camera_ns = buffer.timestamp();
        // The buffer goes back to the stream whatever it held.
        self.stream.push_buffer(buffer);
        filled?;
        let now = self.clock.now();
        let timestamp = match (self.first, camera_ns) {
            (_, 0) => now,
            (None, t) => {
                self.first = Some((t, now));
                now
            }
            (Some((t0, at)), t) => at.after(Duration::from_nanos(t.saturating_sub(t0))),
        };
        frame.info.index = self.index;
        frame.info.timestamp = timestamp;
        frame.info.pixel_size = self.pixel_size;
        self.index += 1;
        Ok(())
    }
}

impl Drop for GenicamCamera {
    fn drop(&mut self) {
        let _ = self.camera.stop_acquisition();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bayer_patterns_put_each_colour_back_where_it_was_sampled() {
        // A flat colour (R 200, G 100, B 50) through each filter comes back flat.
        for name in ["BayerRG8", "BayerGR8", "BayerGB8", "BayerBG8"] {
            let Some(Layout::Bayer(pattern)) = layout_of(name) else {
                panic!("{name} is a Bayer layout");
            };
            let level = [200u8, 100, 50];
            let (w, h) = (6, 4);
            let mosaic: Vec<u8> = (0..w * h)
                .map(|i| level[pattern[((i / w) % 2) * 2 + (i % w) % 2]])
                .collect();
            let mut rgb = vec![0u8; w * h * 3];
            demosaic_bilinear(&mosaic, w, h, pattern, &mut rgb);
            assert!(rgb.chunks_exact(3).all(|p| p == level), "{name}: {rgb:?}");
        }
        assert_eq!(layout_of("Mono12"), Some(Layout::Mono16 { bits: 12 }));
        assert_eq!(layout_of("RGB8"), None);
    }
}
