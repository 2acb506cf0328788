//! Sensapex uMp-3 / uMp-4 micromanipulators over UDP (SMCP v1), written from the protocol
//! facts in `docs/hardware.md` §2 (no vendor code).
//!
//! - **Addressing**: unicast to one configured address and port, never broadcast; the socket
//!   is connected, so only the device's datagrams are read. [`discover`] pings "all devices"
//!   (0x00ff) at configured addresses, one unicast datagram each.
//! - **Requests**: every request asks for an ACK, with an incrementing message id; a request
//!   is sent again (at most [`SensapexConfig::retransmits`] times) when neither ACK nor response
//!   came within [`SensapexConfig::ack_timeout`]. Replies with another id or type (stale,
//!   duplicated, reordered) and undecodable datagrams are counted and ignored.
//! - **Notifications** keep a position cache ([`SensapexConfig::position_max_age`]); those that
//!   ask for an ACK are acknowledged.
//! - **Moves** return once acknowledged. [`Manipulator::status`] reports them finished on
//!   `GOTO_POS_COMPLETED` (duplicates, same message id, ignored) or, when that notification is
//!   lost, once the device has been quiet — no busy status, no position change — for
//!   [`SensapexConfig::lost_completion_after`] (1 s, libum's rule). Then the position is read
//!   again and axes that missed by more than [`SensapexConfig::retry_threshold_um`] (0.4 µm,
//!   sensapex-py) are sent again, at most [`SensapexConfig::max_retries`] times; a move that
//!   still misses latches [`SensapexError::TargetMissed`] into the status.
//! - **Speeds** below 1 µm/s are refused ([`SensapexError::SpeedTooLow`]: "speed < 1 crashes
//!   the uMp", sensapex-py). Straight paths: each axis gets its own speed (second sub-block of
//!   `GOTO_POS`) so that all arrive together at the requested path speed.
//! - **Units**: nm on the wire, µm in the API; 3- or 4-axis units (asked with
//!   `GET_PARAMETER 0x105`, or [`SensapexConfig::n_axes`] for units that do not answer).

use std::io;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::sync::Arc;
use std::time::Duration;

use mm_core::{Clock, Point3, RealClock, Timestamp, Um, Vector3};
use mm_rig::{DeviceError, Focus, Manipulator, ManipulatorStatus, MotionLimits, RigErrorKind, Workspace};
use thiserror::Error;

use crate::smcp::{self, ids, msg, options, param, status, Frame, Header, SubBlock};
use crate::time::DriverClock;

/// The slowest speed sent to a uMp, µm/s.
pub const MIN_SPEED_UM_PER_S: f64 = 1.0;

/// How the axes of one move run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DriveMode {
    /// One axis after another (the device's order; mode 0).
    OneByOne,
    /// All axes together (mode 1): a straight path with per-axis speeds.
    Simultaneous,
}

/// Which axis of the unit moves the focus, for [`Focus`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SensapexAxis {
    /// X.
    X,
    /// Y.
    Y,
    /// Z.
    Z,
    /// The 4th (diagonal) axis of a uMp-4.
    W,
}

impl SensapexAxis {
    fn index(self) -> usize {
        match self {
            SensapexAxis::X => 0,
            SensapexAxis::Y => 1,
            SensapexAxis::Z => 2,
            SensapexAxis::W => 3,
        }
    }
}

/// Configuration of one Sensapex unit.
#[derive(Clone, Debug, PartialEq)]
pub struct SensapexConfig {
    /// The unit's address and port (unicast; link-local 169.254.x.y:55555 on a rig).
    pub address: SocketAddr,
    /// Local address to bind. `None`: an ephemeral port on loopback for a loopback device,
    /// else the same port as the device's on all interfaces (libum on Linux: "ports need to be
    /// symmetric").
    pub bind: Option<SocketAddr>,
    /// The unit's device id (1–254 legacy, 0x1000 + serial digits direct).
    pub dev_id: u16,
    /// This PC's id (PC ids lie above 0x200).
    pub own_id: u16,
    /// Number of axes when the unit does not answer the axis-count query; `None` asks it.
    pub n_axes: Option<usize>,
    /// Wait for an ACK or response per attempt (real time).
    pub ack_timeout: Duration,
    /// Retransmissions of an unanswered request (libum: 3).
    pub retransmits: u32,
    /// Positions younger than this come from the notification cache.
    pub position_max_age: Duration,
    /// A move with no completion notice is done after the device has been quiet this long.
    pub lost_completion_after: Duration,
    /// Axes within this of their target are done (and not sent), µm.
    pub retry_threshold_um: f64,
    /// Re-sends of a move that stopped short.
    pub max_retries: u32,
    /// How the axes of a move run.
    pub drive_mode: DriveMode,
    /// Send per-axis speeds so the path is straight (second `GOTO_POS` sub-block).
    pub per_axis_speeds: bool,
    /// Travel of x, y, z, µm (the 4th axis uses x's range).
    pub travel: Workspace,
    /// Top path speed accepted, µm/s.
    pub max_speed_um_per_s: f64,
    /// Poll interval of [`Sensapex::wait_until_idle`] (sensapex-py: 30 ms).
    pub poll_interval: Duration,
    /// Axis used by the [`Focus`] implementation, if this unit drives the focus.
    pub focus_axis: Option<SensapexAxis>,
    /// Focus speed, µm/s.
    pub focus_speed_um_per_s: f64,
}

