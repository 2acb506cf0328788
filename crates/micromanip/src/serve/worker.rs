//! The worker: the one thread that owns the rig. While idle it grabs the live view at the
//! camera's rate and carries out the controlling page's manual moves; a workflow started from
//! the page runs on this thread too, with the page as one more observer, and writes a run
//! folder as the command line does.
//!
//! The worker is generic over the rig's devices, so a rig of any device types (the simulator,
//! a replayed recording, real drivers) plugs in unchanged; only [`Profile`] says what the
//! server cannot read from the devices.
//!
//! The stop never waits for this thread: the server trips the rig's latch itself, so a run
//! ends within one frame (its own `Run::grab` sees the latch) and a queued move is refused;
//! [`WorkerCmd::StopNow`] then stops a manual move at once.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use mm_core::{
    Affine2, Clock, Frame, LabelImage, PixelFormat, Point2, Point3, Px, RealClock, Um, Vector2, Vector3,
};
use mm_rig::{Camera, Focus, Manipulator};
use mm_vision::segment::{segment, SegmentParams};
use mm_workflow::calibrate::{run_calibrate, CalibrateConfig};
use mm_workflow::dfts::{run_dfts, template_margin_px, DftsConfig, DftsPath, Vertices};
use mm_workflow::dissect::plan::{plan_cuts, CutGeometry};
use mm_workflow::dissect::{run_dissect, CellChoice, DissectConfig};
use mm_workflow::event::{Event, PlannedPath};
use mm_workflow::track::{run_track, TrackConfig};
use mm_workflow::{CancelToken, Delivery, FrameInterest, Observer, ObserverError, Rig, Run, Workflow};
use serde_json::{json, Value};

use super::hub::{CellInfo, ClientId, Hub, Mode, RunEntry};
use super::protocol::{encode_labels, ClientMsg, UiWorkflow};
use super::safety::{focus_concerns, move_concerns, MoveContext};
use crate::observers;
use crate::run_folder::{RunFolder, FAILED_FILE};
use crate::runner::{conclude, failure_reason, flag_error};

/// Speed of manual moves, µm/s (small steps: a 1 µm jog takes 50 ms).
pub const JOG_SPEED_UM_PER_S: f64 = 20.0;
/// A manual move's step may be at most this long on any axis, µm (larger moves are refused,
/// not confirmed: the page jogs in small explicit steps).
pub const MAX_JOG_UM: f64 = 500.0;
/// A confirmation request expires after this long, s.
const CONFIRM_TIMEOUT_S: f64 = 30.0;
/// The live view falls back to this rate when the camera does not say, frames/s.
const DEFAULT_FPS: f64 = 30.0;
/// After a failed grab, wait this long before the next, ms.
const GRAB_RETRY_MS: u64 = 200;
/// Well-separated cells at 40x are tens of µm; below this the planner's choice is noise.
const CLEARANCE_UM: f64 = 1.0;
/// The track workflow's default motion spans this share of the smaller side of the view,
/// and takes this long per size (as the command line's).
const TRACK_MOTION_SHARE_OF_VIEW: f64 = 0.3;
const TRACK_SECONDS_PER_SIZE: f64 = 2.0;

/// What the server cannot read from the devices.
#[derive(Clone, Debug)]
pub struct Profile {
    /// The section's thickness, µm (the simulator's; on a real rig the lab's microtome setting).
    pub section_thickness_um: Option<f64>,
    /// The tool starts in focus this far above the section, µm.
    pub plane_above_section_um: f64,
    /// Segment with the focal plane moved by this much, µm (mid-section on the simulator).
    pub segment_focus_offset_um: Option<f64>,
    /// The objective's magnification (for `calib.toml`).
    pub magnification: f64,
    /// Where run folders go.
    pub runs_dir: PathBuf,
    /// The workflows this rig can run.
    pub workflows: Vec<&'static str>,
}

/// What the server asks of the worker.
#[derive(Debug)]
pub enum WorkerCmd {
    /// A controlling client's command.
    Client {
        /// Who.
        client: ClientId,
        /// What.
        msg: ClientMsg,
    },
    /// The stop was pressed (the latch is already tripped): stop a manual move now.
    StopNow,
    /// The controlling client went away (closed, or no heartbeat).
    ControllerLost {
        /// Who.
        client: ClientId,
    },
    /// The server is shutting down.
    Shutdown,
}

/// A move waiting for its confirmation.
#[derive(Clone, Copy, Debug)]
enum PendingMove {
    Tool(Point3<Um>),
    /// The focus drive to this position, µm.
    Focus(f64),
}

#[derive(Debug)]
struct Pending {
    id: u64,
    client: ClientId,
    action: PendingMove,
    asked: mm_core::Timestamp,
}

