//! JPEG encoding of live-view frames (8-bit grey, 16-bit grey scaled by its bit depth, RGB).
//!
//! A grey frame is encoded as one channel. Its rows go to the encoder through [`GreyRows`]
//! and [`Grey16Rows`], which copy a row at a time (the encoder's own grey buffer pushes pixel
//! by pixel, a fifth of its time on a 1280x1024 frame; a 16-bit frame is scaled row by row with
//! no frame-sized scratch copy). RGB frames take the encoder's own AVX2 colour conversion.
//! Measured figures and where the time goes: `docs/benchmarks.md` ("Web UI").

use jpeg_encoder::{ColorType, Encoder, ImageBuffer, JpegColorType};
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

/// An 8-bit grey frame's rows for the encoder, a row at a time.
#[derive(Debug)]
pub struct GreyRows<'a> {
    pixels: &'a [u8],
    width: u16,
    height: u16,
}

impl ImageBuffer for GreyRows<'_> {
    fn get_jpeg_color_type(&self) -> JpegColorType {
        JpegColorType::Luma
    }

    fn width(&self) -> u16 {
        self.width
    }

    fn height(&self) -> u16 {
        self.height
    }

    fn fill_buffers(&self, y: u16, buffers: &mut [Vec<u8>; 4]) {
        let w = usize::from(self.width);
        let start = usize::from(y) * w;
        // The encoder asks only for rows below its height, which `encode` checked against the
        // pixels; an empty row (never expected) makes a short image, not a panic.
        buffers[0].extend_from_slice(self.pixels.get(start..start + w).unwrap_or_default());
    }
}

/// A 16-bit grey frame's rows for the encoder, its significant bits scaled to 8 row by row.
#[derive(Debug)]
pub struct Grey16Rows<'a> {
    pixels: &'a [u16],
    shift: u8,
    width: u16,
    height: u16,
}

impl ImageBuffer for Grey16Rows<'_> {
    fn get_jpeg_color_type(&self) -> JpegColorType {
        JpegColorType::Luma
    }

    fn width(&self) -> u16 {
        self.width
    }

    fn height(&self) -> u16 {
        self.height
    }

    fn fill_buffers(&self, y: u16, buffers: &mut [Vec<u8>; 4]) {
        let w = usize::from(self.width);
        let start = usize::from(y) * w;
        let row = self.pixels.get(start..start + w).unwrap_or_default();
        buffers[0].extend(row.iter().map(|&v| (v >> self.shift).min(255) as u8));
    }
}

/// Encodes frames.
#[derive(Debug, Default)]
pub struct JpegEncoder;

