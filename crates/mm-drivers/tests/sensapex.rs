//! The Sensapex driver against the Sensapex fake over loopback UDP, on virtual time.
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::sync::Arc;
use std::time::Duration;

use mm_core::{Point3, Vector3};
use mm_drivers::fake::axis::AxisConfig;
use mm_drivers::fake::sensapex::{SensapexFake, SensapexFakeConfig, UdpFaults};
use mm_drivers::fake::Every;
use mm_drivers::sensapex::{discover, Sensapex, SensapexAxis, SensapexConfig, SensapexError};
use mm_drivers::smcp;
use mm_drivers::time::{DriverClock, FakeTime, VirtualTime};
use mm_rig::{DeviceError, Focus, Manipulator, RigErrorKind};

/// Resolution of the comparison between the driver's goal and the fake's true position: the
/// retry threshold (the driver does not send axes closer than this).
const REACH_UM: f64 = 0.4;
const LONG: Duration = Duration::from_secs(60);

struct Rig {
    fake: SensapexFake,
    time: VirtualTime,
}

fn rig(n_axes: usize, faults: UdpFaults) -> Rig {
    let time = VirtualTime::new();
    let fake = SensapexFake::start(
        SensapexFakeConfig {
            axes: AxisConfig {
                n_axes,
                ..AxisConfig::default()
            },
            ..SensapexFakeConfig::default()
        },
        FakeTime::Virtual(time.follower()),
    )
    .unwrap();
    fake.set_faults(faults);
    Rig { fake, time }
}

impl Rig {
    fn config(&self) -> SensapexConfig {
        SensapexConfig::new(self.fake.local_addr(), 1)
    }

    fn open(&self) -> Sensapex {
        self.open_with(self.config()).unwrap()
    }

    fn open_with(&self, config: SensapexConfig) -> Result<Sensapex, SensapexError> {
        Sensapex::open(config, Arc::new(self.time.clone()) as Arc<dyn DriverClock>)
    }
}

fn assert_reached(fake: &SensapexFake, target: Point3<mm_core::Um>) {
    let p = fake.true_position_um();
    for (axis, (got, want)) in p.iter().zip([target.x, target.y, target.z]).enumerate() {
        assert!(
            (got - want).abs() <= REACH_UM,
            "axis {axis}: true {got} µm, target {want} µm"
        );
    }
}

#[test]
fn moves_complete_and_the_true_position_matches() {
    let r = rig(4, UdpFaults::default());
    let mut arm = r.open();
    assert_eq!(arm.n_axes(), 4);
    let start = arm.position().unwrap();
    assert_eq!(start, Point3::new(10_000.0, 10_000.0, 10_000.0));
    let target = Point3::new(10_250.0, 9_900.5, 10_020.0);
    arm.move_to(target, 500.0).unwrap();
    assert!(arm.status().unwrap().moving);
    let t0 = r.time.now();
    let s = arm.wait_until_idle(LONG).unwrap();
    let took = r.time.now().saturating_since(t0);
    assert!(s.fault.is_none());
    assert_reached(&r.fake, target);
    assert!((s.position.x - target.x).abs() <= REACH_UM);
    // 269 µm path at 500 µm/s ≈ 0.54 s of device time, plus ramps and polling.
    assert!(
        took > Duration::from_millis(500) && took < Duration::from_millis(900),
        "{took:?}"
    );
    // The 4th axis was held.
    assert_eq!(r.fake.true_position_um()[3], 10_000.0);
    let targets = r.fake.goto_targets_um();
    assert_eq!(targets.len(), 1);
    assert_eq!(targets[0][3], None);
}

#[test]
fn a_three_axis_unit_gets_its_fourth_position_held() {
    let r = rig(3, UdpFaults::default());
    let mut arm = r.open();
    assert_eq!(arm.n_axes(), 3);
    let target = Point3::new(9_000.0, 10_000.0, 11_000.0);
    arm.move_to(target, 2000.0).unwrap();
    arm.wait_until_idle(LONG).unwrap();
    assert_reached(&r.fake, target);
    let goto = r
        .fake
        .received()
        .into_iter()
        .find(|f| f.frame.header.message_type == smcp::msg::GOTO_POS)
        .unwrap();
    assert_eq!(goto.frame.first_i32s().unwrap()[3], smcp::ARG_UNDEF);
}

