//! What the server's parts share: the newest encoded frame, the event stream to every client,
//! direct messages to one client, the page's state (sent whole to a client that joins), the
//! stop, and who controls.
//!
//! The rig's thread (the worker, or a run's web observer) offers frames to a one-frame slot; the
//! encoder thread takes the newest only while some client is ready for one (credit) or an MJPEG
//! stream is open, so frames nobody will see are never encoded.

use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

use axum::body::Bytes;
use mm_core::{Clock, Frame, PixelFormat, RealClock};
use mm_sim::GroundTruth;
use mm_workflow::event::{Ending, Event, PlannedPath, Progress};
use mm_workflow::{CancelToken, Phase};
use serde::Serialize;
use serde_json::json;
use tokio::sync::{broadcast, watch};

use super::encode::{JpegEncoder, LIVE_QUALITY};
use super::protocol::{FrameHeader, FRAME_HEADER_LEN};
use super::safety::{Safety, StopState};
use super::wall_clock_us;
use super::worker::WorkerCmd;

/// A client's id (in the order they joined, from 1).
pub type ClientId = u64;

/// Events buffered per client before it counts as lagging (it is told how many it missed).
const EVENT_BUFFER: usize = 2048;
/// Encode times kept for the statistics.
const ENCODE_SAMPLES: usize = 600;
/// While anyone watches, frames are encoded ahead of the credits at up to this rate, so a
/// client's `ready` is answered at once with a frame already encoded (encoding is not in the
/// client's round trip); a client with a credit and no newer frame gets one encoded at once. An
/// MJPEG stream (no credit) gets this rate too. 30 frames/s bound the encoder to about a
/// quarter of a core at 1280x1024.
const AHEAD_MAX_FPS: f64 = 30.0;

/// One encoded frame: the binary message (header + JPEG), shared by every client.
#[derive(Debug)]
pub struct EncodedFrame {
    /// Its header.
    pub header: FrameHeader,
    /// Header and JPEG, as sent on the socket.
    pub message: Bytes,
}

impl EncodedFrame {
    /// The JPEG alone (for MJPEG), without a copy.
    pub fn jpeg(&self) -> Bytes {
        self.message.slice(FRAME_HEADER_LEN..)
    }
}

/// A message for one client.
#[derive(Clone, Debug)]
pub enum Direct {
    /// JSON text.
    Text(Arc<str>),
    /// A binary message (labels).
    Binary(Bytes),
}

/// What a new client gets from the hub.
#[derive(Debug)]
pub struct Joined {
    /// Its id.
    pub id: ClientId,
    /// Messages for it alone.
    pub direct: tokio::sync::mpsc::UnboundedReceiver<Direct>,
    /// Messages for every client.
    pub events: broadcast::Receiver<Arc<str>>,
    /// The newest encoded frame.
    pub frames: watch::Receiver<Option<Arc<EncodedFrame>>>,
}

/// Whether a run is going.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum Mode {
    /// Live view, manual moves.
    Idle,
    /// A busy step outside a run (segmenting).
    Busy {
        /// What.
        task: String,
    },
    /// A workflow runs.
    Running {
        /// Which.
        workflow: String,
    },
}

/// The calibration in force, for the page's µm read-out and the move checks.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationView {
    /// The method.
    pub method: String,
    /// `robot_from_image` as rows `[a, b, tx], [c, d, ty]`.
    pub robot_from_image: [[f64; 3]; 2],
    /// Mean residual on the calibration points, µm.
    pub residual_mean_um: f64,
    /// Points used.
    pub points: usize,
}

/// A segmented cell, for the page.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CellInfo {
    /// The label.
    pub label: u32,
    /// Centroid, image px.
    pub centroid_px: [f64; 2],
    /// Area, px.
    pub area_px: usize,
}

/// A run folder, for the list of results.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunEntry {
    /// The folder's name under the runs folder.
    pub name: String,
    /// Whether it has `report.html`.
    pub has_html: bool,
    /// The reason written in `FAILED`, when the run ended early.
    pub failed: Option<String>,
}

