//! Frame rendering cost: the simulator must never be the bottleneck (budget: 5 ms for a
//! 1280x1024 frame on one core). Each iteration grabs one frame while the tool moves.

use divan::Bencher;
use mm_core::{Frame, PixelFormat, Vector3};
use mm_rig::{Camera, Manipulator};
use mm_sim::{Scene, SimConfig, Simulator};

fn main() {
    divan::main();
}

#[divan::bench(args = ["tissue", "dfts", "clutter", "pipette"])]
fn grab_1280x1024(bencher: Bencher, scene: &str) {
    let scene = Scene::from_name(scene).expect("scene");
    let sim = Simulator::new(SimConfig::for_scene(scene), 7).expect("sim");
    let mut camera = sim.camera();
    let mut arm = sim.manipulator();
    let mut frame = Frame::new(1280, 1024, PixelFormat::Gray8).expect("frame");
    camera.grab(&mut frame).expect("grab");
    let mut step = 0u64;
    bencher.bench_local(|| {
        // Keep the needle moving so each frame re-renders it somewhere new.
        if step.is_multiple_of(30) {
            let sign = if (step / 30).is_multiple_of(2) { 1.0 } else { -1.0 };
            arm.move_by(Vector3::new(sign * 20.0, 0.0, 0.0), 100.0)
                .expect("move");
        }
        step += 1;
        camera.grab(&mut frame).expect("grab");
    });
}
