//! Cost of the focus measures on a region of interest around the needle tip: 64×64 (a
//! self-focusing ROI) and 256×256 (a large one), single thread.
//!
//! Inputs: one 640×512 frame of the clean DFTS scene with the needle 100 µm out of focus, built
//! here from the simulator; the ROI is cut around the tip. The allocation profiler shows that
//! the measures allocate nothing.
//!
//! Run: `cargo bench -p mm-vision --bench bench_focus`.
#![allow(clippy::unwrap_used)]

use divan::{black_box, Bencher};
use mm_core::{Frame, ImageView, PixelFormat};
use mm_rig::Camera;
use mm_sim::{Scene, SimConfig, Simulator};
use mm_vision::focus::FocusMeasureKind;

#[global_allocator]
static ALLOC: divan::AllocProfiler = divan::AllocProfiler::system();

fn main() {
    divan::main();
}

const WIDTH: u32 = 640;
const HEIGHT: u32 = 512;

/// The frame's pixels and the tip (rounded), from the simulator.
fn dfts_frame() -> (Vec<u8>, (u32, u32)) {
    let mut config = SimConfig::for_scene(Scene::Dfts);
    config.camera.width_px = WIDTH;
    config.camera.height_px = HEIGHT;
    config.manipulator.start_focus_offset_um = 100.0;
    let sim = Simulator::new(config, 7).unwrap();
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    sim.camera().grab(&mut frame).unwrap();
    let tip = sim.ground_truth().last_frame_tip().unwrap().tip_px;
    let pixels = frame.gray8().unwrap().rows().flatten().copied().collect();
    (pixels, (tip.x.round() as u32, tip.y.round() as u32))
}

fn roi<'a>(pixels: &'a [u8], tip: (u32, u32), side: u32) -> ImageView<'a, u8> {
    let x = tip.0.saturating_sub(side / 2).min(WIDTH - side);
    let y = tip.1.saturating_sub(side / 2).min(HEIGHT - side);
    ImageView::from_slice(pixels, WIDTH, HEIGHT, 1)
        .unwrap()
        .sub(x, y, side, side)
        .unwrap()
}

fn bench_measure(bencher: Bencher, kind: FocusMeasureKind, side: u32) {
    let (pixels, tip) = dfts_frame();
    let mut measure = kind.build();
    let view = roi(&pixels, tip, side);
    bencher.bench_local(|| measure.score(black_box(view)).unwrap());
}

#[divan::bench(args = FocusMeasureKind::ALL)]
fn roi_64x64(bencher: Bencher, kind: FocusMeasureKind) {
    bench_measure(bencher, kind, 64);
}

#[divan::bench(args = FocusMeasureKind::ALL)]
fn roi_256x256(bencher: Bencher, kind: FocusMeasureKind) {
    bench_measure(bencher, kind, 256);
}
