//! A fake Sensapex uMp-3/uMp-4 on a loopback UDP socket, speaking SMCP v1
//! (`docs/hardware.md` §11.3, "Sensapex fake").
//!
//! It answers frames addressed to its device id, to all devices (0x00ff) or to everyone
//! (0x07ff); ACKs every request that asks for one (a retransmission with the same sender and
//! message id is re-answered, not re-executed); answers `GET_POSITIONS`, `GET_PARAMETER`
//! (axis count, device id, serial number), `PING`; moves on `GOTO_POS` (3–7 arguments, an
//! optional per-axis speed sub-block, `INT32_MAX` = hold, negative speed = nm/s, mode 0 = axes
//! one by one, 1 = together) and `TAKE_STEP`; decelerates on `STOP`. While the axes move it
//! sends `POSITION_CHANGED` every 20 ms and `STATUS_CHANGED` on every change; at the end of a
//! move `STATUS_CHANGED = 0` and `GOTO_POS_COMPLETED` (code 0, or 1 after a `STOP`), each as a
//! unicast notification to every address that has sent it a request. It never broadcasts.
//!
//! Faults ([`UdpFaults`]): dropped, duplicated, delayed and reordered datagrams, a garbage
//! datagram before a reply, stale replies (an old message id with old data first), a lost or
//! duplicated "move finished", misses (the move stops short), a unit that never answers the
//! axis-count query, speeds below 1 µm/s refused, and a device that stops answering.

use std::collections::VecDeque;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use mm_core::{Clock, RealClock, Timestamp};

use super::axis::{AxisConfig, AxisModel, MAX_AXES};
use super::{lock, Every, Garbage};
use crate::smcp::{self, ids, msg, options, param, status, Frame, Header, SubBlock};
use crate::time::FakeTime;

/// How long the fake's thread waits for a datagram before it looks at the clock again (real).
const POLL: Duration = Duration::from_millis(1);
/// A reordered datagram with nothing sent after it goes out after this long (real time).
const HOLD_AT_MOST: Duration = Duration::from_millis(30);
/// Replies remembered for re-answering retransmissions.
const REMEMBERED: usize = 32;
/// Speed of a `GOTO_POS` that gives none, µm/s (the real default is not documented).
const DEFAULT_SPEED_UM_PER_S: f64 = 1000.0;

/// What the fake is.
#[derive(Clone, Debug, PartialEq)]
pub struct SensapexFakeConfig {
    /// Where to listen (loopback, port 0 = any free port).
    pub listen: SocketAddr,
    /// Device id it answers to.
    pub dev_id: u16,
    /// Axes: 3 for a uMp-3, 4 for a uMp-4.
    pub axes: AxisConfig,
    /// Start position, µm.
    pub start_um: [f64; MAX_AXES],
    /// Interval of `POSITION_CHANGED` notifications while moving.
    pub notify_interval: Duration,
}

impl Default for SensapexFakeConfig {
    fn default() -> Self {
        Self {
            listen: SocketAddr::from(([127, 0, 0, 1], 0)),
            dev_id: 1,
            axes: AxisConfig {
                n_axes: 4,
                ..AxisConfig::default()
            },
            start_um: [10_000.0; MAX_AXES],
            notify_interval: Duration::from_millis(20),
        }
    }
}

