//! Opt-in hardware test of the Sensapex driver. Skipped (and reported as skipped on stderr)
//! unless `MM_HW_SENSAPEX` names a unit, e.g. `MM_HW_SENSAPEX=169.254.55.1` (port 55555) or
//! `169.254.55.1:55556`; `MM_HW_SENSAPEX_DEV` gives its device id (default 1) and
//! `MM_HW_SENSAPEX_AXES` the axis count for units that do not answer the query.
//!
//! The test moves the unit 20 µm along x at 50 µm/s and back, within 1 mm of where it is.
//! Clear the space around the pipette first.

use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::time::Duration;

use mm_drivers::sensapex::{Sensapex, SensapexConfig};
use mm_drivers::smcp::DEFAULT_PORT;
use mm_drivers::time::{DriverClock, RealTime};
use mm_rig::{Manipulator, MotionLimits, Workspace};

fn address() -> Option<SocketAddr> {
    let raw = std::env::var("MM_HW_SENSAPEX").ok()?;
    raw.parse::<SocketAddr>().ok().or_else(|| {
        raw.parse::<IpAddr>()
            .ok()
            .map(|ip| SocketAddr::new(ip, DEFAULT_PORT))
    })
}

#[test]
fn hw_sensapex_moves_and_returns() {
    let Some(address) = address() else {
        eprintln!("skipped: set MM_HW_SENSAPEX=169.254.x.y[:port] to run the Sensapex hardware test");
        return;
    };
    let dev_id = std::env::var("MM_HW_SENSAPEX_DEV")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let mut config = SensapexConfig::new(address, dev_id);
    config.n_axes = std::env::var("MM_HW_SENSAPEX_AXES")
        .ok()
        .and_then(|v| v.parse().ok());
    config.ack_timeout = Duration::from_millis(200);
    let clock: Arc<dyn DriverClock> = Arc::new(RealTime::new());
    let driver = Sensapex::open(config, clock).expect("open the unit");
    eprintln!("unit {dev_id} at {address}: {} axes", driver.n_axes());
    let mut arm = driver;
    let start = arm.position().expect("read the position");
    let box_around = MotionLimits {
        workspace: Workspace {
            min: start - mm_core::Vector3::new(1000.0, 1000.0, 1000.0),
            max: start + mm_core::Vector3::new(1000.0, 1000.0, 1000.0),
        },
        max_speed_um_per_s: 100.0,
    };
    let mut arm = mm_rig::Guarded::new(arm, box_around).expect("limits overlap the travel");
    let away = start + mm_core::Vector3::new(20.0, 0.0, 0.0);
    arm.move_to(away, 50.0).expect("move out");
    let s = arm
        .inner_mut()
        .wait_until_idle(Duration::from_secs(10))
        .expect("move out finishes");
    assert!(s.fault.is_none(), "{:?}", arm.inner().last_fault());
    assert!((s.position.x - away.x).abs() <= 0.4, "{:?}", s.position);
    arm.move_to(start, 50.0).expect("move back");
    let s = arm
        .inner_mut()
        .wait_until_idle(Duration::from_secs(10))
        .expect("move back finishes");
    assert!((s.position.x - start.x).abs() <= 0.4, "{:?}", s.position);
    eprintln!("stats: {:?}", arm.inner().stats());
}
