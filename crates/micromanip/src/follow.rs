//! Following the tool tip frame by frame: a detector finds it, the tracker keeps it.
//!
//! The shared front end of the workflows that need the tip in every frame (`calibrate`, and
//! the same steps as `track`): until the detector reports the tip (the motion cue needs the
//! tool to move), each frame is "seeking"; from then on the NCC tracker steps, and where the
//! detector is independent of the tracker (motion cue, geometric) its detections anchor the
//! tracker's offset to the tip.

use anyhow::{Context, Result};
use mm_core::{Frame, ImageView};
use mm_vision::detect::TipDetector;
use mm_vision::tracker::{TrackUpdate, Tracker, TrackerParams};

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
}

impl std::fmt::Debug for TipFollower {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TipFollower")
            .field("detector", &self.detector.name())
            .field("tracking", &self.tracker.is_some())
            .field("anchoring", &self.anchoring)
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
        }
    }

    /// The detector's name.
    pub fn detector_name(&self) -> &'static str {
        self.detector.name()
    }

    /// Whether the tracker has started.
    pub fn is_tracking(&self) -> bool {
        self.tracker.is_some()
    }

    /// Takes the next frame.
    pub fn observe(&mut self, frame: &Frame) -> Result<FollowStep> {
        let time = frame.info.timestamp;
        frame.luma8_into(&mut self.luma);
        let view = ImageView::from_slice(&self.luma, frame.width(), frame.height(), 1)?;
        match self.tracker.as_mut() {
            None => {
                if let Some(d) = self.detector.detect(frame)? {
                    let tracker = Tracker::start(view, time, d.position, self.params).with_context(|| {
                        format!(
                            "starting the tracker at ({:.1}, {:.1}) px, frame {}",
                            d.position.x, d.position.y, frame.info.index
                        )
                    })?;
                    self.tracker = Some(tracker);
                }
                Ok(FollowStep::Seeking)
            }
            Some(tracker) => {
                let update = tracker.step(view, time)?;
                if self.anchoring {
                    if let Some(d) = self.detector.detect(frame)? {
                        tracker.anchor_to(d.position)?;
                    }
                }
                Ok(FollowStep::Tracked(update))
            }
        }
    }
}