/// Everything the page shows, sent whole to a client that joins and after each change.
#[derive(Clone, Debug, Serialize)]
pub struct Snapshot {
    /// Where the frames come from.
    pub source: String,
    /// Image size, px.
    pub width: u32,
    /// Image size, px.
    pub height: u32,
    /// Nominal pixel size, µm.
    pub um_per_px: Option<f64>,
    /// Camera rate, frames/s.
    pub fps: f64,
    /// The workflows this rig can run.
    pub workflows: Vec<&'static str>,
    /// Whether a simulator's ground truth is shown (labelled so on the page).
    pub has_truth: bool,
    /// Idle, busy or running.
    pub mode: Mode,
    /// The run's phase.
    pub phase: Option<Phase>,
    /// The run's progress.
    pub progress: Option<Progress>,
    /// The stop.
    pub stop: StopState,
    /// The controlling client.
    pub controller: Option<ClientId>,
    /// The calibration in force.
    pub calibration: Option<CalibrationView>,
    /// The tool's floor, robot z µm.
    pub floor_z_um: Option<f64>,
    /// Segmented cells.
    pub cells: Vec<CellInfo>,
    /// Cells selected for dissection.
    pub selected: Vec<u32>,
    /// The preview of the selected cells' paths (image px).
    pub preview_paths: Vec<PlannedPath>,
    /// Selected cells the planner refused, with the reason.
    pub preview_refused: Vec<(u32, String)>,
    /// The path drawn for DFTS, as checked (image px).
    pub drawn_path: Option<Vec<[f64; 2]>>,
    /// Why the drawn path was refused.
    pub drawn_path_error: Option<String>,
    /// The running (or last) dissection's planned paths.
    pub run_paths: Vec<PlannedPath>,
    /// Per cell of the run: planned, cutting, intact, damaged, not_freed, not_completed.
    pub cell_states: BTreeMap<u32, String>,
    /// How the last run ended, in words.
    pub last_ending: Option<String>,
    /// Finished run folders, newest first.
    pub runs: Vec<RunEntry>,
}

/// Live figures of the server (`GET /api/stats`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Stats {
    /// Frames encoded.
    pub frames_encoded: u64,
    /// Frames offered by the rig's thread.
    pub frames_offered: u64,
    /// Encode time per frame, ms: median and 95th percentile of the last ones.
    pub encode_ms_p50: Option<f64>,
    /// See `encode_ms_p50`.
    pub encode_ms_p95: Option<f64>,
    /// JPEG size of the last frame, bytes.
    pub last_jpeg_bytes: usize,
    /// Clients connected.
    pub clients: usize,
}

struct Slot {
    frame: Frame,
    fresh: bool,
    wall_us: u64,
    closed: bool,
}

struct EncodeTimes {
    ms: Vec<f64>,
    next: usize,
}

/// The shared state.
pub struct Hub {
    frames: watch::Sender<Option<Arc<EncodedFrame>>>,
    events: broadcast::Sender<Arc<str>>,
    clients: Mutex<HashMap<ClientId, tokio::sync::mpsc::UnboundedSender<Direct>>>,
    next_client: AtomicU64,
    hungry: AtomicUsize,
    mjpeg: AtomicUsize,
    slot: Mutex<Slot>,
    slot_ready: Condvar,
    snapshot: Mutex<Snapshot>,
    safety: Safety,
    cancel: Mutex<Option<CancelToken>>,
    labels: Mutex<Option<Bytes>>,
    truth: Option<GroundTruth>,
    worker: Mutex<Option<mpsc::Sender<WorkerCmd>>>,
    moving: AtomicBool,
    frames_offered: AtomicU64,
    frames_encoded: AtomicU64,
    last_jpeg_bytes: AtomicUsize,
    encode_times: Mutex<EncodeTimes>,
}

impl std::fmt::Debug for Hub {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Hub").finish_non_exhaustive()
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn blank() -> Frame {
    Frame::new(1, 1, PixelFormat::Gray8).unwrap_or_else(|_| unreachable!("a 1x1 frame is valid"))
}

impl Hub {
    /// The hub for a rig whose page starts as `snapshot`; `truth` is the simulator's.
    pub fn new(snapshot: Snapshot, safety: Safety, truth: Option<GroundTruth>) -> Arc<Self> {
        let (frames, _) = watch::channel(None);
        let (events, _) = broadcast::channel(EVENT_BUFFER);
        Arc::new(Self {
            frames,
            events,
            clients: Mutex::new(HashMap::new()),
            next_client: AtomicU64::new(1),
            hungry: AtomicUsize::new(0),
            mjpeg: AtomicUsize::new(0),
            slot: Mutex::new(Slot {
                frame: blank(),
                fresh: false,
                wall_us: 0,
                closed: false,
            }),
            slot_ready: Condvar::new(),
            snapshot: Mutex::new(snapshot),
            safety,
            cancel: Mutex::new(None),
            labels: Mutex::new(None),
            truth,
            worker: Mutex::new(None),
            moving: AtomicBool::new(false),
            frames_offered: AtomicU64::new(0),
            frames_encoded: AtomicU64::new(0),
            last_jpeg_bytes: AtomicUsize::new(0),
            encode_times: Mutex::new(EncodeTimes {
                ms: Vec::new(),
                next: 0,
            }),
        })
    }

