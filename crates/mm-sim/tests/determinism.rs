//! Same seed and config → byte-identical frames; save/restore mid-run continues identically.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::{grab_hashes, small};
use mm_core::{Frame, PixelFormat, Point3};
use mm_rig::{Camera, Manipulator};
use mm_sim::{Scene, SimState, Simulator};

#[test]
fn same_seed_gives_identical_frames_and_other_seeds_differ() {
    for scene in Scene::ALL {
        let a = grab_hashes(&Simulator::new(small(scene, 256, 192), 11).unwrap(), 4);
        let b = grab_hashes(&Simulator::new(small(scene, 256, 192), 11).unwrap(), 4);
        let c = grab_hashes(&Simulator::new(small(scene, 256, 192), 12).unwrap(), 4);
        assert_eq!(a, b, "{}", scene.name());
        assert_ne!(a, c, "{}", scene.name());
        // Noise is fresh every frame.
        assert_ne!(a[1], a[2], "{}", scene.name());
    }
}

fn drive(sim: &Simulator, frames: usize, cut: bool) -> Vec<u64> {
    let mut arm = sim.manipulator();
    let mut cam = sim.camera();
    let mut f = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    let mut hashes = Vec::new();
    for i in 0..frames {
        if i % 10 == 0 {
            let p = arm.position().unwrap();
            let dz = if cut { -10.0 } else { 0.0 };
            let target = Point3::new(
                p.x + if i % 20 == 0 { 6.0 } else { -4.0 },
                p.y + 3.0,
                p.z + dz * ((i == 0) as u8 as f64),
            );
            arm.move_to(target, 40.0).unwrap();
        }
        cam.grab(&mut f).unwrap();
        hashes.push(common::hash_frame(&f));
    }
    hashes
}

#[test]
fn save_and_restore_mid_run_continue_identically() {
    let config = small(Scene::Tissue, 240, 200);
    let original = Simulator::new(config.clone(), 5).unwrap();
    drive(&original, 25, true);
    let saved: SimState = original.save_state();
    // The state survives a trip through JSON, as a file would.
    let json = serde_json::to_string(&saved).unwrap();
    let saved: SimState = serde_json::from_str(&json).unwrap();
    let continued = drive(&original, 30, true);
    let restored = Simulator::restore(config, &saved).unwrap();
    let replayed = drive(&restored, 30, true);
    assert_eq!(continued, replayed);
    assert_eq!(
        original.ground_truth().groove_coverage(),
        restored.ground_truth().groove_coverage()
    );
    // The run did cut, so the grooves were part of what was restored.
    assert!(original.ground_truth().groove_coverage().iter().any(|&g| g > 0.5));
}

#[test]
fn restore_refuses_a_foreign_state_format() {
    let config = small(Scene::Dfts, 64, 64);
    let sim = Simulator::new(config.clone(), 1).unwrap();
    let mut state = sim.save_state();
    state.format += 1;
    let e = Simulator::restore(config, &state).unwrap_err();
    assert!(e.to_string().contains("format"), "{e}");
}
