//! JPEG encoding of live-view frames (8-bit grey, 16-bit grey scaled by its bit depth, RGB),
//! into buffers kept from frame to frame.

use jpeg_encoder::{ColorType, Encoder};
use mm_core::{Frame, Pixels};

/// Quality of the live view: 80 keeps the needle's edge and the cells' texture, ~75 KB and
/// ~6 ms a 1280x1024 grey frame (docs/reference/ui-and-interop.md A.5); below 90 the encoder subsamples colour
/// 4:2:0.
pub const LIVE_QUALITY: u8 = 80;

/// A frame could not be encoded.
#[derive(Debug, thiserror::Error)]
#[error("cannot encode a {width}x{height} frame as JPEG: {reason}")]
pub struct EncodeError {
    width: u32,
    height: u32,
    reason: String,
}

/// Encodes frames, keeping its scratch buffer.
#[derive(Debug, Default)]
pub struct JpegEncoder {
    scratch: Vec<u8>,
}

impl JpegEncoder {
    /// An encoder with no buffer yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends `frame` as a JPEG of `quality` to `out`.
    pub fn encode(&mut self, frame: &Frame, quality: u8, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        let (width, height) = (frame.width(), frame.height());
        let fail = |reason: String| EncodeError {
            width,
            height,
            reason,
        };
        let (w, h) = match (u16::try_from(width), u16::try_from(height)) {
            (Ok(w), Ok(h)) => (w, h),
            _ => return Err(fail("JPEG holds at most 65535 px a side".into())),
        };
        let (data, color): (&[u8], ColorType) = match frame.pixels() {
            Pixels::Gray8(p) => (p, ColorType::Luma),
            Pixels::Rgb8(p) => (p, ColorType::Rgb),
            Pixels::Gray16(p) => {
                // The significant bits to 8: a 12-bit camera's 0..=4095 fills 0..=255.
                let shift = frame.info.bit_depth.clamp(8, 16) - 8;
                self.scratch.clear();
                self.scratch
                    .extend(p.iter().map(|&v| (v >> shift).min(255) as u8));
                (&self.scratch, ColorType::Luma)
            }
        };
        Encoder::new(out, quality)
            .encode(data, w, h, color)
            .map_err(|e| fail(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use image::ImageDecoder;
    use mm_core::PixelFormat;

    use super::*;

    fn decode(jpeg: &[u8]) -> (u32, u32, image::ColorType) {
        let d = image::codecs::jpeg::JpegDecoder::new(std::io::Cursor::new(jpeg)).unwrap();
        let (w, h) = d.dimensions();
        (w, h, d.color_type())
    }

    #[test]
    fn grey_rgb_and_16_bit_frames_encode_to_jpegs_of_their_size() {
        let mut encoder = JpegEncoder::new();
        let mut rgb = Frame::new(64, 48, PixelFormat::Rgb8).unwrap();
        if let Pixels::Rgb8(p) = rgb.pixels_mut() {
            for (i, v) in p.iter_mut().enumerate() {
                *v = (i % 251) as u8;
            }
        }
        let mut out = Vec::new();
        encoder.encode(&rgb, LIVE_QUALITY, &mut out).unwrap();
        assert_eq!(&out[..2], &[0xFF, 0xD8], "SOI");
        assert_eq!(&out[out.len() - 2..], &[0xFF, 0xD9], "EOI");
        assert_eq!(decode(&out), (64, 48, image::ColorType::Rgb8));

        let mut deep = Frame::new(40, 30, PixelFormat::Gray16).unwrap();
        deep.set_bit_depth(12).unwrap();
        if let Pixels::Gray16(p) = deep.pixels_mut() {
            p.fill(4095);
        }
        out.clear();
        encoder.encode(&deep, LIVE_QUALITY, &mut out).unwrap();
        assert_eq!(decode(&out), (40, 30, image::ColorType::L8));
        let grey = image::load_from_memory(&out).unwrap().to_luma8();
        assert!(grey.pixels().all(|p| p.0[0] >= 250), "12-bit full scale is white");
    }
}

#[cfg(test)]
mod timing {
    #![allow(clippy::unwrap_used)]
    use mm_core::{Clock, RealClock};
    use mm_rig::Camera;
    use mm_sim::{Scene, SimConfig, Simulator};

    use super::*;

    /// CPU time of this thread so far, ns (Linux: the first field of schedstat), so the figure
    /// holds on a machine shared with other builds.
    fn thread_cpu_ns() -> Option<u64> {
        std::fs::read_to_string("/proc/thread-self/schedstat")
            .ok()?
            .split_whitespace()
            .next()?
            .parse()
            .ok()
    }

    /// Encode time of a simulated 1280x1024 tissue frame (RGB), the minimum over repetitions
    /// (robust to other load on the machine). Run with `--ignored --nocapture`.
    #[test]
    #[ignore = "timing: cargo test -p micromanip --profile ci --lib encode_time -- --ignored --nocapture"]
    fn encode_time_of_a_simulated_tissue_frame() {
        for scene in [Scene::Tissue, Scene::Dfts] {
            let sim = Simulator::new(SimConfig::for_scene(scene), 7).unwrap();
            let mut camera = sim.camera();
            let mut frame = Frame::new(1, 1, mm_core::PixelFormat::Gray8).unwrap();
            camera.grab(&mut frame).unwrap();
            let mut encoder = JpegEncoder::new();
            let clock = RealClock::new();
            let mut times = Vec::new();
            let mut out = Vec::new();
            let cpu_before = thread_cpu_ns();
            for _ in 0..30 {
                out.clear();
                let t = clock.now();
                encoder.encode(&frame, LIVE_QUALITY, &mut out).unwrap();
                times.push(clock.now().saturating_since(t).as_secs_f64() * 1e3);
            }
            let cpu_ms = thread_cpu_ns()
                .zip(cpu_before)
                .map(|(after, before)| (after - before) as f64 / 1e6 / times.len() as f64);
            times.sort_by(f64::total_cmp);
            println!(
                "encode {}x{} {:?} ({}): wall min {:.2} ms, median {:.2} ms; CPU {} ms a frame; {} KB",
                frame.width(),
                frame.height(),
                frame.format(),
                scene.name(),
                times[0],
                times[times.len() / 2],
                cpu_ms.map_or("?".into(), |c| format!("{c:.2}")),
                out.len() / 1024
            );
        }
    }
}