    /// Connects the worker.
    pub fn set_worker(&self, tx: mpsc::Sender<WorkerCmd>) {
        *lock(&self.worker) = Some(tx);
    }

    /// Hands a command to the worker; false when it has gone.
    pub fn to_worker(&self, cmd: WorkerCmd) -> bool {
        lock(&self.worker).as_ref().is_some_and(|tx| tx.send(cmd).is_ok())
    }

    /// The stop and its rules.
    pub fn safety(&self) -> &Safety {
        &self.safety
    }

    /// The simulator's ground truth, when the rig is simulated.
    pub fn truth(&self) -> Option<&GroundTruth> {
        self.truth.as_ref()
    }

    // --- clients -------------------------------------------------------------------------

    /// A new client: its id, its direct channel, the event stream and the frames.
    pub fn join(&self) -> Joined {
        let id = self.next_client.fetch_add(1, Ordering::SeqCst);
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        lock(&self.clients).insert(id, tx);
        // A client starts with a credit.
        self.set_hungry(true);
        let events = self.events.subscribe();
        let frames = self.frames.subscribe();
        {
            let mut s = lock(&self.snapshot);
            if s.controller.is_none() {
                s.controller = Some(id);
            }
        }
        self.publish_state();
        Joined {
            id,
            direct: rx,
            events,
            frames,
        }
    }

    /// A client left (`hungry`: it held an unspent credit). Returns whether it controlled.
    pub fn leave(&self, id: ClientId, hungry: bool) -> bool {
        lock(&self.clients).remove(&id);
        if hungry {
            self.set_hungry(false);
        }
        let was_controller = {
            let mut s = lock(&self.snapshot);
            let was = s.controller == Some(id);
            if was {
                s.controller = None;
            }
            was
        };
        self.publish_state();
        was_controller
    }

    /// Makes `id` the controlling client.
    pub fn take_control(&self, id: ClientId) {
        lock(&self.snapshot).controller = Some(id);
        self.publish_state();
    }

    /// Whether `id` controls.
    pub fn controls(&self, id: ClientId) -> bool {
        lock(&self.snapshot).controller == Some(id)
    }

    /// A client gained (`true`) or spent (`false`) its credit.
    pub fn set_hungry(&self, hungry: bool) {
        if hungry {
            self.hungry.fetch_add(1, Ordering::SeqCst);
            // The encoder may be waiting for someone to want a frame.
            let _guard = lock(&self.slot);
            self.slot_ready.notify_all();
        } else {
            let _ = self
                .hungry
                .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| Some(n.saturating_sub(1)));
        }
    }

