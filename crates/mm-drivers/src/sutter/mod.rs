//! Sutter MPC-200 / MPC-325 / MPC-385 controllers, binary over serial at 128000 baud, written
//! from the protocol facts in `docs/hardware.md` §3.2 (no vendor code).
//!
//! - **Replies have exact lengths** (`C`: 14 bytes with the CR, `K`: 4, `I`: 2); input is purged
//!   before every command, and a reply of the wrong shape is asked again once.
//! - **Moves** use `S` (straight line at (n + 1) × 81.25 µm/s): the speed byte, then a pause of
//!   [`SutterConfig::s_pause`] (≥ 30 ms real time: "MPC200 crashes if the entire packet is
//!   written at once"), then the positions. The CR comes when the move has finished.
//! - **Never polling mid-move**: input during a move interrupts or confuses the controller, so
//!   while a move runs the driver only looks for its CR; [`Manipulator::position`] waits for the
//!   move to finish, [`Manipulator::status`] never blocks and reports the position the move
//!   started from. A new move, or [`Manipulator::stop`], sends `^C` (the one byte allowed) and
//!   waits for its CR; the stray `I` that may then prefix the next `C` reply is dropped.
//! - **No reply for sub-µstep moves**: a move shorter than 16 µsteps (1 µm) on every axis is
//!   ignored by the controller with no CR, so it is not sent.
//! - **Targets never outside 0..=400000 µsteps**: checked before any byte is written.
//! - A move whose CR has not come within twice its expected time plus
//!   [`SutterConfig::move_margin`] is interrupted and reported ([`SutterError::MoveTimeout`]).

pub mod proto;

use std::io;
use std::sync::Arc;
use std::time::Duration;

use mm_core::{Point3, Timestamp, Um, Vector3};
use mm_rig::{DeviceError, Manipulator, ManipulatorStatus, MotionLimits, RigErrorKind, Workspace};
use thiserror::Error;

use self::proto::{PositionReply, CR, INTERRUPT};
use crate::scientifica::serial_io_kind;
use crate::time::DriverClock;
use crate::transport::{read_exact_within, read_until, SerialSettings, Transport};

/// The controller's line speed.
pub const BAUD: u32 = 128_000;

/// Configuration of a Sutter controller.
#[derive(Clone, Debug, PartialEq)]
pub struct SutterConfig {
    /// The drive (manipulator) to use, 1–4.
    pub drive: u8,
    /// Wait for a reply (real time).
    pub reply_timeout: Duration,
    /// Pause between `S`'s speed byte and its positions (real time).
    pub s_pause: Duration,
    /// Allowance on top of twice a move's expected time before it counts as lost.
    pub move_margin: Duration,
    /// Poll interval while waiting for a move's CR (driver time).
    pub poll_interval: Duration,
    /// Travel, µm (0 to 25 mm on every axis).
    pub travel: Workspace,
}

impl Default for SutterConfig {
    fn default() -> Self {
        Self {
            drive: 1,
            reply_timeout: Duration::from_millis(200),
            s_pause: Duration::from_millis(30),
            move_margin: Duration::from_secs(1),
            poll_interval: Duration::from_millis(5),
            travel: Workspace {
                min: Point3::new(0.0, 0.0, 0.0),
                max: Point3::new(25_000.0, 25_000.0, 25_000.0),
            },
        }
    }
}

impl SutterConfig {
    /// Serial settings: 128000 baud, 8N1, no flow control.
    pub fn serial_settings() -> SerialSettings {
        SerialSettings::eight_n_one(BAUD)
    }
}

/// Errors of the Sutter driver.
#[derive(Debug, Error)]
pub enum SutterError {
    /// The serial link failed.
    #[error("serial I/O failed during {command}: {source}")]
    Io {
        /// The command under way.
        command: &'static str,
        /// The OS error.
        source: io::Error,
    },
    /// No (complete) reply in time.
    #[error("no complete reply to {command} (got {got} of {expected} bytes)")]
    Timeout {
        /// The command.
        command: &'static str,
        /// Bytes received.
        got: usize,
        /// Bytes expected.
        expected: usize,
    },
    /// A reply of the wrong shape.
    #[error("bad reply to {command}: {bytes:02x?}")]
    BadReply {
        /// The command.
        command: &'static str,
        /// What came.
        bytes: Vec<u8>,
    },
    /// The controller has no such drive.
    #[error("the controller has no drive {drive}")]
    NoSuchDrive {
        /// The drive asked for.
        drive: u8,
    },
    /// A target or speed outside what the controller takes.
    #[error("{what} {value} lies outside {min}..={max}")]
    OutOfRange {
        /// Which quantity.
        what: String,
        /// The value asked.
        value: f64,
        /// Lowest allowed.
        min: f64,
        /// Highest allowed.
        max: f64,
    },
    /// A command with non-finite numbers.
    #[error("invalid command: {reason}")]
    InvalidCommand {
        /// Why.
        reason: String,
    },
    /// A move's CR never came.
    #[error("move not finished after {waited_ms} ms (expected {expected_ms} ms); interrupted")]
    MoveTimeout {
        /// Time waited (driver clock).
        waited_ms: u64,
        /// Expected duration.
        expected_ms: u64,
    },
    /// The move ended off target.
    #[error("axis {axis} ended at {reached} µsteps, target {target}")]
    TargetMissed {
        /// Axis index.
        axis: usize,
        /// Target µsteps.
        target: u32,
        /// Reached µsteps.
        reached: u32,
    },
}

