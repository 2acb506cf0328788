//! Following the tool tip frame by frame: a detector finds it, the tracker keeps it.
//!
//! The shared front end of the workflows that need the tip in every frame (`calibrate`,
//! `track`, `dissect`, `dfts`): until the detector reports the tip (the motion cue needs the
//! tool to move), each frame is "seeking"; from then on the NCC tracker steps, and where the
//! detector is independent of the tracker (motion cue, geometric) its detections anchor the
//! tracker's offset to the tip.
//!
//! At high magnification over a textured specimen (40x H&E tissue) the template would hold more
//! tissue than needle, so there the tracker follows a steel needle on the background-suppressed
//! darkening image ([`Darkening`]) instead of the frame, and it restarts at the detection when two detections
//! in a row disagree with it by more than [`RESTART_DISAGREEMENT_PX`] (the tissue tests in
//! `mm-vision/tests/tracking_tissue.rs` measure this pipeline). For a cut, a second background
//! learnt at the cutting focus alone takes over between [`TipFollower::relearn_background`]
//! and [`TipFollower::restore_background`] (`cut_background` says why).

use mm_core::{Frame, ImageView, Point2, Px, Timestamp};
use mm_vision::background::{Darkening, DarkeningParams};
use mm_vision::detect::{MotionCueTipDetector, TemplateDetector, TipDetector};
use mm_vision::error::VisionError;
use mm_vision::geometric::{GeometricDetector, GeometricParams};
use mm_vision::motion_cue::{MotionCueConfig, HIGH_MAGNIFICATION_MAX_UM_PER_PX};
use mm_vision::tracker::{TrackUpdate, Tracker, TrackerParams};
use serde::{Deserialize, Serialize};

type Result<T> = std::result::Result<T, VisionError>;

/// How the tip is found before tracking starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DetectorKind {
    /// DFTS motion cue: frame difference and Harris corners while the tool moves.
    MotionCue,
    /// The whole tool segmented in one frame, its far end (works on glass pipettes too).
    Geometric,
    /// The best NCC match of a template whose centre is the tip.
    Template,
}

impl DetectorKind {
    /// The detector that finds this tool without being told: the motion cue for a steel
    /// needle (the tool must move), the geometric detector for a glass pipette (the motion
    /// cue's silhouette needs a tool darker than what it covers; a pipette near focus is a
    /// phase object, bright and dark).
    pub fn default_for(tool: ToolKind) -> Self {
        match tool {
            ToolKind::Steel => DetectorKind::MotionCue,
            ToolKind::Glass => DetectorKind::Geometric,
        }
    }

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            DetectorKind::MotionCue => "motion-cue",
            DetectorKind::Geometric => "geometric",
            DetectorKind::Template => "template",
        }
    }

    /// Builds the detector: `tool` tunes the geometric one, the pixel size (when known) picks
    /// the motion cue's preset, `template` is the template detector's image.
    pub fn build(
        self,
        tool: ToolKind,
        um_per_px: Option<f64>,
        template: Option<&Frame>,
    ) -> Result<Box<dyn TipDetector>> {
        Ok(match self {
            DetectorKind::Geometric => Box::new(GeometricDetector::new(tool.geometric_params())?),
            DetectorKind::MotionCue => {
                let cue = match um_per_px.filter(|u| u.is_finite() && *u > 0.0) {
                    Some(u) => MotionCueConfig::for_pixel_size(u)?,
                    None => MotionCueConfig::default(),
                };
                Box::new(MotionCueTipDetector::new(cue)?)
            }
            DetectorKind::Template => {
                // A config check names the missing template image first.
                let Some(t) = template else {
                    return Err(VisionError::EmptyTemplate);
                };
                let mut luma = Vec::new();
                t.luma8_into(&mut luma);
                let view = ImageView::from_slice(&luma, t.width(), t.height(), 1)?;
                Box::new(TemplateDetector::new(view, None)?)
            }
        })
    }
}

