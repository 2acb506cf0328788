//! Property tests of the Sutter driver: through `Guarded`, no target outside the configured
//! limits (nor outside 0..=400000 µsteps) reaches the controller and no byte is sent during a
//! move; no fault mode makes the driver panic.
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::sync::Arc;
use std::time::Duration;

use mm_core::{Point3, Vector3};
use mm_drivers::fake::sutter::{SutterFake, SutterFakeConfig};
use mm_drivers::fake::{Every, SerialFaults};
use mm_drivers::sutter::{proto, Sutter, SutterConfig};
use mm_drivers::time::{DriverClock, FakeTime, VirtualTime};
use mm_rig::{Command, Guarded, Manipulator, MotionLimits, Workspace};
use proptest::prelude::*;

fn command() -> impl Strategy<Value = Command> {
    let c = -5_000.0..30_000.0f64;
    prop_oneof![
        4 => (c.clone(), c.clone(), c, 1.0..3_000.0f64).prop_map(|(x, y, z, v)| Command::MoveTo {
            target: Point3::new(x, y, z),
            speed_um_per_s: v,
        }),
        2 => (-2_000.0..2_000.0f64, -2_000.0..2_000.0f64, -2_000.0..2_000.0f64)
            .prop_map(|(x, y, z)| Command::Velocity { velocity_um_per_s: Vector3::new(x, y, z) }),
        1 => Just(Command::Stop),
    ]
}

fn config() -> SutterConfig {
    SutterConfig {
        reply_timeout: Duration::from_millis(30),
        ..SutterConfig::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn guarded_commands_never_leave_the_configured_limits(
        commands in proptest::collection::vec((command(), 0u64..300), 1..8)
    ) {
        let time = VirtualTime::new();
        let (fake, link) = SutterFake::start_pty(SutterFakeConfig::default(), FakeTime::Virtual(time.follower())).unwrap();
        let clock: Arc<dyn DriverClock> = Arc::new(time.clone());
        let driver = Sutter::open(link, config(), clock).unwrap();
        let limits = MotionLimits {
            workspace: Workspace { min: Point3::new(12_000.0, 12_200.0, 0.0), max: Point3::new(13_000.0, 12_800.0, 12_600.0) },
            max_speed_um_per_s: 900.0,
        };
        let mut arm = Guarded::new(driver, limits).unwrap();
        for (cmd, wait_ms) in commands {
            let _ = arm.send(cmd);
            for _ in 0..wait_ms / 10 {
                time.sleep(Duration::from_millis(10));
            }
            let _ = arm.status();
        }
        let w = limits.workspace;
        for t in fake.targets() {
            for (axis, (u, lo, hi)) in [(t[0], w.min.x, w.max.x), (t[1], w.min.y, w.max.y), (t[2], w.min.z, w.max.z)].into_iter().enumerate() {
                prop_assert!(u <= proto::MAX_USTEPS);
                let um = proto::um_from_usteps(u);
                prop_assert!(um >= lo - 1.0 / 32.0 && um <= hi + 1.0 / 32.0, "axis {axis}: {um} µm outside {lo}..{hi}");
            }
        }
        prop_assert!(fake.violations().is_empty(), "{:?}", fake.violations());
    }

    #[test]
    fn no_fault_mode_makes_the_driver_panic(
        drop in 0u32..4, garbage in 0u32..4, delay_every in 0u32..4, delay_ms in 0u64..80, silent in any::<bool>(),
        moves in proptest::collection::vec((10_000.0..15_000.0f64, 10.0..2_000.0f64), 1..4),
    ) {
        let time = VirtualTime::new();
        let (fake, link) = SutterFake::start_pty(SutterFakeConfig::default(), FakeTime::Virtual(time.follower())).unwrap();
        fake.set_faults(SerialFaults {
            drop_reply: Every(drop),
            garbage: Every(garbage),
            delay_reply: Every(delay_every),
            delay: Duration::from_millis(delay_ms),
            silent: silent && drop == 3,
        });
        let clock: Arc<dyn DriverClock> = Arc::new(time.clone());
        let Ok(mut arm) = Sutter::open(link, config(), clock) else { return Ok(()); };
        for (x, v) in moves {
            let _ = arm.move_to(Point3::new(x, 12_500.0, 12_500.0), v);
            let _ = arm.wait_until_idle(Duration::from_secs(20));
            let _ = arm.position();
        }
        let _ = arm.stop();
    }
}
