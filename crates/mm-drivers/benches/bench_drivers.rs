//! Driver overhead per command against the protocol fakes, and the `position()` round trip
//! over loopback UDP.
//!
//! `cargo bench -p mm-drivers --bench bench_drivers` (profile `bench` inherits release). Before
//! divan's table the binary prints percentiles of the round trips (divan reports means and
//! medians, the targets are p99).
//!
//! - `codec`: encode a request and decode its reply, the driver's own CPU work per command;
//! - `*_round_trip`: one whole command through the driver, the OS and the fake on its thread
//!   (no simulated device time: virtual time does not advance during the measurement).
#![allow(clippy::unwrap_used)] // bench code: a panic is the failure report

use std::sync::Arc;
use std::time::Duration;

use mm_core::{Clock, Point3, RealClock};
use mm_drivers::fake::scientifica::{ScientificaFake, ScientificaFakeConfig};
use mm_drivers::fake::sensapex::{SensapexFake, SensapexFakeConfig};
use mm_drivers::fake::sutter::{SutterFake, SutterFakeConfig};
use mm_drivers::scientifica::{Scientifica, ScientificaConfig};
use mm_drivers::sensapex::{Sensapex, SensapexConfig};
use mm_drivers::smcp::{self, msg, options, Frame, Header};
use mm_drivers::sutter::{Sutter, SutterConfig};
use mm_drivers::time::{DriverClock, FakeTime, VirtualTime};
use mm_rig::Manipulator;

fn main() {
    print_percentiles();
    divan::main();
}

struct SensapexRig {
    _fake: SensapexFake,
    arm: Sensapex,
}

fn sensapex_rig(always_ask: bool) -> SensapexRig {
    let time = VirtualTime::new();
    let fake =
        SensapexFake::start(SensapexFakeConfig::default(), FakeTime::Virtual(time.follower())).unwrap();
    let mut config = SensapexConfig::new(fake.local_addr(), 1);
    if always_ask {
        config.position_max_age = Duration::ZERO;
    }
    let clock: Arc<dyn DriverClock> = Arc::new(time);
    let arm = Sensapex::open(config, clock).unwrap();
    SensapexRig { _fake: fake, arm }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[i]
}

fn report(name: &str, mut samples_us: Vec<f64>) {
    samples_us.sort_by(f64::total_cmp);
    eprintln!(
        "{name}: n = {}, p50 = {:.1} µs, p99 = {:.1} µs, max = {:.1} µs",
        samples_us.len(),
        percentile(&samples_us, 0.5),
        percentile(&samples_us, 0.99),
        samples_us[samples_us.len() - 1]
    );
}

fn time_us(clock: &RealClock, f: impl FnOnce()) -> f64 {
    let t0 = clock.now();
    f();
    clock.now().saturating_since(t0).as_secs_f64() * 1e6
}

fn print_percentiles() {
    let clock = RealClock::new();
    let mut rig = sensapex_rig(true);
    let n: u64 = 3000;
    for _ in 0..100 {
        rig.arm.position().unwrap();
    }
    let samples = (0..n)
        .map(|_| {
            time_us(&clock, || {
                let _ = rig.arm.position().unwrap();
            })
        })
        .collect();
    report("sensapex position() round trip over loopback UDP", samples);
    let samples = (0..n)
        .map(|i| {
            let x = if i.is_multiple_of(2) { 10_100.0 } else { 10_200.0 };
            time_us(&clock, || {
                rig.arm
                    .move_to(Point3::new(x, 10_000.0, 10_000.0), 1000.0)
                    .unwrap()
            })
        })
        .collect();
    report("sensapex move_to() round trip (GOTO_POS + ACK)", samples);
}

#[divan::bench]
fn sensapex_codec(bencher: divan::Bencher) {
    let request = Frame::new(Header {
        receiver: 1,
        sender: 0x29b,
        message_id: 9,
        options: options::REQ | options::REQ_ACK | options::REQ_NOTIFY,
        message_type: msg::GOTO_POS,
    })
    .with_i32(&[1000, 2000, 3000, smcp::ARG_UNDEF, 500, 1])
    .with_i32(&[300, 400, 1, 1]);
    let reply = Frame::new(Header {
        receiver: 0x29b,
        sender: 1,
        message_id: 9,
        options: options::ACK,
        message_type: msg::GOTO_POS,
    })
    .encode()
    .unwrap();
    let mut out = Vec::with_capacity(128);
    bencher.bench_local(|| {
        divan::black_box(&request).encode_into(&mut out).unwrap();
        divan::black_box(smcp::decode(divan::black_box(&reply)).unwrap())
    });
}

#[divan::bench]
fn sensapex_position_round_trip(bencher: divan::Bencher) {
    let mut rig = sensapex_rig(true);
    bencher.bench_local(|| rig.arm.position().unwrap());
}

#[divan::bench]
fn sensapex_move_to_round_trip(bencher: divan::Bencher) {
    let mut rig = sensapex_rig(false);
    let mut i = 0u64;
    bencher.bench_local(|| {
        i += 1;
        let x = if i.is_multiple_of(2) { 10_100.0 } else { 10_200.0 };
        rig.arm
            .move_to(Point3::new(x, 10_000.0, 10_000.0), 1000.0)
            .unwrap()
    });
}

#[divan::bench]
fn scientifica_position_round_trip_pty(bencher: divan::Bencher) {
    let time = VirtualTime::new();
    let (_fake, link) = ScientificaFake::start_pty(
        ScientificaFakeConfig::default(),
        FakeTime::Virtual(time.follower()),
    )
    .unwrap();
    let clock: Arc<dyn DriverClock> = Arc::new(time);
    let mut card = Scientifica::open(link, ScientificaConfig::default(), clock).unwrap();
    bencher.bench_local(|| card.position().unwrap());
}

#[divan::bench]
fn sutter_position_round_trip_pty(bencher: divan::Bencher) {
    let time = VirtualTime::new();
    let (_fake, link) =
        SutterFake::start_pty(SutterFakeConfig::default(), FakeTime::Virtual(time.follower())).unwrap();
    let clock: Arc<dyn DriverClock> = Arc::new(time);
    let mut arm = Sutter::open(link, SutterConfig::default(), clock).unwrap();
    bencher.bench_local(|| arm.position().unwrap());
}
