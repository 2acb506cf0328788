//! Opt-in hardware test of the Scientifica driver. Skipped (and reported as skipped on stderr)
//! unless `MM_HW_SCIENTIFICA` names the card's serial port, e.g.
//! `MM_HW_SCIENTIFICA=/dev/ttyUSB0`; `MM_HW_SCIENTIFICA_VERSION` = 2 or 3 makes the test
//! refuse a card of the other generation. Close LinLab first (it holds the port).
//!
//! The test moves the axes 20 µm along x at 50 µm/s and back, within 1 mm of where they are.

use std::sync::Arc;
use std::time::Duration;

use mm_drivers::scientifica::proto::CardVersion;
use mm_drivers::scientifica::{Scientifica, ScientificaConfig};
use mm_drivers::time::{DriverClock, RealTime};
use mm_drivers::transport::SerialTransport;
use mm_rig::{Manipulator, MotionLimits, Workspace};

#[test]
fn hw_scientifica_moves_and_returns() {
    let Ok(path) = std::env::var("MM_HW_SCIENTIFICA") else {
        eprintln!("skipped: set MM_HW_SCIENTIFICA=/dev/ttyUSB0 (the card's port) to run the Scientifica hardware test");
        return;
    };
    let config = ScientificaConfig {
        version: match std::env::var("MM_HW_SCIENTIFICA_VERSION").as_deref() {
            Ok("2") => Some(CardVersion::V2),
            Ok("3") => Some(CardVersion::V3),
            _ => None,
        },
        ..ScientificaConfig::default()
    };
    let first_baud = config.baud_rates[0];
    let link = SerialTransport::open(&path, ScientificaConfig::serial_settings(first_baud))
        .expect("open the serial port");
    let clock: Arc<dyn DriverClock> = Arc::new(RealTime::new());
    let card = Scientifica::open(link, config, clock).expect("find the card");
    eprintln!("{path}: {:?} card at {} baud", card.version(), card.baud());
    let mut card = card;
    let start = card.position().expect("read the position");
    let limits = MotionLimits {
        workspace: Workspace {
            min: start - mm_core::Vector3::new(1000.0, 1000.0, 1000.0),
            max: start + mm_core::Vector3::new(1000.0, 1000.0, 1000.0),
        },
        max_speed_um_per_s: 100.0,
    };
    let mut arm = mm_rig::Guarded::new(card, limits).expect("limits overlap the travel");
    let away = start + mm_core::Vector3::new(20.0, 0.0, 0.0);
    arm.move_to(away, 50.0).expect("move out");
    let s = arm
        .inner_mut()
        .wait_until_idle(Duration::from_secs(10))
        .expect("move out finishes");
    assert!((s.position.x - away.x).abs() <= 0.5, "{:?}", s.position);
    arm.move_to(start, 50.0).expect("move back");
    let s = arm
        .inner_mut()
        .wait_until_idle(Duration::from_secs(10))
        .expect("move back finishes");
    assert!((s.position.x - start.x).abs() <= 0.5, "{:?}", s.position);
    eprintln!("stats: {:?}", arm.inner().stats());
}
