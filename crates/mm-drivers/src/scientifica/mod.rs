//! Scientifica PatchStar / MicroStar / SliceScope (LinLab motion cards v2 and v3), ASCII over
//! serial, written from the protocol facts in `docs/hardware.md` §4 (no vendor code).
//!
//! - **Link**: 9600 (power-on default) or 38400 baud, 8N1. [`Scientifica::open`] tries each
//!   configured rate twice ("prior communication at a different baud rate may have garbled
//!   serial communication", ACQ4) until `scientifica` answers `Y519`.
//! - **Framing**: one CR-terminated reply line per command; input is flushed before every
//!   command, so a late reply to an earlier one cannot pair with the next; a reply that does
//!   not parse, or none in time, is asked again once; `E,<n>` is the card refusing.
//! - **Units**: `ver` ≥ 3 is a v3 card (0.01 µm ticks, speeds in µm/s), else v2 (0.1 µm ticks,
//!   speeds `µm/s × 2 × UUX`). A configured version that disagrees with the card is refused
//!   (ACQ4: "speed and acceleration parameter values are NOT compatible").
//! - **Moves**: the card ignores `ABS` while it moves, so a new move first stops the old one
//!   and waits until `S` reads 0. A card reports `S = 0` shortly before the axes have settled,
//!   so a move is finished only when `S` still reads 0 and the position has not changed
//!   [`ScientificaConfig::settle_recheck`] (100 ms) later; then an axis more than
//!   [`ScientificaConfig::reach_um`] (0.5 µm) off is sent again, at most
//!   [`ScientificaConfig::max_retries`] times, before [`ScientificaError::TargetMissed`] is
//!   latched.

pub mod proto;

use std::io;
use std::sync::Arc;
use std::time::Duration;

use mm_core::{Point3, Timestamp, Um, Vector3};
use mm_rig::{DeviceError, Manipulator, ManipulatorStatus, MotionLimits, RigErrorKind, Workspace};
use thiserror::Error;

use self::proto::{CardVersion, ParseError};
use crate::time::DriverClock;
use crate::transport::{read_until, SerialSettings, Transport};

/// Longest reply line kept.
const MAX_LINE: usize = 256;

/// Configuration of a Scientifica card.
#[derive(Clone, Debug, PartialEq)]
pub struct ScientificaConfig {
    /// Baud rates to try, in order (the card resets to 9600 at power-on).
    pub baud_rates: Vec<u32>,
    /// The card version this rig expects; `None` accepts what the card says.
    pub version: Option<CardVersion>,
    /// Wait for a reply line (real time).
    pub reply_timeout: Duration,
    /// Re-asks of a command with no or a garbled reply.
    pub query_retries: u32,
    /// Poll interval while waiting for motion (ACQ4: 50 ms).
    pub poll_interval: Duration,
    /// Second look after `S` first reads 0 (ACQ4: 100 ms).
    pub settle_recheck: Duration,
    /// A move is done when every axis is this close to its target, µm (ACQ4: 0.5 µm).
    pub reach_um: f64,
    /// Re-sends of a move that stopped off target.
    pub max_retries: u32,
    /// Longest wait for the card to stop before a new move (driver time).
    pub stop_wait: Duration,
    /// Travel around the card's zero, µm.
    pub travel: Workspace,
    /// Top path speed accepted, µm/s.
    pub max_speed_um_per_s: f64,
}

impl Default for ScientificaConfig {
    fn default() -> Self {
        Self {
            baud_rates: vec![9600, 38_400],
            version: None,
            reply_timeout: Duration::from_millis(200),
            query_retries: 1,
            poll_interval: Duration::from_millis(50),
            settle_recheck: Duration::from_millis(100),
            reach_um: 0.5,
            max_retries: 3,
            stop_wait: Duration::from_secs(10),
            travel: Workspace {
                min: Point3::new(-10_000.0, -10_000.0, -10_000.0),
                max: Point3::new(10_000.0, 10_000.0, 10_000.0),
            },
            max_speed_um_per_s: 3000.0,
        }
    }
}

impl ScientificaConfig {
    /// Serial settings for `baud`: 8N1, no flow control.
    pub fn serial_settings(baud: u32) -> SerialSettings {
        SerialSettings::eight_n_one(baud)
    }
}