/// The rig's thread.
pub struct Worker<C: Camera, M: Manipulator, F: Focus> {
    rig: Rig<C, M, F>,
    hub: Arc<Hub>,
    profile: Profile,
    rx: Receiver<WorkerCmd>,
    frame: Frame,
    clock: RealClock,
    labels: Option<LabelImage>,
    selected: BTreeSet<u32>,
    floor_z_um: Option<f64>,
    focus_floor_z_um: Option<f64>,
    pending: Option<Pending>,
    next_confirm: u64,
    drawn_path: Option<DftsPath>,
    manual_motion: bool,
    grab_failing: bool,
}

impl<C: Camera, M: Manipulator, F: Focus> std::fmt::Debug for Worker<C, M, F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Worker")
            .field("rig", &self.rig)
            .finish_non_exhaustive()
    }
}

fn blank() -> Frame {
    Frame::new(1, 1, PixelFormat::Gray8).unwrap_or_else(|_| unreachable!("a 1x1 frame is valid"))
}

fn duration_from_s(seconds: f64) -> Duration {
    Duration::from_nanos((seconds.max(0.0) * 1e9) as u64)
}

/// The page as an observer of a run: every event but the per-frame bookkeeping, and the newest
/// frame (best effort: it never slows the run).
struct WebObserver {
    hub: Arc<Hub>,
}

impl Observer for WebObserver {
    fn name(&self) -> String {
        "web page".into()
    }

    fn frames(&self) -> FrameInterest {
        FrameInterest::Newest
    }

    fn delivery(&self) -> Delivery {
        Delivery::BestEffort
    }

    fn on_event(&mut self, event: &Event) -> Result<(), ObserverError> {
        match event {
            Event::Frame(meta) => send_truth(&self.hub, meta.index),
            Event::Trace(_) | Event::Follower { .. } => {}
            other => self.hub.run_event(other),
        }
        Ok(())
    }

    fn on_frame(&mut self, frame: &Frame) -> Result<(), ObserverError> {
        self.hub.offer_frame(frame);
        Ok(())
    }
}

/// The simulator's true tip for frame `frame` (ground truth, labelled so on the page; during a
/// run it is read when the observer sees the frame, at most a frame late).
fn send_truth(hub: &Hub, frame: u64) {
    if let Some(t) = hub.truth().and_then(|t| t.last_frame_tip()) {
        hub.broadcast(&json!({
            "type": "truth",
            "frame": frame,
            "tip_px": [t.tip_px.x, t.tip_px.y],
            "in_view": t.in_view,
        }));
    }
}

/// The run folders under `dir`, newest first.
pub fn list_runs(dir: &Path) -> Vec<RunEntry> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut runs: Vec<RunEntry> = entries
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') {
                return None;
            }
            let path = e.path();
            Some(RunEntry {
                has_html: path.join("report.html").is_file(),
                failed: std::fs::read_to_string(path.join(FAILED_FILE))
                    .ok()
                    .map(|s| s.trim().to_owned()),
                name,
            })
        })
        .collect();
    runs.sort_by(|a, b| b.name.cmp(&a.name));
    runs
}

/// A folder name for a new run: `20261222-104301-dissect` (a suffix when taken).
fn run_folder_name(dir: &Path, workflow: &str) -> PathBuf {
    let stamp: String = mm_core::utc_now_iso8601()
        .chars()
        .filter(|c| c.is_ascii_digit() || *c == 'T')
        .map(|c| if c == 'T' { '-' } else { c })
        .collect();
    let base = format!("{stamp}-{workflow}");
    let mut path = dir.join(&base);
    let mut n = 2;
    while path.exists() {
        path = dir.join(format!("{base}-{n}"));
        n += 1;
    }
    path
}

/// A pixel of `label` near its middle (the mean position when it lies on the label, else the
/// label's middle pixel in scan order, which always does).
fn cell_infos(labels: &LabelImage) -> Vec<CellInfo> {
    let (w, h) = (labels.width(), labels.height());
    let max = labels.max_label() as usize;
    let mut sum = vec![(0.0f64, 0.0f64, 0usize); max + 1];
    for y in 0..h {
        for x in 0..w {
            let l = labels.get(x, y).unwrap_or(0) as usize;
            if l > 0 {
                let s = &mut sum[l];
                s.0 += f64::from(x);
                s.1 += f64::from(y);
                s.2 += 1;
            }
        }
    }
    let mut cells = Vec::new();
    for (label, &(sx, sy, n)) in sum.iter().enumerate().skip(1) {
        if n == 0 {
            continue;
        }
        let (mx, my) = (sx / n as f64, sy / n as f64);
        let on_label = labels.get(mx.round() as u32, my.round() as u32) == Some(label as u32);
        let centroid = if on_label {
            [mx.round(), my.round()]
        } else {
            let mut seen = 0;
            let mut at = [mx, my];
            'scan: for y in 0..h {
                for x in 0..w {
                    if labels.get(x, y) == Some(label as u32) {
                        seen += 1;
                        if seen > n / 2 {
                            at = [f64::from(x), f64::from(y)];
                            break 'scan;
                        }
                    }
                }
            }
            at
        };
        cells.push(CellInfo {
            label: label as u32,
            centroid_px: centroid,
            area_px: n,
        });
    }
    cells
}

