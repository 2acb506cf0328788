//! Property tests of the Scientifica driver: no `ABS` outside the configured limits reaches
//! the card through `Guarded`, and no reply — random bytes or any fault mode — makes the
//! driver panic.
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use mm_core::{Point3, Vector3};
use mm_drivers::fake::scientifica::{ScientificaFake, ScientificaFakeConfig};
use mm_drivers::fake::{Every, SerialFaults};
use mm_drivers::scientifica::{Scientifica, ScientificaConfig};
use mm_drivers::time::{DriverClock, FakeTime, VirtualTime};
use mm_drivers::transport::{SerialTransport, Transport};
use mm_rig::{Command, Guarded, Manipulator, MotionLimits, Workspace};
use proptest::prelude::*;

fn command() -> impl Strategy<Value = Command> {
    let c = -15_000.0..15_000.0f64;
    prop_oneof![
        4 => (c.clone(), c.clone(), c, 0.1..5_000.0f64).prop_map(|(x, y, z, v)| Command::MoveTo {
            target: Point3::new(x, y, z),
            speed_um_per_s: v,
        }),
        2 => (-3_000.0..3_000.0f64, -3_000.0..3_000.0f64, -3_000.0..3_000.0f64)
            .prop_map(|(x, y, z)| Command::Velocity { velocity_um_per_s: Vector3::new(x, y, z) }),
        1 => Just(Command::Stop),
    ]
}

fn config() -> ScientificaConfig {
    ScientificaConfig {
        reply_timeout: Duration::from_millis(30),
        stop_wait: Duration::from_secs(3),
        ..ScientificaConfig::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 16, ..ProptestConfig::default() })]

    #[test]
    fn guarded_commands_never_leave_the_configured_limits(
        commands in proptest::collection::vec((command(), 0u64..300), 1..10)
    ) {
        let time = VirtualTime::new();
        let (fake, link) = ScientificaFake::start_pty(ScientificaFakeConfig::default(), FakeTime::Virtual(time.follower())).unwrap();
        let clock: Arc<dyn DriverClock> = Arc::new(time.clone());
        let card = Scientifica::open(link, config(), clock).unwrap();
        let limits = MotionLimits {
            workspace: Workspace { min: Point3::new(-500.0, -200.0, 0.0), max: Point3::new(500.0, 300.0, 100.0) },
            max_speed_um_per_s: 1000.0,
        };
        let mut arm = Guarded::new(card, limits).unwrap();
        for (cmd, wait_ms) in commands {
            let _ = arm.send(cmd);
            time.sleep(Duration::from_millis(wait_ms));
            let _ = arm.status();
        }
        let w = limits.workspace;
        for line in fake.received() {
            if let Some(args) = line.strip_prefix("ABS ") {
                let ticks: Vec<i64> = args.split(' ').map(|t| t.parse().unwrap()).collect();
                // v2 ticks are 0.1 µm; rounding may land half a tick outside a boundary value.
                for (axis, (t, lo, hi)) in [(ticks[0], w.min.x, w.max.x), (ticks[1], w.min.y, w.max.y), (ticks[2], w.min.z, w.max.z)].into_iter().enumerate() {
                    let um = t as f64 / 10.0;
                    prop_assert!(um >= lo - 0.05 && um <= hi + 0.05, "axis {axis}: {um} µm outside {lo}..{hi}");
                }
            }
            if let Some(v) = line.strip_prefix("TOP ") {
                // v2: µm/s × 2 × 6.4.
                let um_per_s = v.parse::<f64>().unwrap() / 12.8;
                prop_assert!(um_per_s <= limits.max_speed_um_per_s + 0.1, "{um_per_s}");
            }
        }
    }

    #[test]
    fn no_fault_mode_makes_the_driver_panic(
        drop in 0u32..4, garbage in 0u32..4, delay_every in 0u32..4, delay_ms in 0u64..80, silent in any::<bool>(),
        moves in proptest::collection::vec((-1_000.0..1_000.0f64, 0.5..3_000.0f64), 1..4),
    ) {
        let time = VirtualTime::new();
        let (fake, link) = ScientificaFake::start_pty(ScientificaFakeConfig::default(), FakeTime::Virtual(time.follower())).unwrap();
        fake.set_faults(SerialFaults {
            drop_reply: Every(drop),
            garbage: Every(garbage),
            delay_reply: Every(delay_every),
            delay: Duration::from_millis(delay_ms),
            silent: silent && drop == 3,
        });
        let clock: Arc<dyn DriverClock> = Arc::new(time.clone());
        let Ok(mut arm) = Scientifica::open(link, config(), clock) else { return Ok(()); };
        for (x, v) in moves {
            let _ = arm.move_to(Point3::new(x, 0.0, 0.0), v);
            let _ = arm.wait_until_idle(Duration::from_secs(3));
            let _ = arm.position();
        }
        let _ = arm.stop();
    }

    #[test]
    fn random_replies_make_errors_not_panics(replies in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..40), 1..20)) {
        let (mut device, link) = SerialTransport::pty_pair().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let junk = std::thread::spawn(move || {
            let mut buf = [0u8; 64];
            let mut i = 0;
            while !flag.load(Ordering::SeqCst) {
                if let Ok(n) = device.read(&mut buf, Duration::from_millis(1)) {
                    if buf[..n].contains(&b'\r') {
                        // A valid identity now and then, so the driver gets past open().
                        let reply: Vec<u8> = if i % 3 == 0 { b"Y519\r".to_vec() } else { replies[i % replies.len()].clone() };
                        let _ = device.write_all(&reply);
                        i += 1;
                    }
                }
            }
        });
        let time = VirtualTime::new();
        let clock: Arc<dyn DriverClock> = Arc::new(time.clone());
        if let Ok(mut arm) = Scientifica::open(link, ScientificaConfig { reply_timeout: Duration::from_millis(5), ..config() }, clock) {
            let _ = arm.move_to(Point3::new(10.0, 0.0, 0.0), 100.0);
            let _ = arm.wait_until_idle(Duration::from_millis(500));
            let _ = arm.position();
            let _ = arm.stop();
        }
        stop.store(true, Ordering::SeqCst);
        junk.join().unwrap();
    }
}
