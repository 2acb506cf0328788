//! Injection pipette detection: normalised-SSD template matching (paper eq. 1,
//! `R = Σ(T − I)² / √(ΣT²·ΣI²)`, 0 is perfect) restricted to the right half of the frame
//! (`x ≥ (W − 1)/2`), with a trimmed template and the way from the template to the tip
//! (paper Fig. 4).
//!
//! The paper trims the template to the part of the pipette far from the tip, which does not
//! change while it pierces, and adds a fixed offset to reach the tip. Two kinds of template:
//! - [`TipLocation::Offset`]: a template with a feature along the axis (a user template of a
//!   tapered pipette, [`PipetteTemplate::new`]); the tip is the match plus the offset.
//! - [`TipLocation::EndOfTube`]: the automatic template of a straight tube of constant
//!   diameter ([`PipetteTemplate::from_frame`]), the tube's rows (plus a margin) a distance
//!   behind the tip. Such a tube has no feature along its axis but its end, so the match gives
//!   the axis and a point on the tube; the tip is then the end face, found by walking the
//!   tube's cross-section (walls and lumen) towards the embryo (module `tube`). The tip may then be
//!   anywhere left of the template, also in the left half once the embryo is indented deep.
//!
//! Tracking searches a window around the previous match first and falls back to the right
//! half when the score is poor; a frame without the pipette is an error value
//! ([`DeformError::PipetteNotFound`]), never a panic.

mod tube;

use mm_core::{ImageView, Point2, Px, Vector2};
use mm_vision::matching::{Match, Matcher, Method, SearchWindow, Template};

use crate::error::{check_range, DeformError};
use tube::{find_tube_rows, not_found, CrossSection};

/// Parameters of the pipette detector.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PipetteParams {
    /// Outer radius of the injection pipette `w`, px (50 µm / µm per px).
    pub half_width_px: f64,
    /// Distance from the tip to the automatic template's left edge, px: beyond the dimple's
    /// reach, so the template stays unchanged while the pipette pierces.
    pub template_trim_px: u32,
    /// Length of the automatic template along the tube, px.
    pub template_length_px: u32,
    /// Rows of the automatic template beyond the outer walls.
    pub template_margin_px: u32,
    /// Search window margin around the previous match, px each side.
    pub search_margin_px: u32,
    /// Largest normalised SSD accepted as the pipette.
    pub max_score: f64,
}

impl Default for PipetteParams {
    fn default() -> Self {
        Self {
            half_width_px: 12.5,
            template_trim_px: 40,
            template_length_px: 64,
            template_margin_px: 3,
            search_margin_px: 16,
            max_score: 0.1,
        }
    }
}

impl PipetteParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), DeformError> {
        check_range("pipette.half_width_px", self.half_width_px, 2.0, 500.0)?;
        check_range(
            "pipette.template_trim_px",
            f64::from(self.template_trim_px),
            0.0,
            5000.0,
        )?;
        check_range(
            "pipette.template_length_px",
            f64::from(self.template_length_px),
            4.0,
            5000.0,
        )?;
        check_range(
            "pipette.template_margin_px",
            f64::from(self.template_margin_px),
            0.0,
            200.0,
        )?;
        check_range(
            "pipette.search_margin_px",
            f64::from(self.search_margin_px),
            1.0,
            2000.0,
        )?;
        check_range("pipette.max_score", self.max_score, 0.0, 1.0)
    }
}

/// Where the pipette is in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PipettePose {
    /// Tip centre (on the axis, at the end face), px.
    pub tip_px: Point2<Px>,
    /// The pipette axis, image y (horizontal pipette).
    pub axis_y_px: f64,
    /// Normalised SSD of the match (eq. 1; 0 is perfect).
    pub score: f64,
}

/// How the tip follows from a match.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TipLocation {
    /// The tip is at this offset from the template's top-left pixel.
    Offset(Vector2<Px>),
    /// The template is a section of a straight tube (axis at this row of the template); the
    /// tip is the tube's end face to the left of the match.
    EndOfTube {
        /// Row of the axis in the template, px.
        axis_in_template_px: f64,
    },
}

/// A pipette template and how to reach the tip from a match.
#[derive(Clone, Debug)]
pub struct PipetteTemplate {
    template: Template,
    tip: TipLocation,
}

impl PipetteTemplate {
    /// A user template (grey) with the tip at `tip_in_template` from its top-left pixel.
    pub fn new(image: ImageView<'_, u8>, tip_in_template: Vector2<Px>) -> Result<Self, DeformError> {
        if !(tip_in_template.x.is_finite() && tip_in_template.y.is_finite()) {
            return Err(DeformError::InvalidParameter {
                name: "tip_in_template",
                value: if tip_in_template.x.is_finite() {
                    tip_in_template.y
                } else {
                    tip_in_template.x
                },
                reason: "must be finite",
            });
        }
        Ok(Self {
            template: Template::new(image)?,
            tip: TipLocation::Offset(tip_in_template),
        })
    }

