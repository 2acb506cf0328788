//! Template tracking of the tip (DFTS §III-D), filtered by the Kalman filter (dissection
//! paper eq. 8–10).
//!
//! Each frame: predict the tip with the constant-velocity filter to the frame's timestamp,
//! search a window centred on the prediction for the template by zero-mean NCC (DFTS eq. 4) —
//! first by hill climbing from the prediction, and only when that ends below `refresh_score`
//! by the full coarse-to-fine search of the window — and
//! - if the best score reaches `lost_score`, take its sub-pixel position as the measurement and
//!   update the filter;
//! - otherwise report [`TrackState::Lost`] (the tip is occluded or has left the view): no
//!   measurement, the filter coasts on its prediction so the window follows the expected
//!   motion, and a workflow must stop the servo, as DFTS does.
//!
//! The template is cut around the tip when the tracker starts, integer-aligned, with the
//! sub-pixel offset from the template's centre to the tip kept, so positions do not drift by
//! rounding. When the appearance changes (defocus, contact), a score that falls below
//! `refresh_score` (but stays above `lost_score`) re-cuts the template at the measured tip.

use mm_core::{ImageView, Point2, Px, Timestamp, Vector2};

use crate::error::VisionError;
use crate::kalman::{KalmanFilter, KalmanParams};
use crate::matching::{Matcher, Method, SearchWindow, Template};
use crate::subpixel::SubpixelAligner;

/// Parameters of the tracker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerParams {
    /// Side of the square template cut around the tip, px.
    pub template_size_px: u32,
    /// Side of the square search window centred on the prediction, px; the tip may move
    /// about half of (window − template) between frames.
    pub window_size_px: u32,
    /// Below this NCC score the tip counts as lost.
    pub lost_score: f64,
    /// Below this score (and above `lost_score`) the template is re-cut at the measured tip;
    /// set it at or below `lost_score` to never update.
    pub refresh_score: f64,
    /// The Kalman filter's noise model.
    pub kalman: KalmanParams,
}

impl Default for TrackerParams {
    fn default() -> Self {
        Self {
            template_size_px: 48,
            window_size_px: 128,
            lost_score: 0.6,
            refresh_score: 0.85,
            kalman: KalmanParams::default(),
        }
    }
}

impl TrackerParams {
    fn validate(&self) -> Result<(), VisionError> {
        let sizes = [
            ("template_size_px", self.template_size_px),
            ("window_size_px", self.window_size_px),
        ];
        for (name, value) in sizes {
            if value < MIN_TEMPLATE_SIDE_PX {
                return Err(VisionError::InvalidParameter {
                    name,
                    value: value as f64,
                    reason: "must be at least 8 px",
                });
            }
        }
        if self.window_size_px <= self.template_size_px {
            return Err(VisionError::InvalidParameter {
                name: "window_size_px",
                value: self.window_size_px as f64,
                reason: "must be larger than template_size_px",
            });
        }
        for (name, value) in [
            ("lost_score", self.lost_score),
            ("refresh_score", self.refresh_score),
        ] {
            if !(value.is_finite() && (-1.0..=1.0).contains(&value)) {
                return Err(VisionError::InvalidParameter {
                    name,
                    value,
                    reason: "must be an NCC score in [-1, 1]",
                });
            }
        }
        self.kalman.validate()
    }
}

/// Anchoring averages at most this many detections; later ones keep a small, fixed weight so
/// the offset can still follow slow changes.
const MAX_ANCHORS: u32 = 200;
/// Grey-level variance below which a template has no texture to track (8-bit scale).
const MIN_TEMPLATE_VARIANCE: f64 = 1.0;
/// Smallest template side that still carries texture for NCC.
const MIN_TEMPLATE_SIDE_PX: u32 = 8;

/// Whether the tracker sees the tip.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackState {
    /// The template was found with a score at or above `lost_score`.
    Tracking,
    /// The best score fell below `lost_score`: occluded or out of view.
    Lost,
}

