//! JPEG encoding of live-view frames (8-bit grey, 16-bit grey scaled by its bit depth, RGB)
//! with `mm-jpeg`, the workspace's own baseline encoder.
//!
//! A grey frame is encoded as one channel; a 16-bit frame is scaled to its top 8 significant
//! bits row by row inside the encoder, with no frame-sized scratch copy. The encoder keeps its
//! scratch memory from frame to frame, so a warm encoder allocates nothing but what `out`
//! needs. Measured figures and where the time goes: `docs/benchmarks.md` ("Web UI").

use mm_core::{Frame, Pixels};

/// Quality of the live view: 80 keeps the needle's edge and the cells' texture, ~50 KB a
/// 1280x1024 grey frame, ~140 KB a colour one (docs/reference/ui-and-interop.md A.5); below 90
/// the encoder subsamples colour 4:2:0.
pub const LIVE_QUALITY: u8 = 80;

/// A frame could not be encoded.
#[derive(Debug, thiserror::Error)]
#[error("cannot encode a {width}x{height} frame as JPEG: {reason}")]
pub struct EncodeError {
    width: u32,
    height: u32,
    reason: mm_jpeg::Error,
}

/// Encodes frames, reusing its scratch memory.
#[derive(Debug, Default)]
pub struct JpegEncoder {
    encoder: mm_jpeg::Encoder,
}

impl JpegEncoder {
    /// An encoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends `frame` as a JPEG of `quality` to `out`.
    pub fn encode(&mut self, frame: &Frame, quality: u8, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        let (width, height) = (frame.width(), frame.height());
        let image = match frame.pixels() {
            Pixels::Gray8(p) => mm_jpeg::Image::grey8(p, width, height),
            // The significant bits to 8: a 12-bit camera's 0..=4095 fills 0..=255.
            Pixels::Gray16(p) => {
                mm_jpeg::Image::grey16(p, width, height, frame.info.bit_depth.clamp(8, 16) - 8)
            }
            Pixels::Rgb8(p) => mm_jpeg::Image::rgb8(p, width, height),
        };
        self.encoder
            .encode(&image, quality, out)
            .map_err(|reason| EncodeError {
                width,
                height,
                reason,
            })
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

    /// The bit depth chooses the shift: a 12-bit frame encodes as its top 8 bits would, a
    /// 16-bit one as its high bytes, whatever the low bits hold.
    #[test]
    fn a_deep_frame_encodes_as_its_top_eight_bits() {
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
        let mut expected = Vec::new();
        JpegEncoder::new()
            .encode(&grey, LIVE_QUALITY, &mut expected)
            .unwrap();
        for bits in [12u8, 16] {
            let mut deep = Frame::new(w, h, PixelFormat::Gray16).unwrap();
            deep.set_bit_depth(bits).unwrap();
            let low_bits = bits - 8;
            if let Pixels::Gray16(p) = deep.pixels_mut() {
                for (v, &g) in p.iter_mut().zip(p8) {
                    *v = (u16::from(g) << low_bits) | ((1 << low_bits) - 1);
                }
            }
            let mut out = Vec::new();
            JpegEncoder::new().encode(&deep, LIVE_QUALITY, &mut out).unwrap();
            assert_eq!(out, expected, "{bits}-bit scaled to its top 8 bits");
        }
    }

    #[test]
    fn a_frame_wider_than_a_jpeg_is_an_error_naming_its_size() {
        let wide = Frame::new(70_000, 1, PixelFormat::Gray8).unwrap();
        let error = JpegEncoder::new()
            .encode(&wide, LIVE_QUALITY, &mut Vec::new())
            .unwrap_err();
        assert!(error.to_string().contains("70000x1"), "{error}");
    }
}

#[cfg(test)]
mod timing {
    #![allow(clippy::unwrap_used)]
    use jpeg_encoder::{ColorType, Encoder, ImageBuffer, JpegColorType};
    use mm_core::{Clock, RealClock};
    use mm_rig::Camera;
    use mm_sim::{Scene, SimConfig, Simulator};

    use super::*;