impl SensapexConfig {
    /// Defaults for the unit `dev_id` at `address`.
    pub fn new(address: SocketAddr, dev_id: u16) -> Self {
        Self {
            address,
            bind: None,
            dev_id,
            own_id: 0x02ff - 100,
            n_axes: None,
            ack_timeout: Duration::from_millis(50),
            retransmits: 3,
            position_max_age: Duration::from_millis(20),
            lost_completion_after: Duration::from_secs(1),
            retry_threshold_um: 0.4,
            max_retries: 3,
            drive_mode: DriveMode::Simultaneous,
            per_axis_speeds: true,
            travel: Workspace {
                min: Point3::new(0.0, 0.0, 0.0),
                max: Point3::new(20_000.0, 20_000.0, 20_000.0),
            },
            max_speed_um_per_s: 3000.0,
            poll_interval: Duration::from_millis(30),
            focus_axis: None,
            focus_speed_um_per_s: 500.0,
        }
    }
}

/// Errors of the Sensapex driver.
#[derive(Debug, Error)]
pub enum SensapexError {
    /// The configuration cannot be used.
    #[error("invalid Sensapex configuration: {reason}")]
    Config {
        /// What is wrong.
        reason: String,
    },
    /// A socket operation failed.
    #[error("{op} failed for Sensapex unit {dev_id} at {address}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// The unit.
        dev_id: u16,
        /// Its address.
        address: SocketAddr,
        /// The OS error.
        source: io::Error,
    },
    /// No ACK or response after every retransmission.
    #[error("Sensapex unit {dev_id} did not answer message type {message_type} after {attempts} attempts ({waited_ms} ms)")]
    Timeout {
        /// The unit.
        dev_id: u16,
        /// The request's type.
        message_type: u16,
        /// Datagrams sent.
        attempts: u32,
        /// Real time waited.
        waited_ms: u64,
    },
    /// The unit answered with its error bit set.
    #[error("Sensapex unit {dev_id} refused message type {message_type}")]
    Refused {
        /// The unit.
        dev_id: u16,
        /// The request's type.
        message_type: u16,
    },
    /// The unit does not say how many axes it has.
    #[error("Sensapex unit {dev_id} does not answer the axis-count query; set n_axes (3 or 4) in its configuration")]
    AxisCountUnknown {
        /// The unit.
        dev_id: u16,
    },
    /// An axis count this driver does not drive.
    #[error("Sensapex unit {dev_id} reports {n_axes} axes; expected 3 or 4")]
    UnsupportedAxisCount {
        /// The unit.
        dev_id: u16,
        /// What it reported.
        n_axes: i64,
    },
    /// A reply that does not fit the protocol.
    #[error("unexpected reply from Sensapex unit {dev_id}: {reason}")]
    BadReply {
        /// The unit.
        dev_id: u16,
        /// What is wrong.
        reason: String,
    },
    /// Speeds below 1 µm/s crash a uMp.
    #[error("speed {speed_um_per_s} µm/s is below the uMp's minimum of {min_um_per_s} µm/s")]
    SpeedTooLow {
        /// The speed asked.
        speed_um_per_s: f64,
        /// The minimum.
        min_um_per_s: f64,
    },
    /// A target or speed outside the unit's range.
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
    /// A command with a non-finite number, or for an axis the unit lacks.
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
    /// A move that has not finished in the time allowed.
    #[error("move not finished after {waited_ms} ms")]
    MoveTimeout {
        /// Time waited (driver clock).
        waited_ms: u64,
    },
}

impl DeviceError for SensapexError {
    fn kind(&self) -> RigErrorKind {
        match self {
            SensapexError::Config { .. } | SensapexError::InvalidCommand { .. } => {
                RigErrorKind::InvalidCommand
            }
            SensapexError::SpeedTooLow { .. } => RigErrorKind::InvalidCommand,
            SensapexError::Io { source, .. } => io_kind(source),
            SensapexError::Timeout { .. }
            | SensapexError::AxisCountUnknown { .. }
            | SensapexError::MoveTimeout { .. } => RigErrorKind::Timeout,
            SensapexError::OutOfRange { .. } => RigErrorKind::OutOfRange,
            SensapexError::UnsupportedAxisCount { .. } | SensapexError::BadReply { .. } => {
                RigErrorKind::BadData
            }
            SensapexError::Refused { .. } | SensapexError::TargetMissed { .. } => RigErrorKind::Other,
        }
    }
}