/// Errors of the Scientifica driver.
#[derive(Debug, Error)]
pub enum ScientificaError {
    /// The serial link failed.
    #[error("serial I/O failed during {command:?}: {source}")]
    Io {
        /// The command under way.
        command: String,
        /// The OS error.
        source: io::Error,
    },
    /// No reply line in time, after every re-ask.
    #[error("no reply to {command:?} after {attempts} attempts")]
    Timeout {
        /// The command.
        command: String,
        /// Times asked.
        attempts: u32,
    },
    /// No card answered `Y519` at any baud rate.
    #[error("no Scientifica card answered at {bauds:?} baud (is LinLab holding the port?)")]
    NotFound {
        /// Rates tried.
        bauds: Vec<u32>,
    },
    /// The card refused a command.
    #[error("card refused {command:?} with error {code}")]
    Refused {
        /// The command.
        command: String,
        /// `E,<n>` number.
        code: i64,
    },
    /// A reply that does not parse, after every re-ask.
    #[error("bad reply to {command:?}: {source}")]
    BadReply {
        /// The command.
        command: String,
        /// What failed.
        source: ParseError,
    },
    /// The configured card version is not the card's.
    #[error("configured for a {configured:?} card but the card reports {card:?} (speed and acceleration units differ)")]
    VersionMismatch {
        /// Configured.
        configured: CardVersion,
        /// Reported.
        card: CardVersion,
    },
    /// A target or speed outside the configured range.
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
    /// After every retry an axis is still off target.
    #[error("axis {axis} stopped at {reached_um} µm, {miss_um} µm from its target {target_um} µm, after {retries} retries")]
    TargetMissed {
        /// Axis index (0 = x).
        axis: usize,
        /// The target.
        target_um: f64,
        /// Where it stopped.
        reached_um: f64,
        /// Distance.
        miss_um: f64,
        /// Retries made.
        retries: u32,
    },
    /// Motion that has not finished in the time allowed.
    #[error("motion not finished after {waited_ms} ms")]
    MoveTimeout {
        /// Time waited (driver clock).
        waited_ms: u64,
    },
}

impl DeviceError for ScientificaError {
    fn kind(&self) -> RigErrorKind {
        match self {
            ScientificaError::Io { source, .. } => serial_io_kind(source),
            ScientificaError::Timeout { .. }
            | ScientificaError::NotFound { .. }
            | ScientificaError::MoveTimeout { .. } => RigErrorKind::Timeout,
            ScientificaError::Refused { .. } | ScientificaError::TargetMissed { .. } => RigErrorKind::Other,
            ScientificaError::BadReply { .. } | ScientificaError::VersionMismatch { .. } => {
                RigErrorKind::BadData
            }
            ScientificaError::OutOfRange { .. } => RigErrorKind::OutOfRange,
            ScientificaError::InvalidCommand { .. } => RigErrorKind::InvalidCommand,
        }
    }
}

/// The rig kind of a serial error: EIO (the other end of the line gone: a USB adapter
/// unplugged, a pty closed) and the usual socket-like errors are disconnections.
pub(crate) fn serial_io_kind(e: &io::Error) -> RigErrorKind {
    // EIO is 5 on every Unix this builds on.
    if cfg!(unix) && e.raw_os_error() == Some(5) {
        return RigErrorKind::Disconnected;
    }
    crate::sensapex::io_kind(e)
}

/// Counters of what the driver has coped with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ScientificaStats {
    /// Commands sent (first attempts).
    pub commands: u64,
    /// Commands asked again after no or a garbled reply.
    pub reasks: u64,
    /// Times `S` read 0 but the axes were still settling.
    pub early_stops: u64,
    /// Moves re-sent.
    pub move_retries: u64,
    /// Stops sent before a new move because the card was moving.
    pub stops_before_move: u64,
}

#[derive(Clone, Copy, Debug)]
enum Phase {
    Moving,
    Settling { since: Timestamp, at: [i64; 3] },
}

#[derive(Clone, Copy, Debug)]
struct ActiveMove {
    target: [i64; 3],
    phase: Phase,
    retries: u32,
}

