//! Property tests of the Sensapex driver: no command outside the configured limits reaches the
//! device through `Guarded`, and no reply — random bytes, mangled frames, any fault mode —
//! makes the driver panic.
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use mm_core::{Point3, Vector3};
use mm_drivers::fake::sensapex::{SensapexFake, SensapexFakeConfig, UdpFaults};
use mm_drivers::fake::Every;
use mm_drivers::sensapex::{Sensapex, SensapexConfig};
use mm_drivers::smcp;
use mm_drivers::time::{DriverClock, FakeTime, VirtualTime};
use mm_rig::{Command, Guarded, Manipulator, MotionLimits, Workspace};
use proptest::prelude::*;

fn configured_limits() -> MotionLimits {
    MotionLimits {
        workspace: Workspace {
            min: Point3::new(9_000.0, 9_500.0, 9_800.0),
            max: Point3::new(11_000.0, 10_500.0, 10_200.0),
        },
        max_speed_um_per_s: 800.0,
    }
}

fn command() -> impl Strategy<Value = Command> {
    let coord = -5_000.0..30_000.0f64;
    prop_oneof![
        4 => (coord.clone(), coord.clone(), coord, 0.1..5_000.0f64).prop_map(|(x, y, z, v)| Command::MoveTo {
            target: Point3::new(x, y, z),
            speed_um_per_s: v,
        }),
        2 => (-3_000.0..3_000.0f64, -3_000.0..3_000.0f64, -3_000.0..3_000.0f64).prop_map(|(x, y, z)| {
            Command::Velocity {
                velocity_um_per_s: Vector3::new(x, y, z),
            }
        }),
        1 => Just(Command::Stop),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn guarded_commands_never_leave_the_configured_limits(
        commands in proptest::collection::vec((command(), 0u64..400), 1..12)
    ) {
        let time = VirtualTime::new();
        let fake = SensapexFake::start(SensapexFakeConfig::default(), FakeTime::Virtual(time.follower())).unwrap();
        let driver = Sensapex::open(
            SensapexConfig::new(fake.local_addr(), 1),
            Arc::new(time.clone()) as Arc<dyn DriverClock>,
        ).unwrap();
        let limits = configured_limits();
        let mut arm = Guarded::new(driver, limits).unwrap();
        for (cmd, wait_ms) in commands {
            // Errors (a refused speed, say) are fine; commands outside the limits are not.
            let _ = arm.send(cmd);
            time.sleep(Duration::from_millis(wait_ms));
            let _ = arm.status();
        }
        let w = limits.workspace;
        for frame in fake.received() {
            if frame.frame.header.message_type != smcp::msg::GOTO_POS {
                continue;
            }
            let args = frame.frame.first_i32s().unwrap();
            for (axis, (lo, hi)) in [(w.min.x, w.max.x), (w.min.y, w.max.y), (w.min.z, w.max.z)].into_iter().enumerate() {
                let nm = args[axis];
                if nm == smcp::ARG_UNDEF {
                    continue;
                }
                let um = smcp::um_from_nm(nm);
                // nm are truncated toward zero: at most 1 nm inside the boundary, never outside.
                prop_assert!(um >= lo - 1e-9 && um <= hi + 1e-9, "axis {axis} sent {um} µm outside {lo}..{hi}");
            }
            prop_assert_eq!(args[3], smcp::ARG_UNDEF, "the 4th axis is never moved by move_to");
            let speed = smcp::speed_from_arg(args[4]);
            prop_assert!((1.0..=limits.max_speed_um_per_s + 0.5).contains(&speed), "speed {speed}");
            if let Some(per_axis) = frame.frame.blocks.get(1).and_then(smcp::SubBlock::as_i32) {
                for v in per_axis {
                    prop_assert!(smcp::speed_from_arg(v) >= 1.0);
                }
            }
        }
    }
}

/// One way to damage a datagram on its way to the driver.
#[derive(Clone, Debug)]
enum Mangle {
    Pass,
    Drop,
    Truncate(usize),
    Flip { at: usize, mask: u8 },
    Append(Vec<u8>),
    Replace(Vec<u8>),
    Duplicate,
}

fn mangle() -> impl Strategy<Value = Mangle> {
    prop_oneof![
        4 => Just(Mangle::Pass),
        1 => Just(Mangle::Drop),
        1 => (0usize..40).prop_map(Mangle::Truncate),
        2 => (0usize..40, 1u8..=255).prop_map(|(at, mask)| Mangle::Flip { at, mask }),
        1 => proptest::collection::vec(any::<u8>(), 0..24).prop_map(Mangle::Append),
        1 => proptest::collection::vec(any::<u8>(), 0..64).prop_map(Mangle::Replace),
        1 => Just(Mangle::Duplicate),
    ]
}

/// A UDP proxy between driver and fake that damages the fake's datagrams in a given order.
struct Mangler {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Mangler {
    fn start(device: SocketAddr, plan: Vec<Mangle>) -> Self {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket.set_read_timeout(Some(Duration::from_millis(1))).unwrap();
        let addr = socket.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            let mut driver: Option<SocketAddr> = None;
            let mut buf = [0u8; 2048];
            let mut step = 0usize;
            while !flag.load(Ordering::SeqCst) {
                let Ok((n, from)) = socket.recv_from(&mut buf) else {
                    continue;
                };
                if from != device {
                    driver = Some(from);
                    let _ = socket.send_to(&buf[..n], device);
                    continue;
                }
                let Some(to) = driver else { continue };
                let mut bytes = buf[..n].to_vec();
                let m = if plan.is_empty() {
                    Mangle::Pass
                } else {
                    plan[step % plan.len()].clone()
                };
                step += 1;
                let mut copies = 1;
                match m {
                    Mangle::Pass => {}
                    Mangle::Drop => copies = 0,
                    Mangle::Truncate(k) => bytes.truncate(k),
                    Mangle::Flip { at, mask } => {
                        if let Some(b) = bytes.get_mut(at) {
                            *b ^= mask;
                        }
                    }
                    Mangle::Append(extra) => bytes.extend(extra),
                    Mangle::Replace(junk) => bytes = junk,
                    Mangle::Duplicate => copies = 2,
                }
                for _ in 0..copies {
                    let _ = socket.send_to(&bytes, to);
                }
            }
        });
        Self {
            addr,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Mangler {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn faults() -> impl Strategy<Value = UdpFaults> {
    (
        0u32..4,
        0u32..4,
        0u32..4,
        0u32..4,
        0u32..4,
        any::<bool>(),
        any::<bool>(),
        any::<bool>(),
        0u32..3,
        any::<bool>(),
    )
        .prop_map(
            |(drop, dup, reorder, garbage, drop_in, stale, lose, dup_completion, miss, silent)| UdpFaults {
                drop_outgoing: Every(drop),
                drop_incoming: Every(drop_in),
                duplicate: Every(dup),
                reorder: Every(reorder),
                garbage: Every(garbage),
                stale_replies: stale,
                lose_completion: lose,
                duplicate_completion: dup_completion,
                miss_moves: miss,
                miss_um: 0.7,
                silent: silent && drop == 3,
                ..UdpFaults::default()
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn no_reply_and_no_fault_mode_makes_the_driver_panic(
        plan in proptest::collection::vec(mangle(), 1..16),
        faults in faults(),
        moves in proptest::collection::vec((9_000.0..11_000.0f64, 0.5..3_000.0f64), 1..4),
    ) {
        let time = VirtualTime::new();
        let fake = SensapexFake::start(SensapexFakeConfig::default(), FakeTime::Virtual(time.follower())).unwrap();
        fake.set_faults(faults);
        let proxy = Mangler::start(fake.local_addr(), plan);
        let mut config = SensapexConfig::new(proxy.addr, 1);
        config.ack_timeout = Duration::from_millis(10);
        let clock = Arc::new(time.clone()) as Arc<dyn DriverClock>;
        // Opening may fail (the axis count mangled away); that is an error, not a panic.
        let Ok(mut arm) = Sensapex::open(config, clock) else {
            return Ok(());
        };
        for (x, v) in moves {
            let _ = arm.move_to(Point3::new(x, 10_000.0, 10_000.0), v);
            let _ = arm.wait_until_idle(Duration::from_secs(3));
            let _ = arm.status();
            let _ = arm.position();
        }
        let _ = arm.stop();
    }

    #[test]
    fn decoding_random_bytes_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        let _ = smcp::decode(&bytes);
        let mut framed = bytes.clone();
        if framed.len() >= 16 {
            framed[0] = smcp::VERSION;
            if let Ok(f) = smcp::decode(&framed) {
                // What decodes re-encodes to a frame that decodes the same.
                let again = smcp::decode(&f.encode().unwrap()).unwrap();
                prop_assert_eq!(again, f);
            }
        }
    }
}