impl DeviceError for SutterError {
    fn kind(&self) -> RigErrorKind {
        match self {
            SutterError::Io { source, .. } => serial_io_kind(source),
            SutterError::Timeout { .. } | SutterError::MoveTimeout { .. } => RigErrorKind::Timeout,
            SutterError::BadReply { .. } => RigErrorKind::BadData,
            SutterError::NoSuchDrive { .. } | SutterError::InvalidCommand { .. } => {
                RigErrorKind::InvalidCommand
            }
            SutterError::OutOfRange { .. } => RigErrorKind::OutOfRange,
            SutterError::TargetMissed { .. } => RigErrorKind::Other,
        }
    }
}

/// Counters of what the driver has coped with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SutterStats {
    /// Moves sent.
    pub moves: u64,
    /// Moves not sent because every axis was within 16 µsteps.
    pub sub_step_moves_skipped: u64,
    /// Interrupts sent.
    pub interrupts: u64,
    /// Stray bytes dropped before a `C` reply.
    pub stray_bytes: u64,
    /// Commands asked again after a bad or missing reply.
    pub reasks: u64,
}

#[derive(Clone, Copy, Debug)]
struct ActiveMove {
    target: [u32; 3],
    started: Timestamp,
    expected: Duration,
}

/// A Sutter MPC controller on a [`Transport`], driving one of its drives.
#[derive(Debug)]
pub struct Sutter<T: Transport> {
    config: SutterConfig,
    transport: T,
    clock: Arc<dyn DriverClock>,
    last: [u32; 3],
    active: Option<ActiveMove>,
    fault: Option<SutterError>,
    stats: SutterStats,
    firmware: Option<(u8, u8)>,
}

impl<T: Transport> Sutter<T> {
    /// Reads the firmware version (`K`), selects the configured drive (`I`), reads the position.
    pub fn open(
        transport: T,
        config: SutterConfig,
        clock: Arc<dyn DriverClock>,
    ) -> Result<Self, SutterError> {
        if !(1..=4).contains(&config.drive) {
            return Err(SutterError::NoSuchDrive { drive: config.drive });
        }
        let mut s = Self {
            config,
            transport,
            clock,
            last: [0; 3],
            active: None,
            fault: None,
            stats: SutterStats::default(),
            firmware: None,
        };
        s.purge("K")?;
        s.write(b"K", "K")?;
        let mut line = Vec::new();
        let done = read_until(&mut s.transport, &mut line, CR, s.config.reply_timeout, 8)
            .map_err(|source| SutterError::Io { command: "K", source })?;
        if !done {
            return Err(SutterError::Timeout {
                command: "K",
                got: line.len(),
                expected: 4,
            });
        }
        // Firmware ≥ 3 answers drive, minor, major; older ones the drive alone.
        if line.len() == 3 {
            s.firmware = Some((line[2], line[1]));
        }
        s.select_drive()?;
        s.last = s.read_position()?.usteps;
        Ok(s)
    }

    /// Firmware (major, minor) in BCD, when the controller reports it.
    pub fn firmware(&self) -> Option<(u8, u8)> {
        self.firmware
    }

    /// What the driver has coped with so far.
    pub fn stats(&self) -> SutterStats {
        self.stats
    }

    /// The position the controller reported last (no command is sent).
    pub fn last_position(&self) -> Point3<Um> {
        Self::point(self.last)
    }

    /// The latched fault of the last move (cleared by the next move).
    pub fn last_fault(&self) -> Option<&SutterError> {
        self.fault.as_ref()
    }

    fn io(command: &'static str) -> impl Fn(io::Error) -> SutterError {
        move |source| SutterError::Io { command, source }
    }

    fn purge(&mut self, command: &'static str) -> Result<(), SutterError> {
        self.transport.clear_input().map_err(Self::io(command))
    }

    fn write(&mut self, bytes: &[u8], command: &'static str) -> Result<(), SutterError> {
        self.transport.write_all(bytes).map_err(Self::io(command))
    }