/// The rig kind of a socket error: a vanished peer or network is a disconnection.
pub(crate) fn io_kind(e: &io::Error) -> RigErrorKind {
    use io::ErrorKind as K;
    match e.kind() {
        K::ConnectionRefused
        | K::ConnectionReset
        | K::ConnectionAborted
        | K::NotConnected
        | K::BrokenPipe
        | K::AddrNotAvailable
        | K::NetworkUnreachable
        | K::HostUnreachable
        | K::NetworkDown
        | K::NotFound
        | K::UnexpectedEof => RigErrorKind::Disconnected,
        K::TimedOut | K::WouldBlock => RigErrorKind::Timeout,
        _ => RigErrorKind::Other,
    }
}

/// Counters of what the driver has coped with (for tests, logs and benchmarks).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SensapexStats {
    /// Requests sent (first attempts).
    pub requests: u64,
    /// Retransmissions.
    pub retransmits: u64,
    /// Datagrams that were not SMCP v1.
    pub undecodable: u64,
    /// Replies with another id or type (stale, duplicated, reordered).
    pub stale: u64,
    /// Notifications received.
    pub notifications: u64,
    /// Notifications acknowledged.
    pub acks_sent: u64,
    /// Duplicate completion notices ignored.
    pub duplicate_completions: u64,
    /// Moves taken as finished by the "quiet for 1 s" rule.
    pub assumed_completions: u64,
    /// Moves re-sent because they stopped short.
    pub move_retries: u64,
    /// Positions answered from the cache.
    pub cache_hits: u64,
}

/// What one receive brought.
enum Incoming {
    /// Nothing arrived in time.
    Nothing,
    /// A notification or a datagram to ignore, handled.
    Handled,
    /// An ACK or a response.
    Reply(Frame),
}

#[derive(Clone, Debug)]
struct ActiveMove {
    /// nm per axis, `ARG_UNDEF` = not commanded.
    target_nm: [i32; 4],
    speeds_um_per_s: [f64; 4],
    path_speed: f64,
    started: Timestamp,
    completion: Option<u32>,
    retries: u32,
}

/// A Sensapex uMp unit.
#[derive(Debug)]
pub struct Sensapex {
    config: SensapexConfig,
    clock: Arc<dyn DriverClock>,
    socket: UdpSocket,
    n_axes: usize,
    next_id: u16,
    recv_buf: Vec<u8>,
    send_buf: Vec<u8>,
    cache_nm: [i32; 4],
    cache_at: Option<Timestamp>,
    last_position_change: Timestamp,
    status_word: u32,
    last_busy_at: Option<Timestamp>,
    last_completion_id: Option<u16>,
    active: Option<ActiveMove>,
    fault: Option<SensapexError>,
    stats: SensapexStats,
    real: RealClock,
}

fn is_forbidden_target(ip: IpAddr) -> bool {
    match ip {
        IpAddr::V4(v4) => {
            v4.is_broadcast()
                || v4.is_multicast()
                || v4.is_unspecified()
                || v4 == Ipv4Addr::new(169, 254, 255, 255)
        }
        IpAddr::V6(v6) => v6.is_multicast() || v6.is_unspecified(),
    }
}

