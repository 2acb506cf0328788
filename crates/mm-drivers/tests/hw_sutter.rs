//! Opt-in hardware test of the Sutter driver. Skipped (and reported as skipped on stderr)
//! unless `MM_HW_SUTTER` names the controller's serial port, e.g. `MM_HW_SUTTER=/dev/ttyUSB0`
//! (Linux needs the FTDI driver to know Sutter's id: `echo 1342 0001 >
//! /sys/bus/usb-serial/drivers/ftdi_sio/new_id`); `MM_HW_SUTTER_DRIVE` = 1–4 (default 1).
//!
//! The test moves the drive 20 µm along x at 81.25 µm/s and back, within 1 mm of where it is.

use std::sync::Arc;
use std::time::Duration;

use mm_drivers::sutter::{Sutter, SutterConfig};
use mm_drivers::time::{DriverClock, RealTime};
use mm_drivers::transport::SerialTransport;
use mm_rig::{Manipulator, MotionLimits, Workspace};

#[test]
fn hw_sutter_moves_and_returns() {
    let Ok(path) = std::env::var("MM_HW_SUTTER") else {
        eprintln!(
            "skipped: set MM_HW_SUTTER=/dev/ttyUSB0 (the controller's port) to run the Sutter hardware test"
        );
        return;
    };
    let drive = std::env::var("MM_HW_SUTTER_DRIVE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let link = SerialTransport::open(&path, SutterConfig::serial_settings()).expect("open the serial port");
    let clock: Arc<dyn DriverClock> = Arc::new(RealTime::new());
    let config = SutterConfig {
        drive,
        ..SutterConfig::default()
    };
    let mut driver = Sutter::open(link, config, clock).expect("talk to the controller");
    eprintln!("{path}: drive {drive}, firmware {:?}", driver.firmware());
    let start = driver.position().expect("read the position");
    let limits = MotionLimits {
        workspace: Workspace {
            min: start - mm_core::Vector3::new(1000.0, 1000.0, 1000.0),
            max: start + mm_core::Vector3::new(1000.0, 1000.0, 1000.0),
        },
        max_speed_um_per_s: 100.0,
    };
    let mut arm = mm_rig::Guarded::new(driver, limits).expect("limits overlap the travel");
    let away = start + mm_core::Vector3::new(20.0, 0.0, 0.0);
    arm.move_to(away, 81.25).expect("move out");
    let s = arm
        .inner_mut()
        .wait_until_idle(Duration::from_secs(10))
        .expect("move out finishes");
    assert!(s.fault.is_none(), "{:?}", arm.inner().last_fault());
    arm.move_to(start, 81.25).expect("move back");
    let s = arm
        .inner_mut()
        .wait_until_idle(Duration::from_secs(10))
        .expect("move back finishes");
    assert!((s.position.x - start.x).abs() <= 0.0625, "{:?}", s.position);
    eprintln!("stats: {:?}", arm.inner().stats());
}
