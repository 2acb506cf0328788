//! The Scientifica driver against the Scientifica fake over a pty pair, on virtual time.
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::sync::Arc;
use std::time::Duration;

use mm_core::Point3;
use mm_drivers::fake::scientifica::{ScientificaFake, ScientificaFakeConfig};
use mm_drivers::fake::{Every, SerialFaults};
use mm_drivers::scientifica::proto::CardVersion;
use mm_drivers::scientifica::{Scientifica, ScientificaConfig, ScientificaError};
use mm_drivers::time::{DriverClock, FakeTime, VirtualTime};
use mm_drivers::transport::SerialTransport;
use mm_rig::{DeviceError, Manipulator, RigErrorKind};

const LONG: Duration = Duration::from_secs(60);

struct Rig {
    fake: ScientificaFake,
    time: VirtualTime,
    link: Option<SerialTransport>,
}

fn rig(version: CardVersion) -> Rig {
    let time = VirtualTime::new();
    let (fake, link) = ScientificaFake::start_pty(
        ScientificaFakeConfig {
            version,
            ..ScientificaFakeConfig::default()
        },
        FakeTime::Virtual(time.follower()),
    )
    .unwrap();
    Rig {
        fake,
        time,
        link: Some(link),
    }
}

fn config() -> ScientificaConfig {
    ScientificaConfig {
        reply_timeout: Duration::from_millis(60),
        ..ScientificaConfig::default()
    }
}

impl Rig {
    fn open_with(
        &mut self,
        config: ScientificaConfig,
    ) -> Result<Scientifica<SerialTransport>, ScientificaError> {
        let clock: Arc<dyn DriverClock> = Arc::new(self.time.clone());
        Scientifica::open(self.link.take().unwrap(), config, clock)
    }

    fn open(&mut self) -> Scientifica<SerialTransport> {
        self.open_with(config()).unwrap()
    }
}

fn assert_reached(fake: &ScientificaFake, target: Point3<mm_core::Um>, tol: f64) {
    let p = fake.true_position_um();
    for (axis, (got, want)) in p.iter().zip([target.x, target.y, target.z]).enumerate() {
        assert!(
            (got - want).abs() <= tol,
            "axis {axis}: true {got} µm, target {want} µm"
        );
    }
}

#[test]
fn moves_complete_on_v2_and_v3_cards_with_their_own_units() {
    for (version, tick) in [(CardVersion::V2, 0.1), (CardVersion::V3, 0.01)] {
        let mut r = rig(version);
        let mut arm = r.open();
        assert_eq!(arm.version(), version);
        let target = Point3::new(123.45, -67.89, 10.0);
        arm.move_to(target, 800.0).unwrap();
        let s = arm.wait_until_idle(LONG).unwrap();
        assert!(s.fault.is_none());
        // The card's tick is the resolution: the target is rounded to it.
        assert_reached(&r.fake, target, tick / 2.0 + 0.011);
        assert!(
            (s.position.x - target.x).abs() <= tick / 2.0 + 1e-9,
            "{version:?}: {:?}",
            s.position
        );
        let lines = r.fake.received();
        let abs = lines.iter().find(|l| l.starts_with("ABS")).unwrap();
        match version {
            CardVersion::V2 => assert_eq!(abs, "ABS 1235 -679 100"),
            CardVersion::V3 => assert_eq!(abs, "ABS 12345 -6789 1000"),
        }
        // v2 speed: 800 µm/s × 2 × 6.4 = 10240; v3: µm/s.
        let top = lines.iter().find(|l| l.starts_with("TOP ")).unwrap();
        match version {
            CardVersion::V2 => assert_eq!(top, "TOP 10240"),
            CardVersion::V3 => assert_eq!(top, "TOP 800"),
        }
    }
}

#[test]
fn stopped_is_rechecked_before_a_move_counts_as_done() {
    let mut r = rig(CardVersion::V2);
    let mut arm = r.open();
    let target = Point3::new(500.0, 0.0, 0.0);
    arm.move_to(target, 1000.0).unwrap();
    arm.wait_until_idle(LONG).unwrap();
    // The card said "0" early; the driver looked again and waited for the axes.
    assert!(arm.stats().early_stops >= 1, "{:?}", arm.stats());
    assert!(!r.fake.is_moving());
    assert_reached(&r.fake, target, 0.06);
}

#[test]
fn a_new_move_while_moving_stops_the_old_one_first() {
    let mut r = rig(CardVersion::V2);
    let mut arm = r.open();
    arm.move_to(Point3::new(2000.0, 0.0, 0.0), 1000.0).unwrap();
    r.time.sleep(Duration::from_millis(300));
    let target = Point3::new(100.0, 50.0, 0.0);
    arm.move_to(target, 1000.0).unwrap();
    arm.wait_until_idle(LONG).unwrap();
    assert_reached(&r.fake, target, 0.06);
    assert_eq!(arm.stats().stops_before_move, 1);
    assert_eq!(r.fake.ignored_moves(), 0, "no ABS was sent into a moving card");
}