impl TrackState {
    /// The state's name as written in trace files.
    pub fn name(self) -> &'static str {
        match self {
            TrackState::Tracking => "tracking",
            TrackState::Lost => "lost",
        }
    }
}

/// One frame's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackUpdate {
    /// The tip measured by template matching, when tracking.
    pub measured: Option<Point2<Px>>,
    /// Best NCC score in the window.
    pub score: f64,
    /// The Kalman filter's estimate (after the update when tracking; the prediction when lost).
    pub filtered: Point2<Px>,
    /// Tracking or lost.
    pub state: TrackState,
    /// Consecutive frames lost so far (0 while tracking).
    pub lost_frames: u32,
}

/// Tracks the tip from frame to frame; keeps its buffers, so a step does not allocate.
#[derive(Debug)]
pub struct Tracker {
    params: TrackerParams,
    matcher: Matcher,
    template: Template,
    aligner: SubpixelAligner,
    /// From the template's centre to the tip.
    tip_offset: Vector2<Px>,
    kalman: KalmanFilter,
    frame_size: (u32, u32),
    lost_frames: u32,
    /// The tip measured at the last step, if tracking.
    last_measured: Option<Point2<Px>>,
    /// Detections averaged into the tip offset so far.
    anchors: u32,
}

impl Tracker {
    /// Starts tracking the tip at `tip` in `frame` (taken at `time`): cuts the template and
    /// initialises the filter.
    pub fn start(
        frame: ImageView<'_, u8>,
        time: Timestamp,
        tip: Point2<Px>,
        params: TrackerParams,
    ) -> Result<Self, VisionError> {
        params.validate()?;
        if !tip.is_finite() {
            return Err(VisionError::InvalidParameter {
                name: "tip",
                value: if tip.x.is_finite() { tip.y } else { tip.x },
                reason: "the starting tip must be finite",
            });
        }
        let side = params.template_size_px;
        if side > frame.width() || side > frame.height() {
            return Err(VisionError::TemplateTooLarge {
                template_width: side,
                template_height: side,
                image_width: frame.width(),
                image_height: frame.height(),
            });
        }
        let (template, aligner, tip_offset) = cut_template(&frame, tip, side)?;
        let mut kalman = KalmanFilter::new(params.kalman)?;
        kalman.initialise(tip, Vector2::zero())?;
        kalman.predict_to(time)?;
        Ok(Self {
            params,
            matcher: Matcher::new(Method::CcoeffNormed),
            template,
            aligner,
            tip_offset,
            kalman,
            frame_size: (frame.width(), frame.height()),
            lost_frames: 0,
            last_measured: None,
            anchors: 0,
        })
    }

    /// The template in use.
    pub fn template(&self) -> &Template {
        &self.template
    }

    /// The parameters.
    pub fn params(&self) -> &TrackerParams {
        &self.params
    }

    /// Pulls the tracked tip towards an independent detection of the tip in the frame last
    /// stepped (e.g. the motion cue's estimate). The tracker keeps whatever offset its starting
    /// detection had; anchoring averages many detections into that offset (a running mean, so
    /// the correction settles as detections accumulate, up to `MAX_ANCHORS` of them) and so
    /// removes the starting error without adding the detector's frame-to-frame noise.
    /// Ignored while lost.
    pub fn anchor_to(&mut self, detection: Point2<Px>) -> Result<(), VisionError> {
        if !detection.is_finite() {
            return Err(VisionError::InvalidParameter {
                name: "detection",
                value: if detection.x.is_finite() {
                    detection.y
                } else {
                    detection.x
                },
                reason: "must be finite",
            });
        }
        let Some(measured) = self.last_measured else {
            return Ok(());
        };
        self.anchors = (self.anchors + 1).min(MAX_ANCHORS);
        let correction = (detection - measured) / self.anchors as f64;
        self.tip_offset += correction;
        self.last_measured = Some(measured + correction);
        Ok(())
    }

