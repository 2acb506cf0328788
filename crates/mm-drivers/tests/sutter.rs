//! The Sutter driver against the Sutter fake over a pty pair, on virtual time.
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::sync::Arc;
use std::time::Duration;

use mm_core::Point3;
use mm_drivers::fake::sutter::{SutterFake, SutterFakeConfig};
use mm_drivers::fake::{Every, SerialFaults};
use mm_drivers::sutter::proto;
use mm_drivers::sutter::{Sutter, SutterConfig, SutterError};
use mm_drivers::time::{DriverClock, FakeTime, VirtualTime};
use mm_drivers::transport::{SerialTransport, Transport};
use mm_rig::{DeviceError, Manipulator, RigErrorKind};

const LONG: Duration = Duration::from_secs(120);
/// One µstep.
const USTEP_UM: f64 = 1.0 / 16.0;

struct Rig {
    fake: SutterFake,
    time: VirtualTime,
    link: Option<SerialTransport>,
}

fn rig() -> Rig {
    let time = VirtualTime::new();
    let (fake, link) =
        SutterFake::start_pty(SutterFakeConfig::default(), FakeTime::Virtual(time.follower())).unwrap();
    Rig {
        fake,
        time,
        link: Some(link),
    }
}

fn config() -> SutterConfig {
    SutterConfig {
        reply_timeout: Duration::from_millis(60),
        ..SutterConfig::default()
    }
}

impl Rig {
    fn open_with(&mut self, config: SutterConfig) -> Result<Sutter<SerialTransport>, SutterError> {
        let clock: Arc<dyn DriverClock> = Arc::new(self.time.clone());
        Sutter::open(self.link.take().unwrap(), config, clock)
    }

    fn open(&mut self) -> Sutter<SerialTransport> {
        self.open_with(config()).unwrap()
    }
}

fn assert_reached(fake: &SutterFake, drive: u8, target: Point3<mm_core::Um>) {
    let p = fake.true_position_um(drive);
    for (axis, (got, want)) in p.iter().zip([target.x, target.y, target.z]).enumerate() {
        assert!(
            (got - want).abs() <= USTEP_UM / 2.0 + 1e-9,
            "axis {axis}: true {got} µm, target {want} µm"
        );
    }
}

#[test]
fn straight_moves_complete_without_polling_mid_move() {
    let mut r = rig();
    let mut arm = r.open();
    assert_eq!(arm.firmware(), Some((3, 6)));
    assert_eq!(arm.position().unwrap(), Point3::new(12_500.0, 12_500.0, 12_500.0));
    let target = Point3::new(12_900.0, 12_300.0, 12_500.062_5);
    arm.move_to(target, 500.0).unwrap();
    assert!(arm.status().unwrap().moving);
    let t0 = r.time.now();
    let s = arm.wait_until_idle(LONG).unwrap();
    let took = r.time.now().saturating_since(t0);
    assert!(s.fault.is_none());
    assert_reached(&r.fake, 1, target);
    assert_eq!(s.position, target);
    // 447 µm at 487.5 µm/s (index 5) ≈ 0.92 s.
    assert!(
        took > Duration::from_millis(880) && took < Duration::from_millis(1200),
        "{took:?}"
    );
    assert!(r.fake.violations().is_empty(), "{:?}", r.fake.violations());
    assert_eq!(*r.fake.targets().last().unwrap(), [206_400, 196_800, 200_001]);
}

#[test]
fn position_waits_for_the_move_instead_of_polling() {
    let mut r = rig();
    let mut arm = r.open();
    let target = Point3::new(13_000.0, 12_500.0, 12_500.0);
    arm.move_to(target, 1300.0).unwrap();
    let p = arm.position().unwrap();
    assert_eq!(p, target);
    assert!(r.fake.violations().is_empty(), "{:?}", r.fake.violations());
}

#[test]
fn a_new_move_interrupts_the_old_one_and_the_stray_byte_is_dropped() {
    let mut r = rig();
    let mut arm = r.open();
    arm.move_to(Point3::new(20_000.0, 12_500.0, 12_500.0), 1300.0)
        .unwrap();
    r.time.sleep(Duration::from_millis(500));
    let target = Point3::new(14_000.0, 12_600.0, 12_500.0);
    arm.move_to(target, 1300.0).unwrap();
    arm.wait_until_idle(LONG).unwrap();
    assert_reached(&r.fake, 1, target);
    assert_eq!(arm.stats().interrupts, 1);
    assert_eq!(arm.stats().stray_bytes, 1);
    assert!(r.fake.violations().is_empty(), "{:?}", r.fake.violations());
}

#[test]
fn stop_interrupts_and_the_axes_stay_short() {
    let mut r = rig();
    let mut arm = r.open();
    arm.move_to(Point3::new(20_000.0, 12_500.0, 12_500.0), 1000.0)
        .unwrap();
    // In steps: the fake takes the command when it reads it from the pty, at most a step late.
    for _ in 0..40 {
        r.time.sleep(Duration::from_millis(10));
    }
    arm.stop().unwrap();
    let s = arm.status().unwrap();
    assert!(!s.moving);
    assert!(
        s.position.x > 12_700.0 && s.position.x < 13_100.0,
        "{:?}",
        s.position
    );
    assert!(r.fake.violations().is_empty(), "{:?}", r.fake.violations());
}

#[test]
fn sub_step_moves_are_not_sent() {
    let mut r = rig();
    let mut arm = r.open();
    arm.move_to(Point3::new(12_500.9, 12_499.2, 12_500.0), 500.0)
        .unwrap();
    assert!(!arm.status().unwrap().moving);
    assert_eq!(arm.stats().sub_step_moves_skipped, 1);
    assert!(r.fake.targets().is_empty());
}