impl JpegEncoder {
    /// An encoder.
    pub fn new() -> Self {
        Self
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
        let pixels_needed = usize::from(w) * usize::from(h);
        let encoder = Encoder::new(out, quality);
        let encoded = match frame.pixels() {
            Pixels::Rgb8(p) => encoder.encode(p, w, h, ColorType::Rgb),
            Pixels::Gray8(p) if p.len() >= pixels_needed => encoder.encode_image(GreyRows {
                pixels: p,
                width: w,
                height: h,
            }),
            Pixels::Gray16(p) if p.len() >= pixels_needed => encoder.encode_image(Grey16Rows {
                pixels: p,
                // The significant bits to 8: a 12-bit camera's 0..=4095 fills 0..=255.
                shift: frame.info.bit_depth.clamp(8, 16) - 8,
                width: w,
                height: h,
            }),
            Pixels::Gray8(p) => return Err(fail(format!("{} pixels, not {pixels_needed}", p.len()))),
            Pixels::Gray16(p) => return Err(fail(format!("{} pixels, not {pixels_needed}", p.len()))),
        };
        encoded.map_err(|e| fail(e.to_string()))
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
mod rows {
    #![allow(clippy::unwrap_used)]
    use mm_core::PixelFormat;

    use super::*;

    /// The encoder's own grey path on `grey` (the reference the row copies must match).
    fn reference(grey: &[u8], w: u16, h: u16) -> Vec<u8> {
        let mut out = Vec::new();
        Encoder::new(&mut out, LIVE_QUALITY)
            .encode(grey, w, h, ColorType::Luma)
            .unwrap();
        out
    }

    #[test]
    fn grey_rows_give_the_encoders_own_bytes_for_8_and_16_bit_frames() {
        // 37x29: neither side a multiple of 8, so the encoder pads the last blocks.
        let (w, h) = (37u32, 29u32);
        let mut grey = Frame::new(w, h, PixelFormat::Gray8).unwrap();
        if let Pixels::Gray8(p) = grey.pixels_mut() {
            for (i, v) in p.iter_mut().enumerate() {
                *v = ((i * 7) % 253) as u8;
            }
        }
        let Pixels::Gray8(p8) = grey.pixels() else {
            unreachable!()
        };
        let mut out = Vec::new();
        JpegEncoder::new().encode(&grey, LIVE_QUALITY, &mut out).unwrap();
        assert_eq!(out, reference(p8, w as u16, h as u16));

        let mut deep = Frame::new(w, h, PixelFormat::Gray16).unwrap();
        deep.set_bit_depth(12).unwrap();
        if let Pixels::Gray16(p) = deep.pixels_mut() {
            for (v, &g) in p.iter_mut().zip(p8) {
                *v = (u16::from(g) << 4) | 0xF;
            }
        }
        out.clear();
        JpegEncoder::new().encode(&deep, LIVE_QUALITY, &mut out).unwrap();
        assert_eq!(
            out,
            reference(p8, w as u16, h as u16),
            "12-bit scaled to its top 8 bits"
        );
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

    /// Wall (min, median) and this thread's CPU time a call of `f`, ms, over `reps` calls.
    fn time_ms(reps: usize, mut f: impl FnMut()) -> (f64, f64, Option<f64>) {
        let clock = RealClock::new();
        f();
        let mut times = Vec::new();
        let cpu_before = thread_cpu_ns();
        for _ in 0..reps {
            let t = clock.now();
            f();
            times.push(clock.now().saturating_since(t).as_secs_f64() * 1e3);
        }
        let cpu_ms = thread_cpu_ns()
            .zip(cpu_before)
            .map(|(after, before)| (after - before) as f64 / 1e6 / reps as f64);
        times.sort_by(f64::total_cmp);
        (times[0], times[reps / 2], cpu_ms)
    }

    /// Encode time of simulated 1280x1024 frames: the tissue scene (RGB) and the dfts scene
    /// (grey), each as the live view encodes it, then variants that show where the time goes:
    /// lower qualities, a flat frame of the same size (almost no entropy coding: what is left
    /// is colour conversion, block copies and the DCT), the RGB frame as grey (no chroma), and
    /// the two halves encoded at once on two threads (the best two horizontal strips could
    /// do; the CPU figure is then the calling thread's half only). Minimum and median over
    /// repetitions, and CPU time (robust to other load). Run with `--ignored --nocapture`.
    #[test]
    #[ignore = "timing: cargo test -p micromanip --profile ci --lib encode_time -- --ignored --nocapture"]
    fn encode_time_of_a_simulated_tissue_frame() {
        const REPS: usize = 30;
        let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
        println!("load average: {}", load.trim());
        for scene in [Scene::Tissue, Scene::Dfts] {
            let sim = Simulator::new(SimConfig::for_scene(scene), 7).unwrap();
            let mut camera = sim.camera();
            let mut frame = Frame::new(1, 1, mm_core::PixelFormat::Gray8).unwrap();
            camera.grab(&mut frame).unwrap();
            let (w, h) = (frame.width(), frame.height());
            let mut encoder = JpegEncoder::new();
            let mut out = Vec::new();
            let report = |what: &str, (min, median, cpu): (f64, f64, Option<f64>), bytes: usize| {
                println!(
                    "encode {w}x{h} {} {what}: wall min {min:.2} ms, median {median:.2} ms; CPU {} ms a frame; {} KB",
                    scene.name(),
                    cpu.map_or("?".into(), |c| format!("{c:.2}")),
                    bytes / 1024
                );
            };
            for quality in [LIVE_QUALITY, 70, 60] {
                let t = time_ms(REPS, || {
                    out.clear();
                    encoder.encode(&frame, quality, &mut out).unwrap();
                });
                report(&format!("{:?} q{quality}", frame.format()), t, out.len());
            }
            let mut flat = Frame::new(w, h, frame.format()).unwrap();
            match flat.pixels_mut() {
                Pixels::Gray8(p) | Pixels::Rgb8(p) => p.fill(128),
                Pixels::Gray16(p) => p.fill(128),
            }
            let t = time_ms(REPS, || {
                out.clear();
                encoder.encode(&flat, LIVE_QUALITY, &mut out).unwrap();
            });
            report("flat frame (no entropy to code)", t, out.len());
            if let Pixels::Rgb8(p) = frame.pixels() {
                let mut grey = Frame::new(w, h, mm_core::PixelFormat::Gray8).unwrap();
                if let Pixels::Gray8(g) = grey.pixels_mut() {
                    for (g, rgb) in g.iter_mut().zip(p.chunks_exact(3)) {
                        let y = 77 * u32::from(rgb[0]) + 150 * u32::from(rgb[1]) + 29 * u32::from(rgb[2]);
                        *g = (y >> 8) as u8;
                    }
                }
                let t = time_ms(REPS, || {
                    out.clear();
                    encoder.encode(&grey, LIVE_QUALITY, &mut out).unwrap();
                });
                report("as grey", t, out.len());
            }
            let (bytes, color, bytes_per_px): (&[u8], ColorType, usize) = match frame.pixels() {
                Pixels::Rgb8(p) => (p, ColorType::Rgb, 3),
                Pixels::Gray8(p) => (p, ColorType::Luma, 1),
                Pixels::Gray16(_) => continue,
            };
            let half = h / 2;
            let (top, bottom) = bytes.split_at(half as usize * w as usize * bytes_per_px);
            let (mut a, mut b) = (Vec::new(), Vec::new());
            let t = time_ms(REPS, || {
                a.clear();
                b.clear();
                std::thread::scope(|s| {
                    let upper = s.spawn(|| {
                        Encoder::new(&mut a, LIVE_QUALITY).encode(top, w as u16, half as u16, color)
                    });
                    Encoder::new(&mut b, LIVE_QUALITY)
                        .encode(bottom, w as u16, (h - half) as u16, color)
                        .unwrap();
                    upper.join().unwrap().unwrap();
                });
            });
            report("two halves on two threads", t, a.len() + b.len());
        }
    }
}
