//! Replaying a recorded run offline: the recorded frames go through a follower built as the
//! run built its own, with every follower action the run took (restarts, background passes)
//! at the same place in the stream, and each tip estimate is compared with the recorded one.
//! On the same build the two are identical; a difference says where the vision behaves
//! otherwise than it did on the rig (a user sends the recording when a run failed there).

use mm_core::{Frame, Point2, Px, Timestamp};
use serde::Serialize;

use crate::event::{Event, FollowerAction, TipEstimate, TipState};
use crate::follow::{FollowStep, TipFollower};
use crate::run::Abort;

/// Differences kept in the report (the count covers all).
const MAX_LISTED: usize = 200;

/// One frame where the replayed estimate differs from the recorded one.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Difference {
    /// The frame.
    pub frame: u64,
    /// What the run recorded.
    pub recorded: TipEstimate,
    /// What the replay found.
    pub replayed: TipEstimate,
    /// Distance between the two tips (measured, else filtered), px, when both have one.
    pub distance_px: Option<f64>,
}

/// What a replay found.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReplayReport {
    /// Frames in the recording.
    pub frames: u64,
    /// Tip estimates compared.
    pub compared: u64,
    /// Of those, bit for bit the same.
    pub identical: u64,
    /// The largest distance between a recorded and a replayed tip, px.
    pub max_distance_px: f64,
    /// The first frame that differs.
    pub first_difference: Option<u64>,
    /// The differences (the first ones, up to a few hundred).
    pub differences: Vec<Difference>,
    /// Per compared frame: (frame, recorded tip, replayed tip), for a trace.
    #[serde(skip)]
    pub rows: Vec<(u64, TipEstimate, TipEstimate)>,
}

impl ReplayReport {
    /// Whether every estimate was reproduced exactly.
    pub fn is_identical(&self) -> bool {
        self.compared == self.identical
    }
}

fn estimate_of(step: FollowStep, frame: u64, recorded: &TipEstimate) -> TipEstimate {
    match step {
        FollowStep::Seeking => TipEstimate {
            frame,
            state: TipState::Seeking,
            measured_px: None,
            filtered_px: None,
            robot_um: None,
            score: None,
        },
        FollowStep::Tracked(u) => TipEstimate {
            frame,
            state: match u.state {
                mm_vision::tracker::TrackState::Tracking => TipState::Tracking,
                mm_vision::tracker::TrackState::Lost => TipState::Lost,
            },
            measured_px: u.measured,
            filtered_px: Some(u.filtered),
            // The calibration is the run's, not the vision's: carried over for the comparison.
            robot_um: recorded.robot_um,
            score: Some(u.score),
        },
    }
}

fn tip(e: &TipEstimate) -> Option<Point2<Px>> {
    e.measured_px.or(e.filtered_px)
}

/// Replays `events` (a run's, in order) over its recorded frames: `next_frame` fills the
/// frame of each recorded `Frame` event in turn; `template` is the template detector's image
/// when the run used one.
pub fn replay(
    events: impl IntoIterator<Item = Event>,
    mut next_frame: impl FnMut(&mut Frame) -> Result<(), Abort>,
    template: Option<&Frame>,
) -> Result<ReplayReport, Abort> {
    let mut follower: Option<TipFollower> = None;
    let mut frame = Frame::new(1, 1, mm_core::PixelFormat::Gray8)?;
    let mut have_frame = false;
    let mut report = ReplayReport::default();
    for event in events {
        match event {
            Event::Frame(meta) => {
                next_frame(&mut frame).map_err(|e| e.context(format!("recorded frame {}", meta.index)))?;
                if (frame.width(), frame.height()) != (meta.width, meta.height) {
                    return Err(Abort::failed(format!(
                        "recorded frame {} is {}x{} but the run saw {}x{}",
                        meta.index,
                        frame.width(),
                        frame.height(),
                        meta.width,
                        meta.height
                    )));
                }
                frame.info.index = meta.index;
                frame.info.timestamp = Timestamp::from_nanos(meta.timestamp_ns);
                report.frames += 1;
                have_frame = true;
            }
            Event::Follower { action, .. } => match action {
                FollowerAction::Start { spec } => follower = Some(spec.build(template)?),
                FollowerAction::RestartAt { at, time_s, .. } => {
                    if let Some(f) = follower.as_mut() {
                        f.restart_at(at, Timestamp::try_from_secs(time_s)?);
                    }
                }
                FollowerAction::RelearnBackground => {
                    if let Some(f) = follower.as_mut() {
                        f.relearn_background()?;
                    }
                }
                FollowerAction::RestoreBackground { at, time_s } => {
                    if let Some(f) = follower.as_mut() {
                        f.restore_background(at, Timestamp::try_from_secs(time_s)?);
                    }
                }
                FollowerAction::Reset => {
                    if let Some(f) = follower.as_mut() {
                        f.reset();
                    }
                }
            },
            Event::Tip(recorded) => {
                let (Some(f), true) = (follower.as_mut(), have_frame) else {
                    return Err(Abort::failed(format!(
                        "the recording has a tip estimate for frame {} before a follower or a frame",
                        recorded.frame
                    )));
                };
                let replayed = estimate_of(f.observe(&frame)?, recorded.frame, &recorded);
                report.compared += 1;
                if replayed == recorded {
                    report.identical += 1;
                } else {
                    let distance_px = tip(&recorded).zip(tip(&replayed)).map(|(a, b)| a.distance(&b));
                    if let Some(d) = distance_px {
                        report.max_distance_px = report.max_distance_px.max(d);
                    }
                    report.first_difference.get_or_insert(recorded.frame);
                    if report.differences.len() < MAX_LISTED {
                        report.differences.push(Difference {
                            frame: recorded.frame,
                            recorded,
                            replayed,
                            distance_px,
                        });
                    }
                }
                report.rows.push((recorded.frame, recorded, replayed));
            }
            _ => {}
        }
    }
    Ok(report)
}
