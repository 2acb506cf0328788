//! Following the tool tip frame by frame: a detector finds it, the tracker keeps it.
//!
//! The shared front end of the workflows that need the tip in every frame (`calibrate`, and
//! the same steps as `track`): until the detector reports the tip (the motion cue needs the
//! tool to move), each frame is "seeking"; from then on the NCC tracker steps, and where the
//! detector is independent of the tracker (motion cue, geometric) its detections anchor the
//! tracker's offset to the tip.
//!
//! At high magnification over a textured specimen (40x H&E tissue) the template would hold more
//! tissue than needle, so there the tracker runs on the background-suppressed darkening image
//! ([`Darkening`]) instead of the frame, and it restarts at the detection when two detections
//! in a row disagree with it by more than [`RESTART_DISAGREEMENT_PX`] (the tissue tests in
//! `mm-vision/tests/tracking_tissue.rs` measure this pipeline).

use anyhow::{Context, Result};
use mm_core::{Frame, ImageView, Point2, Px, Timestamp};
use mm_vision::background::{Darkening, DarkeningParams};
use mm_vision::detect::TipDetector;
use mm_vision::motion_cue::HIGH_MAGNIFICATION_MAX_UM_PER_PX;
use mm_vision::tracker::{TrackUpdate, Tracker, TrackerParams};

/// A detection farther than this from the tracked tip counts as a disagreement (px).
pub const RESTART_DISAGREEMENT_PX: f64 = 1.5;
/// Consecutive disagreements that restart the tracker at the detection.
const RESTART_AFTER: u32 = 2;

/// What one frame gave.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FollowStep {
    /// The detector has not found the tip yet.
    Seeking,
    /// The tracker's result for this frame (it may be `Lost`).
    Tracked(TrackUpdate),
}

/// Detector + tracker; keeps its buffers, so a frame does not allocate once tracking.
pub struct TipFollower {
    detector: Box<dyn TipDetector>,
    tracker: Option<Tracker>,
    params: TrackerParams,
    anchoring: bool,
    luma: Vec<u8>,
    /// Track on the darkening image rather than the frame (high magnification).
    darkening: Option<Darkening>,
    disagreements: u32,
    restarts: u64,
    /// Width and height of the latest frame in `luma`.
    latest_size: Option<(u32, u32)>,
}

impl std::fmt::Debug for TipFollower {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TipFollower")
            .field("detector", &self.detector.name())
            .field("tracking", &self.tracker.is_some())
            .field("anchoring", &self.anchoring)
            .field("background_suppressed", &self.darkening.is_some())
            .finish()
    }
}

impl TipFollower {
    /// Follows with `detector`; anchors to it unless it is the template detector (whose
    /// detections are the tracker's own kind of measurement and add nothing).
    pub fn new(detector: Box<dyn TipDetector>, params: TrackerParams) -> Self {
        let anchoring = detector.name() != "template";
        Self {
            detector,
            tracker: None,
            params,
            anchoring,
            luma: Vec::new(),
            darkening: None,
            disagreements: 0,
            restarts: 0,
            latest_size: None,
        }
    }

    /// Tracks on the background-suppressed darkening image and restarts on disagreement (for
    /// high magnification over a textured specimen; a moving tool with a static specimen).
    pub fn with_background_suppression(mut self) -> Result<Self> {
        self.darkening = Some(Darkening::new(DarkeningParams::default())?);
        Ok(self)
    }