    /// An MJPEG stream opened (`true`) or closed.
    pub fn set_mjpeg(&self, open: bool) {
        if open {
            self.mjpeg.fetch_add(1, Ordering::SeqCst);
            let _guard = lock(&self.slot);
            self.slot_ready.notify_all();
        } else {
            let _ = self
                .mjpeg
                .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| Some(n.saturating_sub(1)));
        }
    }

    /// Whether anyone watches (frames are copied for the encoder only then).
    pub fn has_viewers(&self) -> bool {
        !lock(&self.clients).is_empty() || self.mjpeg.load(Ordering::SeqCst) > 0
    }

    /// The newest frame's receiver (MJPEG).
    pub fn frames(&self) -> watch::Receiver<Option<Arc<EncodedFrame>>> {
        self.frames.subscribe()
    }

    /// Sends JSON to one client.
    pub fn send_to(&self, id: ClientId, value: &serde_json::Value) {
        if let Some(tx) = lock(&self.clients).get(&id) {
            let _ = tx.send(Direct::Text(Arc::from(value.to_string())));
        }
    }

    /// Sends a binary message to one client.
    pub fn send_binary_to(&self, id: ClientId, bytes: Bytes) {
        if let Some(tx) = lock(&self.clients).get(&id) {
            let _ = tx.send(Direct::Binary(bytes));
        }
    }

    /// Sends a binary message to every client.
    pub fn binary_to_all(&self, bytes: Bytes) {
        for tx in lock(&self.clients).values() {
            let _ = tx.send(Direct::Binary(bytes.clone()));
        }
    }

    /// An error for one client (a bad or refused command): never a panic, never a silence.
    pub fn error_to(&self, id: ClientId, message: &str) {
        self.send_to(id, &json!({"type": "error", "message": message}));
    }

    /// Sends JSON to every client.
    pub fn broadcast(&self, value: &serde_json::Value) {
        let _ = self.events.send(Arc::from(value.to_string()));
    }

    /// A log line for every client (and the server's standard error).
    pub fn log(&self, level: &str, message: &str) {
        eprintln!("serve: {level}: {message}");
        self.broadcast(&json!({"type": "log", "level": level, "message": message}));
    }

    // --- state ---------------------------------------------------------------------------

    /// The page's state now.
    pub fn snapshot(&self) -> Snapshot {
        let mut s = lock(&self.snapshot).clone();
        s.stop = self.safety.state();
        s
    }

    /// Changes the state and sends it to every client.
    pub fn update(&self, change: impl FnOnce(&mut Snapshot)) {
        change(&mut lock(&self.snapshot));
        self.publish_state();
    }

    /// Sends the state to every client.
    pub fn publish_state(&self) {
        let s = self.snapshot();
        self.broadcast(&json!({"type": "state", "state": s}));
    }

    /// The state as a message for one client.
    pub fn state_message(&self) -> serde_json::Value {
        json!({"type": "state", "state": self.snapshot()})
    }

    /// Whether a run (or a busy step) is going.
    pub fn is_running(&self) -> bool {
        !matches!(lock(&self.snapshot).mode, Mode::Idle)
    }

    /// The manipulator's last status said it moves (`true`) or is at rest.
    pub fn set_moving(&self, moving: bool) {
        self.moving.store(moving, Ordering::SeqCst);
    }

    /// Whether the manipulator moved at its last status.
    pub fn is_moving(&self) -> bool {
        self.moving.load(Ordering::SeqCst)
    }

    /// The running workflow's cancel token.
    pub fn set_cancel(&self, token: Option<CancelToken>) {
        *lock(&self.cancel) = token;
    }

    /// Cancels the running workflow (its safe exit, no latch); false when none runs.
    pub fn cancel_run(&self, reason: &str) -> bool {
        match lock(&self.cancel).as_ref() {
            Some(t) => {
                t.cancel(reason);
                true
            }
            None => false,
        }
    }

    /// The segmentation as a label message, for clients that join later.
    pub fn set_labels(&self, message: Option<Bytes>) {
        *lock(&self.labels) = message;
    }

    /// The segmentation's label message.
    pub fn labels(&self) -> Option<Bytes> {
        lock(&self.labels).clone()
    }

    /// A run's event: kept in the state where the page needs it later, forwarded to every client.
    pub fn run_event(&self, event: &Event) {
        let mut changed = true;
        {
            let mut s = lock(&self.snapshot);
            match event {
                Event::Started { .. } => {
                    s.phase = None;
                    s.progress = None;
                    s.last_ending = None;
                }
                Event::Phase { phase } => s.phase = Some(*phase),
                Event::Status { moving, .. } => {
                    self.moving.store(*moving, Ordering::SeqCst);
                    changed = false;
                }
                Event::Progress(p) => s.progress = Some(*p),
                Event::Calibrated {
                    method,
                    robot_from_image,
                    residual_mean_um,
                    points,
                } => {
                    s.calibration = Some(CalibrationView {
                        method: method.clone(),
                        robot_from_image: *robot_from_image,
                        residual_mean_um: *residual_mean_um,
                        points: *points,
                    })
                }
                Event::Planned { paths, .. } => {
                    s.run_paths = paths.clone();
                    s.cell_states = paths.iter().map(|p| (p.cell, "planned".to_owned())).collect();
                }
                Event::CellStarted { cell, .. } => {
                    s.cell_states.insert(*cell, "cutting".into());
                }
                Event::CellFinished {
                    cell,
                    completed,
                    outcome,
                    ..
                } => {
                    let state = match (completed, outcome) {
                        (_, Some(o)) => o.clone(),
                        (true, None) => "done".to_owned(),
                        (false, None) => "not_completed".to_owned(),
                    };
                    s.cell_states.insert(*cell, state);
                }
                Event::Finished { ending } => {
                    s.last_ending = Some(match ending {
                        Ending::Completed => "completed".to_owned(),
                        Ending::Stopped {
                            phase,
                            reason,
                            safe_exit,
                            ..
                        } => format!(
                            "stopped during {}: {reason} ({})",
                            phase.name(),
                            safe_exit.summary()
                        ),
                    });
                }
                _ => changed = false,
            }
        }
        self.broadcast(&json!({"type": "run", "event": event}));
        if changed {
            self.publish_state();
        }
    }

    // --- frames --------------------------------------------------------------------------

    /// The rig's thread offers a frame (a copy into the one-frame slot; nothing when nobody
    /// watches). Never waits for the encoder.
    pub fn offer_frame(&self, frame: &Frame) {
        if !self.has_viewers() {
            return;
        }
        self.frames_offered.fetch_add(1, Ordering::Relaxed);
        let mut slot = lock(&self.slot);
        slot.frame.copy_from(frame);
        slot.fresh = true;
        slot.wall_us = wall_clock_us();
        self.slot_ready.notify_all();
    }

    /// Ends the encoder thread.
    pub fn close(&self) {
        lock(&self.slot).closed = true;
        self.slot_ready.notify_all();
    }

    fn hungry(&self) -> bool {
        self.hungry.load(Ordering::SeqCst) > 0
    }

    /// The encoder thread: the newest frame, when someone wants one, as JPEG into the watch.
    pub fn encode_loop(&self) {
        let mut encoder = JpegEncoder::new();
        let mut local = blank();
        let clock = RealClock::new();
        let mut last_start: Option<mm_core::Timestamp> = None;
        let ahead_interval = Duration::from_nanos((1e9 / AHEAD_MAX_FPS) as u64);
        loop {
            let wall_us = {
                let mut slot = lock(&self.slot);
                loop {
                    if slot.closed {
                        return;
                    }
                    let due = last_start.is_none_or(|t| clock.now().saturating_since(t) >= ahead_interval);
                    if slot.fresh && (self.hungry() || (due && self.has_viewers())) {
                        break;
                    }
                    // Woken by a new frame or a new credit; the timeout serves the rate cap.
                    slot = self
                        .slot_ready
                        .wait_timeout(slot, Duration::from_millis(5))
                        .unwrap_or_else(|p| p.into_inner())
                        .0;
                }
                std::mem::swap(&mut slot.frame, &mut local);
                slot.fresh = false;
                slot.wall_us
            };
            let start = clock.now();
            last_start = Some(start);
            let header = FrameHeader {
                frame_id: local.info.index,
                capture_ns: local.info.timestamp.nanos,
                wall_us,
                width: local.width(),
                height: local.height(),
            };
            let mut message = Vec::with_capacity(FRAME_HEADER_LEN + 256 * 1024);
            header.write(&mut message);
            if let Err(e) = encoder.encode(&local, LIVE_QUALITY, &mut message) {
                self.log("error", &e.to_string());
                continue;
            }
            let ms = clock.now().saturating_since(start).as_secs_f64() * 1e3;
            {
                let mut t = lock(&self.encode_times);
                if t.ms.len() < ENCODE_SAMPLES {
                    t.ms.push(ms);
                } else {
                    let at = t.next;
                    t.ms[at] = ms;
                }
                t.next = (t.next + 1) % ENCODE_SAMPLES;
            }
            self.frames_encoded.fetch_add(1, Ordering::Relaxed);
            self.last_jpeg_bytes
                .store(message.len() - FRAME_HEADER_LEN, Ordering::Relaxed);
            let frame = Arc::new(EncodedFrame {
                header,
                message: Bytes::from(message),
            });
            self.frames.send_replace(Some(frame));
        }
    }

    /// The live figures.
    pub fn stats(&self) -> Stats {
        let mut ms = lock(&self.encode_times).ms.clone();
        ms.sort_by(f64::total_cmp);
        let at = |q: f64| (!ms.is_empty()).then(|| ms[((ms.len() - 1) as f64 * q).round() as usize]);
        Stats {
            frames_encoded: self.frames_encoded.load(Ordering::Relaxed),
            frames_offered: self.frames_offered.load(Ordering::Relaxed),
            encode_ms_p50: at(0.5),
            encode_ms_p95: at(0.95),
            last_jpeg_bytes: self.last_jpeg_bytes.load(Ordering::Relaxed),
            clients: lock(&self.clients).len(),
        }
    }
}
