//! A fake Sutter MPC-200 on a pty: a byte-driven state machine with the manual's exact reply
//! lengths (`docs/hardware.md` §11.3, "Sutter MPC-200 fake").
//!
//! `U` → 5 bytes + CR; `K` → 3 bytes + CR; `I d` → `d` (or `E`) + CR; `C` → drive, x, y, z +
//! CR (14 bytes); `M` + 12 bytes → CR when the axis-by-axis ("stereotypic") move has finished;
//! `S` + speed + 12 bytes → CR after a straight move at (n + 1) × 81.25 µm/s — but if the
//! position bytes start less than 20 ms (real time) after the speed byte the controller hangs
//! (no CR) until `^C`; `^C` during a move stops it and answers CR, and the next `C` reply is
//! then prefixed by a stray `I`. Moves shorter than 16 µsteps on every axis get no CR at all.
//!
//! The fake records as violations what the manual forbids and a correct driver never does —
//! any byte but `^C` during a move (dropped), an `S` without its pause, a target above 400000
//! µsteps or with the sign bit set (not executed) — so a test can assert there were none.

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use mm_core::{Clock, RealClock, Timestamp};

use super::axis::{AxisConfig, AxisModel, MAX_AXES};
use super::{lock, SerialFaults, SerialOut};
use crate::sutter::proto::{self, PositionReply, CR, INTERRUPT};
use crate::time::FakeTime;
use crate::transport::{SerialTransport, Transport};

const POLL: Duration = Duration::from_millis(1);
/// Shortest gap between `S`'s speed byte and its positions that the fake accepts (real time).
pub const MIN_S_GAP: Duration = Duration::from_millis(20);

/// What the fake controller is.
#[derive(Clone, Debug, PartialEq)]
pub struct SutterFakeConfig {
    /// Drives connected (1–4).
    pub drives: u8,
    /// The axes of each drive (0 to 25 mm, 1/16 µm steps).
    pub axes: AxisConfig,
    /// Start position of every drive, µm.
    pub start_um: [f64; 3],
    /// Speed of `M` moves, µm/s.
    pub fast_speed_um_per_s: f64,
}

