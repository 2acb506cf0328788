//! A fake Scientifica LinLab card on a pty, speaking its ASCII line protocol
//! (`docs/hardware.md` §11.3, "Scientifica fake").
//!
//! Input is buffered to CR and every command line gets exactly one CR-terminated reply:
//! `scientifica` → `Y519`; `ver`, `type`, `desc`, `DATE`; `POS`/`P` → tab-separated ticks;
//! `PX`/`PY`/`PZ` read, `PX n` sets (no motion); `ABS x y z`, `ABSZ z`, `REL x y [z]` → `A`
//! and motion at the `TOP` speed; `S` → non-zero while moving, but `0` from about
//! [`ScientificaFakeConfig::early_stop`] (50 ms) before the axes have settled; `STOP`, `ZERO`,
//! `TOP`/`FIRST`/`ACC`, `UUX`/`UUY`/`UUZ` (v2) or `USTEP` (v3) get/set, `limits`, `BAUD`;
//! `E,1` for an unknown command, `E,2` for bad arguments. A new `ABS` while the axes move is
//! answered `A` and ignored, as on the card. Ticks are 0.1 µm on a v2 card, 0.01 µm on v3; v2
//! speeds are `µm/s × 2 × UUX`.
//!
//! Faults: [`super::SerialFaults`] (lost, garbled and late replies, silence) and
//! [`ScientificaFake::set_garble_first_line`]: the first line after it is taken as line noise
//! and not answered, as after talking at another baud rate.

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use super::axis::{AxisConfig, AxisModel, MAX_AXES};
use super::{lock, SerialFaults, SerialOut};
use crate::scientifica::proto::CardVersion;
use crate::time::FakeTime;
use crate::transport::{SerialTransport, Transport};

const POLL: Duration = Duration::from_millis(1);

/// What the fake card is.
#[derive(Clone, Debug, PartialEq)]
pub struct ScientificaFakeConfig {
    /// Card generation.
    pub version: CardVersion,
    /// The axes (x, y, z). The card's zero starts at the middle of the travel.
    pub axes: AxisConfig,
    /// Start position relative to the zero, µm.
    pub start_um: [f64; 3],
    /// v2 axis scale (`UUX`).
    pub axis_scale: f64,
    /// `S` reads 0 this long before the axes settle.
    pub early_stop: Duration,
    /// Start speed, µm/s.
    pub speed_um_per_s: f64,
}

impl Default for ScientificaFakeConfig {
    fn default() -> Self {
        Self {
            version: CardVersion::V2,
            axes: AxisConfig {
                n_axes: 3,
                travel_um: 25_000.0,
                resolution_um: 0.01,
                max_speed_um_per_s: 4000.0,
                max_acceleration_um_per_s2: 20_000.0,
            },
            start_um: [0.0; 3],
            axis_scale: 6.4,
            early_stop: Duration::from_millis(50),
            speed_um_per_s: 1000.0,
        }
    }
}

#[derive(Debug)]
struct State {
    config: ScientificaFakeConfig,
    model: AxisModel,
    zero_um: [f64; 3],
    target_um: Option<[f64; 3]>,
    top: f64,
    first: f64,
    acc: f64,
    scale: [f64; 3],
    out: SerialOut,
    lines: Vec<String>,
    garble_next: bool,
    ignored_moves: u64,
}

