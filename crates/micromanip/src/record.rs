//! `--record` and `micromanip replay`: a run folder's `record/` holds every frame
//! (`frames/NNNNNN.png`, lossless) and every event of the run (`events.jsonl`: frames,
//! tip estimates, follower actions, commands, device status, phases); `replay` re-runs the
//! detection, tracking and Kalman filter on the recorded frames (`mm_workflow::replay`) and
//! reports where the estimates differ from the recorded ones. This is what to send when a run
//! on a real rig went wrong.
//!
//! A recording is large (a lossless PNG per frame: a few MB at 1280x1024 RGB); on the
//! simulator the run waits for the recorder, on a rig frames the recorder cannot keep up with
//! are dropped and counted.

use std::fs;
use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use mm_core::Frame;
use mm_rig::{Camera, ReplayCamera};
use mm_workflow::event::Event;
use mm_workflow::replay::replay;
use mm_workflow::{Abort, FrameInterest, Observer, ObserverError};
use serde::Serialize;

use crate::cli::ReplayArgs;
use crate::input::read_frame;
use crate::output::write_png;
use crate::run_folder::RunFolder;
use crate::runner::{conclude, write_json};

/// The recording's folder inside a run folder.
pub const RECORD_DIR: &str = "record";
const EVENTS_FILE: &str = "events.jsonl";
const FRAMES_DIR: &str = "frames";
/// The template image of a run that tracked with the template detector.
pub const TEMPLATE_FILE: &str = "template.png";

/// Records a run's frames and events into `record/`.
#[derive(Debug)]
pub struct Recorder {
    dir: PathBuf,
    events: BufWriter<fs::File>,
}

impl Recorder {
    /// A recorder writing into `run_folder/record`.
    pub fn create(run_folder: &Path) -> Result<Self> {
        let dir = run_folder.join(RECORD_DIR);
        fs::create_dir_all(dir.join(FRAMES_DIR))
            .with_context(|| format!("cannot create {}", dir.display()))?;
        let path = dir.join(EVENTS_FILE);
        let events = BufWriter::new(
            fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?,
        );
        Ok(Self { dir, events })
    }

    fn fail(&self, what: &str, e: impl std::fmt::Display) -> ObserverError {
        ObserverError::new(format!("cannot write {what} in {}: {e}", self.dir.display()))
    }
}

impl Observer for Recorder {
    fn name(&self) -> String {
        "the recorder".into()
    }

    fn frames(&self) -> FrameInterest {
        FrameInterest::Every
    }

    fn on_event(&mut self, event: &Event) -> Result<(), ObserverError> {
        serde_json::to_writer(&mut self.events, event).map_err(|e| self.fail(EVENTS_FILE, e))?;
        self.events
            .write_all(b"\n")
            .map_err(|e| self.fail(EVENTS_FILE, e))
    }

    fn on_frame(&mut self, frame: &Frame) -> Result<(), ObserverError> {
        let path = self
            .dir
            .join(FRAMES_DIR)
            .join(format!("{:06}.png", frame.info.index));
        write_png(frame, &path).map_err(|e| self.fail("a frame", e))
    }

    fn finish(&mut self) -> Result<(), ObserverError> {
        self.events.flush().map_err(|e| self.fail(EVENTS_FILE, e))
    }
}

/// A row of `replay.csv`.
#[derive(Serialize)]
struct Row {
    frame: u64,
    recorded_state: &'static str,
    replayed_state: &'static str,
    recorded_x_px: Option<f64>,
    recorded_y_px: Option<f64>,
    replayed_x_px: Option<f64>,
    replayed_y_px: Option<f64>,
    identical: bool,
}

fn state_name(s: mm_workflow::event::TipState) -> &'static str {
    match s {
        mm_workflow::event::TipState::Seeking => "seeking",
        mm_workflow::event::TipState::Tracking => "tracking",
        mm_workflow::event::TipState::Lost => "lost",
    }
}

/// Runs `replay`.
pub fn run(args: &ReplayArgs) -> Result<()> {
    let record = args.run.join(RECORD_DIR);
    let events_path = record.join(EVENTS_FILE);
    if !events_path.is_file() {
        bail!(
            "{} has no recording (run the workflow with --record): {}",
            args.run.display(),
            events_path.display()
        );
    }
    let file =
        fs::File::open(&events_path).with_context(|| format!("cannot read {}", events_path.display()))?;
    let mut events = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("cannot read {}", events_path.display()))?;
        let event: Event = serde_json::from_str(&line).with_context(|| {
            format!(
                "line {} is not an event of this build: {}",
                i + 1,
                events_path.display()
            )
        })?;
        events.push(event);
    }
    let template_path = record.join(TEMPLATE_FILE);
    let template = if template_path.is_file() {
        Some(read_frame(&template_path)?)
    } else {
        None
    };
    let mut camera = ReplayCamera::open(record.join(FRAMES_DIR))?;
    let folder = RunFolder::create(&args.out, args.overwrite, &[args.run.as_path()])?;
    let report = replay(
        events,
        |frame| {
            camera
                .grab(frame)
                .map_err(|e| Abort::device(mm_workflow::event::DeviceRole::Camera, &e))
        },
        template.as_ref(),
    )
    .map_err(|e| anyhow::anyhow!("{e}: {}", args.run.display()))?;
    let out = folder.path();
    write_json(out, "report.json", &report)?;
    let csv_path = out.join("replay.csv");
    let mut csv =
        csv::Writer::from_path(&csv_path).with_context(|| format!("cannot create {}", csv_path.display()))?;
    for (frame, recorded, replayed) in &report.rows {
        let tip = |e: &mm_workflow::event::TipEstimate| e.measured_px.or(e.filtered_px);
        csv.serialize(Row {
            frame: *frame,
            recorded_state: state_name(recorded.state),
            replayed_state: state_name(replayed.state),
            recorded_x_px: tip(recorded).map(|p| p.x),
            recorded_y_px: tip(recorded).map(|p| p.y),
            replayed_x_px: tip(replayed).map(|p| p.x),
            replayed_y_px: tip(replayed).map(|p| p.y),
            identical: recorded == replayed,
        })?;
    }
    csv.flush()?;
    let failure = (!report.is_identical()).then(|| {
        format!(
            "the replay differs from the recording on {} of {} frames (first at frame {}, at most {:.3} px)",
            report.compared - report.identical,
            report.compared,
            report.first_difference.unwrap_or_default(),
            report.max_distance_px
        )
    });
    let path = conclude(folder, failure)?;
    println!(
        "replayed {} frames: all {} tip estimates identical to the recording; wrote report.json, replay.csv to {}",
        report.frames,
        report.compared,
        path.display()
    );
    Ok(())
}