/// `robot_from_image` of the page's calibration.
fn robot_from_image(rows: &[[f64; 3]; 2]) -> Affine2<Um, Px> {
    Affine2::new(
        [[rows[0][0], rows[0][1]], [rows[1][0], rows[1][1]]],
        Vector2::new(rows[0][2], rows[1][2]),
    )
}

impl<C: Camera, M: Manipulator, F: Focus> Worker<C, M, F> {
    /// A worker owning `rig`.
    pub fn new(rig: Rig<C, M, F>, hub: Arc<Hub>, profile: Profile, rx: Receiver<WorkerCmd>) -> Self {
        Self {
            rig,
            hub,
            profile,
            rx,
            frame: blank(),
            clock: RealClock::new(),
            labels: None,
            selected: BTreeSet::new(),
            floor_z_um: None,
            focus_floor_z_um: None,
            pending: None,
            next_confirm: 1,
            drawn_path: None,
            manual_motion: false,
            grab_failing: false,
        }
    }

    /// Sets the tool's floor (moves below it ask first).
    pub fn with_floor(mut self, floor_z_um: Option<f64>) -> Self {
        self.floor_z_um = floor_z_um;
        self
    }

    fn fps(&self) -> f64 {
        let fps = self.rig.camera().format().fps;
        if fps.is_finite() && fps > 0.0 {
            fps
        } else {
            DEFAULT_FPS
        }
    }

