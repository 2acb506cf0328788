//! The simulator behaves as a rig: the unknown mounting, limits, faults and the focus drive.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::small;
use mm_core::{Frame, PixelFormat, Point3, Vector3};
use mm_rig::{
    Adjustment, Camera, DeviceError, Focus, Guarded, Manipulator, MotionLimits, RigErrorKind, Workspace,
};
use mm_sim::{Scene, Simulator};

#[test]
fn mounting_differs_per_seed_and_is_not_the_identity() {
    let a = Simulator::new(small(Scene::Dfts, 64, 64), 1)
        .unwrap()
        .ground_truth()
        .stage_from_robot();
    let b = Simulator::new(small(Scene::Dfts, 64, 64), 2)
        .unwrap()
        .ground_truth()
        .stage_from_robot();
    assert_ne!(a.matrix, b.matrix);
    let identity = nalgebra::Matrix3::<f64>::identity();
    assert!((a.matrix - identity).norm() > 1e-3);
    // Mostly a rotation about z with small tilt and scale errors: z stays nearly vertical.
    assert!((a.matrix[(2, 2)] - 1.0).abs() < 0.05);
}

#[test]
fn a_robot_move_shows_in_the_image_as_the_true_transform_predicts() {
    let mut c = small(Scene::Dfts, 320, 256);
    c.manipulator.position_noise_um = 0.0;
    c.manipulator.backlash_um = 0.0;
    let sim = Simulator::new(c, 9).unwrap();
    let truth = sim.ground_truth();
    let mut arm = sim.manipulator();
    let mut cam = sim.camera();
    let mut f = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    let start = arm.position().unwrap();
    arm.move_by(Vector3::new(100.0, -50.0, 0.0), 500.0).unwrap();
    for _ in 0..30 {
        cam.grab(&mut f).unwrap();
    }
    let tip = truth.last_frame_tip().unwrap();
    let predicted = truth.image_from_robot(Point3::new(start.x + 100.0, start.y - 50.0, start.z));
    assert!(
        tip.tip_px.distance(&predicted) < 0.5,
        "{:?} vs {predicted:?}",
        tip.tip_px
    );
    assert!((arm.position().unwrap().x - start.x - 100.0).abs() <= 1.25);
}

#[test]
fn guarded_commands_never_leave_the_configured_workspace() {
    let sim = Simulator::new(small(Scene::Tissue, 128, 128), 4).unwrap();
    let device = sim.manipulator();
    let home = sim.manipulator().position().unwrap();
    let configured = MotionLimits {
        workspace: Workspace {
            min: home - Vector3::new(20.0, 20.0, 10.0),
            max: home + Vector3::new(20.0, 20.0, 10.0),
        },
        max_speed_um_per_s: 100.0,
    };
    let mut arm = Guarded::new(device, configured).unwrap();
    arm.move_to(home + Vector3::new(500.0, 0.0, 0.0), 1e6).unwrap();
    let adjustments = arm.take_adjustments();
    assert!(adjustments
        .iter()
        .any(|a| matches!(a, Adjustment::TargetClamped { .. })));
    assert!(adjustments
        .iter()
        .any(|a| matches!(a, Adjustment::SpeedClamped { .. })));
    arm.move_velocity(Vector3::new(0.0, -1000.0, 0.0)).unwrap();
    let mut cam = sim.camera();
    let mut f = Frame::new(1, 1, PixelFormat::Rgb8).unwrap();
    for _ in 0..120 {
        cam.grab(&mut f).unwrap();
        let p = arm.position().unwrap();
        assert!(configured.workspace.contains(p), "{p:?}");
    }
}

#[test]
fn device_checks_travel_and_faults_reach_the_workflow_as_kinds() {
    let sim = Simulator::new(small(Scene::Dfts, 64, 64), 4).unwrap();
    let mut arm = sim.manipulator();
    let e = arm.move_to(Point3::new(-1.0, 0.0, 0.0), 10.0).unwrap_err();
    assert_eq!(e.kind(), RigErrorKind::OutOfRange);
    let e = arm.move_to(Point3::new(f64::NAN, 0.0, 0.0), 10.0).unwrap_err();
    assert_eq!(e.kind(), RigErrorKind::InvalidCommand);
    sim.ground_truth()
        .inject_manipulator_fault(RigErrorKind::Disconnected);
    let e = arm.position().unwrap_err();
    assert_eq!(e.kind(), RigErrorKind::Disconnected);
    assert!(e.to_string().contains("simulated manipulator"), "{e}");
}

#[test]
fn focus_drive_moves_the_focal_plane_and_refuses_out_of_range() {
    let sim = Simulator::new(small(Scene::Dfts, 64, 64), 4).unwrap();
    let mut focus = sim.focus();
    let z0 = focus.z_um().unwrap();
    focus.move_z_to(z0 + 100.0).unwrap();
    let mut f = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    sim.camera().grab(&mut f).unwrap();
    let tip = sim.ground_truth().last_frame_tip().unwrap();
    assert!(
        (tip.focus_offset_um + 100.0).abs() < 2.0,
        "{}",
        tip.focus_offset_um
    );
    let e = focus.move_z_to(1e9).unwrap_err();
    assert_eq!(e.kind(), RigErrorKind::OutOfRange);
    assert!(focus.move_z_to(f64::NAN).is_err());
}

#[test]
fn frames_carry_index_timestamp_and_pixel_size() {
    let sim = Simulator::new(small(Scene::Tissue, 96, 64), 4).unwrap();
    let mut cam = sim.camera();
    let mut f = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    cam.grab(&mut f).unwrap();
    cam.grab(&mut f).unwrap();
    assert_eq!(f.info.index, 1);
    assert_eq!(f.format(), PixelFormat::Rgb8);
    assert!((f.info.timestamp.as_secs_f64() - 1.0 / 60.0).abs() < 1e-6);
    let px = f.info.pixel_size.unwrap().um_per_px;
    assert!((px - 0.203).abs() < 0.001);
    let mut c = small(Scene::Dfts, 96, 64);
    c.camera.bit_depth = 12;
    let sim = Simulator::new(c, 4).unwrap();
    sim.camera().grab(&mut f).unwrap();
    assert_eq!(f.format(), PixelFormat::Gray16);
    assert_eq!(f.info.bit_depth, 12);
    assert!(f.gray16().unwrap().rows().flatten().all(|&s| s <= 4095));
}