    /// Times the tracker was restarted (at a disagreeing detection or by [`Self::restart_at`]).
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// The detector's name.
    pub fn detector_name(&self) -> &'static str {
        self.detector.name()
    }

    /// What the tracker sees of the latest frame: the darkening image when background
    /// suppression is on (tool bright), else `None`.
    pub fn evidence(&self) -> Option<ImageView<'_, u8>> {
        self.darkening.as_ref().map(Darkening::darkening)
    }

    /// Restarts the tracker at `at` on the latest frame (a template cut there), when another
    /// sensor says where the tip is; false when no template can be cut there (flat image) or
    /// nothing has been observed yet, and the running tracker is kept.
    pub fn restart_at(&mut self, at: Point2<Px>, time: Timestamp) -> bool {
        let Some(tracker) = self.tracker.as_mut() else {
            return false;
        };
        let view = match self.darkening.as_ref() {
            Some(d) => d.darkening(),
            None => match self.latest_size {
                Some((w, h)) => match ImageView::from_slice(&self.luma, w, h, 1) {
                    Ok(v) => v,
                    Err(_) => return false,
                },
                None => return false,
            },
        };
        match Tracker::start(view, time, at, self.params) {
            Ok(restarted) => {
                *tracker = restarted;
                self.restarts += 1;
                true
            }
            Err(_) => false,
        }
    }

    /// Drops the tracker: the detector seeds a new one (after the tip was lost).
    pub fn reset(&mut self) {
        self.tracker = None;
        self.disagreements = 0;
    }

    /// Whether the tracker has started.
    pub fn is_tracking(&self) -> bool {
        self.tracker.is_some()
    }

    /// Takes the next frame.
    pub fn observe(&mut self, frame: &Frame) -> Result<FollowStep> {
        let time = frame.info.timestamp;
        frame.luma8_into(&mut self.luma);
        self.latest_size = Some((frame.width(), frame.height()));
        let grey = ImageView::from_slice(&self.luma, frame.width(), frame.height(), 1)?;
        let detection = match (&self.tracker, self.anchoring) {
            (None, _) | (Some(_), true) => self.detector.detect(frame)?.map(|d| d.position),
            (Some(_), false) => None,
        };
        let suppressing = self.darkening.is_some();
        let view = match self.darkening.as_mut() {
            Some(d) => d.push(&grey)?,
            None => grey,
        };
        let Some(tracker) = self.tracker.as_mut() else {
            if let Some(at) = detection {
                self.tracker = Some(start(view, time, at, self.params, frame.info.index)?);
            }
            return Ok(FollowStep::Seeking);
        };
        let update = tracker.step(view, time)?;
        if let Some(at) = detection {
            tracker.anchor_to(at)?;
            if suppressing {
                let disagrees = update
                    .measured
                    .is_none_or(|m| m.distance(&at) > RESTART_DISAGREEMENT_PX);
                self.disagreements = if disagrees { self.disagreements + 1 } else { 0 };
                if self.disagreements >= RESTART_AFTER {
                    self.disagreements = 0;
                    // A template that cannot be cut there (flat darkening) keeps the old one.
                    if let Ok(restarted) = Tracker::start(view, time, at, self.params) {
                        *tracker = restarted;
                        self.restarts += 1;
                    }
                }
            }
        }
        Ok(FollowStep::Tracked(update))
    }
}

/// The follower for a rig at `um_per_px` (when known): background suppression at high
/// magnification ([`HIGH_MAGNIFICATION_MAX_UM_PER_PX`]) unless the detector is the template.
pub fn follower_for(detector: Box<dyn TipDetector>, um_per_px: Option<f64>) -> Result<TipFollower> {
    let high_magnification = um_per_px.is_some_and(|u| u <= HIGH_MAGNIFICATION_MAX_UM_PER_PX);
    let template = detector.name() == "template";
    let follower = TipFollower::new(detector, TrackerParams::default());
    if high_magnification && !template {
        follower.with_background_suppression()
    } else {
        Ok(follower)
    }
}

fn start(
    view: ImageView<'_, u8>,
    time: Timestamp,
    at: Point2<Px>,
    params: TrackerParams,
    frame_index: u64,
) -> Result<Tracker> {
    Tracker::start(view, time, at, params).with_context(|| {
        format!(
            "starting the tracker at ({:.1}, {:.1}) px, frame {frame_index}",
            at.x, at.y
        )
    })
}