/// A Scientifica motion card on a [`Transport`].
#[derive(Debug)]
pub struct Scientifica<T: Transport> {
    config: ScientificaConfig,
    transport: T,
    clock: Arc<dyn DriverClock>,
    version: CardVersion,
    axis_scale: f64,
    speed_sent: Option<i64>,
    active: Option<ActiveMove>,
    fault: Option<ScientificaError>,
    stats: ScientificaStats,
    line: Vec<u8>,
    baud: u32,
}

impl<T: Transport> Scientifica<T> {
    /// Finds the card's baud rate, checks its identity and version, reads its axis scale.
    pub fn open(
        mut transport: T,
        config: ScientificaConfig,
        clock: Arc<dyn DriverClock>,
    ) -> Result<Self, ScientificaError> {
        let mut found = None;
        'bauds: for &baud in &config.baud_rates {
            transport
                .set_baud_rate(baud)
                .map_err(|source| ScientificaError::Io {
                    command: format!("set baud {baud}"),
                    source,
                })?;
            for _ in 0..2 {
                let reply = exchange(
                    &mut transport,
                    &mut Vec::new(),
                    "scientifica",
                    config.reply_timeout,
                )?;
                if reply.as_deref().map(str::trim) == Some(proto::IDENTITY_REPLY) {
                    found = Some(baud);
                    break 'bauds;
                }
            }
        }
        let Some(baud) = found else {
            return Err(ScientificaError::NotFound {
                bauds: config.baud_rates.clone(),
            });
        };
        let mut card = Self {
            config,
            transport,
            clock,
            version: CardVersion::V2,
            axis_scale: 1.0,
            speed_sent: None,
            active: None,
            fault: None,
            stats: ScientificaStats::default(),
            line: Vec::with_capacity(MAX_LINE),
            baud,
        };
        let version = card.query_parsed("ver", CardVersion::from_ver_reply)?;
        if let Some(configured) = card.config.version {
            if configured != version {
                return Err(ScientificaError::VersionMismatch {
                    configured,
                    card: version,
                });
            }
        }
        card.version = version;
        if version == CardVersion::V2 {
            let scale = card.query_parsed("UUX", proto::parse_number)?;
            card.axis_scale = if scale == 0.0 { 1.0 } else { scale };
        }
        Ok(card)
    }

    /// The card version.
    pub fn version(&self) -> CardVersion {
        self.version
    }

    /// The baud rate the card answered at.
    pub fn baud(&self) -> u32 {
        self.baud
    }

    /// What the driver has coped with so far.
    pub fn stats(&self) -> ScientificaStats {
        self.stats
    }

    /// The latched fault of the last move, if it missed (cleared by the next move).
    pub fn last_fault(&self) -> Option<&ScientificaError> {
        self.fault.as_ref()
    }

    /// The transport (for tests that inspect it).
    pub fn transport(&self) -> &T {
        &self.transport
    }

    /// Sends any command (without CR) and returns its reply line, re-asking on silence: for
    /// settings this driver does not wrap (`ACC`, `CURRENT`, …). Do not start motion with it.
    pub fn query(&mut self, command: &str) -> Result<String, ScientificaError> {
        self.query_parsed(command, |s| Ok::<String, ParseError>(s.to_owned()))
    }

    /// Sends `command` and parses its reply, re-asking on silence or a garbled reply.
    fn query_parsed<R>(
        &mut self,
        command: &str,
        parse: impl Fn(&str) -> Result<R, ParseError>,
    ) -> Result<R, ScientificaError> {
        self.stats.commands += 1;
        let attempts = 1 + self.config.query_retries;
        let mut last_parse_error = None;
        for attempt in 0..attempts {
            if attempt > 0 {
                self.stats.reasks += 1;
            }
            let Some(reply) = exchange(
                &mut self.transport,
                &mut self.line,
                command,
                self.config.reply_timeout,
            )?
            else {
                continue;
            };
            if let Some(code) = proto::error_code(&reply) {
                return Err(ScientificaError::Refused {
                    command: command.to_owned(),
                    code,
                });
            }
            match parse(reply.trim()) {
                Ok(v) => return Ok(v),
                Err(e) => last_parse_error = Some(e),
            }
        }
        Err(match last_parse_error {
            Some(source) => ScientificaError::BadReply {
                command: command.to_owned(),
                source,
            },
            None => ScientificaError::Timeout {
                command: command.to_owned(),
                attempts,
            },
        })
    }

    /// Sends a command that answers `A`.
    fn command(&mut self, command: &str) -> Result<(), ScientificaError> {
        self.query_parsed(command, |r| {
            if r == proto::ACCEPTED {
                Ok(())
            } else {
                Err(ParseError {
                    what: "A",
                    reply: r.to_owned(),
                })
            }
        })
    }

    fn read_ticks(&mut self) -> Result<[i64; 3], ScientificaError> {
        let cmd = self.version.position_command();
        self.query_parsed(cmd, proto::parse_position)
    }

    fn read_moving(&mut self) -> Result<bool, ScientificaError> {
        self.query_parsed("S", proto::parse_moving)
    }

    fn um(&self, ticks: [i64; 3]) -> Point3<Um> {
        let v = self.version;
        Point3::new(
            proto::um_from_ticks(ticks[0], v),
            proto::um_from_ticks(ticks[1], v),
            proto::um_from_ticks(ticks[2], v),
        )
    }

    /// Polls until the card reads `S = 0` (or `max_wait` of driver time passes).
    fn wait_stopped(&mut self, max_wait: Duration) -> Result<(), ScientificaError> {
        let start = self.clock.now();
        while self.read_moving()? {
            let waited = self.clock.now().saturating_since(start);
            if waited >= max_wait {
                return Err(ScientificaError::MoveTimeout {
                    waited_ms: waited.as_millis() as u64,
                });
            }
            self.clock.sleep(self.config.poll_interval);
        }
        Ok(())
    }

    /// Polls [`Manipulator::status`] every [`ScientificaConfig::poll_interval`] until the move
    /// (with its settle check and retries) has finished, or `max_wait` of driver time passed.
    pub fn wait_until_idle(&mut self, max_wait: Duration) -> Result<ManipulatorStatus, ScientificaError> {
        let start = self.clock.now();
        loop {
            let s = self.status()?;
            if !s.moving {
                return Ok(s);
            }
            let waited = self.clock.now().saturating_since(start);
            if waited >= max_wait {
                return Err(ScientificaError::MoveTimeout {
                    waited_ms: waited.as_millis() as u64,
                });
            }
            self.clock.sleep(self.config.poll_interval);
        }
    }

    fn set_speed(&mut self, speed_um_per_s: f64) -> Result<(), ScientificaError> {
        let value = self.version.speed_value(speed_um_per_s, self.axis_scale).max(1);
        if self.speed_sent != Some(value) {
            self.command(&format!("TOP {value}"))?;
            self.speed_sent = Some(value);
        }
        Ok(())
    }

    fn send_move(&mut self, target: [i64; 3]) -> Result<(), ScientificaError> {
        self.command(&proto::abs_command(target))
    }

    fn update_move(&mut self) -> Result<(), ScientificaError> {
        let Some(mut m) = self.active.take() else {
            return Ok(());
        };
        let moving = self.read_moving()?;
        let now = self.clock.now();
        match m.phase {
            Phase::Moving => {
                if !moving {
                    let at = self.read_ticks()?;
                    m.phase = Phase::Settling { since: now, at };
                }
            }
            Phase::Settling { since, at } => {
                if moving {
                    self.stats.early_stops += 1;
                    m.phase = Phase::Moving;
                } else if now.saturating_since(since) >= self.config.settle_recheck {
                    let here = self.read_ticks()?;
                    if here != at {
                        // Still creeping: "stopped" came before the axes settled.
                        self.stats.early_stops += 1;
                        m.phase = Phase::Settling { since: now, at: here };
                    } else {
                        return self.finish(m, here);
                    }
                }
            }
        }
        self.active = Some(m);
        Ok(())
    }

    fn finish(&mut self, mut m: ActiveMove, here: [i64; 3]) -> Result<(), ScientificaError> {
        let ticks_per_um = self.version.ticks_per_um();
        let worst = (0..3)
            .map(|a| (a, (m.target[a] - here[a]).abs() as f64 / ticks_per_um))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((axis, miss)) = worst {
            if miss > self.config.reach_um {
                if m.retries < self.config.max_retries {
                    m.retries += 1;
                    self.stats.move_retries += 1;
                    self.send_move(m.target)?;
                    m.phase = Phase::Moving;
                    self.active = Some(m);
                } else {
                    self.fault = Some(ScientificaError::TargetMissed {
                        axis,
                        target_um: m.target[axis] as f64 / ticks_per_um,
                        reached_um: here[axis] as f64 / ticks_per_um,
                        miss_um: miss,
                        retries: m.retries,
                    });
                }
            }
        }
        Ok(())
    }

    fn check(&self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), ScientificaError> {
        if !target.is_finite() || !speed_um_per_s.is_finite() {
            return Err(ScientificaError::InvalidCommand {
                reason: format!("target {target:?} at {speed_um_per_s} µm/s is not finite"),
            });
        }
        if !(speed_um_per_s > 0.0 && speed_um_per_s <= self.config.max_speed_um_per_s) {
            return Err(ScientificaError::OutOfRange {
                what: "speed, µm/s".into(),
                value: speed_um_per_s,
                min: 0.0,
                max: self.config.max_speed_um_per_s,
            });
        }
        let w = self.config.travel;
        for (axis, (v, lo, hi)) in [
            (target.x, w.min.x, w.max.x),
            (target.y, w.min.y, w.max.y),
            (target.z, w.min.z, w.max.z),
        ]
        .into_iter()
        .enumerate()
        {
            if !(lo..=hi).contains(&v) {
                return Err(ScientificaError::OutOfRange {
                    what: format!("target of axis {axis}, µm"),
                    value: v,
                    min: lo,
                    max: hi,
                });
            }
        }
        Ok(())
    }
}

