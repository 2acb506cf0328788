//! The workflows over devices that are not the simulator: `calibrate` with a scripted fake
//! manipulator and a camera that draws a dark needle where the fake says the tool is (both
//! written here), and `track` over a replayed folder of frames. Nothing of `mm-sim` is used:
//! the library runs on any rig.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::sync::{Arc, Mutex};
use std::time::Duration;

use mm_core::{
    Affine2, Frame, PixelFormat, Pixels, Point2, Point3, Px, SimClock, Timestamp, Um, Vector2, Vector3,
};
use mm_rig::{
    Camera, CameraFormat, Manipulator, ManipulatorStatus, MotionLimits, ReplayCamera, RigError, Workspace,
};
use mm_workflow::calibrate::{run_calibrate, CalibrateConfig};
use mm_workflow::follow::{DetectorKind, ToolKind};
use mm_workflow::track::{run_track, TrackConfig};
use mm_workflow::{
    CancelToken, Ending, NoFocus, NoManipulator, Observers, Pace, RecordedTruth, Rig, RigInfo, Run, Workflow,
};

const W: u32 = 400;
const H: u32 = 320;
const FPS: f64 = 60.0;
const UM_PER_PX: f64 = 2.0;

/// The camera's view of the robot: rotated 12°, scaled 1/2 px per µm with a 3 % x error, the
/// robot's (500, 500) µm at the centre of the image.
fn image_from_robot() -> Affine2<Px, Um> {
    let (s, c) = 12f64.to_radians().sin_cos();
    let k = 1.0 / UM_PER_PX;
    let m = [[1.03 * k * c, -k * s], [1.03 * k * s, k * c]];
    let centre = (f64::from(W) / 2.0, f64::from(H) / 2.0);
    Affine2::new(
        m,
        Vector2::new(
            centre.0 - 500.0 * (m[0][0] + m[0][1]),
            centre.1 - 500.0 * (m[1][0] + m[1][1]),
        ),
    )
}

/// A straight-line manipulator: moves at the commanded speed as time passes.
#[derive(Debug)]
struct Arm {
    position: Point3<Um>,
    target: Point3<Um>,
    speed_um_per_s: f64,
}

impl Arm {
    fn advance(&mut self, seconds: f64) {
        let to_go = self.target - self.position;
        let step = self.speed_um_per_s * seconds;
        if to_go.norm() <= step {
            self.position = self.target;
        } else {
            self.position += to_go * (step / to_go.norm());
        }
    }
}

type Shared = Arc<Mutex<Arm>>;

#[derive(Debug)]
struct FakeArm(Shared);

impl Manipulator for FakeArm {
    type Error = RigError;
    fn position(&mut self) -> Result<Point3<Um>, RigError> {
        Ok(self.0.lock().unwrap().position)
    }
    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), RigError> {
        let mut arm = self.0.lock().unwrap();
        arm.target = target;
        arm.speed_um_per_s = speed_um_per_s;
        Ok(())
    }
    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), RigError> {
        let here = self.position()?;
        self.move_to(here + velocity_um_per_s, velocity_um_per_s.norm())
    }
    fn stop(&mut self) -> Result<(), RigError> {
        let mut arm = self.0.lock().unwrap();
        arm.target = arm.position;
        Ok(())
    }
    fn limits(&self) -> MotionLimits {
        MotionLimits {
            workspace: Workspace {
                min: Point3::new(0.0, 0.0, 0.0),
                max: Point3::new(1000.0, 1000.0, 1000.0),
            },
            max_speed_um_per_s: 2000.0,
        }
    }
    fn status(&mut self) -> Result<ManipulatorStatus, RigError> {
        let arm = self.0.lock().unwrap();
        Ok(ManipulatorStatus {
            position: arm.position,
            moving: arm.position != arm.target,
            fault: None,
        })
    }
}