    fn select_drive(&mut self) -> Result<(), SutterError> {
        let drive = self.config.drive;
        for attempt in 0..2 {
            if attempt > 0 {
                self.stats.reasks += 1;
            }
            self.purge("I")?;
            self.write(&[b'I', drive], "I")?;
            let mut reply = [0u8; 2];
            let got = read_exact_within(&mut self.transport, &mut reply, self.config.reply_timeout)
                .map_err(Self::io("I"))?;
            match (got, reply) {
                (2, [d, CR]) if d == drive => return Ok(()),
                (2, [b'E', CR]) => return Err(SutterError::NoSuchDrive { drive }),
                _ => {}
            }
        }
        Err(SutterError::Timeout {
            command: "I",
            got: 0,
            expected: 2,
        })
    }

    /// `C`: the active drive's position. Never called while a move runs.
    fn read_position(&mut self) -> Result<PositionReply, SutterError> {
        let mut last_bad = Vec::new();
        for attempt in 0..2 {
            if attempt > 0 {
                self.stats.reasks += 1;
            }
            self.purge("C")?;
            self.write(b"C", "C")?;
            let mut reply = [0u8; proto::POSITION_REPLY_LEN + 1];
            let mut got = read_exact_within(
                &mut self.transport,
                &mut reply[..proto::POSITION_REPLY_LEN],
                self.config.reply_timeout,
            )
            .map_err(Self::io("C"))?;
            // After an interrupt a stray byte may come first: then the 14th byte is not a CR.
            let mut start = 0;
            if got == proto::POSITION_REPLY_LEN && reply[13] != CR && reply[0] == b'I' {
                got += read_exact_within(
                    &mut self.transport,
                    &mut reply[proto::POSITION_REPLY_LEN..],
                    self.config.reply_timeout,
                )
                .map_err(Self::io("C"))?;
                start = 1;
                self.stats.stray_bytes += 1;
            }
            if let Some(p) = proto::decode_position(&reply[start..got.max(start)]) {
                return Ok(p);
            }
            last_bad = reply[..got].to_vec();
        }
        if last_bad.is_empty() {
            Err(SutterError::Timeout {
                command: "C",
                got: 0,
                expected: proto::POSITION_REPLY_LEN,
            })
        } else {
            Err(SutterError::BadReply {
                command: "C",
                bytes: last_bad,
            })
        }
    }