/// Fault switches of the Sensapex fake. Counters count datagrams the fake sends (or receives,
/// for `drop_incoming`), from 1.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UdpFaults {
    /// Drop these outgoing datagrams.
    pub drop_outgoing: Every,
    /// Drop these incoming datagrams (before parsing).
    pub drop_incoming: Every,
    /// Send these outgoing datagrams twice.
    pub duplicate: Every,
    /// Hold these outgoing datagrams back and send them after the next one.
    pub reorder: Every,
    /// Delay every outgoing datagram by this much (real time).
    pub delay: Duration,
    /// Send a datagram of random bytes before these outgoing datagrams.
    pub garbage: Every,
    /// Before every ACK or response, send the previous one again (an old message id).
    pub stale_replies: bool,
    /// Never send `GOTO_POS_COMPLETED`.
    pub lose_completion: bool,
    /// Send every `GOTO_POS_COMPLETED` twice with the same message id.
    pub duplicate_completion: bool,
    /// The next this many moves stop short by `miss_um` on each moving axis (at most half the
    /// axis's distance, so a retry of the remainder lands within 0.4 µm).
    pub miss_moves: u32,
    /// How far a missing move stops short, µm.
    pub miss_um: f64,
    /// Acknowledge but never answer the axis-count query (some units, `docs/hardware.md` §2).
    pub ignore_axis_count_query: bool,
    /// Refuse `GOTO_POS` below 1 µm/s with an error (stand-in for the crash sensapex-py warns
    /// of).
    pub refuse_slow_speed: bool,
    /// Answer nothing at all.
    pub silent: bool,
}

/// A command the fake received, decoded.
#[derive(Clone, Debug, PartialEq)]
pub struct Received {
    /// Virtual (or real) time of receipt.
    pub at: Timestamp,
    /// The frame.
    pub frame: Frame,
}

impl Received {
    /// The target of a `GOTO_POS` in µm (`None` = axis held), if this is one.
    pub fn goto_target_um(&self) -> Option<[Option<f64>; MAX_AXES]> {
        if self.frame.header.message_type != msg::GOTO_POS {
            return None;
        }
        let args = self.frame.first_i32s()?;
        let mut out = [None; MAX_AXES];
        for (o, &a) in out.iter_mut().zip(args.iter().take(4)) {
            if a != smcp::ARG_UNDEF {
                *o = Some(smcp::um_from_nm(a));
            }
        }
        Some(out)
    }
}

/// A request's source address, sender id and message id.
type RequestKey = (SocketAddr, u16, u16);

#[derive(Debug)]
struct ActiveGoto {
    stopped: bool,
}

#[derive(Debug)]
struct State {
    config: SensapexFakeConfig,
    faults: UdpFaults,
    model: AxisModel,
    peers: Vec<SocketAddr>,
    received: Vec<Received>,
    replies: VecDeque<(RequestKey, Vec<Vec<u8>>)>,
    last_reply: Option<Vec<u8>>,
    outgoing: u64,
    incoming: u64,
    held: Option<(Timestamp, Vec<u8>, SocketAddr)>,
    delayed: VecDeque<(Timestamp, Vec<u8>, SocketAddr)>,
    message_id: u16,
    last_status: u32,
    last_notified_nm: Option<Vec<i32>>,
    last_notify_at: Option<Timestamp>,
    active: Option<ActiveGoto>,
    acks_received: u64,
    garbage: Garbage,
}