    /// Tracks the tip into `frame`, taken at `time` (not earlier than the previous frame).
    pub fn step(&mut self, frame: ImageView<'_, u8>, time: Timestamp) -> Result<TrackUpdate, VisionError> {
        if (frame.width(), frame.height()) != self.frame_size {
            return Err(VisionError::SizeMismatch {
                what: "the tracker",
                width: frame.width(),
                height: frame.height(),
                expected_width: self.frame_size.0,
                expected_height: self.frame_size.1,
            });
        }
        self.kalman.predict_to(time)?;
        let predicted = self.kalman.state().map(|s| s.position).unwrap_or_default();
        let side = self.params.window_size_px;
        let window = SearchWindow::centred(predicted - self.tip_offset, side, side)?;
        // Climb from the prediction first; only a weak result pays for the full window search
        // (the tip moved unexpectedly, or the climb stopped on a side peak).
        let climbed =
            self.matcher
                .climb_in_window(frame, &self.template, window, predicted - self.tip_offset);
        let found = match climbed {
            Ok(m) if m.score >= self.params.refresh_score => Ok(m),
            _ => self.matcher.best_in_window(frame, &self.template, window),
        };
        // A window pushed entirely off the frame (the tip left the view) is "not found", not an
        // error of the caller's.
        let best = match found {
            Ok(m) => Some(m),
            Err(VisionError::TemplateTooLarge { .. }) => None,
            Err(e) => return Err(e),
        };
        let score = best.map_or(f64::NEG_INFINITY, |m| m.score);
        match best {
            Some(m) if m.score >= self.params.lost_score => {
                // NCC's quadratic peak fit locks towards whole pixels on sharp tips; align the
                // template directly for the sub-pixel part.
                let half = self.template.centre_offset();
                let refined = self.aligner.refine(frame, m.position - half);
                let tip = refined + half + self.tip_offset;
                self.kalman.update(tip)?;
                self.lost_frames = 0;
                if m.score < self.params.refresh_score {
                    let (template, aligner, offset) =
                        cut_template(&frame, tip, self.params.template_size_px)?;
                    self.template = template;
                    self.aligner = aligner;
                    self.tip_offset = offset;
                }
                self.last_measured = Some(tip);
                let filtered = self.kalman.state().map_or(tip, |s| s.position);
                Ok(TrackUpdate {
                    measured: Some(tip),
                    score,
                    filtered,
                    state: TrackState::Tracking,
                    lost_frames: 0,
                })
            }
            _ => {
                self.last_measured = None;
                self.lost_frames = self.lost_frames.saturating_add(1);
                Ok(TrackUpdate {
                    measured: None,
                    score,
                    filtered: predicted,
                    state: TrackState::Lost,
                    lost_frames: self.lost_frames,
                })
            }
        }
    }
}