#[test]
fn units_that_do_not_answer_the_axis_count_need_the_override() {
    let r = rig(
        4,
        UdpFaults {
            ignore_axis_count_query: true,
            ..UdpFaults::default()
        },
    );
    let err = r.open_with(r.config()).unwrap_err();
    assert!(
        matches!(err, SensapexError::AxisCountUnknown { dev_id: 1 }),
        "{err}"
    );
    assert_eq!(err.kind(), RigErrorKind::Timeout);
    let mut config = r.config();
    config.n_axes = Some(4);
    let mut arm = r.open_with(config).unwrap();
    arm.move_to(Point3::new(10_010.0, 10_000.0, 10_000.0), 100.0)
        .unwrap();
    arm.wait_until_idle(LONG).unwrap();
    assert!((r.fake.true_position_um()[0] - 10_010.0).abs() <= REACH_UM);
}

#[test]
fn slow_speeds_are_refused_before_reaching_the_device() {
    let r = rig(4, UdpFaults::default());
    let mut arm = r.open();
    let err = arm
        .move_to(Point3::new(10_001.0, 10_000.0, 10_000.0), 0.5)
        .unwrap_err();
    assert!(matches!(err, SensapexError::SpeedTooLow { .. }), "{err}");
    assert_eq!(err.kind(), RigErrorKind::InvalidCommand);
    assert!(err.to_string().contains("below the uMp's minimum of 1"), "{err}");
    let far = arm
        .move_to(Point3::new(30_000.0, 10_000.0, 10_000.0), 10.0)
        .unwrap_err();
    assert_eq!(far.kind(), RigErrorKind::OutOfRange);
    let nan = arm
        .move_to(Point3::new(f64::NAN, 10_000.0, 10_000.0), 10.0)
        .unwrap_err();
    assert_eq!(nan.kind(), RigErrorKind::InvalidCommand);
    assert!(r.fake.goto_targets_um().is_empty());
}

#[test]
fn dropped_duplicated_reordered_and_garbage_datagrams_are_survived() {
    for faults in [
        // Every 3rd, not every 2nd: a request answered by ACK + response would otherwise lose
        // its response on every retransmission too.
        UdpFaults {
            drop_outgoing: Every(3),
            ..UdpFaults::default()
        },
        UdpFaults {
            drop_incoming: Every(2),
            ..UdpFaults::default()
        },
        UdpFaults {
            duplicate: Every(1),
            ..UdpFaults::default()
        },
        UdpFaults {
            reorder: Every(2),
            ..UdpFaults::default()
        },
        UdpFaults {
            garbage: Every(1),
            ..UdpFaults::default()
        },
        UdpFaults {
            stale_replies: true,
            ..UdpFaults::default()
        },
    ] {
        let r = rig(4, faults.clone());
        let mut arm = r
            .open_with(r.config())
            .unwrap_or_else(|e| panic!("{faults:?}: {e}"));
        let target = Point3::new(10_100.0, 10_050.0, 9_990.0);
        arm.move_to(target, 1000.0)
            .unwrap_or_else(|e| panic!("{faults:?}: {e}"));
        arm.wait_until_idle(LONG)
            .unwrap_or_else(|e| panic!("{faults:?}: {e}"));
        assert_reached(&r.fake, target);
        let p = arm.position().unwrap();
        assert!((p.x - target.x).abs() <= REACH_UM, "{faults:?}: {p:?}");
        let stats = arm.stats();
        if faults.drop_outgoing != Every::NEVER || faults.drop_incoming != Every::NEVER {
            assert!(stats.retransmits > 0, "{faults:?}: {stats:?}");
        }
        if faults.garbage != Every::NEVER {
            assert!(stats.undecodable > 0, "{stats:?}");
        }
        if faults.stale_replies || faults.duplicate != Every::NEVER {
            assert!(stats.stale > 0, "{faults:?}: {stats:?}");
        }
    }
}

