//! `track`: find the tip, then track it frame by frame (NCC template + Kalman filter), and
//! measure the result against ground truth where there is some.
//!
//! The frames come from any camera: the simulator (the tool moving by a scripted motion), a
//! real camera (the tool moved by hand or by a motion plan), or a recording (no manipulator).
//! The run ends when the camera has no more frames, after the configured number, or on a stop.
//!
//! With the motion cue and a scripted motion, the tool first seeks as `calibrate` does
//! ([`Run::seek`]: a small square about where it is, until the detector has found the tip, then
//! back), so the scripted motion is tracked from its first frame whichever way it goes (even
//! `still`). A single-frame detector (geometric, template) needs no seek. Every tracking frame's
//! loop time (the follower and the scripted command, not the grab) is in the trace and, as a
//! distribution, in the report.

use mm_core::{Clock, Frame, Point2, Px, RealClock, Timestamp};
use mm_rig::script::{MotionPlan, MotionScript};
use mm_rig::{Camera, Focus, Manipulator, RigErrorKind};
use serde::{Deserialize, Serialize};

use crate::calibrate::field_of_view;
use crate::config::{positive, ConfigError};
use crate::event::{AbortCause, DeviceRole, Ending, Phase, ProgressUnit, TipState};
use crate::follow::{DetectorKind, FollowStep, FollowerSpec, TipFollower, ToolKind};
use crate::metrics::{accuracy, AccuracyMetrics, LoopTime};
use crate::moves::SEEK_SQUARE_SHARE_OF_VIEW;
use crate::run::{Abort, Run};
use crate::trace::{TraceRow, TrackRow};

/// Frames between progress events.
const PROGRESS_EVERY: u64 = 30;

/// `track`'s configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackConfig {
    /// How the tip is found to start tracking (motion-cue: the tool must move).
    pub detector: DetectorKind,
    /// The tool, for the geometric detector (default: the rig's).
    pub tool: Option<ToolKind>,
    /// The tool's motion while tracking, in the robot frame around where it starts (none:
    /// nothing is commanded, e.g. a recording or a tool moved by hand).
    pub motion: Option<MotionPlan>,
    /// Frames to track (none: until the camera has no more).
    pub frames: Option<u64>,
}

impl Default for TrackConfig {
    fn default() -> Self {
        Self {
            detector: DetectorKind::MotionCue,
            tool: None,
            motion: None,
            frames: None,
        }
    }
}

impl TrackConfig {
    /// Checks every key (`template_given`: the template detector's image comes with the run).
    pub fn validate(&self, template_given: bool) -> Result<(), ConfigError> {
        if let Some(m) = &self.motion {
            positive("motion.size_um", m.size_um)?;
            positive("motion.speed_um_per_s", m.speed_um_per_s)?;
        }
        if self.frames == Some(0) {
            return Err(ConfigError::new("frames", "must be at least 1"));
        }
        if self.detector == DetectorKind::Template && !template_given {
            return Err(ConfigError::new(
                "template",
                "the template detector needs a template image (its centre is the tip)",
            ));
        }
        Ok(())
    }
}

/// What `track` measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrackReport {
    /// Where the frames came from.
    pub source: String,
    /// The config run.
    pub config: TrackConfig,
    /// The detector.
    pub detector: &'static str,
    /// The frame the tracker started on.
    pub found_at_frame: Option<u64>,
    /// Frames processed, the seek's included.
    pub frames: u64,
    /// Frames before tracking: the seek's (the motion cue with a manipulator: the tool makes
    /// a small square until the tip is found, and goes back), or those before the detector
    /// found the tip.
    pub frames_seeking: u64,
    /// Frames the tracker had lost the tip.
    pub frames_lost: u64,
    /// Times the tracker restarted at a disagreeing detection.
    pub tracker_restarts: u64,
    /// Nominal pixel size, µm (NaN when unknown).
    pub um_per_px: f64,
    /// The tracker's measurements against ground truth (where there is some).
    pub measured: Option<AccuracyMetrics>,
    /// The Kalman estimates against ground truth.
    pub filtered: Option<AccuracyMetrics>,
    /// The tracking frames' loop time (trace column `loop_time_us`).
    pub loop_time: Option<LoopTime>,
    /// How the run ended.
    pub ending: Ending,
    /// What the figures mean.
    pub notes: &'static str,
}

const NOTES: &str = "errors against ground truth over the tracked frames; lost frames count as failures in the success rates; orthogonal: distance to the polyline of true tips; loop_time: wall-clock (monotonic) time per tracking frame of the vision and estimation (the follower: detector, darkening, NCC tracker, Kalman) and the control (the scripted command: status, next command, send), without the grab (the simulator's rendering)";

/// Whether an abort is the camera's normal end (a recording has no more frames).
fn is_end_of_stream(abort: &Abort) -> bool {
    matches!(
        abort.cause,
        AbortCause::DeviceFault {
            device: DeviceRole::Camera,
            fault: RigErrorKind::EndOfStream
        }
    )
}

/// Runs `track`; `template` is the template detector's image.
pub fn run_track<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &TrackConfig,
    template: Option<&Frame>,
) -> Result<TrackReport, ConfigError> {
    config.validate(template.is_some())?;
    let info = run.rig().info().clone();
    let mut report = TrackReport {
        source: info.source.clone(),
        config: config.clone(),
        detector: config.detector.name(),
        found_at_frame: None,
        frames: 0,
        frames_seeking: 0,
        frames_lost: 0,
        tracker_restarts: 0,
        um_per_px: info.um_per_px.unwrap_or(f64::NAN),
        measured: None,
        filtered: None,
        loop_time: None,
        ending: Ending::Completed,
        notes: NOTES,
    };
    let mut samples = Samples::default();
    let result = body(run, config, template, &mut report, &mut samples);
    report.ending = run.finish(result);
    report.tracker_restarts = run.follower().map_or(0, |f| f.restarts());
    report.loop_time = LoopTime::of(&samples.loop_times_us);
    if !samples.truth.is_empty() {
        let upp = report.um_per_px;
        report.measured = Some(accuracy(&samples.measured, &samples.truth, upp));
        report.filtered = Some(accuracy(&samples.filtered, &samples.truth, upp));
    }
    Ok(report)
}