/// Cuts a `side × side` template whose centre is nearest `tip` (moved inside the frame where
/// needed) and returns it with the offset from its centre to `tip`.
fn cut_template(
    frame: &ImageView<'_, u8>,
    tip: Point2<Px>,
    side: u32,
) -> Result<(Template, SubpixelAligner, Vector2<Px>), VisionError> {
    let half = (side as f64 - 1.0) / 2.0;
    let max_x = (frame.width() - side) as f64;
    let max_y = (frame.height() - side) as f64;
    let left = (tip.x - half).round().clamp(0.0, max_x);
    let top = (tip.y - half).round().clamp(0.0, max_y);
    let view = frame.sub(left as u32, top as u32, side, side)?;
    let template = Template::new(view)?;
    // NCC needs texture: a flat patch (no tip in it) cannot be tracked.
    if template.variance() < MIN_TEMPLATE_VARIANCE {
        return Err(VisionError::ConstantTemplate {
            variance: template.variance(),
        });
    }
    let aligner = SubpixelAligner::new(view)?;
    let centre = Point2::<Px>::new(left + half, top + half);
    Ok((template, aligner, tip - centre))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 160x120 image with a smooth, textured blob centred at (cx, cy).
    fn scene(cx: f64, cy: f64) -> Vec<u8> {
        let (w, h) = (160, 120);
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let r2 = (x - cx).powi(2) + (y - cy).powi(2);
                let blob = 150.0 * (-r2 / 60.0).exp();
                let stripes = 20.0 * ((x - cx) * 0.4).sin() * (-r2 / 400.0).exp();
                (50.0 + blob + stripes).clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    #[test]
    fn follows_a_moving_blob_to_sub_pixel_accuracy() {
        let params = TrackerParams {
            template_size_px: 24,
            window_size_px: 64,
            ..TrackerParams::default()
        };
        let first = scene(60.0, 50.0);
        let view = ImageView::from_slice(&first, 160, 120, 1).unwrap();
        let mut tracker = Tracker::start(view, Timestamp::ZERO, Point2::new(60.0, 50.0), params).unwrap();
        for k in 1..20 {
            let (cx, cy) = (60.0 + 1.3 * k as f64, 50.0 + 0.7 * k as f64);
            let img = scene(cx, cy);
            let view = ImageView::from_slice(&img, 160, 120, 1).unwrap();
            let t = Timestamp::from_nanos(k * 16_666_667);
            let u = tracker.step(view, t).unwrap();
            assert_eq!(u.state, TrackState::Tracking);
            let m = u.measured.unwrap();
            assert!(
                m.distance(&Point2::new(cx, cy)) < 0.15,
                "frame {k}: {m:?} vs ({cx}, {cy})"
            );
        }
    }

    #[test]
    fn a_vanished_target_is_lost_and_bad_input_is_an_error() {
        let params = TrackerParams {
            template_size_px: 24,
            window_size_px: 64,
            ..TrackerParams::default()
        };
        let first = scene(60.0, 50.0);
        let view = ImageView::from_slice(&first, 160, 120, 1).unwrap();
        let mut tracker = Tracker::start(view, Timestamp::ZERO, Point2::new(60.0, 50.0), params).unwrap();
        let empty = vec![50u8; 160 * 120];
        let view = ImageView::from_slice(&empty, 160, 120, 1).unwrap();
        let u = tracker.step(view, Timestamp::from_nanos(16_666_667)).unwrap();
        assert_eq!(u.state, TrackState::Lost);
        assert!(u.measured.is_none());
        let small = vec![0u8; 80 * 60];
        let view = ImageView::from_slice(&small, 80, 60, 1).unwrap();
        assert!(matches!(
            tracker.step(view, Timestamp::from_nanos(33_333_333)),
            Err(VisionError::SizeMismatch { .. })
        ));
        let view = ImageView::from_slice(&first, 160, 120, 1).unwrap();
        assert!(Tracker::start(view, Timestamp::ZERO, Point2::new(f64::NAN, 1.0), params).is_err());
        let big = TrackerParams {
            template_size_px: 200,
            window_size_px: 300,
            ..params
        };
        assert!(matches!(
            Tracker::start(view, Timestamp::ZERO, Point2::new(60.0, 50.0), big),
            Err(VisionError::TemplateTooLarge { .. })
        ));
        let flat = vec![7u8; 160 * 120];
        let view = ImageView::from_slice(&flat, 160, 120, 1).unwrap();
        assert!(Tracker::start(view, Timestamp::ZERO, Point2::new(60.0, 50.0), params).is_err());
        let bad = TrackerParams {
            lost_score: f64::NAN,
            ..params
        };
        let view = ImageView::from_slice(&first, 160, 120, 1).unwrap();
        assert!(Tracker::start(view, Timestamp::ZERO, Point2::new(60.0, 50.0), bad).is_err());
    }
}