#[test]
fn a_card_that_ignores_moves_while_moving_is_reproduced() {
    // Talk to the fake directly: ABS during a move is answered and ignored.
    let mut r = rig(CardVersion::V3);
    let mut link = r.link.take().unwrap();
    use mm_drivers::transport::Transport;
    let mut ask = |cmd: &str| {
        link.write_all(format!("{cmd}\r").as_bytes()).unwrap();
        let mut line = Vec::new();
        assert!(
            mm_drivers::transport::read_until(&mut link, &mut line, b'\r', Duration::from_secs(1), 64)
                .unwrap()
        );
        String::from_utf8(line).unwrap()
    };
    assert_eq!(ask("ABS 100000 0 0"), "A");
    assert_eq!(ask("ABS 0 5000 0"), "A");
    assert_eq!(ask("S").parse::<i64>().unwrap() & 1, 1);
    assert_eq!(ask("FOO"), "E,1");
    assert_eq!(ask("ABS 1 2"), "A");
    assert_eq!(ask("ABS x"), "E,2");
    assert_eq!(ask("scientifica"), "Y519");
    assert!(r.fake.ignored_moves() >= 2);
}

#[test]
fn the_baud_search_survives_a_garbled_first_line() {
    let mut r = rig(CardVersion::V2);
    r.fake.set_garble_first_line();
    let arm = r.open();
    assert_eq!(arm.baud(), 9600);
    let hello: Vec<String> = r
        .fake
        .received()
        .into_iter()
        .filter(|l| l == "scientifica")
        .collect();
    assert_eq!(hello.len(), 2, "asked once more after the garbled line");
}

#[test]
fn a_configured_version_must_match_the_card() {
    let mut r = rig(CardVersion::V3);
    let err = r
        .open_with(ScientificaConfig {
            version: Some(CardVersion::V2),
            ..config()
        })
        .unwrap_err();
    assert!(matches!(err, ScientificaError::VersionMismatch { .. }), "{err}");
    assert_eq!(err.kind(), RigErrorKind::BadData);
}

#[test]
fn lost_garbled_and_late_replies_are_asked_again() {
    for faults in [
        SerialFaults {
            drop_reply: Every(3),
            ..SerialFaults::default()
        },
        SerialFaults {
            garbage: Every(2),
            ..SerialFaults::default()
        },
        SerialFaults {
            delay_reply: Every(4),
            delay: Duration::from_millis(90),
            ..SerialFaults::default()
        },
    ] {
        let mut r = rig(CardVersion::V2);
        r.fake.set_faults(faults.clone());
        let mut arm = r
            .open_with(config())
            .unwrap_or_else(|e| panic!("{faults:?}: {e}"));
        let target = Point3::new(-250.0, 40.0, 5.0);
        arm.move_to(target, 1500.0)
            .unwrap_or_else(|e| panic!("{faults:?}: {e}"));
        arm.wait_until_idle(LONG)
            .unwrap_or_else(|e| panic!("{faults:?}: {e}"));
        assert_reached(&r.fake, target, 0.06);
        assert!(arm.stats().reasks > 0, "{faults:?}: {:?}", arm.stats());
    }
}

#[test]
fn a_stalled_axis_is_retried_then_latched() {
    let mut r = rig(CardVersion::V2);
    let mut arm = r.open();
    r.fake.set_stalled(2, true);
    arm.move_to(Point3::new(0.0, 0.0, 30.0), 1000.0).unwrap();
    let s = arm.wait_until_idle(LONG).unwrap();
    assert_eq!(s.fault, Some(RigErrorKind::Other));
    assert!(matches!(
        arm.last_fault(),
        Some(ScientificaError::TargetMissed {
            axis: 2,
            retries: 3,
            ..
        })
    ));
}

#[test]
fn a_silent_card_times_out_and_a_closed_line_disconnects() {
    let mut r = rig(CardVersion::V2);
    let mut arm = r.open();
    r.fake.set_faults(SerialFaults {
        silent: true,
        ..SerialFaults::default()
    });
    let err = arm.position().unwrap_err();
    assert_eq!(err.kind(), RigErrorKind::Timeout, "{err}");
    let Rig { fake, .. } = r;
    drop(fake);
    let err = arm.position().unwrap_err();
    assert!(
        matches!(err.kind(), RigErrorKind::Disconnected | RigErrorKind::Timeout),
        "{err}"
    );
}

#[test]
fn targets_outside_the_travel_are_refused() {
    let mut r = rig(CardVersion::V2);
    let mut arm = r.open();
    let err = arm.move_to(Point3::new(20_000.0, 0.0, 0.0), 100.0).unwrap_err();
    assert_eq!(err.kind(), RigErrorKind::OutOfRange);
    let err = arm.move_to(Point3::new(0.0, f64::NAN, 0.0), 100.0).unwrap_err();
    assert_eq!(err.kind(), RigErrorKind::InvalidCommand);
    assert!(!r.fake.received().iter().any(|l| l.starts_with("ABS")));
}