/// Flushes input, sends `command` + CR and reads one reply line (`None` = no line in time).
fn exchange<T: Transport>(
    transport: &mut T,
    line: &mut Vec<u8>,
    command: &str,
    timeout: Duration,
) -> Result<Option<String>, ScientificaError> {
    let io = |source| ScientificaError::Io {
        command: command.to_owned(),
        source,
    };
    transport.clear_input().map_err(io)?;
    let mut bytes = Vec::with_capacity(command.len() + 1);
    bytes.extend_from_slice(command.as_bytes());
    bytes.push(b'\r');
    transport.write_all(&bytes).map_err(io)?;
    line.clear();
    if read_until(transport, line, b'\r', timeout, MAX_LINE).map_err(io)? {
        Ok(Some(String::from_utf8_lossy(line).into_owned()))
    } else {
        Ok(None)
    }
}

impl<T: Transport> Manipulator for Scientifica<T> {
    type Error = ScientificaError;

    fn position(&mut self) -> Result<Point3<Um>, ScientificaError> {
        let t = self.read_ticks()?;
        Ok(self.um(t))
    }

    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), ScientificaError> {
        self.check(target, speed_um_per_s)?;
        self.fault = None;
        self.active = None;
        // The card ignores ABS while it moves: stop the old move first.
        if self.read_moving()? {
            self.stats.stops_before_move += 1;
            self.command("STOP")?;
            self.wait_stopped(self.config.stop_wait)?;
        }
        self.set_speed(speed_um_per_s)?;
        let v = self.version;
        let ticks = [
            proto::ticks_from_um(target.x, v),
            proto::ticks_from_um(target.y, v),
            proto::ticks_from_um(target.z, v),
        ];
        self.send_move(ticks)?;
        self.active = Some(ActiveMove {
            target: ticks,
            phase: Phase::Moving,
            retries: 0,
        });
        Ok(())
    }

    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), ScientificaError> {
        // Towards the end of the configured travel along the velocity (one command, bounded).
        if !velocity_um_per_s.to_point().is_finite() {
            return Err(ScientificaError::InvalidCommand {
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

    fn stop(&mut self) -> Result<(), ScientificaError> {
        self.active = None;
        self.command("STOP")
    }

    fn limits(&self) -> MotionLimits {
        MotionLimits {
            workspace: self.config.travel,
            max_speed_um_per_s: self.config.max_speed_um_per_s,
        }
    }

    fn status(&mut self) -> Result<ManipulatorStatus, ScientificaError> {
        self.update_move()?;
        let position = self.position()?;
        Ok(ManipulatorStatus {
            position,
            moving: self.active.is_some(),
            fault: self.fault.as_ref().map(DeviceError::kind),
        })
    }
}
