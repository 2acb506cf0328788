//! Tip detectors behind one trait: feed frames, get the tip with a confidence.
//!
//! - [`MotionCueTipDetector`]: the DFTS motion cue (frame difference + Harris, DFTS eq. 1–3),
//!   reporting once successive estimates agree ([`crate::motion_cue`]).
//! - [`TemplateDetector`]: the best zero-mean NCC match of a tip template over the whole frame
//!   (coarse to fine, [`crate::matching`]), refined to sub-pixel by direct alignment.
//! - [`crate::geometric::GeometricDetector`]: the whole tool segmented, its far end refined.
//!
//! Every detector accepts 8-bit grey, 16-bit grey and RGB frames (converted to 8-bit luma).

use mm_core::{Frame, ImageView, PixelFormat, Pixels, Point2, Px, Vector2};

use crate::error::VisionError;
use crate::geometric::GeometricDetector;
use crate::matching::{Matcher, Method, Template};
pub use crate::motion_cue::Detection;
use crate::motion_cue::{MotionCueConfig, MotionCueDetector};
use crate::subpixel::SubpixelAligner;

/// Something that finds the tool tip in frames.
pub trait TipDetector {
    /// Short name, as on the command line.
    fn name(&self) -> &'static str;

    /// Takes the next frame and returns the tip in it, or `None` when it is not found (or, for
    /// detectors that need several frames, not yet).
    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, VisionError>;
}

impl TipDetector for GeometricDetector {
    fn name(&self) -> &'static str {
        "geometric"
    }

    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, VisionError> {
        Ok(GeometricDetector::detect(self, frame)?.map(|d| Detection {
            position: d.tip,
            confidence: d.confidence,
        }))
    }
}

/// 8-bit luma of `frame` in a reusable grey frame (a no-op copy for 8-bit grey).
fn luma_into(frame: &Frame, luma: &mut Frame, samples: &mut Vec<u8>) -> Result<(), VisionError> {
    frame.luma8_into(samples);
    luma.reshape(frame.width(), frame.height(), PixelFormat::Gray8)?;
    if let Pixels::Gray8(out) = luma.pixels_mut() {
        out.copy_from_slice(samples);
    }
    luma.info = frame.info;
    luma.info.bit_depth = 8;
    Ok(())
}

/// The DFTS motion-cue detector as a [`TipDetector`]: reports the consensus of successive
/// frame-difference estimates (nothing until the tool has moved for a few frames).
#[derive(Debug)]
pub struct MotionCueTipDetector {
    inner: MotionCueDetector,
    luma: Frame,
    samples: Vec<u8>,
}

impl MotionCueTipDetector {
    /// A detector with `config`.
    pub fn new(config: MotionCueConfig) -> Result<Self, VisionError> {
        Ok(Self {
            inner: MotionCueDetector::new(config)?,
            luma: Frame::new(1, 1, PixelFormat::Gray8)?,
            samples: Vec::new(),
        })
    }
}

impl TipDetector for MotionCueTipDetector {
    fn name(&self) -> &'static str {
        "motion-cue"
    }

    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, VisionError> {
        luma_into(frame, &mut self.luma, &mut self.samples)?;
        Ok(self.inner.push_frame(&self.luma)?.consensus)
    }
}

/// Finds a tip template anywhere in the frame.
#[derive(Debug)]
pub struct TemplateDetector {
    matcher: Matcher,
    template: Template,
    aligner: SubpixelAligner,
    /// From the template's centre to the tip.
    tip_offset: Vector2<Px>,
    luma: Frame,
    samples: Vec<u8>,
}

impl TemplateDetector {
    /// A detector for `template` (8-bit grey), whose tip lies at `tip_in_template` (template
    /// pixels; `None`: the template's centre). Fails for a flat template.
    pub fn new(
        template: ImageView<'_, u8>,
        tip_in_template: Option<Point2<Px>>,
    ) -> Result<Self, VisionError> {
        let t = Template::new(template)?;
        let centre = t.centre_offset().to_point();
        let tip = tip_in_template.unwrap_or(centre);
        if !tip.is_finite() {
            return Err(VisionError::InvalidParameter {
                name: "tip_in_template",
                value: tip.x,
                reason: "must be finite",
            });
        }
        Ok(Self {
            aligner: SubpixelAligner::new(template)?,
            matcher: Matcher::new(Method::CcoeffNormed),
            template: t,
            tip_offset: tip - centre,
            luma: Frame::new(1, 1, PixelFormat::Gray8)?,
            samples: Vec::new(),
        })
    }
}

impl TipDetector for TemplateDetector {
    fn name(&self) -> &'static str {
        "template"
    }

    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, VisionError> {
        luma_into(frame, &mut self.luma, &mut self.samples)?;
        let view = self.luma.gray8()?;
        let m = self.matcher.find_best_full(view, &self.template)?;
        let half = self.template.centre_offset();
        let top_left = self.aligner.refine(view, m.position - half);
        Ok(Some(Detection {
            position: top_left + half + self.tip_offset,
            confidence: m.score.clamp(0.0, 1.0),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(cx: f64, cy: f64, w: usize, h: usize) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let r2 = (x - cx).powi(2) + 0.6 * (y - cy).powi(2);
                (40.0 + 180.0 * (-r2 / 30.0).exp() + 10.0 * ((x - cx) * 0.3).sin() * (-r2 / 300.0).exp())
                    as u8
            })
            .collect()
    }

    #[test]
    fn template_detector_finds_the_template_with_its_tip_offset() {
        let img = scene(70.3, 40.6, 160, 120);
        let frame = Frame::from_pixels(160, 120, Pixels::Gray8(img.clone())).unwrap();
        let view = frame.gray8().unwrap();
        let template = view.sub(58, 28, 24, 24).unwrap();
        // Tip declared at the template's pixel (12.3, 12.6), i.e. frame (70.3, 40.6).
        let mut d = TemplateDetector::new(template, Some(Point2::new(12.3, 12.6))).unwrap();
        let moved = Frame::from_pixels(160, 120, Pixels::Gray8(scene(100.7, 70.2, 160, 120))).unwrap();
        let found = d.detect(&moved).unwrap().unwrap();
        assert!(
            found.position.distance(&Point2::new(100.7, 70.2)) < 0.1,
            "{found:?}"
        );
        assert!(found.confidence > 0.9);
        assert_eq!(d.name(), "template");
        let flat = vec![5u8; 24 * 24];
        assert!(TemplateDetector::new(ImageView::from_slice(&flat, 24, 24, 1).unwrap(), None).is_err());
    }
}
