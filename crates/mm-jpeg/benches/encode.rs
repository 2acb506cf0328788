//! Encode time of a 1280x1024 frame, mm-jpeg beside `jpeg-encoder` 0.7 (AVX2 at run time) on
//! the same simulated frames: the `tissue` scene (RGB, H&E colour camera) and the `dfts` scene
//! (8-bit grey), at the live view's quality 80 (4:2:0 chroma). Both encoders append to a
//! reused `Vec`.
//!
//! `cargo bench -p mm-jpeg --profile ci --bench encode`

use divan::Bencher;
use mm_core::{Frame, PixelFormat, Pixels};
use mm_rig::Camera;
use mm_sim::{Scene, SimConfig, Simulator};

fn main() {
    divan::main();
}

const QUALITY: u8 = 80;

/// The first frame of `scene` (seed 7), as the live view would get it.
fn frame(scene: Scene) -> Frame {
    let sim = Simulator::new(SimConfig::for_scene(scene), 7).expect("sim");
    let mut camera = sim.camera();
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8).expect("frame");
    camera.grab(&mut frame).expect("grab");
    frame
}

/// The frame's 8-bit samples and whether they are RGB.
fn samples(frame: &Frame) -> (&[u8], bool) {
    match frame.pixels() {
        Pixels::Gray8(p) => (p, false),
        Pixels::Rgb8(p) => (p, true),
        Pixels::Gray16(_) => panic!("the scenes render 8-bit frames"),
    }
}

#[divan::bench(args = ["tissue", "dfts"])]
fn mm_jpeg(bencher: Bencher, scene: &str) {
    let frame = frame(Scene::from_name(scene).expect("scene"));
    let (pixels, rgb) = samples(&frame);
    let (w, h) = (frame.width(), frame.height());
    let image = if rgb {
        mm_jpeg::Image::rgb8(pixels, w, h)
    } else {
        mm_jpeg::Image::grey8(pixels, w, h)
    };
    let mut encoder = mm_jpeg::Encoder::new();
    let mut out = Vec::new();
    bencher.bench_local(|| {
        out.clear();
        encoder.encode(&image, QUALITY, &mut out).expect("encode");
        out.len()
    });
}

#[divan::bench(args = ["tissue", "dfts"])]
fn jpeg_encoder(bencher: Bencher, scene: &str) {
    let frame = frame(Scene::from_name(scene).expect("scene"));
    let (pixels, rgb) = samples(&frame);
    let (w, h) = (frame.width() as u16, frame.height() as u16);
    let colour = if rgb {
        jpeg_encoder::ColorType::Rgb
    } else {
        jpeg_encoder::ColorType::Luma
    };
    let mut out = Vec::new();
    bencher.bench_local(|| {
        out.clear();
        jpeg_encoder::Encoder::new(&mut out, QUALITY)
            .encode(pixels, w, h, colour)
            .expect("encode");
        out.len()
    });
}