    /// The automatic, trimmed template of a straight horizontal tube entering from the right
    /// border (meant for a frame before contact; a contact frame works too): the axis is the
    /// dark band of the row profile at the border, the tip the end of the tube's
    /// cross-section; the template is the tube's rows (plus the margin) from
    /// `template_trim_px` behind the tip, `template_length_px` long (kept in the right half).
    /// Returns the template and the pose found.
    pub fn from_frame(
        frame: ImageView<'_, u8>,
        params: &PipetteParams,
    ) -> Result<(Self, PipettePose), DeformError> {
        params.validate()?;
        let (axis_y, upper, lower) = find_tube_rows(frame, params.half_width_px)?;
        let width = i64::from(frame.width());
        let start = width - 1 - 4;
        let mut buffer = Vec::new();
        let section =
            CrossSection::at(&frame, start, axis_y, params.half_width_px, &mut buffer).ok_or_else(|| {
                not_found(
                    f64::NAN,
                    0.0,
                    "the tube at the right border has no wall/lumen pattern",
                )
            })?;
        let visible_end = section
            .end_face(&frame, start - 1, 0)
            .ok_or_else(|| not_found(f64::NAN, 0.0, "the tube has no end in the frame"))?;
        let tip_x = section
            .membrane_on_face(&frame, visible_end)
            .unwrap_or(visible_end);
        let half_x = i64::from((frame.width() - 1) / 2);
        let length = i64::from(params.template_length_px);
        let left = (tip_x.ceil() as i64 + i64::from(params.template_trim_px))
            .max(half_x)
            .min(width - length);
        let top = (upper.floor() as i64 - i64::from(params.template_margin_px)).max(0);
        let bottom =
            (lower.ceil() as i64 + i64::from(params.template_margin_px)).min(i64::from(frame.height()) - 1);
        if left < half_x || bottom - top < 2 {
            return Err(not_found(
                f64::NAN,
                0.0,
                "no room for the template in the right half",
            ));
        }
        let view = frame.sub(left as u32, top as u32, length as u32, (bottom - top + 1) as u32)?;
        let template = Self {
            template: Template::new(view)?,
            tip: TipLocation::EndOfTube {
                axis_in_template_px: axis_y - top as f64,
            },
        };
        let pose = PipettePose {
            tip_px: Point2::new(tip_x, axis_y),
            axis_y_px: axis_y,
            score: 0.0,
        };
        Ok((template, pose))
    }

    /// The template.
    pub fn template(&self) -> &Template {
        &self.template
    }

    /// How the tip follows from a match.
    pub fn tip_location(&self) -> TipLocation {
        self.tip
    }
}

/// Finds the pipette frame after frame; owns the matcher and its buffers.
#[derive(Debug)]
pub struct PipetteDetector {
    params: PipetteParams,
    template: PipetteTemplate,
    matcher: Matcher,
    /// Centre of the last accepted match.
    last_match: Option<Point2<Px>>,
    /// The tube's cross-section, reused.
    section: Vec<f64>,
}

impl PipetteDetector {
    /// A detector for `template`.
    pub fn new(template: PipetteTemplate, params: PipetteParams) -> Result<Self, DeformError> {
        params.validate()?;
        Ok(Self {
            params,
            template,
            matcher: Matcher::new(Method::SqdiffNormed),
            last_match: None,
            section: Vec::new(),
        })
    }

    /// Forgets the previous match: the next frame searches the whole right half.
    pub fn reset(&mut self) {
        self.last_match = None;
    }

    /// The template in use.
    pub fn template(&self) -> &PipetteTemplate {
        &self.template
    }

    /// The pipette in `frame`: a window around the previous match, else the right half;
    /// [`DeformError::PipetteNotFound`] when the best score is poor or no tip is found.
    pub fn detect(&mut self, frame: ImageView<'_, u8>) -> Result<PipettePose, DeformError> {
        let (tw, th) = (self.template.template.width(), self.template.template.height());
        if let Some(centre) = self.last_match {
            let margin = 2 * self.params.search_margin_px;
            let near = SearchWindow::centred(centre, tw + margin, th + margin)
                .ok()
                .and_then(|window| {
                    self.matcher
                        .best_in_window(frame, &self.template.template, window)
                        .ok()
                })
                .filter(|found| found.score <= self.params.max_score);
            if let Some(pose) = near.and_then(|found| self.accept(&frame, found).ok()) {
                return Ok(pose);
            }
        }
        self.last_match = None;
        let x0 = (frame.width() - 1) / 2;
        let half = SearchWindow::new(i64::from(x0), 0, frame.width() - x0, frame.height());
        let found = self
            .matcher
            .best_in_window(frame, &self.template.template, half)
            .map_err(|_| {
                not_found(
                    f64::NAN,
                    self.params.max_score,
                    "the template does not fit in the right half",
                )
            })?;
        if found.score > self.params.max_score {
            return Err(not_found(
                found.score,
                self.params.max_score,
                "best match in the right half is poor",
            ));
        }
        self.accept(&frame, found)
    }