#[test]
fn targets_outside_the_travel_and_slow_speeds_are_refused() {
    let mut r = rig();
    let mut arm = r.open();
    for bad in [
        Point3::new(-1.0, 0.0, 0.0),
        Point3::new(25_000.1, 0.0, 0.0),
        Point3::new(0.0, f64::NAN, 0.0),
    ] {
        let err = arm.move_to(bad, 500.0).unwrap_err();
        assert!(
            matches!(
                err.kind(),
                RigErrorKind::OutOfRange | RigErrorKind::InvalidCommand
            ),
            "{err}"
        );
    }
    let err = arm
        .move_to(Point3::new(13_000.0, 12_500.0, 12_500.0), 50.0)
        .unwrap_err();
    assert_eq!(err.kind(), RigErrorKind::OutOfRange);
    assert!(err.to_string().contains("81.25"), "{err}");
    assert!(r.fake.targets().is_empty());
}

#[test]
fn the_pause_inside_s_is_kept_and_its_absence_hangs_the_fake() {
    let mut r = rig();
    let mut arm = r.open();
    arm.move_to(Point3::new(12_600.0, 12_500.0, 12_500.0), 500.0)
        .unwrap();
    arm.wait_until_idle(LONG).unwrap();
    assert!(r.fake.violations().is_empty());
    // Without the pause the controller hangs: the driver gives up on the CR and interrupts.
    let mut hasty = rig();
    let mut arm = hasty
        .open_with(SutterConfig {
            s_pause: Duration::ZERO,
            ..config()
        })
        .unwrap();
    arm.move_to(Point3::new(12_600.0, 12_500.0, 12_500.0), 500.0)
        .unwrap();
    let s = arm.wait_until_idle(LONG).unwrap();
    assert_eq!(s.fault, Some(RigErrorKind::Timeout));
    assert!(matches!(arm.last_fault(), Some(SutterError::MoveTimeout { .. })));
    assert!(hasty
        .fake
        .violations()
        .iter()
        .any(|v| v.contains("after the speed byte")));
}

#[test]
fn the_other_drive_holds_still_and_a_missing_drive_is_refused() {
    let mut r = rig();
    let mut arm = r.open_with(SutterConfig { drive: 2, ..config() }).unwrap();
    let target = Point3::new(12_000.0, 12_500.0, 12_000.0);
    arm.move_to(target, 800.0).unwrap();
    arm.wait_until_idle(LONG).unwrap();
    assert_reached(&r.fake, 2, target);
    assert_eq!(r.fake.true_position_um(1), [12_500.0; 3]);
    let mut other = rig();
    let err = other
        .open_with(SutterConfig { drive: 4, ..config() })
        .unwrap_err();
    assert!(matches!(err, SutterError::NoSuchDrive { drive: 4 }), "{err}");
}

#[test]
fn a_stalled_axis_is_reported_as_a_miss() {
    let mut r = rig();
    let mut arm = r.open();
    r.fake.set_stalled(0, true);
    arm.move_to(Point3::new(12_600.0, 12_600.0, 12_500.0), 800.0)
        .unwrap();
    let s = arm.wait_until_idle(LONG).unwrap();
    assert_eq!(s.fault, Some(RigErrorKind::Other));
    assert!(matches!(
        arm.last_fault(),
        Some(SutterError::TargetMissed { axis: 0, .. })
    ));
}

#[test]
fn garbled_and_lost_replies_are_asked_again_and_silence_times_out() {
    let mut r = rig();
    r.fake.set_faults(SerialFaults {
        garbage: Every(3),
        ..SerialFaults::default()
    });
    let mut arm = r.open();
    for x in [12_600.0, 12_700.0, 12_800.0] {
        let target = Point3::new(x, 12_500.0, 12_500.0);
        arm.move_to(target, 800.0).unwrap();
        arm.wait_until_idle(LONG).unwrap();
        assert_reached(&r.fake, 1, target);
        arm.status().unwrap();
    }
    assert!(arm.stats().reasks > 0, "{:?}", arm.stats());
    r.fake.set_faults(SerialFaults {
        silent: true,
        ..SerialFaults::default()
    });
    let err = arm.position().unwrap_err();
    assert_eq!(err.kind(), RigErrorKind::Timeout, "{err}");
    let Rig { fake, .. } = r;
    drop(fake);
    let err = arm.position().unwrap_err();
    assert_eq!(err.kind(), RigErrorKind::Disconnected, "{err}");
}

#[test]
fn the_fake_answers_with_the_manuals_reply_lengths() {
    let mut r = rig();
    let mut link = r.link.take().unwrap();
    let mut ask = |bytes: &[u8], len: usize| {
        link.write_all(bytes).unwrap();
        let mut reply = vec![0u8; len];
        assert_eq!(
            mm_drivers::transport::read_exact_within(&mut link, &mut reply, Duration::from_secs(1)).unwrap(),
            len
        );
        let mut extra = [0u8; 1];
        assert_eq!(
            link.read(&mut extra, Duration::from_millis(20)).unwrap(),
            0,
            "nothing after {bytes:?}"
        );
        reply
    };
    assert_eq!(ask(b"U", 6), [2, 1, 1, 0, 0, proto::CR]);
    assert_eq!(ask(b"K", 4), [1, 6, 3, proto::CR]);
    assert_eq!(ask(&[b'I', 2], 2), [2, proto::CR]);
    assert_eq!(ask(&[b'I', 3], 2), [b'E', proto::CR]);
    let c = ask(b"C", 14);
    assert_eq!(proto::decode_position(&c).unwrap().usteps, [200_000; 3]);
}
