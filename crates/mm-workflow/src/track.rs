//! `track`: find the tip, then track it frame by frame (NCC template + Kalman filter), and
//! measure the result against ground truth where there is some.
//!
//! The frames come from any camera: the simulator (the tool moving by a scripted motion), a
//! real camera (the tool moved by hand or by a motion plan), or a recording (no manipulator).
//! The run ends when the camera has no more frames, after the configured number, or on a stop.

use mm_core::{Frame, Point2, Px};
use mm_rig::script::{MotionPlan, MotionScript};
use mm_rig::{Camera, Focus, Manipulator, RigErrorKind};
use serde::{Deserialize, Serialize};

use crate::config::{positive, ConfigError};
use crate::event::{AbortCause, DeviceRole, Ending, Phase, ProgressUnit, TipState};
use crate::follow::{DetectorKind, FollowStep, FollowerSpec, ToolKind};
use crate::metrics::{accuracy, AccuracyMetrics};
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
    /// Frames processed.
    pub frames: u64,
    /// Frames before the tracker started.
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
    /// How the run ended.
    pub ending: Ending,
    /// What the figures mean.
    pub notes: &'static str,
}

const NOTES: &str = "errors against ground truth over the tracked frames; lost frames count as failures in the success rates; orthogonal: distance to the polyline of true tips";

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
        ending: Ending::Completed,
        notes: NOTES,
    };
    let mut samples = Samples::default();
    let result = body(run, config, template, &mut report, &mut samples);
    report.ending = run.finish(result);
    report.tracker_restarts = run.follower().map_or(0, |f| f.restarts());
    if !samples.truth.is_empty() {
        let upp = report.um_per_px;
        report.measured = Some(accuracy(&samples.measured, &samples.truth, upp));
        report.filtered = Some(accuracy(&samples.filtered, &samples.truth, upp));
    }
    Ok(report)
}

/// Tracked frames with ground truth.
#[derive(Default)]
struct Samples {
    measured: Vec<Option<Point2<Px>>>,
    filtered: Vec<Option<Point2<Px>>>,
    truth: Vec<Point2<Px>>,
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
    let mut script = match &config.motion {
        Some(plan) if info.has_manipulator => Some(MotionScript::new(*plan, run.position()?)),
        _ => None,
    };
    run.set_phase(Phase::Tracking);
    let mut index = 0u64;
    loop {
        if config.frames.is_some_and(|n| index >= n) {
            break;
        }
        if let Some(s) = script.as_mut() {
            let status = run.status()?;
            if let Some(command) = s.next(index, fps, &status) {
                run.send(command)?;
            }
        }
        match run.grab() {
            Ok(()) => {}
            Err(e) if is_end_of_stream(&e) => break,
            Err(e) => return Err(e),
        }
        let step = run.follow_latest()?;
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
        report.frames = index;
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