/// Tracked frames with ground truth, and every tracking frame's loop time.
#[derive(Default)]
struct Samples {
    measured: Vec<Option<Point2<Px>>>,
    filtered: Vec<Option<Point2<Px>>>,
    truth: Vec<Point2<Px>>,
    loop_times_us: Vec<f64>,
}

/// Microseconds on `wall` since `since`.
fn elapsed_us(wall: &RealClock, since: Timestamp) -> f64 {
    wall.now().saturating_since(since).as_secs_f64() * 1e6
}

fn body<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    config: &TrackConfig,
    template: Option<&Frame>,
    report: &mut TrackReport,
    samples: &mut Samples,
) -> Result<(), Abort> {
    let info = run.rig().info().clone();
    run.start_follower(
        FollowerSpec {
            detector: config.detector,
            tool: config.tool.unwrap_or(info.tool),
            um_per_px: info.um_per_px,
            keep_first_template: false,
        },
        template,
    )?;
    let fps = 1.0 / run.frame_interval_s();
    let moving = config.motion.is_some() && info.has_manipulator;
    if moving && config.detector == DetectorKind::MotionCue {
        // The motion cue needs the tool to move: as `calibrate` does, a small square about
        // where the tool is until the detector has found the tip, then back (`Run::seek`).
        let (view_um, _) = field_of_view(run)?;
        let view_min_um = view_um.width_um.min(view_um.height_um);
        run.speed_um_per_s = view_min_um / 2.0;
        let start = run.position()?;
        run.set_phase(Phase::Seek);
        run.seek(start, SEEK_SQUARE_SHARE_OF_VIEW * view_min_um)?;
        report.frames_seeking = run.frames();
        report.found_at_frame = run.follower().and_then(TipFollower::started_at_frame);
        run.info(format!(
            "{} found the tip at frame {} while seeking; tracking from frame {}",
            report.detector,
            report.found_at_frame.unwrap_or(run.frame.info.index),
            run.frame.info.index + 1
        ));
    }
    let mut script = match &config.motion {
        Some(plan) if moving => Some(MotionScript::new(*plan, run.position()?)),
        _ => None,
    };
    run.set_phase(Phase::Tracking);
    let wall = RealClock::new();
    let mut index = 0u64;
    loop {
        if config.frames.is_some_and(|n| index >= n) {
            break;
        }
        // The loop time: the control (the scripted command) and, after the grab, the vision
        // and estimation (the follower), on the wall clock.
        let control_started = wall.now();
        if let Some(s) = script.as_mut() {
            let status = run.status()?;
            if let Some(command) = s.next(index, fps, &status) {
                run.send(command)?;
            }
        }
        let control_us = elapsed_us(&wall, control_started);
        match run.grab() {
            Ok(()) => {}
            Err(e) if is_end_of_stream(&e) => break,
            Err(e) => return Err(e),
        }
        let vision_started = wall.now();
        let step = run.follow_latest()?;
        let loop_time_us = control_us + elapsed_us(&wall, vision_started);
        samples.loop_times_us.push(loop_time_us);
        let frame = run.frame.info.index;
        let truth = run.true_tip().map(|t| t.image_px);
        let mut row = TrackRow {
            frame,
            time_s: run.frame.info.timestamp.as_secs_f64(),
            x_px: None,
            y_px: None,
            score: None,
            state: TipState::Seeking,
            filtered_x_px: None,
            filtered_y_px: None,
            true_x_px: truth.map(|t| t.x),
            true_y_px: truth.map(|t| t.y),
            loop_time_us,
        };
        match step {
            FollowStep::Seeking => {
                report.frames_seeking += 1;
                if report.found_at_frame.is_none() && run.follower().is_some_and(|f| f.is_tracking()) {
                    report.found_at_frame = Some(frame);
                    run.info(format!(
                        "frame {frame}: {} found the tip, tracking",
                        report.detector
                    ));
                }
            }
            FollowStep::Tracked(u) => {
                row.state = match u.state {
                    mm_vision::tracker::TrackState::Tracking => TipState::Tracking,
                    mm_vision::tracker::TrackState::Lost => {
                        report.frames_lost += 1;
                        TipState::Lost
                    }
                };
                row.x_px = u.measured.map(|m| m.x);
                row.y_px = u.measured.map(|m| m.y);
                row.score = Some(u.score);
                row.filtered_x_px = Some(u.filtered.x);
                row.filtered_y_px = Some(u.filtered.y);
                if let Some(t) = truth {
                    samples.measured.push(u.measured);
                    samples.filtered.push(Some(u.filtered));
                    samples.truth.push(t);
                }
            }
        }
        run.emit(crate::event::Event::Trace(TraceRow::Track(row)));
        index += 1;
        report.frames = run.frames();
        if index.is_multiple_of(PROGRESS_EVERY) {
            run.progress(index, config.frames.unwrap_or(index), ProgressUnit::Frames);
        }
    }
    if run.follower().is_none_or(|f| !f.is_tracking()) {
        return Err(Abort::lost_tip(format!(
            "the {} detector never found the tip in {index} frames of {}",
            report.detector, report.source
        )));
    }
    if script.is_some() {
        run.send(mm_rig::Command::Stop)?;
    }
    Ok(())
}