/// Draws a dark needle (a thin taper from the upper left, soft edges) with its apex at
/// `apex` over a faintly textured background.
fn draw(apex: Point2<Px>, pixels: &mut [u8]) {
    let axis = Vector2::<Px>::new(-0.9, -0.436);
    for (i, p) in pixels.iter_mut().enumerate() {
        let (x, y) = ((i as u32 % W) as f64, (i as u32 / W) as f64);
        let background = 180.0 + 6.0 * ((0.21 * x).sin() * (0.17 * y).cos());
        let d = Vector2::<Px>::new(x - apex.x, y - apex.y);
        let along = d.dot(&axis);
        let across = d.cross(&axis).abs();
        // Half-width 1 px at the apex, growing 0.06 px per px behind it up to 7 px; one-pixel
        // soft edges.
        let half_width = (1.0 + 0.06 * along.max(0.0)).min(7.0);
        let inside = if along < -0.5 {
            0.0
        } else {
            (0.5 + half_width - across).clamp(0.0, 1.0) * (along + 0.5).clamp(0.0, 1.0)
        };
        *p = (background * (1.0 - 0.7 * inside)).round() as u8;
    }
}

/// Renders the needle where the fake arm is; each grab moves time on one frame.
#[derive(Debug)]
struct NeedleCamera {
    arm: Shared,
    clock: SimClock,
    index: u64,
}

impl Camera for NeedleCamera {
    type Error = RigError;
    fn format(&self) -> CameraFormat {
        CameraFormat {
            width: W,
            height: H,
            pixel_format: PixelFormat::Gray8,
            bit_depth: 8,
            fps: FPS,
        }
    }
    fn grab(&mut self, frame: &mut Frame) -> Result<(), RigError> {
        self.arm.lock().unwrap().advance(1.0 / FPS);
        self.clock.advance(Duration::from_nanos((1e9 / FPS) as u64));
        frame.reshape(W, H, PixelFormat::Gray8).unwrap();
        let apex = image_from_robot() * self.arm.lock().unwrap().position.xy();
        let Pixels::Gray8(px) = frame.pixels_mut() else {
            unreachable!()
        };
        draw(apex, px);
        frame.info.index = self.index;
        frame.info.timestamp = Timestamp::from_nanos((self.index as f64 * 1e9 / FPS) as u64);
        self.index += 1;
        Ok(())
    }
}

/// Time passes only through the fake camera.
struct FramePace {
    arm: Shared,
}

impl Pace for FramePace {
    fn wait(&mut self, duration: Duration) {
        self.arm.lock().unwrap().advance(duration.as_secs_f64());
    }
    fn is_simulated(&self) -> bool {
        true
    }
}

fn info(has_manipulator: bool) -> RigInfo {
    RigInfo {
        source: "a rig written in this test".into(),
        um_per_px: Some(UM_PER_PX),
        tool: ToolKind::Steel,
        tool_elevation_deg: None,
        has_manipulator,
        depth_of_field_um: None,
    }
}