#[test]
fn delayed_replies_cost_retransmissions_not_errors() {
    let r = rig(
        4,
        UdpFaults {
            delay: Duration::from_millis(70),
            ..UdpFaults::default()
        },
    );
    let mut arm = r.open();
    assert!(arm.stats().retransmits > 0);
    let target = Point3::new(10_030.0, 10_000.0, 10_000.0);
    arm.move_to(target, 300.0).unwrap();
    arm.wait_until_idle(LONG).unwrap();
    assert_reached(&r.fake, target);
}

#[test]
fn a_lost_completion_is_assumed_after_a_quiet_second() {
    let r = rig(
        4,
        UdpFaults {
            lose_completion: true,
            ..UdpFaults::default()
        },
    );
    let mut arm = r.open();
    let target = Point3::new(10_200.0, 10_000.0, 10_000.0);
    arm.move_to(target, 1000.0).unwrap();
    let t0 = r.time.now();
    arm.wait_until_idle(LONG).unwrap();
    let took = r.time.now().saturating_since(t0);
    assert_reached(&r.fake, target);
    assert_eq!(arm.stats().assumed_completions, 1);
    // 0.2 s of motion, then one quiet second.
    assert!(
        took >= Duration::from_millis(1200) && took < Duration::from_millis(1500),
        "{took:?}"
    );
}

#[test]
fn duplicate_completions_are_ignored() {
    let r = rig(
        4,
        UdpFaults {
            duplicate_completion: true,
            ..UdpFaults::default()
        },
    );
    let mut arm = r.open();
    for x in [10_100.0, 10_200.0] {
        arm.move_to(Point3::new(x, 10_000.0, 10_000.0), 1000.0).unwrap();
        arm.wait_until_idle(LONG).unwrap();
        assert!((r.fake.true_position_um()[0] - x).abs() <= REACH_UM);
    }
    assert_eq!(arm.stats().duplicate_completions, 2);
    // The completion notices asked for ACKs and got them.
    assert!(r.fake.acks_received() >= 2);
}

#[test]
fn moves_that_stop_short_are_retried() {
    let r = rig(
        4,
        UdpFaults {
            miss_moves: 2,
            miss_um: 0.8,
            ..UdpFaults::default()
        },
    );
    let mut arm = r.open();
    let target = Point3::new(10_020.0, 10_010.0, 10_000.0);
    arm.move_to(target, 2000.0).unwrap();
    let s = arm.wait_until_idle(LONG).unwrap();
    assert!(s.fault.is_none());
    assert_reached(&r.fake, target);
    assert!(arm.stats().move_retries >= 1, "{:?}", arm.stats());
    assert!(r.fake.goto_targets_um().len() >= 2);
}

#[test]
fn a_stalled_axis_ends_in_a_latched_miss_after_three_retries() {
    let r = rig(4, UdpFaults::default());
    r.fake.set_stalled(1, true);
    let mut arm = r.open();
    arm.move_to(Point3::new(10_000.0, 10_050.0, 10_000.0), 1000.0)
        .unwrap();
    let s = arm.wait_until_idle(LONG).unwrap();
    assert_eq!(s.fault, Some(RigErrorKind::Other));
    assert!(matches!(
        arm.last_fault(),
        Some(SensapexError::TargetMissed {
            axis: 1,
            retries: 3,
            ..
        })
    ));
    assert_eq!(r.fake.goto_targets_um().len(), 4);
    // The next move clears the fault.
    r.fake.set_stalled(1, false);
    arm.move_to(Point3::new(10_000.0, 10_050.0, 10_000.0), 1000.0)
        .unwrap();
    assert!(arm.wait_until_idle(LONG).unwrap().fault.is_none());
}

#[test]
fn a_device_that_stops_answering_times_out() {
    let r = rig(4, UdpFaults::default());
    let mut arm = r.open();
    arm.move_to(Point3::new(10_500.0, 10_000.0, 10_000.0), 100.0)
        .unwrap();
    r.fake.set_faults(UdpFaults {
        silent: true,
        ..UdpFaults::default()
    });
    r.time.sleep(Duration::from_millis(100));
    let err = arm.status().unwrap_err();
    assert_eq!(err.kind(), RigErrorKind::Timeout, "{err}");
    assert!(matches!(err, SensapexError::Timeout { attempts: 4, .. }), "{err}");
    let err = arm.stop().unwrap_err();
    assert_eq!(err.kind(), RigErrorKind::Timeout);
}