    /// The grey rows `jpeg-encoder` was given by the live view before mm-jpeg: a row at a time
    /// (its own grey buffer pushes pixel by pixel, a fifth slower), so the comparison is with
    /// what `serve` used to do.
    struct GreyRows<'a> {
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
            buffers[0].extend_from_slice(&self.pixels[start..start + w]);
        }
    }

    /// `frame` through `jpeg-encoder` 0.7 as the live view used it.
    fn jpeg_encoder(frame: &Frame, quality: u8, out: &mut Vec<u8>) {
        let (w, h) = (frame.width() as u16, frame.height() as u16);
        let encoder = Encoder::new(out, quality);
        match frame.pixels() {
            Pixels::Rgb8(p) => encoder.encode(p, w, h, ColorType::Rgb).unwrap(),
            Pixels::Gray8(p) => encoder
                .encode_image(GreyRows {
                    pixels: p,
                    width: w,
                    height: h,
                })
                .unwrap(),
            Pixels::Gray16(_) => unreachable!("the scenes render 8-bit frames"),
        }
    }

    /// 8-bit samples as an mm-jpeg image.
    fn view(samples: &[u8], width: u32, height: u32, rgb: bool) -> mm_jpeg::Image<'_> {
        if rgb {
            mm_jpeg::Image::rgb8(samples, width, height)
        } else {
            mm_jpeg::Image::grey8(samples, width, height)
        }
    }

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

    fn figures((min, median, cpu): (f64, f64, Option<f64>), bytes: usize) -> String {
        format!(
            "wall min {min:.2} ms, median {median:.2} ms; CPU {} ms; {} KB",
            cpu.map_or("?".into(), |c| format!("{c:.2}")),
            bytes / 1024
        )
    }

    /// Encode time of simulated 1280x1024 frames: the tissue scene (RGB) and the dfts scene
    /// (grey), each as the live view encodes it with mm-jpeg and, beside it, with
    /// `jpeg-encoder` 0.7 as the live view used to (the ratio is jpeg-encoder's time over
    /// mm-jpeg's, wall minimum). Then mm-jpeg's variants that show where the time goes: lower
    /// qualities, a flat frame of the same size (almost no entropy coding: what is left is
    /// colour conversion, block copies and the DCT), the RGB frame as grey (no chroma),
    /// restart markers at every MCU row, and the two halves encoded at once on two threads
    /// (the best two horizontal strips could do; the CPU figure is then the calling thread's
    /// half only). Minimum and median over repetitions, and CPU time (robust to other load).
    /// Run with `--ignored --nocapture`.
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
            let name = |what: &str| format!("encode {w}x{h} {} {what}", scene.name());

            for quality in [LIVE_QUALITY, 70, 60] {
                let ours = time_ms(REPS, || {
                    out.clear();
                    encoder.encode(&frame, quality, &mut out).unwrap();
                });
                let our_bytes = out.len();
                println!(
                    "{}: mm-jpeg {}",
                    name(&format!("{:?} q{quality}", frame.format())),
                    figures(ours, our_bytes)
                );
                if quality == LIVE_QUALITY {
                    let theirs = time_ms(REPS, || {
                        out.clear();
                        jpeg_encoder(&frame, quality, &mut out);
                    });
                    println!(
                        "{}: jpeg-encoder {}; jpeg-encoder / mm-jpeg {:.2}x",
                        name(&format!("{:?} q{quality}", frame.format())),
                        figures(theirs, out.len()),
                        theirs.0 / ours.0
                    );
                }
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
            println!(
                "{}: mm-jpeg {}",
                name("flat frame (no entropy to code)"),
                figures(t, out.len())
            );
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
                println!("{}: mm-jpeg {}", name("as grey"), figures(t, out.len()));
            }
            let (bytes, bytes_per_px) = match frame.pixels() {
                Pixels::Rgb8(p) => (p.as_slice(), 3),
                Pixels::Gray8(p) => (p.as_slice(), 1),
                Pixels::Gray16(_) => continue,
            };
            let rgb = bytes_per_px == 3;
            // A restart marker at the end of every MCU row (16 rows for 4:2:0, 8 for grey): what
            // strips encoded in parallel and joined into one JPEG would cost in markers.
            let mcu_side = if bytes_per_px == 3 { 16 } else { 8 };
            let options = mm_jpeg::Options {
                restart_interval: w.div_ceil(mcu_side) as u16,
                ..mm_jpeg::Options::new(LIVE_QUALITY)
            };
            let mut plain = mm_jpeg::Encoder::new();
            let t = time_ms(REPS, || {
                out.clear();
                plain
                    .encode_with(&view(bytes, w, h, rgb), &options, &mut out)
                    .unwrap();
            });
            println!(
                "{}: mm-jpeg {}",
                name("restart marker every MCU row"),
                figures(t, out.len())
            );
            let half = h / 2;
            let (top, bottom) = bytes.split_at(half as usize * w as usize * bytes_per_px);
            let (mut a, mut b) = (Vec::new(), Vec::new());
            let (mut upper_encoder, mut lower_encoder) = (mm_jpeg::Encoder::new(), mm_jpeg::Encoder::new());
            let t = time_ms(REPS, || {
                a.clear();
                b.clear();
                std::thread::scope(|s| {
                    let upper =
                        s.spawn(|| upper_encoder.encode(&view(top, w, half, rgb), LIVE_QUALITY, &mut a));
                    lower_encoder
                        .encode(&view(bottom, w, h - half, rgb), LIVE_QUALITY, &mut b)
                        .unwrap();
                    upper.join().unwrap().unwrap();
                });
            });
            println!(
                "{}: mm-jpeg {}",
                name("two halves on two threads"),
                figures(t, a.len() + b.len())
            );
        }
    }
}