    /// Looks for the running move's CR without sending anything; true once it has come.
    fn move_done(&mut self) -> Result<bool, SutterError> {
        let mut b = [0u8; 1];
        while self
            .transport
            .read(&mut b, Duration::ZERO)
            .map_err(Self::io("S"))?
            == 1
        {
            if b[0] == CR {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Sends `^C` and waits for its CR.
    fn interrupt(&mut self) -> Result<(), SutterError> {
        self.stats.interrupts += 1;
        self.write(&[INTERRUPT], "^C")?;
        let mut line = Vec::new();
        // The CR of the interrupted move and that of the interrupt may both come; one is enough.
        read_until(&mut self.transport, &mut line, CR, self.config.reply_timeout, 64)
            .map_err(Self::io("^C"))?;
        self.active = None;
        Ok(())
    }

    /// Applies the move's completion: its CR, or its deadline.
    fn update_move(&mut self) -> Result<(), SutterError> {
        let Some(m) = self.active else {
            return Ok(());
        };
        if self.move_done()? {
            self.active = None;
            let p = self.read_position()?;
            self.last = p.usteps;
            // ACQ4 checks the end to ±1 µstep.
            if let Some(axis) = (0..3).find(|&a| p.usteps[a].abs_diff(m.target[a]) > 1) {
                self.fault = Some(SutterError::TargetMissed {
                    axis,
                    target: m.target[axis],
                    reached: p.usteps[axis],
                });
            }
            return Ok(());
        }
        let waited = self.clock.now().saturating_since(m.started);
        if waited > m.expected * 2 + self.config.move_margin {
            self.interrupt()?;
            self.last = self.read_position()?.usteps;
            self.fault = Some(SutterError::MoveTimeout {
                waited_ms: waited.as_millis() as u64,
                expected_ms: m.expected.as_millis() as u64,
            });
        }
        Ok(())
    }

    /// Polls for the move's CR every [`SutterConfig::poll_interval`] (sending nothing) until it
    /// has finished or been given up.
    pub fn wait_until_idle(&mut self, max_wait: Duration) -> Result<ManipulatorStatus, SutterError> {
        let start = self.clock.now();
        loop {
            let s = self.status()?;
            if !s.moving {
                return Ok(s);
            }
            let waited = self.clock.now().saturating_since(start);
            if waited >= max_wait {
                return Err(SutterError::MoveTimeout {
                    waited_ms: waited.as_millis() as u64,
                    expected_ms: self.active.map_or(0, |m| m.expected.as_millis() as u64),
                });
            }
            self.clock.sleep(self.config.poll_interval);
        }
    }

    fn point(usteps: [u32; 3]) -> Point3<Um> {
        Point3::new(
            proto::um_from_usteps(usteps[0]),
            proto::um_from_usteps(usteps[1]),
            proto::um_from_usteps(usteps[2]),
        )
    }

    fn usteps(&self, target: Point3<Um>) -> Result<[u32; 3], SutterError> {
        let w = self.config.travel;
        let mut out = [0u32; 3];
        for (axis, (v, lo, hi)) in [
            (target.x, w.min.x, w.max.x),
            (target.y, w.min.y, w.max.y),
            (target.z, w.min.z, w.max.z),
        ]
        .into_iter()
        .enumerate()
        {
            if !v.is_finite() {
                return Err(SutterError::InvalidCommand {
                    reason: format!("target {target:?} is not finite"),
                });
            }
            let range = || SutterError::OutOfRange {
                what: format!("target of axis {axis}, µm"),
                value: v,
                min: lo.max(0.0),
                max: hi.min(proto::um_from_usteps(proto::MAX_USTEPS)),
            };
            if !(lo..=hi).contains(&v) {
                return Err(range());
            }
            out[axis] = proto::usteps_from_um(v).ok_or_else(range)?;
        }
        Ok(out)
    }
}

impl<T: Transport> Manipulator for Sutter<T> {
    type Error = SutterError;

    fn position(&mut self) -> Result<Point3<Um>, SutterError> {
        if self.active.is_some() {
            // No polling mid-move: wait for the move's CR.
            let max = self
                .active
                .map_or(Duration::ZERO, |m| m.expected * 2 + self.config.move_margin * 2);
            self.wait_until_idle(max)?;
            return Ok(Self::point(self.last));
        }
        let p = self.read_position()?;
        self.last = p.usteps;
        Ok(Self::point(p.usteps))
    }

    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), SutterError> {
        let to = self.usteps(target)?;
        let Some(index) = proto::speed_index(speed_um_per_s) else {
            return Err(SutterError::OutOfRange {
                what: "speed, µm/s (the slowest straight-line speed is 81.25)".into(),
                value: speed_um_per_s,
                min: proto::SPEED_STEP_UM_PER_S,
                max: f64::INFINITY,
            });
        };
        self.fault = None;
        if self.active.is_some() {
            self.update_move()?;
        }
        if self.active.is_some() {
            self.interrupt()?;
            self.last = self.read_position()?.usteps;
        }
        if proto::is_sub_step_move(self.last, to) {
            // The controller would ignore it and never send the CR.
            self.stats.sub_step_moves_skipped += 1;
            return Ok(());
        }
        self.purge("S")?;
        self.write(&proto::straight_move_head(index), "S")?;
        // Real time on purpose: the controller's input handling needs the gap, whatever clock
        // the motion runs on.
        std::thread::sleep(self.config.s_pause);
        self.write(&proto::position_bytes(to), "S")?;
        self.stats.moves += 1;
        let d = (0..3)
            .map(|a| {
                let du = f64::from(self.last[a].abs_diff(to[a]));
                du * du
            })
            .sum::<f64>()
            .sqrt()
            / proto::USTEPS_PER_UM;
        let secs = d / proto::speed_um_per_s(index);
        self.active = Some(ActiveMove {
            target: to,
            started: self.clock.now(),
            expected: Duration::from_micros((secs * 1e6) as u64),
        });
        Ok(())
    }

    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), SutterError> {
        if !velocity_um_per_s.to_point().is_finite() {
            return Err(SutterError::InvalidCommand {
                reason: format!("velocity {velocity_um_per_s:?} is not finite"),
            });
        }
        let speed = velocity_um_per_s.norm();
        if speed == 0.0 {
            return self.stop();
        }
        let here = self.position()?;
        let w = self.config.travel;
        self.move_to(w.exit_point(here, velocity_um_per_s), speed)
    }

    fn stop(&mut self) -> Result<(), SutterError> {
        if self.active.is_some() {
            self.update_move()?;
        }
        if self.active.is_some() {
            self.interrupt()?;
            self.last = self.read_position()?.usteps;
        }
        Ok(())
    }

    fn limits(&self) -> MotionLimits {
        MotionLimits {
            workspace: self.config.travel,
            max_speed_um_per_s: proto::speed_um_per_s(proto::MAX_SPEED_INDEX),
        }
    }

    fn status(&mut self) -> Result<ManipulatorStatus, SutterError> {
        self.update_move()?;
        if self.active.is_none() {
            self.last = self.read_position()?.usteps;
        }
        Ok(ManipulatorStatus {
            position: Self::point(self.last),
            moving: self.active.is_some(),
            fault: self.fault.as_ref().map(DeviceError::kind),
        })
    }
}