#[test]
fn calibrates_a_rig_that_is_not_the_simulator() {
    let start = Point3::new(500.0, 500.0, 100.0);
    let arm = Arc::new(Mutex::new(Arm {
        position: start,
        target: start,
        speed_um_per_s: 0.0,
    }));
    let clock = SimClock::new();
    let camera = NeedleCamera {
        arm: arm.clone(),
        clock: clock.clone(),
        index: 0,
    };
    let mut rig = Rig::new(
        camera,
        FakeArm(arm.clone()),
        None,
        None::<NoFocus>,
        info(true),
        Arc::new(clock),
        Box::new(FramePace { arm: arm.clone() }),
    )
    .unwrap();
    let config = CalibrateConfig {
        detector: DetectorKind::Geometric,
        settle_frames: 3,
        average_frames: 3,
        ..CalibrateConfig::default()
    };
    let observers = Observers::default();
    let mut run = Run::start(&mut rig, Workflow::Calibrate, observers, CancelToken::new());
    let report = run_calibrate(&mut run, &config).unwrap();
    run.close();
    assert_eq!(report.ending, Ending::Completed, "{:?}", report.ending);
    assert_eq!(report.points_lost, 0);
    let (chosen, _) = report.chosen.as_ref().unwrap();
    // The fitted map against the true one: its linear part (rotation, scales, shear) within a
    // tenth of a pixel over 160 µm; the offset within the geometric detector's apex bias
    // (about 0.35 px along the shank on this drawing).
    let truth = image_from_robot();
    let fitted = chosen.image_from_robot;
    let corners = [(420.0, 420.0), (580.0, 420.0), (580.0, 580.0), (420.0, 580.0)];
    let centre = Point2::<Um>::new(500.0, 500.0);
    let offset = (fitted * centre) - (truth * centre);
    let mut worst_linear = 0.0f64;
    for (x, y) in corners {
        let p = Point2::<Um>::new(x, y);
        let linear = ((fitted * p) - (fitted * centre)) - ((truth * p) - (truth * centre));
        worst_linear = worst_linear.max(linear.norm());
    }
    assert!(
        worst_linear < 0.1,
        "{}: the fitted map's linear part is off by {worst_linear:.3} px",
        chosen.method
    );
    assert!(offset.norm() < 0.6, "{}: offset {offset:?}", chosen.method);
    // Validated on the fresh trajectories: the detector's noise only.
    let mean = report.chosen_validation_mean_um.unwrap();
    assert!(mean < 0.3 * UM_PER_PX, "validation mean {mean:.3} µm");
    // No ground truth on this rig: the true errors are absent, not made up.
    let affine = report.methods.iter().find(|m| m.method == "AFFINE").unwrap();
    assert!(affine.validation_true_um.is_none());
}

#[test]
fn tracks_a_replayed_recording_against_its_recorded_truth() {
    let dir = tempfile::tempdir().unwrap();
    let mut truth = Vec::new();
    let mut pixels = vec![0u8; (W * H) as usize];
    for k in 0..90u32 {
        // A circle of 40 px radius at 2 s per turn.
        let a = f64::from(k) / FPS * std::f64::consts::PI;
        let apex = Point2::<Px>::new(230.0 + 40.0 * a.cos(), 170.0 + 40.0 * a.sin());
        draw(apex, &mut pixels);
        image::GrayImage::from_raw(W, H, pixels.clone())
            .unwrap()
            .save(dir.path().join(format!("frame_{k:05}.png")))
            .unwrap();
        truth.push(apex);
    }
    let camera = ReplayCamera::open(dir.path()).unwrap().with_fps(FPS).unwrap();
    let mut rig = Rig::new(
        camera,
        NoManipulator,
        None,
        None::<NoFocus>,
        info(false),
        Arc::new(SimClock::new()),
        Box::new(mm_workflow::RealTime),
    )
    .unwrap()
    .with_evaluator(Box::new(RecordedTruth::new("the recording", truth)));
    let config = TrackConfig {
        detector: DetectorKind::Geometric,
        ..TrackConfig::default()
    };
    let mut run = Run::start(
        &mut rig,
        Workflow::Track,
        Observers::default(),
        CancelToken::new(),
    );
    let report = run_track(&mut run, &config, None).unwrap();
    run.close();
    assert_eq!(report.ending, Ending::Completed, "{:?}", report.ending);
    assert_eq!(report.frames, 90, "every frame of the recording, then its end");
    let measured = report.measured.unwrap();
    assert_eq!(measured.frames_with_estimate, measured.frames, "no frame lost");
    assert!(measured.frames >= 85, "{} frames tracked", measured.frames);
    assert!(
        measured.mean_error_px < 0.5 && measured.max_error_px < 1.5,
        "tracking error mean {:.3} px, max {:.3} px",
        measured.mean_error_px,
        measured.max_error_px
    );
}