    fn accept(&mut self, frame: &ImageView<'_, u8>, found: Match) -> Result<PipettePose, DeformError> {
        let top_left = found.position - self.template.template().centre_offset();
        let tip = match self.template.tip {
            TipLocation::Offset(offset) => top_left + offset,
            TipLocation::EndOfTube { axis_in_template_px } => {
                let axis_y = top_left.y + axis_in_template_px;
                let start = found.top_left.x as i64;
                let section =
                    CrossSection::at(frame, start, axis_y, self.params.half_width_px, &mut self.section)
                        .ok_or_else(|| {
                            not_found(
                                found.score,
                                self.params.max_score,
                                "the matched tube has no pattern",
                            )
                        })?;
                let visible_end = section.end_face(frame, start - 1, 0).ok_or_else(|| {
                    not_found(found.score, self.params.max_score, "the matched tube has no end")
                })?;
                let x = section
                    .membrane_on_face(frame, visible_end)
                    .unwrap_or(visible_end);
                Point2::new(x, axis_y)
            }
        };
        self.last_match = Some(found.position);
        Ok(PipettePose {
            tip_px: tip,
            axis_y_px: tip.y,
            score: found.score,
        })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const W: usize = 240;
    const H: usize = 120;

    /// A medium field with a tube (outer 25 px, lumen 5 px) from the right border.
    fn frame(tip_x: f64, axis_y: f64) -> Vec<u8> {
        let mut px = vec![190u8; W * H];
        for y in 0..H {
            for x in 0..W {
                let (dx, dy) = (x as f64 - tip_x, (y as f64 - axis_y).abs());
                let coverage = (dx + 0.5).clamp(0.0, 1.0) * (12.5 - dy + 0.5).clamp(0.0, 1.0);
                let tube = if dy < 2.5 { 150.0 } else { 50.0 };
                let v = 190.0 * (1.0 - coverage) + tube * coverage + ((x * 7 + y * 13) % 5) as f64;
                px[y * W + x] = v as u8;
            }
        }
        px
    }

    fn params() -> PipetteParams {
        PipetteParams {
            template_trim_px: 10,
            template_length_px: 40,
            ..PipetteParams::default()
        }
    }

    #[test]
    fn builds_the_template_and_tracks_the_tip() {
        let pixels = frame(140.3, 60.0);
        let view = ImageView::from_slice(&pixels, W as u32, H as u32, 1).unwrap();
        let (template, pose) = PipetteTemplate::from_frame(view, &params()).unwrap();
        assert!((pose.tip_px.x - 140.3).abs() < 0.2, "{:?}", pose.tip_px);
        assert!((pose.axis_y_px - 60.0).abs() < 0.2);
        let mut detector = PipetteDetector::new(template, params()).unwrap();
        // The tip may leave the right half; the template stays in it.
        for tip_x in [140.3, 131.8, 96.1] {
            let pixels = frame(tip_x, 61.0);
            let view = ImageView::from_slice(&pixels, W as u32, H as u32, 1).unwrap();
            let pose = detector.detect(view).unwrap();
            assert!((pose.tip_px.x - tip_x).abs() < 0.2, "{tip_x}: {:?}", pose.tip_px);
            assert!((pose.axis_y_px - 61.0).abs() < 0.2);
        }
    }

    #[test]
    fn a_frame_without_the_pipette_is_an_error_value() {
        let pixels = frame(140.3, 60.0);
        let view = ImageView::from_slice(&pixels, W as u32, H as u32, 1).unwrap();
        let (template, _) = PipetteTemplate::from_frame(view, &params()).unwrap();
        let mut detector = PipetteDetector::new(template, params()).unwrap();
        let empty = vec![190u8; W * H];
        let view = ImageView::from_slice(&empty, W as u32, H as u32, 1).unwrap();
        assert!(matches!(
            detector.detect(view),
            Err(DeformError::PipetteNotFound { .. })
        ));
        assert!(PipetteTemplate::from_frame(view, &params()).is_err());
        let user = PipetteTemplate::new(view.sub(0, 0, 8, 8).unwrap(), Vector2::new(f64::NAN, 0.0));
        assert!(user.is_err());
    }
}