impl Sensapex {
    /// Opens the unit: binds, connects (unicast), learns the axis count (or takes
    /// [`SensapexConfig::n_axes`]) and reads the position once.
    pub fn open(config: SensapexConfig, clock: Arc<dyn DriverClock>) -> Result<Self, SensapexError> {
        if is_forbidden_target(config.address.ip()) {
            return Err(SensapexError::Config {
                reason: format!(
                    "address {} is a broadcast, multicast or unspecified address; give the unit's own address (169.254.x.y)",
                    config.address
                ),
            });
        }
        if let Some(n) = config.n_axes {
            if !(n == 3 || n == 4) {
                return Err(SensapexError::Config {
                    reason: format!("n_axes must be 3 or 4, got {n}"),
                });
            }
        }
        if config.max_speed_um_per_s.is_nan() || config.max_speed_um_per_s < MIN_SPEED_UM_PER_S {
            return Err(SensapexError::Config {
                reason: format!(
                    "max_speed_um_per_s must be at least 1, got {}",
                    config.max_speed_um_per_s
                ),
            });
        }
        let bind = config.bind.unwrap_or_else(|| {
            if config.address.ip().is_loopback() {
                SocketAddr::new(config.address.ip(), 0)
            } else {
                SocketAddr::new(IpAddr::V4(Ipv4Addr::UNSPECIFIED), config.address.port())
            }
        });
        let io_err = |op: &'static str, source: io::Error| SensapexError::Io {
            op,
            dev_id: config.dev_id,
            address: config.address,
            source,
        };
        let socket = UdpSocket::bind(bind).map_err(|e| io_err("bind", e))?;
        socket.connect(config.address).map_err(|e| io_err("connect", e))?;
        let now = clock.now();
        let mut driver = Self {
            n_axes: config.n_axes.unwrap_or(4),
            config,
            clock,
            socket,
            next_id: 0,
            recv_buf: vec![0u8; smcp::MAX_FRAME_LEN + 64],
            send_buf: Vec::with_capacity(128),
            cache_nm: [0; 4],
            cache_at: None,
            last_position_change: now,
            status_word: 0,
            last_busy_at: None,
            last_completion_id: None,
            active: None,
            fault: None,
            stats: SensapexStats::default(),
            real: RealClock::new(),
        };
        if driver.config.n_axes.is_none() {
            driver.n_axes = driver.query_axis_count()?;
        }
        driver.read_positions()?;
        Ok(driver)
    }

    fn query_axis_count(&mut self) -> Result<usize, SensapexError> {
        let reply = match self.request(msg::GET_PARAMETER, &[param::AXIS_COUNT], None, true, false) {
            Ok(r) => r,
            Err(SensapexError::Timeout { .. }) => {
                return Err(SensapexError::AxisCountUnknown {
                    dev_id: self.config.dev_id,
                })
            }
            Err(e) => return Err(e),
        };
        let values = reply.and_then(|f| f.first_i32s()).unwrap_or_default();
        match values.as_slice() {
            [id, n, ..] if *id == param::AXIS_COUNT => match *n {
                3 | 4 => Ok(*n as usize),
                other => Err(SensapexError::UnsupportedAxisCount {
                    dev_id: self.config.dev_id,
                    n_axes: i64::from(other),
                }),
            },
            _ => Err(SensapexError::BadReply {
                dev_id: self.config.dev_id,
                reason: format!("axis-count reply {values:?}"),
            }),
        }
    }

    /// Number of axes (3 or 4).
    pub fn n_axes(&self) -> usize {
        self.n_axes
    }

    /// The configuration.
    pub fn config(&self) -> &SensapexConfig {
        &self.config
    }

    /// What the driver has coped with so far.
    pub fn stats(&self) -> SensapexStats {
        self.stats
    }

    /// The 4 axis positions (µm; the 4th is 0 on a 3-axis unit), cache or device.
    pub fn positions_um(&mut self) -> Result<[f64; 4], SensapexError> {
        self.pump()?;
        let fresh = self
            .cache_at
            .is_some_and(|t| self.clock.now().saturating_since(t) < self.config.position_max_age);
        if fresh {
            self.stats.cache_hits += 1;
        } else {
            self.read_positions()?;
        }
        Ok(self.cache_nm.map(smcp::um_from_nm))
    }

    /// Polls [`Manipulator::status`] every [`SensapexConfig::poll_interval`] until the move
    /// (and its retries) has finished, or `max_wait` of driver time has passed.
    pub fn wait_until_idle(&mut self, max_wait: Duration) -> Result<ManipulatorStatus, SensapexError> {
        let start = self.clock.now();
        loop {
            let s = self.status()?;
            if !s.moving {
                return Ok(s);
            }
            let waited = self.clock.now().saturating_since(start);
            if waited >= max_wait {
                return Err(SensapexError::MoveTimeout {
                    waited_ms: waited.as_millis() as u64,
                });
            }
            self.clock.sleep(self.config.poll_interval);
        }
    }

    /// The latched fault of the last move, if it missed its target (cleared by the next move).
    pub fn last_fault(&self) -> Option<&SensapexError> {
        self.fault.as_ref()
    }

    fn io_error(&self, op: &'static str, source: io::Error) -> SensapexError {
        SensapexError::Io {
            op,
            dev_id: self.config.dev_id,
            address: self.config.address,
            source,
        }
    }

    fn header(&mut self, message_type: u16, opts: u32) -> Header {
        self.next_id = self.next_id.wrapping_add(1);
        Header {
            receiver: self.config.dev_id,
            sender: self.config.own_id,
            message_id: self.next_id,
            options: opts,
            message_type,
        }
    }

    fn send_frame(&mut self, frame: &Frame) -> Result<(), SensapexError> {
        frame
            .encode_into(&mut self.send_buf)
            .map_err(|e| SensapexError::InvalidCommand {
                reason: e.to_string(),
            })?;
        self.socket
            .send(&self.send_buf)
            .map_err(|e| self.io_error("send", e))?;
        Ok(())
    }

    /// Sends a request and waits for its ACK (and response when `want_response`).
    fn request(
        &mut self,
        message_type: u16,
        args: &[i32],
        extra: Option<&[i32]>,
        want_response: bool,
        want_notify: bool,
    ) -> Result<Option<Frame>, SensapexError> {
        let mut opts = options::REQ | options::REQ_ACK;
        if want_response {
            opts |= options::REQ_RESP;
        }
        if want_notify {
            opts |= options::REQ_NOTIFY;
        }
        let header = self.header(message_type, opts);
        let mut frame = Frame::new(header);
        if !args.is_empty() || extra.is_some() {
            frame.blocks.push(SubBlock::Int32(args.to_vec()));
        }
        if let Some(extra) = extra {
            frame.blocks.push(SubBlock::Int32(extra.to_vec()));
        }
        self.stats.requests += 1;
        let started = self.real.now();
        let attempts = 1 + self.config.retransmits;
        for attempt in 0..attempts {
            if attempt > 0 {
                self.stats.retransmits += 1;
            }
            self.send_frame(&frame)?;
            let deadline = self.real.now().after(self.config.ack_timeout);
            let mut acked = false;
            loop {
                let now = self.real.now();
                if now >= deadline {
                    break;
                }
                let left = deadline.saturating_since(now).max(Duration::from_micros(50));
                let Incoming::Reply(reply) = self.receive(Some(left))? else {
                    continue;
                };
                let h = reply.header;
                if h.message_id != header.message_id || h.message_type != message_type || h.has(options::REQ)
                {
                    self.stats.stale += 1;
                    continue;
                }
                if h.has(options::ACK) {
                    if h.has(options::ERROR) {
                        return Err(self.refused(message_type));
                    }
                    acked = true;
                    if !want_response {
                        return Ok(None);
                    }
                } else {
                    if h.has(options::ERROR) {
                        return Err(self.refused(message_type));
                    }
                    if want_response {
                        return Ok(Some(reply));
                    }
                    if acked {
                        return Ok(None);
                    }
                }
            }
        }
        Err(SensapexError::Timeout {
            dev_id: self.config.dev_id,
            message_type,
            attempts,
            waited_ms: self.real.now().saturating_since(started).as_millis() as u64,
        })
    }

    fn refused(&self, message_type: u16) -> SensapexError {
        SensapexError::Refused {
            dev_id: self.config.dev_id,
            message_type,
        }
    }

    /// Receives one datagram, waiting at most `timeout` (`None`: the socket is non-blocking).
    /// Notifications are handled here; replies (ACKs, responses) are returned.
    fn receive(&mut self, timeout: Option<Duration>) -> Result<Incoming, SensapexError> {
        if let Some(t) = timeout {
            self.socket
                .set_read_timeout(Some(t))
                .map_err(|e| self.io_error("set_read_timeout", e))?;
        }
        let n = match self.socket.recv(&mut self.recv_buf) {
            Ok(n) => n,
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {
                return Ok(Incoming::Nothing)
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => return Ok(Incoming::Handled),
            Err(e) => return Err(self.io_error("recv", e)),
        };
        let frame = match smcp::decode(&self.recv_buf[..n]) {
            Ok(f) => f,
            Err(_) => {
                self.stats.undecodable += 1;
                return Ok(Incoming::Handled);
            }
        };
        if frame.header.sender != self.config.dev_id {
            self.stats.stale += 1;
            return Ok(Incoming::Handled);
        }
        if frame.header.has(options::NOTIFY) {
            self.on_notification(&frame)?;
            return Ok(Incoming::Handled);
        }
        Ok(Incoming::Reply(frame))
    }

    fn on_notification(&mut self, frame: &Frame) -> Result<(), SensapexError> {
        self.stats.notifications += 1;
        let h = frame.header;
        if h.has(options::REQ_ACK) {
            let ack = Frame::new(Header {
                receiver: h.sender,
                sender: self.config.own_id,
                message_id: h.message_id,
                options: options::ACK,
                message_type: h.message_type,
            });
            self.send_frame(&ack)?;
            self.stats.acks_sent += 1;
        }
        let now = self.clock.now();
        match h.message_type {
            msg::NOTIFY_POSITION_CHANGED => {
                if let Some(values) = frame.first_i32s() {
                    self.store_positions(&values, now);
                }
            }
            msg::NOTIFY_STATUS_CHANGED => {
                if let Some(word) = frame.blocks.first().and_then(SubBlock::first_u32) {
                    self.status_word = word;
                    if word & status::BUSY_MASK != 0 {
                        self.last_busy_at = Some(now);
                    }
                }
            }
            msg::NOTIFY_GOTO_POS_COMPLETED => {
                if self.last_completion_id == Some(h.message_id) {
                    self.stats.duplicate_completions += 1;
                } else {
                    self.last_completion_id = Some(h.message_id);
                    let code = frame.blocks.first().and_then(SubBlock::first_u32).unwrap_or(0);
                    if let Some(m) = &mut self.active {
                        m.completion = Some(code);
                    }
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn store_positions(&mut self, values: &[i32], now: Timestamp) {
        let mut nm = self.cache_nm;
        match values.len() {
            1 => nm[0] = values[0],
            3 | 4 => {
                for (n, v) in nm.iter_mut().zip(values) {
                    *n = *v;
                }
            }
            _ => return,
        }
        if nm != self.cache_nm {
            self.last_position_change = now;
        }
        self.cache_nm = nm;
        self.cache_at = Some(now);
    }

    /// Handles every datagram already waiting (replies to nothing are stale).
    fn pump(&mut self) -> Result<(), SensapexError> {
        self.socket
            .set_nonblocking(true)
            .map_err(|e| self.io_error("set_nonblocking", e))?;
        let mut result = Ok(());
        for _ in 0..1024 {
            match self.receive(None) {
                Ok(Incoming::Nothing) => break,
                Ok(Incoming::Handled) => {}
                Ok(Incoming::Reply(_)) => self.stats.stale += 1,
                Err(e) => {
                    result = Err(e);
                    break;
                }
            }
        }
        self.socket
            .set_nonblocking(false)
            .map_err(|e| self.io_error("set_nonblocking", e))?;
        result
    }

    fn read_positions(&mut self) -> Result<(), SensapexError> {
        let reply = self.request(msg::GET_POSITIONS, &[], None, true, false)?;
        let values = reply.and_then(|f| f.first_i32s()).unwrap_or_default();
        if !matches!(values.len(), 1 | 3 | 4) {
            return Err(SensapexError::BadReply {
                dev_id: self.config.dev_id,
                reason: format!("{} positions in GET_POSITIONS reply", values.len()),
            });
        }
        let now = self.clock.now();
        self.store_positions(&values, now);
        Ok(())
    }

    fn check_target(&self, axis: usize, um: f64) -> Result<i32, SensapexError> {
        if !um.is_finite() {
            return Err(SensapexError::InvalidCommand {
                reason: format!("target {um} for axis {axis} is not finite"),
            });
        }
        let (min, max) = match axis {
            0 | 3 => (self.config.travel.min.x, self.config.travel.max.x),
            1 => (self.config.travel.min.y, self.config.travel.max.y),
            _ => (self.config.travel.min.z, self.config.travel.max.z),
        };
        if !(min..=max).contains(&um) {
            return Err(SensapexError::OutOfRange {
                what: format!("target of axis {axis}, µm"),
                value: um,
                min,
                max,
            });
        }
        Ok(smcp::nm_from_um(um))
    }

    fn check_speed(&self, speed_um_per_s: f64) -> Result<(), SensapexError> {
        if !speed_um_per_s.is_finite() {
            return Err(SensapexError::InvalidCommand {
                reason: format!("speed {speed_um_per_s} is not finite"),
            });
        }
        if speed_um_per_s < MIN_SPEED_UM_PER_S {
            return Err(SensapexError::SpeedTooLow {
                speed_um_per_s,
                min_um_per_s: MIN_SPEED_UM_PER_S,
            });
        }
        if speed_um_per_s > self.config.max_speed_um_per_s {
            return Err(SensapexError::OutOfRange {
                what: "speed, µm/s".into(),
                value: speed_um_per_s,
                min: MIN_SPEED_UM_PER_S,
                max: self.config.max_speed_um_per_s,
            });
        }
        Ok(())
    }

    /// Starts a move of the axes given in `target_um` (`None` = hold) at path speed.
    pub fn move_axes(
        &mut self,
        target_um: [Option<f64>; 4],
        speed_um_per_s: f64,
    ) -> Result<(), SensapexError> {
        self.check_speed(speed_um_per_s)?;
        let mut target_nm = [smcp::ARG_UNDEF; 4];
        for (axis, t) in target_um.iter().enumerate() {
            if let Some(t) = *t {
                if axis >= self.n_axes {
                    return Err(SensapexError::InvalidCommand {
                        reason: format!("axis {axis} on a {}-axis unit", self.n_axes),
                    });
                }
                target_nm[axis] = self.check_target(axis, t)?;
            }
        }
        // A unit that does not answer the position read still gets the move, aimed from the
        // last positions it reported: its reply path may be what failed, and the safe exit's
        // lift must reach it. The read's error is returned once the move is out.
        let (here, unanswered) = match self.positions_um() {
            Ok(here) => (here, None),
            Err(e) if e.kind() == RigErrorKind::Timeout && self.cache_at.is_some() => {
                (self.cache_nm.map(smcp::um_from_nm), Some(e))
            }
            Err(e) => return Err(e),
        };
        self.fault = None;
        self.active = None;
        let mut m = ActiveMove {
            target_nm,
            speeds_um_per_s: [speed_um_per_s; 4],
            path_speed: speed_um_per_s,
            started: self.clock.now(),
            completion: None,
            retries: 0,
        };
        if self.send_goto(&mut m, here)? {
            self.active = Some(m);
        }
        unanswered.map_or(Ok(()), Err)
    }

    /// Sends the axes of `m` that are off target; false when none is.
    fn send_goto(&mut self, m: &mut ActiveMove, here_um: [f64; 4]) -> Result<bool, SensapexError> {
        let mut args = [smcp::ARG_UNDEF; 4];
        let mut delta = [0.0f64; 4];
        for axis in 0..4 {
            if m.target_nm[axis] == smcp::ARG_UNDEF {
                continue;
            }
            let d = smcp::um_from_nm(m.target_nm[axis]) - here_um[axis];
            if d.abs() > self.config.retry_threshold_um {
                args[axis] = m.target_nm[axis];
                delta[axis] = d;
            }
        }
        if args.iter().all(|&a| a == smcp::ARG_UNDEF) {
            return Ok(false);
        }
        // Per-axis speeds so that every axis arrives together at the path speed; no axis
        // slower than 1 µm/s.
        let length = delta.iter().map(|d| d * d).sum::<f64>().sqrt();
        let mut speeds = [0.0f64; 4];
        for axis in 0..4 {
            speeds[axis] = if args[axis] == smcp::ARG_UNDEF {
                MIN_SPEED_UM_PER_S
            } else if self.config.per_axis_speeds && self.config.drive_mode == DriveMode::Simultaneous {
                (m.path_speed * delta[axis].abs() / length).max(MIN_SPEED_UM_PER_S)
            } else {
                m.path_speed
            };
        }
        m.speeds_um_per_s = speeds;
        let top = speeds.iter().copied().fold(MIN_SPEED_UM_PER_S, f64::max);
        let mode = match self.config.drive_mode {
            DriveMode::OneByOne => 0,
            DriveMode::Simultaneous => 1,
        };
        let block = [args[0], args[1], args[2], args[3], smcp::speed_arg(top), mode];
        let per_axis = speeds.map(smcp::speed_arg);
        let extra = (self.config.per_axis_speeds && mode == 1).then_some(&per_axis[..]);
        self.request(msg::GOTO_POS, &block, extra, false, true)?;
        m.started = self.clock.now();
        m.completion = None;
        Ok(true)
    }

    /// Applies the completion rules to the active move.
    fn update_move(&mut self) -> Result<(), SensapexError> {
        let Some(mut m) = self.active.take() else {
            return Ok(());
        };
        let now = self.clock.now();
        let finished = if m.completion.is_some() {
            true
        } else {
            let quiet_since = [
                Some(m.started),
                self.last_busy_at,
                Some(self.last_position_change),
            ]
            .into_iter()
            .flatten()
            .max()
            .unwrap_or(m.started);
            let quiet = now.saturating_since(quiet_since) >= self.config.lost_completion_after;
            if quiet {
                self.stats.assumed_completions += 1;
            }
            quiet
        };
        if !finished {
            self.active = Some(m);
            return Ok(());
        }
        // Re-read the position: the move may have stopped short.
        self.read_positions()?;
        let here = self.cache_nm.map(smcp::um_from_nm);
        let worst = (0..4)
            .filter(|&a| m.target_nm[a] != smcp::ARG_UNDEF)
            .map(|a| (a, (smcp::um_from_nm(m.target_nm[a]) - here[a]).abs()))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match worst {
            Some((axis, miss)) if miss > self.config.retry_threshold_um => {
                if m.retries < self.config.max_retries {
                    m.retries += 1;
                    self.stats.move_retries += 1;
                    if self.send_goto(&mut m, here)? {
                        self.active = Some(m);
                    }
                } else {
                    self.fault = Some(SensapexError::TargetMissed {
                        axis,
                        target_um: smcp::um_from_nm(m.target_nm[axis]),
                        reached_um: here[axis],
                        miss_um: miss,
                        retries: m.retries,
                    });
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn target_array(&self, p: Point3<Um>) -> [Option<f64>; 4] {
        [Some(p.x), Some(p.y), Some(p.z), None]
    }
}

impl Manipulator for Sensapex {
    type Error = SensapexError;

    fn position(&mut self) -> Result<Point3<Um>, SensapexError> {
        let p = self.positions_um()?;
        Ok(Point3::new(p[0], p[1], p[2]))
    }

    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), SensapexError> {
        let t = self.target_array(target);
        self.move_axes(t, speed_um_per_s)
    }

    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), SensapexError> {
        // SMCP has no velocity command: go towards the end of travel along the velocity.
        if !velocity_um_per_s.to_point().is_finite() {
            return Err(SensapexError::InvalidCommand {
                reason: format!("velocity {velocity_um_per_s:?} is not finite"),
            });
        }
        let speed = velocity_um_per_s.norm();
        if speed == 0.0 {
            return self.stop();
        }
        let here = self.position()?;
        let w = self.config.travel;
        let end = w.exit_point(here, velocity_um_per_s);
        self.move_to(end, speed)
    }

    fn stop(&mut self) -> Result<(), SensapexError> {
        // Forget the move first: even if the STOP goes unanswered, nothing re-sends it.
        self.active = None;
        self.request(msg::STOP, &[], None, false, false)?;
        Ok(())
    }

    fn limits(&self) -> MotionLimits {
        MotionLimits {
            workspace: self.config.travel,
            max_speed_um_per_s: self.config.max_speed_um_per_s,
        }
    }

    fn status(&mut self) -> Result<ManipulatorStatus, SensapexError> {
        self.pump()?;
        self.update_move()?;
        let position = self.position()?;
        Ok(ManipulatorStatus {
            position,
            moving: self.active.is_some(),
            fault: self.fault.as_ref().map(DeviceError::kind),
        })
    }
}

impl Focus for Sensapex {
    type Error = SensapexError;

    fn z_um(&mut self) -> Result<f64, SensapexError> {
        let axis = self.focus_axis()?;
        Ok(self.positions_um()?[axis])
    }

    fn move_z_to(&mut self, z_um: f64) -> Result<(), SensapexError> {
        let axis = self.focus_axis()?;
        let mut target = [None; 4];
        target[axis] = Some(z_um);
        self.move_axes(target, self.config.focus_speed_um_per_s)
    }

    fn z_range_um(&self) -> (f64, f64) {
        let w = self.config.travel;
        match self.config.focus_axis {
            Some(SensapexAxis::Y) => (w.min.y, w.max.y),
            Some(SensapexAxis::Z) => (w.min.z, w.max.z),
            _ => (w.min.x, w.max.x),
        }
    }
}

impl Sensapex {
    fn focus_axis(&self) -> Result<usize, SensapexError> {
        match self.config.focus_axis {
            Some(a) if a.index() < self.n_axes => Ok(a.index()),
            Some(a) => Err(SensapexError::Config {
                reason: format!("focus axis {a:?} on a {}-axis unit", self.n_axes),
            }),
            None => Err(SensapexError::Config {
                reason: "this unit has no focus_axis configured".into(),
            }),
        }
    }
}

/// A unit that answered a discovery ping.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Discovered {
    /// Where it answered from.
    pub address: SocketAddr,
    /// Its device id.
    pub dev_id: u16,
}

/// Pings "all devices" (0x00ff) at each of `addresses` — one unicast datagram each, never a
/// broadcast — from a fresh socket, and lists who acknowledged within `wait` (real time).
pub fn discover(addresses: &[SocketAddr], own_id: u16, wait: Duration) -> io::Result<Vec<Discovered>> {
    if let Some(bad) = addresses.iter().find(|a| is_forbidden_target(a.ip())) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{bad} is a broadcast, multicast or unspecified address: discovery is unicast only"),
        ));
    }
    let all_loopback = addresses.iter().all(|a| a.ip().is_loopback());
    let bind = if all_loopback {
        SocketAddr::from(([127, 0, 0, 1], 0))
    } else {
        SocketAddr::from(([0, 0, 0, 0], 0))
    };
    let socket = UdpSocket::bind(bind)?;
    for (i, address) in addresses.iter().enumerate() {
        let frame = Frame::new(Header {
            receiver: ids::ALL_DEVICES,
            sender: own_id,
            message_id: i as u16 + 1,
            options: options::REQ | options::REQ_ACK,
            message_type: msg::PING,
        });
        let bytes = frame
            .encode()
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e.to_string()))?;
        socket.send_to(&bytes, address)?;
    }
    let real = RealClock::new();
    let mut found = Vec::new();
    let mut buf = vec![0u8; smcp::MAX_FRAME_LEN + 64];
    loop {
        let waited = real.now().saturating_since(Timestamp::ZERO);
        let Some(left) = wait.checked_sub(waited) else {
            break;
        };
        socket.set_read_timeout(Some(left.max(Duration::from_micros(50))))?;
        match socket.recv_from(&mut buf) {
            Ok((n, from)) => {
                if let Ok(h) = smcp::decode_header(&buf[..n]) {
                    let d = Discovered {
                        address: from,
                        dev_id: h.sender,
                    };
                    if h.has(options::ACK) && h.message_type == msg::PING && !found.contains(&d) {
                        found.push(d);
                    }
                }
            }
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {}
            // A closed port answers with ICMP: no device there.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
            Err(e) => return Err(e),
        }
    }
    Ok(found)
}