    /// The idle loop: commands as they come, a live frame at the camera's rate.
    pub fn run(mut self) {
        let interval = duration_from_s(1.0 / self.fps());
        let mut next = self.clock.now();
        self.hub.update(|s| s.runs = list_runs(&self.profile.runs_dir));
        loop {
            let now = self.clock.now();
            let wait = next.saturating_since(now);
            match self.rx.recv_timeout(wait) {
                Ok(cmd) => {
                    if !self.handle(cmd) {
                        break;
                    }
                    continue;
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            let now = self.clock.now();
            next = next.after(interval);
            if next.nanos < now.nanos {
                // Behind (a long command): start again from now rather than catch up.
                next = now.after(interval);
            }
            self.live_frame();
        }
        let _ = self.rig.stop_now();
    }

    fn live_frame(&mut self) {
        match self.rig.grab(&mut self.frame) {
            Ok(()) => {
                self.grab_failing = false;
                self.hub.offer_frame(&self.frame);
                let index = self.frame.info.index;
                send_truth(&self.hub, index);
                self.send_status(index);
            }
            Err(e) => {
                if !self.grab_failing {
                    self.hub.log("error", &format!("the camera: {e}"));
                }
                self.grab_failing = true;
                std::thread::sleep(Duration::from_millis(GRAB_RETRY_MS));
            }
        }
    }

    fn send_status(&mut self, frame: u64) {
        let focus_z = self.rig.focus_z().and_then(|r| r.ok());
        match self.rig.status() {
            Ok(s) => {
                if !s.moving {
                    self.manual_motion = false;
                }
                self.hub.set_moving(s.moving);
                self.hub.broadcast(&json!({
                    "type": "status",
                    "frame": frame,
                    "position_um": [s.position.x, s.position.y, s.position.z],
                    "moving": s.moving,
                    "fault": s.fault.map(|f| format!("{f:?}")),
                    "focus_z_um": focus_z,
                }));
            }
            Err(e) => self.hub.broadcast(&json!({
                "type": "status", "frame": frame, "error": e.to_string(), "focus_z_um": focus_z,
            })),
        }
    }

    /// One command; false to end the loop.
    fn handle(&mut self, cmd: WorkerCmd) -> bool {
        match cmd {
            WorkerCmd::Shutdown => return false,
            WorkerCmd::StopNow => {
                self.pending = None;
                self.manual_motion = false;
                if let Err(e) = self.rig.stop_now() {
                    self.hub
                        .log("error", &format!("the Stop did not reach the manipulator: {e}"));
                }
            }
            WorkerCmd::ControllerLost { client } => {
                if self.manual_motion {
                    self.hub.safety().stop(&format!(
                        "the controlling page (client {client}) went away during a manual move"
                    ));
                    self.manual_motion = false;
                    let _ = self.rig.stop_now();
                    self.hub.log(
                        "warning",
                        &format!(
                            "client {client} went away during a manual move: motion stopped and latched"
                        ),
                    );
                    self.hub.publish_state();
                }
            }
            WorkerCmd::Client { client, msg } => {
                if let Err(e) = self.client_command(client, msg) {
                    self.hub.error_to(client, &format!("{e:#}"));
                }
            }
        }
        true
    }

    fn client_command(&mut self, client: ClientId, msg: ClientMsg) -> Result<()> {
        match msg {
            ClientMsg::Jog { dx_um, dy_um, dz_um } => {
                let delta = [dx_um, dy_um, dz_um];
                if delta.iter().any(|d| !d.is_finite() || d.abs() > MAX_JOG_UM) {
                    bail!("a jog step must be a number of µm within ±{MAX_JOG_UM}: {delta:?}");
                }
                let from = self.tool_position()?;
                let target = Point3::new(from.x + dx_um, from.y + dy_um, from.z + dz_um);
                self.request_move(client, target)
            }
            ClientMsg::MoveTipTo { x_px, y_px } => {
                if !(x_px.is_finite() && y_px.is_finite()) {
                    bail!("the target must be a point in the image: ({x_px}, {y_px})");
                }
                let Some(cal) = self.hub.snapshot().calibration else {
                    bail!("moving the tip to a point needs a calibration: run calibrate first");
                };
                let xy = robot_from_image(&cal.robot_from_image) * Point2::<Px>::new(x_px, y_px);
                let from = self.tool_position()?;
                self.request_move(client, Point3::new(xy.x, xy.y, from.z))
            }
            ClientMsg::Focus { dz_um } => {
                if !dz_um.is_finite() || dz_um.abs() > MAX_JOG_UM {
                    bail!("a focus step must be a number of µm within ±{MAX_JOG_UM}: {dz_um}");
                }
                self.hub.safety().check_motion().map_err(anyhow::Error::msg)?;
                let z = self.focus_position()?;
                let target = z + dz_um;
                let concerns = focus_concerns(target, self.focus_floor_z_um);
                if concerns.is_empty() {
                    return self.move_focus(target);
                }
                let id = self.ask(client, PendingMove::Focus(target));
                self.hub.send_to(
                    client,
                    &json!({
                        "type": "confirm",
                        "id": id,
                        "axis": "focus",
                        "reasons": concerns.iter().map(|c| c.sentence()).collect::<Vec<_>>(),
                        "concerns": concerns,
                        "from_um": [z],
                        "to_um": [target],
                        "from_px": null,
                        "to_px": null,
                    }),
                );
                Ok(())
            }
            ClientMsg::SetFocusFloor => {
                let z = self.focus_position()?;
                self.focus_floor_z_um = Some(z);
                self.hub.update(|s| s.focus_floor_z_um = Some(z));
                self.hub.log(
                    "info",
                    &format!("the focus floor is now {z:.1} µm (focus moves below ask first)"),
                );
                Ok(())
            }
            ClientMsg::SetFloor => {
                let z = self.tool_position()?.z;
                self.floor_z_um = Some(z);
                self.hub.update(|s| s.floor_z_um = Some(z));
                self.hub.log(
                    "info",
                    &format!("the tool's floor is now z {z:.1} µm (moves below ask first)"),
                );
                Ok(())
            }
            ClientMsg::Confirm { id } => {
                let Some(p) = self.pending.take() else {
                    bail!("nothing waits for a confirmation (it expired, or the stop cancelled it)");
                };
                let age_s = self.clock.now().saturating_since(p.asked).as_secs_f64();
                if p.id != id || p.client != client || age_s > CONFIRM_TIMEOUT_S {
                    bail!("that confirmation is out of date; ask for the move again");
                }
                match p.action {
                    PendingMove::Tool(target) => self.move_tool(target),
                    PendingMove::Focus(z) => {
                        self.hub.safety().check_motion().map_err(anyhow::Error::msg)?;
                        self.move_focus(z)
                    }
                }
            }
            ClientMsg::Segment => self.segment_section(),
            ClientMsg::ToggleCell { label, x_px, y_px } => {
                let Some(labels) = &self.labels else {
                    bail!("segment the section first");
                };
                let label = match (label, x_px, y_px) {
                    (Some(l), _, _) => l,
                    (None, Some(x), Some(y)) if x.is_finite() && y.is_finite() && x >= -0.5 && y >= -0.5 => {
                        labels.get(x.round() as u32, y.round() as u32).unwrap_or(0)
                    }
                    _ => bail!("toggle_cell needs a label or a point in the image"),
                };
                if label == 0 || label > labels.max_label() {
                    bail!("no cell there (label {label})");
                }
                if !self.selected.remove(&label) {
                    self.selected.insert(label);
                }
                self.preview();
                Ok(())
            }
            ClientMsg::ClearCells => {
                self.selected.clear();
                self.preview();
                Ok(())
            }
            ClientMsg::PlanPath { points_px } => {
                self.plan_path(&points_px);
                Ok(())
            }
            ClientMsg::Start { workflow, config } => self.start(client, workflow, config),
            // Handled by the server itself.
            ClientMsg::Ready
            | ClientMsg::Ping
            | ClientMsg::TakeControl
            | ClientMsg::Stop { .. }
            | ClientMsg::ResetStop { .. }
            | ClientMsg::Cancel => Ok(()),
        }
    }

    fn focus_position(&mut self) -> Result<f64> {
        match self.rig.focus_z() {
            Some(z) => z.map_err(|e| anyhow::anyhow!("the focus drive: {e}")),
            None => bail!("this rig has no focus drive"),
        }
    }

    fn move_focus(&mut self, z_um: f64) -> Result<()> {
        self.rig.move_focus(z_um).map_err(|e| anyhow::anyhow!("{e}"))
    }

    /// Keeps `action` waiting for the client's confirmation; its id.
    fn ask(&mut self, client: ClientId, action: PendingMove) -> u64 {
        let id = self.next_confirm;
        self.next_confirm += 1;
        self.pending = Some(Pending {
            id,
            client,
            action,
            asked: self.clock.now(),
        });
        id
    }

    fn tool_position(&mut self) -> Result<Point3<Um>> {
        self.rig
            .status()
            .map(|s| s.position)
            .map_err(|e| anyhow::anyhow!("the manipulator: {e}"))
    }

    /// A move of the tool to `target`: at once when nothing about it needs a confirmation,
    /// else a confirmation request with a preview (where the tool is and where it would go).
    fn request_move(&mut self, client: ClientId, target: Point3<Um>) -> Result<()> {
        self.hub.safety().check_motion().map_err(anyhow::Error::msg)?;
        let from = self.tool_position()?;
        let calibration = self.hub.snapshot().calibration;
        let image_from_robot = calibration
            .as_ref()
            .and_then(|c| robot_from_image(&c.robot_from_image).try_inverse().ok());
        let format = self.rig.camera().format();
        let context = MoveContext {
            tool_um: from,
            image_from_robot,
            view_px: (format.width, format.height),
            floor_z_um: self.floor_z_um,
        };
        let concerns = move_concerns(&context, target);
        if concerns.is_empty() {
            return self.move_tool(target);
        }
        let id = self.ask(client, PendingMove::Tool(target));
        let to_px = image_from_robot.map(|m| {
            let p = m * Point2::<Um>::new(target.x, target.y);
            [p.x, p.y]
        });
        let from_px = image_from_robot.map(|m| {
            let p = m * Point2::<Um>::new(from.x, from.y);
            [p.x, p.y]
        });
        self.hub.send_to(
            client,
            &json!({
                "type": "confirm",
                "id": id,
                "reasons": concerns.iter().map(|c| c.sentence()).collect::<Vec<_>>(),
                "concerns": concerns,
                "from_um": [from.x, from.y, from.z],
                "to_um": [target.x, target.y, target.z],
                "from_px": from_px,
                "to_px": to_px,
            }),
        );
        Ok(())
    }

    fn move_tool(&mut self, target: Point3<Um>) -> Result<()> {
        let from = self.tool_position()?;
        let delta = Vector3::<Um>::new(target.x - from.x, target.y - from.y, target.z - from.z);
        self.rig
            .jog(delta, JOG_SPEED_UM_PER_S)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        self.manual_motion = true;
        Ok(())
    }

    fn segment_section(&mut self) -> Result<()> {
        if !self.profile.workflows.contains(&"dissect") {
            bail!("this scene has no section to segment (dissect runs on the 40x tissue scene)");
        }
        self.hub.update(|s| {
            s.mode = Mode::Busy {
                task: "segmenting".into(),
            }
        });
        let result = self.segment_inner();
        self.hub.update(|s| s.mode = Mode::Idle);
        result
    }

    fn segment_inner(&mut self) -> Result<()> {
        // The section is sharp with the focal plane inside it; the live view's plane is above it.
        let focus = self.rig.focus_z().and_then(|r| r.ok());
        let offset = self
            .profile
            .segment_focus_offset_um
            .filter(|_| !self.rig.stop_latch().is_tripped());
        let moved = match (focus, offset) {
            (Some(z), Some(dz)) => self.rig.move_focus(z + dz).is_ok(),
            _ => false,
        };
        let grabbed = self.rig.grab(&mut self.frame);
        let section = self.frame.clone();
        if let (true, Some(z)) = (moved, focus) {
            let _ = self.rig.move_focus(z);
        }
        grabbed.map_err(|e| anyhow::anyhow!("the camera: {e}"))?;
        self.hub.offer_frame(&section);
        let labels = segment(&section, &SegmentParams::cells_40x())
            .map_err(|e| anyhow::anyhow!("segmenting the frame: {e}"))?
            .relabelled_sequential();
        let cells = cell_infos(&labels);
        let message =
            axum::body::Bytes::from(encode_labels(labels.width(), labels.height(), labels.as_slice()));
        self.hub.set_labels(Some(message.clone()));
        self.hub.binary_to_all(message);
        self.hub
            .log("info", &format!("segmented the section: {} cells", cells.len()));
        self.labels = Some(labels);
        self.selected.clear();
        self.hub.update(|s| s.cells = cells);
        self.preview();
        Ok(())
    }

    /// The selected cells' paths as the planner would cut them, or why not.
    fn preview(&mut self) {
        let selected: Vec<u32> = self.selected.iter().copied().collect();
        let (paths, refused) = match (&self.labels, selected.is_empty()) {
            (Some(labels), false) => {
                let snapshot = self.hub.snapshot();
                let nominal = self.rig.info().um_per_px.unwrap_or(1.0);
                // The calibration's own pixel size when there is one (the run plans with it).
                let um_per_px = snapshot
                    .calibration
                    .as_ref()
                    .map(|c| {
                        let m = robot_from_image(&c.robot_from_image).matrix;
                        (m[0][0] * m[1][1] - m[0][1] * m[1][0]).abs().sqrt()
                    })
                    .filter(|u| u.is_finite() && *u > 0.0)
                    .unwrap_or(nominal);
                let thickness = self.profile.section_thickness_um.unwrap_or(5.0);
                let depth = DissectConfig {
                    section_thickness_um: thickness,
                    ..DissectConfig::default()
                }
                .depth();
                let geometry = CutGeometry {
                    um_per_px,
                    depth_um: depth,
                    clearance_um: CLEARANCE_UM,
                    elevation_deg: self.rig.info().tool_elevation_deg.unwrap_or(35.0),
                };
                match plan_cuts(
                    labels,
                    selected.clone(),
                    selected.len(),
                    false,
                    &geometry,
                    None,
                    None,
                ) {
                    Ok(p) => (
                        p.plan
                            .cuts
                            .iter()
                            .map(|c| PlannedPath {
                                cell: c.cell,
                                points_px: c.points.clone(),
                            })
                            .collect(),
                        p.plan
                            .refused
                            .iter()
                            .map(|r| (r.cell, r.reason.to_string()))
                            .collect(),
                    ),
                    Err(e) => (
                        Vec::new(),
                        selected.iter().map(|c| (*c, e.message.clone())).collect(),
                    ),
                }
            }
            _ => (Vec::new(), Vec::new()),
        };
        self.hub.update(|s| {
            s.selected = selected;
            s.preview_paths = paths;
            s.preview_refused = refused;
        });
    }

    fn plan_path(&mut self, points: &[[f64; 2]]) {
        let format = self.rig.camera().format();
        let result = if points.iter().flatten().any(|v| !v.is_finite()) {
            Err("every vertex must be a point in the image".to_owned())
        } else {
            let px: Vec<Point2<Px>> = points.iter().map(|p| Point2::new(p[0], p[1])).collect();
            DftsPath::new("drawn in the browser", Vertices::Px(px.clone()))
                .and_then(|path| {
                    path.check_in_view(&px, format.width, format.height, template_margin_px())?;
                    Ok(path)
                })
                .map_err(|e| e.reason)
        };
        match result {
            Ok(path) => {
                self.drawn_path = Some(path);
                let points = points.to_vec();
                self.hub.update(|s| {
                    s.drawn_path = Some(points);
                    s.drawn_path_error = None;
                });
            }
            Err(reason) => {
                self.drawn_path = None;
                self.hub.update(|s| {
                    s.drawn_path = None;
                    s.drawn_path_error = Some(reason);
                });
            }
        }
    }

    fn start(&mut self, client: ClientId, workflow: UiWorkflow, config: Value) -> Result<()> {
        self.hub.safety().check_motion().map_err(anyhow::Error::msg)?;
        let name = match workflow {
            UiWorkflow::Calibrate => "calibrate",
            UiWorkflow::Track => "track",
            UiWorkflow::Dissect => "dissect",
            UiWorkflow::Dfts => "dfts",
        };
        if !self.profile.workflows.contains(&name) {
            bail!(
                "{name} does not run on this rig (it runs: {})",
                self.profile.workflows.join(", ")
            );
        }
        let config = if config.is_null() { json!({}) } else { config };
        let job = self
            .prepare(workflow, config)
            .with_context(|| format!("the {name} settings"))?;
        self.pending = None;
        let folder = RunFolder::create(&run_folder_name(&self.profile.runs_dir, name), false, &[])?;
        let cancel = CancelToken::new();
        self.hub.set_cancel(Some(cancel.clone()));
        self.hub.update(|s| {
            s.mode = Mode::Running {
                workflow: name.into(),
            };
            if workflow == UiWorkflow::Dissect {
                s.run_paths.clear();
                s.cell_states.clear();
            }
        });
        self.hub.log(
            "info",
            &format!(
                "client {client} started {name}; run folder {}",
                folder.target().display()
            ),
        );
        let result = self.run_job(job, folder, cancel);
        self.hub.set_cancel(None);
        let runs = list_runs(&self.profile.runs_dir);
        self.hub.update(|s| {
            s.mode = Mode::Idle;
            s.phase = None;
            s.runs = runs;
        });
        match result {
            Ok(path) => self
                .hub
                .log("info", &format!("{name} finished: {}", path.display())),
            Err(e) => self.hub.log("warning", &format!("{name}: {e:#}")),
        }
        Ok(())
    }

    /// The workflow's config from the page's settings and what the server owns.
    fn prepare(&self, workflow: UiWorkflow, config: Value) -> Result<Job> {
        Ok(match workflow {
            UiWorkflow::Calibrate => {
                let c: CalibrateConfig = serde_json::from_value(config)?;
                c.validate().map_err(flag_error)?;
                Job::Calibrate(c)
            }
            UiWorkflow::Track => {
                let mut config = config;
                let format = self.rig.camera().format();
                // `"motion": "square"` names a motion; its size and speed as the command line's.
                if let Some(kind) = config.get("motion").and_then(Value::as_str).map(str::to_owned) {
                    let view_um =
                        self.rig.info().um_per_px.unwrap_or(1.0) * f64::from(format.width.min(format.height));
                    let size = TRACK_MOTION_SHARE_OF_VIEW * view_um;
                    config["motion"] = json!({
                        "kind": kind,
                        "size_um": size,
                        "speed_um_per_s": size / TRACK_SECONDS_PER_SIZE,
                        "grid_points": 4,
                        "settle_frames": 10,
                    });
                }
                let c: TrackConfig = serde_json::from_value(config)?;
                c.validate(false).map_err(flag_error)?;
                Job::Track(c)
            }
            UiWorkflow::Dissect => {
                let mut c: DissectConfig = serde_json::from_value(config)?;
                if let Some(t) = self.profile.section_thickness_um {
                    c.section_thickness_um = t;
                }
                c.plane_above_section_um = self.profile.plane_above_section_um;
                let masks = match (&self.labels, self.selected.is_empty()) {
                    (Some(labels), false) => {
                        c.cells = CellChoice::Labels(self.selected.iter().copied().collect());
                        c.max_cells = c.max_cells.max(self.selected.len());
                        Some(labels.clone())
                    }
                    _ => None,
                };
                c.validate(masks.is_some()).map_err(flag_error)?;
                Job::Dissect(c, masks)
            }
            UiWorkflow::Dfts => {
                let c: DftsConfig = serde_json::from_value(config)?;
                c.validate().map_err(flag_error)?;
                let Some(path) = self.drawn_path.clone() else {
                    bail!("draw a path first (click its points in DFTS path mode, or draw it freehand)");
                };
                Job::Dfts(c, path)
            }
        })
    }

    fn run_job(&mut self, job: Job, folder: RunFolder, cancel: CancelToken) -> Result<PathBuf> {
        let out = folder.path().to_path_buf();
        let magnification = self.profile.magnification;
        let mut observers = observers::standard(&out, false)?;
        observers.add(Box::new(WebObserver {
            hub: self.hub.clone(),
        }))?;
        let (ending, summary) = match job {
            Job::Calibrate(c) => {
                let mut run = Run::start(&mut self.rig, Workflow::Calibrate, observers, cancel);
                let report = run_calibrate(&mut run, &c).map_err(flag_error);
                let summary = run.close();
                let report = report?;
                crate::calibrate_cmd::write_outputs(&out, &report, magnification)?;
                (report.ending, summary)
            }
            Job::Track(c) => {
                let mut run = Run::start(&mut self.rig, Workflow::Track, observers, cancel);
                let report = run_track(&mut run, &c, None).map_err(flag_error);
                let summary = run.close();
                let report = report?;
                crate::track_cmd::write_outputs(&out, &report)?;
                (report.ending, summary)
            }
            Job::Dissect(c, masks) => {
                let mut run = Run::start(&mut self.rig, Workflow::Dissect, observers, cancel);
                let report = run_dissect(&mut run, &c, masks).map_err(flag_error);
                let summary = run.close();
                let report = report?;
                crate::dissect_cmd::write_outputs(&out, &report)?;
                (report.ending, summary)
            }
            Job::Dfts(c, path) => {
                let mut run = Run::start(&mut self.rig, Workflow::Dfts, observers, cancel);
                let report = run_dfts(&mut run, &c, &path).map_err(flag_error);
                let summary = run.close();
                let report = report?;
                crate::dfts::write_outputs(&out, &report)?;
                (report.ending, summary)
            }
        };
        conclude(folder, failure_reason(&ending, &summary))
    }
}

/// A workflow ready to run.
enum Job {
    Calibrate(CalibrateConfig),
    Track(TrackConfig),
    Dissect(DissectConfig, Option<LabelImage>),
    Dfts(DftsConfig, DftsPath),
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_cells_point_lies_on_the_cell_even_when_it_is_concave() {
        // An L-shaped cell 1 whose mean position falls outside it, and a square cell 2.
        let mut labels = LabelImage::zeros(20, 20).unwrap();
        for i in 0..15 {
            labels.set(2, i, 1);
            labels.set(i, 14, 1);
        }
        for y in 3..8 {
            for x in 10..15 {
                labels.set(x, y, 2);
            }
        }
        let cells = cell_infos(&labels);
        assert_eq!(cells.len(), 2);
        for c in &cells {
            let [x, y] = c.centroid_px;
            assert_eq!(labels.get(x as u32, y as u32), Some(c.label), "{c:?}");
        }
        assert_eq!(cells[1].centroid_px, [12.0, 5.0]);
        assert_eq!(cells[1].area_px, 25);
    }

    #[test]
    fn run_folders_are_listed_newest_first_without_work_folders() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "20261222-100000-calibrate",
            "20261222-110000-dissect",
            ".x.partial-1",
        ] {
            std::fs::create_dir(dir.path().join(name)).unwrap();
        }
        std::fs::write(dir.path().join("20261222-110000-dissect/report.html"), "<html>").unwrap();
        std::fs::write(
            dir.path().join("20261222-100000-calibrate").join(FAILED_FILE),
            "lost the tip\n",
        )
        .unwrap();
        let runs = list_runs(dir.path());
        assert_eq!(runs.len(), 2);
        assert_eq!(runs[0].name, "20261222-110000-dissect");
        assert!(runs[0].has_html);
        assert_eq!(runs[1].failed.as_deref(), Some("lost the tip"));
        let next = run_folder_name(dir.path(), "dissect");
        assert!(next.file_name().unwrap().to_string_lossy().ends_with("-dissect"));
    }
}

