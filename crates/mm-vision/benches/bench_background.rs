//! Cost of one frame through the darkening background (`Darkening::push`: 5×5 blur, leaky
//! maximum, `1 − G/B`) at the dissection rig's 1280×1024 and at 640×512, single thread. The
//! tracker runs on it every frame at 40x, twice during a cut (the background of every focal
//! plane and the one learnt at the cutting focus).
//!
//! Inputs: two frames of the simulator's tissue scene (seed 7) with the tool 10 µm apart,
//! pushed alternately so the maximum and the division both work. The allocation profiler
//! shows that a push allocates nothing once the model has seen a frame of the size.
//!
//! Run: `cargo bench -p mm-vision --bench bench_background`.
#![allow(clippy::unwrap_used)]

use divan::{black_box, Bencher};
use mm_core::{Frame, ImageView, PixelFormat, Point3};
use mm_rig::{Camera, Manipulator};
use mm_sim::{Scene, SimConfig, Simulator};
use mm_vision::background::{Darkening, DarkeningParams};

#[global_allocator]
static ALLOC: divan::AllocProfiler = divan::AllocProfiler::system();

fn main() {
    divan::main();
}

/// Two frames of the (colour) tissue scene as grey, the tool moved 10 µm in x between them.
fn tissue_frames(width: u32, height: u32) -> [Vec<u8>; 2] {
    let mut config = SimConfig::for_scene(Scene::Tissue);
    config.camera.width_px = width;
    config.camera.height_px = height;
    let sim = Simulator::new(config, 7).unwrap();
    let mut camera = sim.camera();
    let mut arm = sim.manipulator();
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    let mut grab = |camera: &mut mm_sim::SimCamera| {
        camera.grab(&mut frame).unwrap();
        let mut grey = Vec::new();
        frame.luma8_into(&mut grey);
        grey
    };
    let first = grab(&mut camera);
    let p = arm.position().unwrap();
    arm.move_to(Point3::new(p.x + 10.0, p.y, p.z), 100.0).unwrap();
    let mut second = grab(&mut camera);
    for _ in 0..30 {
        second = grab(&mut camera);
    }
    [first, second]
}

fn bench_push(bencher: Bencher, width: u32, height: u32) {
    let frames = tissue_frames(width, height);
    let views = frames
        .each_ref()
        .map(|f| ImageView::from_slice(f, width, height, 1).unwrap());
    let mut model = Darkening::new(DarkeningParams::default()).unwrap();
    model.push(&views[0]).unwrap();
    let mut k = 0;
    bencher.bench_local(|| {
        k ^= 1;
        black_box(model.push(black_box(&views[k])).unwrap().row(0)[0])
    });
}

#[divan::bench]
fn push_1280x1024(bencher: Bencher) {
    bench_push(bencher, 1280, 1024);
}

/// A cut's frame: the lasting model and the one learnt at the cutting focus, blurred once.
#[divan::bench]
fn push_and_push_as_1280x1024(bencher: Bencher) {
    let (width, height) = (1280, 1024);
    let frames = tissue_frames(width, height);
    let views = frames
        .each_ref()
        .map(|f| ImageView::from_slice(f, width, height, 1).unwrap());
    let mut lasting = Darkening::new(DarkeningParams::default()).unwrap();
    let mut focused = Darkening::new(DarkeningParams::default()).unwrap();
    lasting.push(&views[0]).unwrap();
    focused.push_as(&lasting).unwrap();
    let mut k = 0;
    bencher.bench_local(|| {
        k ^= 1;
        lasting.push(black_box(&views[k])).unwrap();
        black_box(focused.push_as(&lasting).unwrap().row(0)[0])
    });
}

#[divan::bench]
fn push_640x512(bencher: Bencher) {
    bench_push(bencher, 640, 512);
}
