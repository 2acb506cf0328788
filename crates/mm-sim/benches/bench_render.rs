//! Frame rendering cost: the simulator must never be the bottleneck (budget: 5 ms for a
//! 1280x1024 frame on one core). Each iteration grabs one frame while the tool moves.

use divan::Bencher;
use mm_core::{Frame, PixelFormat, Vector3};
use mm_rig::{Camera, Focus, Manipulator};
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

/// The pipette scene while the focus also sweeps ±0.5 µm around the tip, 0.05 µm a frame: the
/// glass comes from planes cached in the first sweep (warmed up before timing); the specimen is
/// re-blurred as the focus moves, as in every scene. `examples/render_pipette.rs` splits the
/// cost and times planes not yet cached.
#[divan::bench]
fn grab_1280x1024_pipette_focus_moving(bencher: Bencher) {
    const HALF_UM: f64 = 0.5;
    const STEP_UM: f64 = 0.05;
    let sim = Simulator::new(SimConfig::for_scene(Scene::Pipette), 7).expect("sim");
    let (mut camera, mut arm, mut focus) = (sim.camera(), sim.manipulator(), sim.focus());
    let mut frame = Frame::new(1280, 1024, PixelFormat::Gray8).expect("frame");
    camera.grab(&mut frame).expect("grab");
    let tip = sim.ground_truth().last_frame_tip().expect("tip");
    let z0 = focus.z_um().expect("z") + tip.focus_offset_um;
    let period = (4.0 * HALF_UM / STEP_UM) as u64;
    let mut step = 0u64;
    let mut next = move || {
        if step.is_multiple_of(30) {
            let sign = if (step / 30).is_multiple_of(2) { 1.0 } else { -1.0 };
            arm.move_by(Vector3::new(sign * 5.0, 0.0, 0.0), 100.0)
                .expect("move");
        }
        let phase = (step % period) as f64 * STEP_UM;
        let triangle = if phase <= 2.0 * HALF_UM {
            phase
        } else {
            4.0 * HALF_UM - phase
        };
        focus.move_z_to(z0 - HALF_UM + triangle).expect("focus");
        step += 1;
        camera.grab(&mut frame).expect("grab");
    };
    for _ in 0..2 * period {
        next();
    }
    bencher.bench_local(next);
}