#[cfg(test)]
mod timing {
    #![allow(clippy::unwrap_used)]
    use mm_rig::script::{MotionKind, MotionPlan};
    use mm_sim::{Scene, SimConfig};
    use mm_workflow::sim::sim_rig;
    use mm_workflow::Observers;

    use super::*;
    use crate::serve::safety::Safety;

    /// CPU time of this thread so far, ns (Linux schedstat): robust to other load.
    fn thread_cpu_ns() -> u64 {
        std::fs::read_to_string("/proc/thread-self/schedstat")
            .ok()
            .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
            .unwrap_or(0)
    }

    /// The control loop's CPU time per frame of a 1280x1024 tissue track run, without and with
    /// the page watching (the web observer, a client counted as a viewer, the encoder running on
    /// its own thread). Run with `--ignored --nocapture`.
    #[test]
    #[ignore = "timing: cargo test -p micromanip --profile ci --lib control_loop_cost -- --ignored --nocapture"]
    fn control_loop_cost_of_the_page() {
        const FRAMES: u64 = 240;
        let config = TrackConfig {
            motion: Some(MotionPlan {
                kind: MotionKind::Square,
                size_um: 50.0,
                speed_um_per_s: 25.0,
                grid_points: 4,
                settle_frames: 10,
            }),
            frames: Some(FRAMES),
            ..TrackConfig::default()
        };
        let mut per_frame_ms = Vec::new();
        for watched in [false, true, false, true] {
            // The tip starts where `micromanip track` starts it (in focus above the section):
            // 10 µm out of focus the motion cue never finds it and nothing is measured.
            let mut sim_config = SimConfig::for_scene(Scene::Tissue);
            crate::sim_cmd::start_above_specimen(&mut sim_config, None, "test").unwrap();
            let (mut rig, sim) = sim_rig(sim_config, 7, "tissue", Vec::new()).unwrap();
            let hub = Hub::new(
                crate::serve::initial_snapshot_for_tests(),
                Safety::new(rig.stop_latch()),
                Some(sim.ground_truth()),
            );
            let mut observers = Observers::default();
            let encoder = watched.then(|| {
                let h = hub.clone();
                std::thread::spawn(move || h.encode_loop())
            });
            let joined = watched.then(|| hub.join());
            if watched {
                observers.add(Box::new(WebObserver { hub: hub.clone() })).unwrap();
            }
            let before = thread_cpu_ns();
            let mut run = Run::start(&mut rig, Workflow::Track, observers, CancelToken::new());
            let report = run_track(&mut run, &config, None).unwrap();
            assert_eq!(
                report.frames - report.frames_seeking,
                FRAMES,
                "the run did not track its frames: {:?}",
                report.ending
            );
            let cpu_ms = (thread_cpu_ns() - before) as f64 / 1e6 / report.frames as f64;
            run.close();
            hub.close();
            if let Some(e) = encoder {
                e.join().unwrap();
            }
            drop(joined);
            println!(
                "track run, {} frames, page {}: control loop {cpu_ms:.2} ms CPU a frame; frames encoded {}",
                report.frames,
                if watched { "watching" } else { "absent" },
                hub.stats().frames_encoded
            );
            per_frame_ms.push((watched, cpu_ms));
        }
        let mean = |w: bool| {
            let v: Vec<f64> = per_frame_ms
                .iter()
                .filter(|(x, _)| *x == w)
                .map(|(_, m)| *m)
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        println!(
            "the page adds {:.1} % to the control loop's CPU time a frame ({:.2} vs {:.2} ms)",
            100.0 * (mean(true) / mean(false) - 1.0),
            mean(true),
            mean(false)
        );
    }
}