/// The tool the manipulator holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ToolKind {
    /// An opaque (steel or tungsten) needle: sharpest at focus.
    Steel,
    /// A transparent glass pipette: a phase object, faintest at focus.
    Glass,
}

impl ToolKind {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            ToolKind::Steel => "steel",
            ToolKind::Glass => "glass",
        }
    }

    /// The geometric detector's parameters for this tool.
    pub fn geometric_params(self) -> GeometricParams {
        match self {
            ToolKind::Steel => GeometricParams::default(),
            ToolKind::Glass => GeometricParams::glass_pipette(),
        }
    }
}

/// How a follower is built, so a replay builds the same one.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FollowerSpec {
    /// The detector that finds the tip (and anchors the tracker, unless it is the template).
    pub detector: DetectorKind,
    /// The tool.
    pub tool: ToolKind,
    /// The rig's pixel size, when known (picks presets and background suppression).
    pub um_per_px: Option<f64>,
    /// Keep the first template for good (its score then measures focus: DFTS depth
    /// compensation); otherwise the tracker refreshes it as it goes.
    pub keep_first_template: bool,
}

impl FollowerSpec {
    /// The follower: background suppression at high magnification
    /// ([`HIGH_MAGNIFICATION_MAX_UM_PER_PX`]) for a steel needle, unless the detector is the
    /// template. A glass pipette is tracked on the frame: it is no darker than what it covers
    /// (bright lumen, dark rim), so its darkening `1 − G/B` keeps only part of it; on the
    /// `pipette` scene (640x512, seeds 21–23) tracking on the frame gave 1.4–1.9 px mean error
    /// against 1.8–2.3 px on the darkening (`docs/tracking.md`).
    pub fn build(&self, template: Option<&Frame>) -> Result<TipFollower> {
        let detector = self.detector.build(self.tool, self.um_per_px, template)?;
        let defaults = TrackerParams::default();
        let params = if self.keep_first_template {
            TrackerParams {
                refresh_score: defaults.lost_score,
                ..defaults
            }
        } else {
            defaults
        };
        let high_magnification = self
            .um_per_px
            .is_some_and(|u| u <= HIGH_MAGNIFICATION_MAX_UM_PER_PX);
        let follower = TipFollower::new(detector, params);
        if high_magnification
            && self.tool == ToolKind::Steel
            && self.detector != DetectorKind::Template
            && !self.keep_first_template
        {
            follower.with_background_suppression()
        } else {
            Ok(follower)
        }
    }
}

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
    /// Track on the darkening image rather than the frame (high magnification): its
    /// background, the brightest seen at each pixel through every focal plane so far.
    darkening: Option<Darkening>,
    /// A background learnt at one focal plane (`relearn_background`); the tracker runs on it
    /// while it exists.
    focused: Option<Darkening>,
    disagreements: u32,
    restarts: u64,
    /// Re-learning the darkening background: frames feed it, the tracker waits (`relearn_background`).
    relearning: bool,
    /// Width and height of the latest frame in `luma`.
    latest_size: Option<(u32, u32)>,
    /// The frame the tracker started on last.
    started_at_frame: Option<u64>,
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
            focused: None,
            disagreements: 0,
            restarts: 0,
            relearning: false,
            latest_size: None,
            started_at_frame: None,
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
        self.focused
            .as_ref()
            .or(self.darkening.as_ref())
            .map(Darkening::darkening)
    }

    /// Restarts the tracker at `at` on the latest frame (a template cut there), when another
    /// sensor says where the tip is; false when no template can be cut there (flat image) or
    /// nothing has been observed yet, and the running tracker is kept.
    pub fn restart_at(&mut self, at: Point2<Px>, time: Timestamp) -> bool {
        let Some(tracker) = self.tracker.as_mut() else {
            return false;
        };
        let view = match self.focused.as_ref().or(self.darkening.as_ref()) {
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
                self.relearning = false;
                self.disagreements = 0;
                true
            }
            Err(_) => false,
        }
    }

    /// Learns a background at the current focal plane and holds the tracker until
    /// [`Self::restart_at`]: the frames in between only teach it. The tracker then runs on it
    /// until [`Self::restore_background`]. For a cut: the background through every focal plane
    /// is the brightest each pixel has looked, and a nucleus defocused is lighter than in focus,
    /// so at the cutting focus it would show every in-focus nucleus as darkening next to the
    /// tool. The tool must move away from where it is now before it shows on the new one. False
    /// (and nothing changes) without background suppression or before tracking.
    pub fn relearn_background(&mut self) -> Result<bool> {
        if self.darkening.is_none() || self.tracker.is_none() {
            return Ok(false);
        }
        match self.focused.as_mut() {
            Some(f) => f.reset(),
            None => self.focused = Some(Darkening::new(DarkeningParams::default())?),
        }
        self.relearning = true;
        Ok(true)
    }

    /// Back to the background through every focal plane (kept up to date meanwhile), the
    /// tracker restarted at `at` on it (as [`Self::restart_at`]): for moves between focal
    /// planes, where the one-plane background would show the specimen's change as darkening.
    pub fn restore_background(&mut self, at: Point2<Px>, time: Timestamp) -> bool {
        if self.focused.take().is_none() {
            return true;
        }
        self.relearning = false;
        self.restart_at(at, time)
    }

    /// Drops the tracker: the detector seeds a new one (after the tip was lost).
    pub fn reset(&mut self) {
        self.tracker = None;
        self.disagreements = 0;
        self.relearning = false;
        self.focused = None;
    }

    /// Whether the tracker has started.
    pub fn is_tracking(&self) -> bool {
        self.tracker.is_some()
    }

    /// The frame on which the detector last started the tracker (`None` before it has).
    pub fn started_at_frame(&self) -> Option<u64> {
        self.started_at_frame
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
        let view = match (self.darkening.as_mut(), self.focused.as_mut()) {
            (Some(d), Some(f)) => {
                d.push(&grey)?;
                // The same blurred frame, filtered once.
                f.push_as(d)?
            }
            (Some(d), None) => d.push(&grey)?,
            (None, _) => grey,
        };
        if self.relearning {
            return Ok(FollowStep::Seeking);
        }
        let Some(tracker) = self.tracker.as_mut() else {
            if let Some(at) = detection {
                match start(view, time, at, self.params) {
                    Ok(tracker) => {
                        self.tracker = Some(tracker);
                        self.started_at_frame = Some(frame.info.index);
                    }
                    // The darkening is flat where its background has not yet seen the tool
                    // move off (a single-frame detector's first frames): keep seeking.
                    Err(VisionError::ConstantTemplate { .. }) if suppressing => {}
                    Err(e) => return Err(e),
                }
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

fn start(view: ImageView<'_, u8>, time: Timestamp, at: Point2<Px>, params: TrackerParams) -> Result<Tracker> {
    Tracker::start(view, time, at, params)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // test code: a panic is the failure report

    use std::cell::Cell;
    use std::rc::Rc;

    use mm_core::{Pixels, Timestamp};
    use mm_vision::detect::Detection;
    use mm_vision::error::VisionError;

    use super::*;

    const W: u32 = 256;
    const H: u32 = 192;
    /// The row the tool lies along (its shank runs to the left of the apex).
    const AXIS_Y: f64 = 96.0;
    /// A nucleus this far right of the apex, inside the tracker's template.
    const NUCLEUS: (f64, f64) = (124.0, 96.0);

    /// Reports the tip it is told, or nothing.
    struct Told(Rc<Cell<Option<Point2<Px>>>>);

    impl TipDetector for Told {
        fn name(&self) -> &'static str {
            "told"
        }
        fn detect(&mut self, _frame: &Frame) -> std::result::Result<Option<Detection>, VisionError> {
            Ok(self.0.get().map(|position| Detection {
                position,
                confidence: 1.0,
            }))
        }
    }

    /// Textured tissue with a nucleus (grey 150 defocused, 60 in focus) and a dark wedge (the
    /// tool, transmission 0.3) with its apex at `apex`, opening to the left.
    fn frame(index: u64, apex: Point2<Px>, nucleus_in_focus: bool) -> Frame {
        let pixels = (0..W * H)
            .map(|i| {
                let (x, y) = (f64::from(i % W), f64::from(i / W));
                let mut b = 170.0 + 20.0 * ((0.31 * x).sin() * (0.23 * y).cos());
                if (x - NUCLEUS.0).hypot(y - NUCLEUS.1) < 12.0 {
                    b = if nucleus_in_focus { 60.0 } else { 150.0 };
                }
                let behind = apex.x - x;
                let t = if behind >= 0.0 && (y - apex.y).abs() <= 1.0 + 0.3 * behind {
                    0.3
                } else {
                    1.0
                };
                (b * t).round() as u8
            })
            .collect();
        let mut f = Frame::from_pixels(W, H, Pixels::Gray8(pixels)).unwrap();
        f.info.index = index;
        f.info.timestamp = Timestamp::from_nanos(index * 16_666_667);
        f
    }

    #[test]
    fn a_background_learnt_at_the_new_focus_drops_a_refocused_nucleus_until_restored() {
        let told = Rc::new(Cell::new(None));
        let mut follower = TipFollower::new(Box::new(Told(told.clone())), TrackerParams::default())
            .with_background_suppression()
            .unwrap();
        let at = |x: f64, y: f64| Point2::<Px>::new(x, y);
        let home = at(100.0, AXIS_Y);
        let index = Cell::new(0u64);
        let show = |f: &mut TipFollower, apex: Point2<Px>, focus: bool| {
            index.set(index.get() + 1);
            f.observe(&frame(index.get(), apex, focus)).unwrap()
        };
        // The tool moves in from the left (its background is seen), and the detector finds it.
        for x in [40.0, 60.0, 80.0] {
            show(&mut follower, at(x, AXIS_Y - 40.0), false);
        }
        told.set(Some(home));
        show(&mut follower, home, false);
        told.set(None);
        assert!(matches!(show(&mut follower, home, false), FollowStep::Tracked(_)));
        // The focal plane moves: the nucleus sharpens and the old background shows it.
        show(&mut follower, home, true);
        let nucleus = |f: &TipFollower| f.evidence().unwrap().row(NUCLEUS.1 as u32)[NUCLEUS.0 as usize];
        assert!(nucleus(&follower) > 100, "stale nucleus {}", nucleus(&follower));
        assert!(follower.relearn_background().unwrap());
        // Across the shank both ways and back: the tracker waits meanwhile.
        for y in [AXIS_Y, AXIS_Y + 30.0, AXIS_Y - 30.0, AXIS_Y] {
            let step = show(&mut follower, at(home.x, y), true);
            assert_eq!(step, FollowStep::Seeking);
        }
        let time = Timestamp::from_nanos(index.get() * 16_666_667);
        assert!(follower.restart_at(home, time));
        let step = show(&mut follower, home, true);
        assert_eq!(nucleus(&follower), 0, "the nucleus is background again");
        let apex_region = follower.evidence().unwrap().row(AXIS_Y as u32)[home.x as usize - 6];
        assert!(apex_region > 100, "the tool shows: {apex_region}");
        let FollowStep::Tracked(u) = step else {
            panic!("not tracking after the restart: {step:?}")
        };
        let measured = u.measured.unwrap();
        assert!(measured.distance(&home) < 0.5, "tip at {measured:?}");
        // Back to the background of every focal plane, kept up to date meanwhile.
        assert!(follower.restore_background(measured, Timestamp::from_nanos(index.get() * 16_666_667)));
        let step = show(&mut follower, home, true);
        assert!(
            nucleus(&follower) > 100,
            "the lasting background shows the nucleus"
        );
        assert!(
            matches!(step, FollowStep::Tracked(u) if u.measured.is_some()),
            "{step:?}"
        );
    }
}