#[test]
fn a_closed_port_is_a_disconnection() {
    let r = rig(4, UdpFaults::default());
    let mut arm = r.open();
    let Rig { fake, time } = r;
    drop(fake);
    time.sleep(Duration::from_millis(100));
    let err = arm.position().unwrap_err();
    // Linux reports the ICMP "port unreachable" on a connected UDP socket as ECONNREFUSED.
    assert_eq!(err.kind(), RigErrorKind::Disconnected, "{err}");
}

#[test]
fn stop_halts_the_axes_short_of_the_target() {
    let r = rig(4, UdpFaults::default());
    let mut arm = r.open();
    arm.move_to(Point3::new(12_000.0, 10_000.0, 10_000.0), 1000.0)
        .unwrap();
    r.time.sleep(Duration::from_millis(300));
    arm.stop().unwrap();
    let s = arm.wait_until_idle(LONG).unwrap();
    assert!(!s.moving);
    r.time.sleep(Duration::from_millis(200));
    let x = r.fake.true_position_um()[0];
    assert!(x > 10_100.0 && x < 10_500.0, "{x}");
    assert!(!r.fake.is_moving());
}

#[test]
fn manual_motion_shows_in_the_position() {
    let r = rig(4, UdpFaults::default());
    let mut arm = r.open();
    r.fake.manual_move([None, None, Some(9_000.0), None], 2000.0);
    r.time.sleep(Duration::from_secs(1));
    let p = arm.position().unwrap();
    assert!((p.z - 9_000.0).abs() < 0.01, "{p:?}");
}

#[test]
fn velocity_moves_run_towards_the_end_of_travel_and_stop() {
    let r = rig(4, UdpFaults::default());
    let mut arm = r.open();
    arm.move_velocity(Vector3::new(100.0, 0.0, 0.0)).unwrap();
    r.time.sleep(Duration::from_millis(500));
    arm.stop().unwrap();
    r.time.sleep(Duration::from_millis(100));
    let x = r.fake.true_position_um()[0];
    assert!(x > 10_030.0 && x < 10_060.0, "{x}");
    let target = r.fake.goto_targets_um()[0];
    assert_eq!(target[0], Some(20_000.0));
}

#[test]
fn the_fourth_axis_can_drive_the_focus() {
    let r = rig(4, UdpFaults::default());
    let mut config = r.config();
    config.focus_axis = Some(SensapexAxis::W);
    let mut arm = r.open_with(config).unwrap();
    arm.move_z_to(9_500.0).unwrap();
    arm.wait_until_idle(LONG).unwrap();
    assert!((arm.z_um().unwrap() - 9_500.0).abs() <= REACH_UM);
    assert!((r.fake.true_position_um()[3] - 9_500.0).abs() <= REACH_UM);
    assert_eq!(r.fake.true_position_um()[0], 10_000.0);
    let mut plain = r.open();
    assert_eq!(plain.z_um().unwrap_err().kind(), RigErrorKind::InvalidCommand);
}

#[test]
fn discovery_is_unicast_and_finds_each_fake() {
    let a = rig(4, UdpFaults::default());
    let b = {
        let time = VirtualTime::new();
        let fake = SensapexFake::start(
            SensapexFakeConfig {
                dev_id: 7,
                ..SensapexFakeConfig::default()
            },
            FakeTime::Virtual(time.follower()),
        )
        .unwrap();
        Rig { fake, time }
    };
    let found = discover(
        &[a.fake.local_addr(), b.fake.local_addr()],
        0x0250,
        Duration::from_millis(200),
    )
    .unwrap();
    let mut ids: Vec<u16> = found.iter().map(|d| d.dev_id).collect();
    ids.sort_unstable();
    assert_eq!(ids, vec![1, 7]);
    assert!(discover(&["169.254.255.255:55555".parse().unwrap()], 0x250, Duration::ZERO).is_err());
    let mut config = a.config();
    config.address = "255.255.255.255:55555".parse().unwrap();
    assert_eq!(
        a.open_with(config).unwrap_err().kind(),
        RigErrorKind::InvalidCommand
    );
}