/// A running Sensapex fake; stops when dropped.
#[derive(Debug)]
pub struct SensapexFake {
    addr: SocketAddr,
    state: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl SensapexFake {
    /// Binds `config.listen` and starts answering on a thread.
    pub fn start(config: SensapexFakeConfig, time: FakeTime) -> io::Result<Self> {
        let socket = UdpSocket::bind(config.listen)?;
        socket.set_read_timeout(Some(POLL))?;
        let addr = socket.local_addr()?;
        let model = AxisModel::new(config.axes, config.start_um);
        let state = Arc::new(Mutex::new(State {
            config,
            faults: UdpFaults::default(),
            model,
            peers: Vec::new(),
            received: Vec::new(),
            replies: VecDeque::new(),
            last_reply: None,
            outgoing: 0,
            incoming: 0,
            held: None,
            delayed: VecDeque::new(),
            message_id: 0,
            last_status: 0,
            last_notified_nm: None,
            last_notify_at: None,
            active: None,
            acks_received: 0,
            garbage: Garbage::new(0x5e45_a9e5),
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let state = Arc::clone(&state);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("sensapex-fake".into())
                .spawn(move || run(socket, state, stop, time))?
        };
        Ok(Self {
            addr,
            state,
            stop,
            thread: Some(thread),
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// True axis positions, µm (what the axes report, to the resolution).
    pub fn true_position_um(&self) -> [f64; MAX_AXES] {
        lock(&self.state).model.position_um()
    }

    /// True while the axes move.
    pub fn is_moving(&self) -> bool {
        lock(&self.state).model.is_moving()
    }

    /// The current fault switches.
    pub fn faults(&self) -> UdpFaults {
        lock(&self.state).faults.clone()
    }

    /// Replaces the fault switches.
    pub fn set_faults(&self, faults: UdpFaults) {
        lock(&self.state).faults = faults;
    }

    /// Every request received so far (not ACKs), oldest first.
    pub fn received(&self) -> Vec<Received> {
        lock(&self.state).received.clone()
    }

    /// Every `GOTO_POS` target received so far, µm.
    pub fn goto_targets_um(&self) -> Vec<[Option<f64>; MAX_AXES]> {
        lock(&self.state)
            .received
            .iter()
            .filter_map(Received::goto_target_um)
            .collect()
    }

    /// ACKs received from the driver for notifications that asked for one.
    pub fn acks_received(&self) -> u64 {
        lock(&self.state).acks_received
    }

    /// Moves the axes as a touch-screen unit would: no command on the wire.
    pub fn manual_move(&self, target_um: [Option<f64>; MAX_AXES], speed_um_per_s: f64) {
        lock(&self.state)
            .model
            .move_to(target_um, [speed_um_per_s; MAX_AXES], true);
    }

    /// Stalls an axis (commanded, it does not move) or frees it.
    pub fn set_stalled(&self, axis: usize, stalled: bool) {
        lock(&self.state).model.set_stalled(axis, stalled);
    }
}

impl Drop for SensapexFake {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn run(socket: UdpSocket, state: Arc<Mutex<State>>, stop: Arc<AtomicBool>, time: FakeTime) {
    let real = RealClock::new();
    let mut buf = vec![0u8; 2048];
    while !stop.load(Ordering::SeqCst) {
        let packet = match socket.recv_from(&mut buf) {
            Ok((n, from)) => Some((buf[..n].to_vec(), from)),
            Err(_) => None,
        };
        let now = time.now();
        let mut s = lock(&state);
        if let Some((bytes, from)) = packet {
            s.incoming += 1;
            let dropped = s.faults.drop_incoming.hits(s.incoming);
            if !dropped {
                // A request is taken at the instant the fake last caught up with: the driver
                // sent it before any later advance of the clock.
                let at = s.model.now();
                s.handle(&socket, &bytes, from, at, &real);
            }
        }
        s.advance(&socket, now, &real);
        s.flush_delayed(&socket, &real);
        drop(s);
        time.caught_up(now);
    }
}

impl State {
    fn n_axes(&self) -> usize {
        self.config.axes.n_axes
    }

    fn next_message_id(&mut self) -> u16 {
        self.message_id = self.message_id.wrapping_add(1);
        self.message_id
    }

    fn positions_nm(&self) -> Vec<i32> {
        let p = self.model.position_um();
        p.iter()
            .take(self.n_axes())
            .map(|&um| (um * 1000.0).round() as i32)
            .collect()
    }

    fn status_word(&self) -> u32 {
        if !self.model.is_moving() {
            return 0;
        }
        let bits = [
            status::X_MOVING,
            status::Y_MOVING,
            status::Z_MOVING,
            status::W_MOVING,
        ];
        let mut word = status::BUSY;
        for (moving, bit) in self.model.axes_moving().iter().zip(bits) {
            if *moving {
                word |= bit;
            }
        }
        word
    }

    /// Sends `bytes` through the fault pipeline.
    fn send(&mut self, socket: &UdpSocket, bytes: Vec<u8>, to: SocketAddr, real: &RealClock) {
        if self.faults.silent {
            return;
        }
        self.outgoing += 1;
        let n = self.outgoing;
        if self.faults.drop_outgoing.hits(n) {
            return;
        }
        if self.faults.garbage.hits(n) {
            let len = 1 + (self.garbage.next_u64() % 40) as usize;
            let junk = self.garbage.bytes(len);
            self.transmit(socket, junk, to, real);
        }
        if self.faults.reorder.hits(n) && self.held.is_none() {
            self.held = Some((real.now(), bytes, to));
            return;
        }
        let copies = if self.faults.duplicate.hits(n) { 2 } else { 1 };
        for _ in 0..copies {
            self.transmit(socket, bytes.clone(), to, real);
        }
        if let Some((_, held, held_to)) = self.held.take() {
            self.transmit(socket, held, held_to, real);
        }
    }

    fn transmit(&mut self, socket: &UdpSocket, bytes: Vec<u8>, to: SocketAddr, real: &RealClock) {
        if self.faults.delay.is_zero() {
            let _ = socket.send_to(&bytes, to);
        } else {
            self.delayed
                .push_back((real.now().after(self.faults.delay), bytes, to));
        }
    }

    fn flush_delayed(&mut self, socket: &UdpSocket, real: &RealClock) {
        let now = real.now();
        while self.delayed.front().is_some_and(|(due, _, _)| *due <= now) {
            if let Some((_, bytes, to)) = self.delayed.pop_front() {
                let _ = socket.send_to(&bytes, to);
            }
        }
        // A held datagram with nothing after it goes out on its own after a while.
        if self
            .held
            .as_ref()
            .is_some_and(|(since, _, _)| now.saturating_since(*since) >= HOLD_AT_MOST)
        {
            if let Some((_, held, to)) = self.held.take() {
                self.transmit(socket, held, to, real);
            }
        }
    }

    fn reply_header(&self, request: &Header, opts: u32) -> Header {
        Header {
            receiver: request.sender,
            sender: self.config.dev_id,
            message_id: request.message_id,
            options: opts,
            message_type: request.message_type,
        }
    }

    fn handle(
        &mut self,
        socket: &UdpSocket,
        bytes: &[u8],
        from: SocketAddr,
        now: Timestamp,
        real: &RealClock,
    ) {
        let Ok(header) = smcp::decode_header(bytes) else {
            return;
        };
        let addressed = [self.config.dev_id, ids::ALL_DEVICES, ids::ALL].contains(&header.receiver);
        if !addressed {
            return;
        }
        if !header.has(options::REQ) {
            if header.has(options::ACK) {
                self.acks_received += 1;
            }
            return;
        }
        let key = (from, header.sender, header.message_id);
        if let Some((_, replies)) = self.replies.iter().find(|(k, _)| *k == key) {
            // A retransmission: answer again, do not execute again.
            let replies = replies.clone();
            for r in replies {
                self.send(socket, r, from, real);
            }
            return;
        }
        if !self.peers.contains(&from) {
            self.peers.push(from);
        }
        let frame = match smcp::decode(bytes) {
            Ok(f) => f,
            Err(_) => {
                // Understood the header but not the body: an ACK with the error bit.
                if header.has(options::REQ_ACK) {
                    let ack = self.reply_header(&header, options::ACK | options::ERROR);
                    self.answer(socket, key, vec![Frame::new(ack)], real);
                }
                return;
            }
        };
        self.received.push(Received {
            at: now,
            frame: frame.clone(),
        });
        let (error, response) = self.execute(&frame);
        let mut replies = Vec::new();
        if header.has(options::REQ_ACK) {
            let opts = options::ACK | if error { options::ERROR } else { 0 };
            replies.push(Frame::new(self.reply_header(&header, opts)));
        }
        if header.has(options::REQ_RESP) {
            match response {
                Some(block) if !error => {
                    let mut resp = Frame::new(self.reply_header(&header, 0));
                    resp.blocks.push(block);
                    replies.push(resp);
                }
                Some(_) => {}
                None if error => replies.push(Frame::new(self.reply_header(&header, options::ERROR))),
                None => {}
            }
        }
        self.answer(socket, key, replies, real);
    }

    fn answer(&mut self, socket: &UdpSocket, key: RequestKey, replies: Vec<Frame>, real: &RealClock) {
        let encoded: Vec<Vec<u8>> = replies.iter().filter_map(|f| f.encode().ok()).collect();
        for bytes in &encoded {
            if self.faults.stale_replies {
                if let Some(old) = self.last_reply.clone() {
                    self.send(socket, old, key.0, real);
                }
            }
            self.send(socket, bytes.clone(), key.0, real);
            self.last_reply = Some(bytes.clone());
        }
        self.replies.push_back((key, encoded));
        while self.replies.len() > REMEMBERED {
            self.replies.pop_front();
        }
    }

    /// Runs a request. Returns (error, response sub-block).
    fn execute(&mut self, frame: &Frame) -> (bool, Option<SubBlock>) {
        let args = frame.first_i32s().unwrap_or_default();
        match frame.header.message_type {
            msg::PING => (false, Some(SubBlock::Int32(args))),
            msg::STOP => {
                self.model.stop();
                if let Some(a) = &mut self.active {
                    a.stopped = true;
                }
                (false, None)
            }
            msg::GET_POSITIONS => (false, Some(SubBlock::Int32(self.positions_nm()))),
            msg::GET_PARAMETER => match args.first() {
                Some(&param::AXIS_COUNT) if self.faults.ignore_axis_count_query => (false, None),
                Some(&param::AXIS_COUNT) => (
                    false,
                    Some(SubBlock::Int32(vec![param::AXIS_COUNT, self.n_axes() as i32])),
                ),
                Some(&param::DEV_ID) => (
                    false,
                    Some(SubBlock::Int32(vec![
                        param::DEV_ID,
                        i32::from(self.config.dev_id),
                    ])),
                ),
                Some(&param::SERIAL_NUMBER) => (
                    false,
                    Some(SubBlock::Int32(vec![
                        param::SERIAL_NUMBER,
                        11_400_000 + i32::from(self.config.dev_id),
                    ])),
                ),
                _ => (true, None),
            },
            msg::SET_PARAMETER => (args.len() < 2, None),
            msg::GOTO_POS => (!self.goto(frame, &args), None),
            msg::TAKE_STEP => (!self.take_step(&args), None),
            _ => (true, None),
        }
    }

    fn goto(&mut self, frame: &Frame, args: &[i32]) -> bool {
        let n = self.n_axes();
        let (positions, rest): (&[i32], &[i32]) = match args.len() {
            1 | 3 | 4 => (args, &[]),
            5..=7 => (&args[..4], &args[4..]),
            _ => return false,
        };
        let mut target = [None; MAX_AXES];
        for (axis, &p) in positions.iter().enumerate() {
            if p == smcp::ARG_UNDEF {
                continue;
            }
            if axis >= n {
                // A real position for an axis this unit does not have.
                return false;
            }
            target[axis] = Some(smcp::um_from_nm(p));
        }
        let speed = rest
            .first()
            .map_or(DEFAULT_SPEED_UM_PER_S, |&a| smcp::speed_from_arg(a));
        let simultaneous = rest.get(1).is_some_and(|&m| m == 1);
        let mut speeds = [speed; MAX_AXES];
        if let Some(per_axis) = frame.blocks.get(1).and_then(SubBlock::as_i32) {
            for (s, &a) in speeds.iter_mut().zip(per_axis.iter()) {
                *s = smcp::speed_from_arg(a);
            }
        }
        if self.faults.refuse_slow_speed
            && speeds
                .iter()
                .zip(target.iter())
                .any(|(s, t)| t.is_some() && *s < 1.0)
        {
            return false;
        }
        if speed.is_nan() || speed <= 0.0 {
            return false;
        }
        if self.faults.miss_moves > 0 && self.faults.miss_um > 0.0 {
            self.faults.miss_moves -= 1;
            let here = self.model.position_um();
            for (axis, t) in target.iter_mut().enumerate() {
                if let Some(t) = t {
                    let d = *t - here[axis];
                    let short = self.faults.miss_um.min(d.abs() / 2.0);
                    *t -= short * d.signum();
                }
            }
        }
        self.model.move_to(target, speeds, simultaneous);
        self.active = Some(ActiveGoto { stopped: false });
        true
    }

    fn take_step(&mut self, args: &[i32]) -> bool {
        let n = self.n_axes();
        if args.is_empty() {
            return false;
        }
        let here = self.model.position_um();
        let mut target = [None; MAX_AXES];
        for (axis, &d) in args.iter().take(n.min(4)).enumerate() {
            if d != 0 {
                target[axis] = Some(here[axis] + smcp::um_from_nm(d));
            }
        }
        let mut speeds = [DEFAULT_SPEED_UM_PER_S; MAX_AXES];
        for (s, &a) in speeds.iter_mut().zip(args.iter().skip(4).take(4)) {
            if a > 0 {
                *s = f64::from(a);
            }
        }
        self.model.move_to(target, speeds, true);
        self.active = Some(ActiveGoto { stopped: false });
        true
    }

    fn notify(
        &mut self,
        socket: &UdpSocket,
        message_type: u16,
        block: SubBlock,
        want_ack: bool,
        real: &RealClock,
    ) {
        let id = self.next_message_id();
        self.notify_with_id(socket, message_type, block, want_ack, id, real);
    }

    fn notify_with_id(
        &mut self,
        socket: &UdpSocket,
        message_type: u16,
        block: SubBlock,
        want_ack: bool,
        message_id: u16,
        real: &RealClock,
    ) {
        for peer in self.peers.clone() {
            let mut f = Frame::new(Header {
                receiver: ids::ALL_PCS,
                sender: self.config.dev_id,
                message_id,
                options: options::NOTIFY | if want_ack { options::REQ_ACK } else { 0 },
                message_type,
            });
            f.blocks.push(block.clone());
            if let Ok(bytes) = f.encode() {
                self.send(socket, bytes, peer, real);
            }
        }
    }

    /// Sends what the time since the last call calls for: positions while moving, status
    /// changes, and the completion of a move.
    fn advance(&mut self, socket: &UdpSocket, now: Timestamp, real: &RealClock) {
        self.model.advance_to(now);
        if self.peers.is_empty() {
            return;
        }
        let nm = self.positions_nm();
        let changed = self.last_notified_nm.as_ref() != Some(&nm);
        let due = self
            .last_notify_at
            .is_none_or(|t| now.saturating_since(t) >= self.config.notify_interval);
        let moving = self.model.is_moving();
        if changed && (due || !moving) {
            self.notify(
                socket,
                msg::NOTIFY_POSITION_CHANGED,
                SubBlock::Int32(nm.clone()),
                false,
                real,
            );
            self.last_notified_nm = Some(nm);
            self.last_notify_at = Some(now);
        }
        let word = self.status_word();
        if word != self.last_status {
            self.last_status = word;
            self.notify(
                socket,
                msg::NOTIFY_STATUS_CHANGED,
                SubBlock::Uint32(vec![word]),
                false,
                real,
            );
        }
        if !moving {
            if let Some(active) = self.active.take() {
                let code = if active.stopped { 1 } else { 0 };
                if !self.faults.lose_completion {
                    let id = self.next_message_id();
                    let copies = if self.faults.duplicate_completion { 2 } else { 1 };
                    for _ in 0..copies {
                        self.notify_with_id(
                            socket,
                            msg::NOTIFY_GOTO_POS_COMPLETED,
                            SubBlock::Uint32(vec![code]),
                            true,
                            id,
                            real,
                        );
                    }
                }
            }
        }
    }
}
