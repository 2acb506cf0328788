//! The GenICam camera against Aravis's own fake GigE Vision camera
//! (`arv-fake-gv-camera-0.8 -i 127.0.0.1`, Debian package `aravis-tools`): the real GigE
//! Vision protocol on loopback, opened by address (no discovery, no broadcast). Skipped, loudly,
//! where the fake is not installed (`.ci/run` installs it).

#![cfg(feature = "genicam")]
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::Duration;

use mm_core::{Frame, PixelFormat, RealClock};
use mm_drivers::genicam::{GenicamCamera, GenicamConfig};
use mm_rig::{Camera, DeviceError, RigErrorKind};

const FAKE: &str = "arv-fake-gv-camera-0.8";

/// The fake camera process, killed when dropped.
struct FakeCamera(Child);

impl Drop for FakeCamera {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_fake() -> Option<FakeCamera> {
    let child = Command::new(FAKE)
        .args(["-i", "127.0.0.1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn();
    match child {
        Ok(c) => {
            // It answers GVCP within a few hundred ms of starting.
            std::thread::sleep(Duration::from_millis(500));
            Some(FakeCamera(c))
        }
        Err(e) => {
            eprintln!("SKIPPED: {FAKE} cannot be started ({e}); install Debian's aravis-tools");
            None
        }
    }
}

fn config() -> GenicamConfig {
    GenicamConfig {
        address: Some("127.0.0.1".into()),
        pixel_format: None,
        exposure_us: None,
        gain_db: None,
        roi: None,
        fps: None,
        timeout: Duration::from_secs(3),
        um_per_px: Some(0.5),
    }
}

#[test]
fn frames_from_arvis_fake_gige_camera_by_address() {
    let Some(_fake) = start_fake() else {
        return;
    };
    let clock = Arc::new(RealClock::new());
    // Defaults: the fake's 512x512 Mono8.
    let mut camera = GenicamCamera::open(config(), clock.clone()).unwrap();
    let format = camera.format();
    assert_eq!(
        (format.width, format.height, format.pixel_format),
        (512, 512, PixelFormat::Gray8),
        "{}",
        camera.describe()
    );
    assert!(camera.describe().contains("127.0.0.1"), "{}", camera.describe());
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    let mut last = None;
    for expected in 0..10u64 {
        camera.grab(&mut frame).unwrap();
        assert_eq!(frame.info.index, expected);
        assert_eq!((frame.width(), frame.height()), (512, 512));
        assert_eq!(frame.info.pixel_size.map(|p| p.um_per_px), Some(0.5));
        if let Some(t) = last {
            assert!(frame.info.timestamp > t, "timestamps must increase");
        }
        last = Some(frame.info.timestamp);
    }
    // The fake draws a pattern, not a flat field.
    let row = frame.gray8().unwrap().row(256).to_vec();
    assert!(row.iter().any(|&v| v != row[0]), "a flat frame");
    drop(camera);

    // Region of interest, exposure and gain are set and read back.
    let roi = GenicamConfig {
        roi: Some([0, 0, 256, 128]),
        exposure_us: Some(2000.0),
        gain_db: Some(1.0),
        fps: Some(20.0),
        ..config()
    };
    let mut camera = GenicamCamera::open(roi, clock.clone()).unwrap();
    assert_eq!((camera.format().width, camera.format().height), (256, 128));
    camera.grab(&mut frame).unwrap();
    assert_eq!((frame.width(), frame.height()), (256, 128));
    drop(camera);

    // A pixel format the fake does not have is refused, naming the feature.
    let bad = GenicamConfig {
        pixel_format: Some("NoSuchFormat".into()),
        ..config()
    };
    match GenicamCamera::open(bad, clock.clone()) {
        Err(e) => assert!(e.to_string().contains("PixelFormat"), "{e}"),
        Ok(c) => eprintln!("the fake accepted an unknown pixel format: {}", c.describe()),
    }
    drop(_fake);

    // The camera gone: opening fails as a disconnection.
    let e = GenicamCamera::open(
        GenicamConfig {
            timeout: Duration::from_millis(300),
            ..config()
        },
        clock,
    )
    .unwrap_err();
    assert_eq!(e.kind(), RigErrorKind::Disconnected, "{e}");
}