impl Default for SutterFakeConfig {
    fn default() -> Self {
        Self {
            drives: 2,
            axes: AxisConfig {
                n_axes: 3,
                travel_um: 25_000.0,
                resolution_um: 1.0 / 16.0,
                max_speed_um_per_s: 5000.0,
                max_acceleration_um_per_s2: 20_000.0,
            },
            start_um: [12_500.0; 3],
            fast_speed_um_per_s: 3000.0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Input {
    Command,
    Drive,
    MoveArgs,
    Speed,
    StraightArgs { speed: u8 },
}

#[derive(Debug)]
struct State {
    config: SutterFakeConfig,
    models: Vec<AxisModel>,
    active: usize,
    input: Input,
    args: Vec<u8>,
    speed_byte_at: Timestamp,
    moving: bool,
    hung: bool,
    stray_i: bool,
    out: SerialOut,
    violations: Vec<String>,
    commands: Vec<u8>,
    targets: Vec<[u32; 3]>,
    real: RealClock,
}

/// A running Sutter fake; stops when dropped.
#[derive(Debug)]
pub struct SutterFake {
    state: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl SutterFake {
    /// Opens a pty pair, serves the controller on one end and returns the other for the driver.
    pub fn start_pty(config: SutterFakeConfig, time: FakeTime) -> io::Result<(Self, SerialTransport)> {
        let (device, driver) = SerialTransport::pty_pair().map_err(io::Error::from)?;
        Ok((Self::start(config, device, time)?, driver))
    }

    /// Serves the controller on `link`.
    pub fn start<L: Transport + 'static>(
        config: SutterFakeConfig,
        link: L,
        time: FakeTime,
    ) -> io::Result<Self> {
        let s = config.start_um;
        let models = (0..config.drives.clamp(1, 4))
            .map(|_| AxisModel::new(config.axes, [s[0], s[1], s[2], 0.0]))
            .collect();
        let state = Arc::new(Mutex::new(State {
            config,
            models,
            active: 0,
            input: Input::Command,
            args: Vec::with_capacity(12),
            speed_byte_at: Timestamp::ZERO,
            moving: false,
            hung: false,
            stray_i: false,
            out: SerialOut::new(0x5077e2),
            violations: Vec::new(),
            commands: Vec::new(),
            targets: Vec::new(),
            real: RealClock::new(),
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let state = Arc::clone(&state);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("sutter-fake".into())
                .spawn(move || run(link, state, stop, time))?
        };
        Ok(Self {
            state,
            stop,
            thread: Some(thread),
        })
    }

    /// True position of `drive` (1–4), µm.
    pub fn true_position_um(&self, drive: u8) -> [f64; 3] {
        let s = lock(&self.state);
        let p = s
            .models
            .get(usize::from(drive.max(1)) - 1)
            .map_or([0.0; MAX_AXES], AxisModel::position_um);
        [p[0], p[1], p[2]]
    }

    /// True while the active drive moves (or the controller hangs in a move).
    pub fn is_moving(&self) -> bool {
        lock(&self.state).moving
    }

    /// Every breach of the manual's rules seen so far.
    pub fn violations(&self) -> Vec<String> {
        lock(&self.state).violations.clone()
    }

    /// Command bytes received (the first byte of each command).
    pub fn commands(&self) -> Vec<u8> {
        lock(&self.state).commands.clone()
    }

    /// Targets of every `M`/`S` move received, µsteps.
    pub fn targets(&self) -> Vec<[u32; 3]> {
        lock(&self.state).targets.clone()
    }

    /// Replaces the fault switches.
    pub fn set_faults(&self, faults: SerialFaults) {
        lock(&self.state).out.faults = faults;
    }

    /// Stalls an axis of the active drive or frees it.
    pub fn set_stalled(&self, axis: usize, stalled: bool) {
        let mut s = lock(&self.state);
        let a = s.active;
        s.models[a].set_stalled(axis, stalled);
    }
}

impl Drop for SutterFake {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn run<L: Transport>(mut link: L, state: Arc<Mutex<State>>, stop: Arc<AtomicBool>, time: FakeTime) {
    let mut buf = [0u8; 64];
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
            s.byte(&mut link, b);
        }
        for m in &mut s.models {
            m.advance_to(now);
        }
        let a = s.active;
        if s.moving && !s.hung && !s.models[a].is_moving() {
            s.moving = false;
            s.out.reply(&mut link, &[CR]);
        }
        s.out.flush(&mut link);
        drop(s);
        time.caught_up(now);
    }
}

impl State {
    fn violation(&mut self, what: String) {
        self.violations.push(what);
    }

    fn usteps(&self) -> [u32; 3] {
        let p = self.models[self.active].position_um();
        [0, 1, 2].map(|a| (p[a] * proto::USTEPS_PER_UM).round().max(0.0) as u32)
    }

    fn byte<L: Transport>(&mut self, link: &mut L, b: u8) {
        if self.moving {
            if b == INTERRUPT {
                self.models[self.active].stop();
                self.moving = false;
                self.hung = false;
                self.stray_i = true;
                self.input = Input::Command;
                self.out.reply(link, &[CR]);
            } else {
                self.violation(format!("byte 0x{b:02x} sent during a move"));
            }
            return;
        }
        match self.input {
            Input::Command => {
                self.commands.push(b);
                match b {
                    b'U' => {
                        let mut r = vec![self.config.drives];
                        r.extend((1..=4).map(|d| u8::from(d <= self.config.drives)));
                        r.push(CR);
                        self.out.reply(link, &r);
                    }
                    b'K' => {
                        let r = [self.active as u8 + 1, 0x06, 0x03, CR];
                        self.out.reply(link, &r);
                    }
                    b'I' => self.input = Input::Drive,
                    b'C' => {
                        let mut r = Vec::with_capacity(15);
                        if std::mem::take(&mut self.stray_i) {
                            r.push(b'I');
                        }
                        r.extend_from_slice(&proto::encode_position(PositionReply {
                            drive: self.active as u8 + 1,
                            usteps: self.usteps(),
                        }));
                        self.out.reply(link, &r);
                    }
                    b'M' => {
                        self.args.clear();
                        self.input = Input::MoveArgs;
                    }
                    b'S' => self.input = Input::Speed,
                    INTERRUPT => self.out.reply(link, &[CR]),
                    // F/O (streaming off/on), N, H, Y: accepted, nothing else modelled.
                    b'F' | b'O' => self.out.reply(link, &[CR]),
                    _ => {}
                }
            }
            Input::Drive => {
                self.input = Input::Command;
                if (1..=self.config.drives).contains(&b) {
                    self.active = usize::from(b) - 1;
                    self.out.reply(link, &[b, CR]);
                } else {
                    self.out.reply(link, &[b'E', CR]);
                }
            }
            Input::Speed => {
                self.speed_byte_at = self.real.now();
                self.args.clear();
                self.input = Input::StraightArgs { speed: b };
            }
            Input::MoveArgs | Input::StraightArgs { .. } => {
                if self.args.is_empty() {
                    if let Input::StraightArgs { .. } = self.input {
                        let gap = self.real.now().saturating_since(self.speed_byte_at);
                        if gap < MIN_S_GAP {
                            self.violation(format!("S positions {gap:?} after the speed byte (< 20 ms)"));
                            self.hung = true;
                        }
                    }
                }
                self.args.push(b);
                if self.args.len() == 12 {
                    let mode = self.input;
                    self.input = Input::Command;
                    self.start_move(mode);
                }
            }
        }
    }

    fn start_move(&mut self, mode: Input) {
        let word = |i: usize| {
            u32::from_le_bytes([self.args[i], self.args[i + 1], self.args[i + 2], self.args[i + 3]])
        };
        let to = [word(0), word(4), word(8)];
        self.targets.push(to);
        if to.iter().any(|&u| u > proto::MAX_USTEPS) {
            self.violation(format!("target {to:?} outside 0..=400000 µsteps"));
            return;
        }
        if self.hung {
            // Hangs: no motion, no CR, until ^C.
            self.moving = true;
            return;
        }
        let from = self.usteps();
        if proto::is_sub_step_move(from, to) {
            // Ignored, and no CR ever comes.
            return;
        }
        let target = [0, 1, 2].map(|a| Some(proto::um_from_usteps(to[a])));
        let target = [target[0], target[1], target[2], None];
        let model = &mut self.models[self.active];
        match mode {
            Input::StraightArgs { speed } => {
                let v = proto::speed_um_per_s(speed);
                let d = [0, 1, 2].map(|a| f64::from(from[a].abs_diff(to[a])));
                let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
                let speeds = [v * d[0] / len, v * d[1] / len, v * d[2] / len, v].map(|s| s.max(1e-3));
                model.move_to(target, speeds, true);
            }
            _ => model.move_to(target, [self.config.fast_speed_um_per_s; MAX_AXES], false),
        }
        self.moving = true;
    }
}