/// A running Scientifica fake; stops when dropped.
#[derive(Debug)]
pub struct ScientificaFake {
    state: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl ScientificaFake {
    /// Opens a pty pair, serves the card on one end and returns the other for the driver
    /// (its path, for a program that opens it by name: `transport.port().name()`).
    pub fn start_pty(config: ScientificaFakeConfig, time: FakeTime) -> io::Result<(Self, SerialTransport)> {
        let (device, driver) = SerialTransport::pty_pair().map_err(io::Error::from)?;
        Ok((Self::start(config, device, time)?, driver))
    }

    /// Serves the card on `link` (the device end of a serial line).
    pub fn start<L: Transport + 'static>(
        config: ScientificaFakeConfig,
        link: L,
        time: FakeTime,
    ) -> io::Result<Self> {
        let half = config.axes.travel_um / 2.0;
        let zero_um = [half; 3];
        let start = [
            config.start_um[0] + half,
            config.start_um[1] + half,
            config.start_um[2] + half,
            0.0,
        ];
        let speed = config.speed_um_per_s;
        let top = match config.version {
            CardVersion::V2 => config.version.speed_value(speed, config.axis_scale) as f64,
            CardVersion::V3 => speed,
        };
        let state = Arc::new(Mutex::new(State {
            model: AxisModel::new(config.axes, start),
            zero_um,
            target_um: None,
            top,
            first: top / 10.0,
            acc: 500.0,
            scale: [config.axis_scale; 3],
            config,
            out: SerialOut::new(0x5c1e),
            lines: Vec::new(),
            garble_next: false,
            ignored_moves: 0,
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let state = Arc::clone(&state);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("scientifica-fake".into())
                .spawn(move || run(link, state, stop, time))?
        };
        Ok(Self {
            state,
            stop,
            thread: Some(thread),
        })
    }

    /// True position relative to the card's zero, µm.
    pub fn true_position_um(&self) -> [f64; 3] {
        lock(&self.state).position_um()
    }

    /// True while the axes move.
    pub fn is_moving(&self) -> bool {
        lock(&self.state).model.is_moving()
    }

    /// Every command line received, oldest first.
    pub fn received(&self) -> Vec<String> {
        lock(&self.state).lines.clone()
    }

    /// `ABS` commands ignored because the axes were moving.
    pub fn ignored_moves(&self) -> u64 {
        lock(&self.state).ignored_moves
    }

    /// Replaces the fault switches.
    pub fn set_faults(&self, faults: SerialFaults) {
        lock(&self.state).out.faults = faults;
    }

    /// The next line is taken as line noise and not answered.
    pub fn set_garble_first_line(&self) {
        lock(&self.state).garble_next = true;
    }

    /// Stalls an axis or frees it.
    pub fn set_stalled(&self, axis: usize, stalled: bool) {
        lock(&self.state).model.set_stalled(axis, stalled);
    }

    /// Moves the axes as the joystick would (relative to the zero, µm).
    pub fn manual_move(&self, target_um: [Option<f64>; 3], speed_um_per_s: f64) {
        let mut s = lock(&self.state);
        let z = s.zero_um;
        let t = [
            target_um[0].map(|v| v + z[0]),
            target_um[1].map(|v| v + z[1]),
            target_um[2].map(|v| v + z[2]),
            None,
        ];
        s.model.move_to(t, [speed_um_per_s; MAX_AXES], true);
    }
}

impl Drop for ScientificaFake {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn run<L: Transport>(mut link: L, state: Arc<Mutex<State>>, stop: Arc<AtomicBool>, time: FakeTime) {
    let mut line = Vec::with_capacity(64);
    let mut buf = [0u8; 256];
    while !stop.load(Ordering::SeqCst) {
        let n = match link.read(&mut buf, POLL) {
            Ok(n) => n,
            Err(_) => {
                std::thread::sleep(POLL);
                0
            }
        };
        let now = time.now();
        let mut s = lock(&state);
        // Commands are taken at the instant the fake last caught up with (the driver wrote
        // them before any later advance of the clock), then the axes move on to `now`.
        for &b in &buf[..n] {
            if b == b'\r' {
                let text = String::from_utf8_lossy(&line).into_owned();
                line.clear();
                s.handle(&mut link, text.trim());
            } else if b != b'\n' && line.len() < 256 {
                line.push(b);
            }
        }
        s.model.advance_to(now);
        s.out.flush(&mut link);
        drop(s);
        time.caught_up(now);
    }
}

impl State {
    fn ticks_per_um(&self) -> f64 {
        self.config.version.ticks_per_um()
    }

    fn position_um(&self) -> [f64; 3] {
        let p = self.model.position_um();
        [
            p[0] - self.zero_um[0],
            p[1] - self.zero_um[1],
            p[2] - self.zero_um[2],
        ]
    }

    fn ticks(&self) -> [i64; 3] {
        self.position_um()
            .map(|um| (um * self.ticks_per_um()).round() as i64)
    }

    fn speed_um_per_s(&self) -> f64 {
        self.config
            .version
            .speed_um_per_s(self.top, self.scale[0])
            .max(0.1)
    }

    /// `S`: moving, except in the last `early_stop` before the axes settle.
    fn status_value(&self) -> i64 {
        if !self.model.is_moving() {
            return 0;
        }
        if let Some(target) = self.target_um {
            let p = self.position_um();
            let left =
                ((target[0] - p[0]).powi(2) + (target[1] - p[1]).powi(2) + (target[2] - p[2]).powi(2)).sqrt();
            if left <= self.model.speed_um_per_s() * self.config.early_stop.as_secs_f64() {
                return 0;
            }
        }
        let m = self.model.axes_moving();
        i64::from(m[0]) | i64::from(m[1]) << 1 | i64::from(m[2]) << 2 | 1
    }

    fn start_move(&mut self, target_um: [Option<f64>; 3]) -> bool {
        if self.model.is_moving() {
            // The card ignores a move while it moves (ACQ4).
            self.ignored_moves += 1;
            return true;
        }
        let here = self.position_um();
        let full = [0, 1, 2].map(|a| target_um[a].unwrap_or(here[a]));
        self.target_um = Some(full);
        let z = self.zero_um;
        let model_target = [
            Some(full[0] + z[0]),
            Some(full[1] + z[1]),
            Some(full[2] + z[2]),
            None,
        ];
        let v = self.speed_um_per_s();
        // One path speed for the move: scale the per-axis speeds with the distances.
        let d = [0, 1, 2].map(|a| (full[a] - here[a]).abs());
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
        let speeds = [v * d[0] / len, v * d[1] / len, v * d[2] / len, v].map(|s| s.max(1e-3));
        self.model.move_to(model_target, speeds, true);
        true
    }

    fn reply<L: Transport>(&mut self, link: &mut L, text: &str) {
        let mut bytes = Vec::with_capacity(text.len() + 1);
        bytes.extend_from_slice(text.as_bytes());
        bytes.push(b'\r');
        self.out.reply(link, &bytes);
    }

    fn handle<L: Transport>(&mut self, link: &mut L, line: &str) {
        self.lines.push(line.to_owned());
        if self.garble_next {
            self.garble_next = false;
            return;
        }
        if line.is_empty() {
            return;
        }
        let reply = self.execute(line);
        self.reply(link, &reply);
    }

    fn execute(&mut self, line: &str) -> String {
        let mut words = line.split_whitespace();
        let Some(cmd) = words.next() else {
            return "E,1".into();
        };
        let args: Vec<&str> = words.collect();
        let ints: Option<Vec<i64>> = args.iter().map(|a| a.parse().ok()).collect();
        let nums: Option<Vec<f64>> = args.iter().map(|a| a.parse().ok()).collect();
        let tpu = self.ticks_per_um();
        let v2 = self.config.version == CardVersion::V2;
        match cmd.to_ascii_uppercase().as_str() {
            "SCIENTIFICA" => "Y519".into(),
            "VER" => if v2 { "2.1" } else { "3.45" }.into(),
            "TYPE" => if v2 { "1.05" } else { "3.05" }.into(),
            "DESC" => "PatchStar".into(),
            "DATE" => "Jan 17 2019".into(),
            "POS" | "P" if args.is_empty() => {
                let t = self.ticks();
                format!("{}\t{}\t{}", t[0], t[1], t[2])
            }
            "PX" | "PY" | "PZ" => {
                let axis = match cmd.to_ascii_uppercase().as_str() {
                    "PX" => 0,
                    "PY" => 1,
                    _ => 2,
                };
                match ints.as_deref() {
                    Some([]) => self.ticks()[axis].to_string(),
                    Some([v]) => {
                        // Re-zero so this axis reads v, without motion.
                        let here = self.model.position_um()[axis];
                        self.zero_um[axis] = here - *v as f64 / tpu;
                        "A".into()
                    }
                    _ => "E,2".into(),
                }
            }
            "ABS" => match ints.as_deref() {
                Some([x, y, z]) => {
                    self.start_move([
                        Some(*x as f64 / tpu),
                        Some(*y as f64 / tpu),
                        Some(*z as f64 / tpu),
                    ]);
                    "A".into()
                }
                Some([x, y]) => {
                    self.start_move([Some(*x as f64 / tpu), Some(*y as f64 / tpu), None]);
                    "A".into()
                }
                _ => "E,2".into(),
            },
            "ABSZ" => match ints.as_deref() {
                Some([z]) => {
                    self.start_move([None, None, Some(*z as f64 / tpu)]);
                    "A".into()
                }
                _ => "E,2".into(),
            },
            "REL" => match ints.as_deref() {
                Some(d) if d.len() == 2 || d.len() == 3 => {
                    let p = self.position_um();
                    let dz = d.get(2).copied().unwrap_or(0) as f64 / tpu;
                    self.start_move([
                        Some(p[0] + d[0] as f64 / tpu),
                        Some(p[1] + d[1] as f64 / tpu),
                        Some(p[2] + dz),
                    ]);
                    "A".into()
                }
                _ => "E,2".into(),
            },
            "S" => self.status_value().to_string(),
            "STOP" => {
                self.model.stop();
                self.target_um = None;
                "A".into()
            }
            "ZERO" => {
                let p = self.model.position_um();
                self.zero_um = [p[0], p[1], p[2]];
                "A".into()
            }
            "TOP" | "FIRST" | "ACC" => {
                let slot = match cmd.to_ascii_uppercase().as_str() {
                    "TOP" => &mut self.top,
                    "FIRST" => &mut self.first,
                    _ => &mut self.acc,
                };
                match nums.as_deref() {
                    Some([]) => format!("{}", *slot),
                    Some([v]) if *v > 0.0 => {
                        *slot = *v;
                        "A".into()
                    }
                    _ => "E,2".into(),
                }
            }
            "UUX" | "UUY" | "UUZ" if v2 => {
                let axis = match cmd.to_ascii_uppercase().as_str() {
                    "UUX" => 0,
                    "UUY" => 1,
                    _ => 2,
                };
                match nums.as_deref() {
                    Some([]) => format!("{}", self.scale[axis]),
                    Some([v]) if *v != 0.0 => {
                        self.scale[axis] = *v;
                        "A".into()
                    }
                    _ => "E,2".into(),
                }
            }
            "USTEP" if !v2 => match args.as_slice() {
                [axis] if ["X", "Y", "Z"].contains(&axis.to_ascii_uppercase().as_str()) => "1".into(),
                [axis, _] if ["X", "Y", "Z"].contains(&axis.to_ascii_uppercase().as_str()) => "A".into(),
                _ => "E,2".into(),
            },
            "LIMITS" => {
                let l = self.model.at_limits();
                let mut bits = 0;
                for (axis, (lo, hi)) in l.iter().take(3).enumerate() {
                    bits |= i64::from(*lo) << (2 * axis);
                    bits |= i64::from(*hi) << (2 * axis + 1);
                }
                bits.to_string()
            }
            "BAUD" => match args.as_slice() {
                ["96"] | ["38"] => "A".into(),
                _ => "E,2".into(),
            },
            _ => "E,1".into(),
        }
    }
}
