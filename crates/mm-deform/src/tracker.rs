//! The per-frame pipeline of the paper's Fig. 3: pipette detection → enhancement → tracking
//! (Hough-initialised Snake, refined to the rim) → dimple angle, with per-step timings from
//! an injected [`Clock`] and per-frame failures that do not stop the run.
//!
//! Frame by frame: the pipette is matched ([`crate::pipette`]; its template is built from the
//! first frame unless one was given); the enhancement runs on the whole frame the first time
//! (and after a loss), afterwards on the previous contour's bounding box plus a margin; on a
//! (re)start the Hough circle of the enhanced embryo is snapped radially onto its outline to
//! seed the Snake, otherwise the previous contour seeds it; the Snake runs on the edge energy
//! of the enhanced image, its points are pushed off the pipette, refined onto the rim and
//! resampled evenly; the dimple angle is measured while the tip touches the membrane.
//! A lost frame (no embryo, no circle, a snake off the rim or collapsed) makes the next one
//! start afresh.

use mm_core::{Clock, ImageView, Point2, Px, RealClock, Timestamp};

use crate::config::TrackerConfig;
use crate::contour::{area, perimeter, resample_closed, vertex_mean};
use crate::dimple::{DimpleAngle, DimpleFitter};
use crate::enhance::{Enhancer, Roi};
use crate::error::DeformError;
use crate::hough::{Circle, HoughCircles};
use crate::pipette::{PipetteDetector, PipettePose, PipetteTemplate};
use crate::rim::{PipetteFootprint, RimRefiner, RimStats};
use crate::snake::field::GradientField;
use crate::snake::{Snake, SnakeOutcome};

/// Fewest points of a tracked contour.
const MIN_CONTOUR_POINTS: usize = 16;
/// Most points of a tracked contour.
const MAX_CONTOUR_POINTS: usize = 4096;
/// Spacing of the contour the dimple angle is measured on, px.
const DIMPLE_SPACING_PX: f64 = 0.5;
/// The dense contour is refined this far beyond the dimple's fit length from the corners, px.
const DIMPLE_REFINE_MARGIN_PX: f64 = 2.0;
/// Room around the embryo's bounding box for the Hough transform's blur and Sobel, px.
const HOUGH_MARGIN_PX: u32 = 8;
/// Radial step of the snap of the Hough circle onto the enhanced outline, px.
const SNAP_STEP_PX: f64 = 0.5;

/// Nanoseconds spent in each step of one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct StepTimings {
    /// Pipette detection (template matching and tip).
    pub pipette_ns: u64,
    /// Enhancement (flattening, threshold, morphology, redraw).
    pub enhance_ns: u64,
    /// Tracking (Hough on a restart, force field, Snake, rim refinement, resampling).
    pub track_ns: u64,
    /// Dimple angle.
    pub dimple_ns: u64,
    /// The whole frame.
    pub total_ns: u64,
}

/// What the pipeline found in one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameResult {
    /// Frames processed before this one.
    pub frame_index: u64,
    /// The pipette displacement given with the frame, µm.
    pub d_um: f64,
    /// The pipette, when found.
    pub pipette: Option<PipettePose>,
    /// The membrane contour (closed, evenly spaced), empty when the embryo was lost.
    pub contour_px: Vec<Point2<Px>>,
    /// Area enclosed by the contour, px².
    pub area_px: f64,
    /// Contour length, px.
    pub perimeter_px: f64,
    /// Whether the tip touches the membrane (within the contact distance).
    pub in_contact: bool,
    /// The dimple angle, while in contact.
    pub dimple: Option<DimpleAngle>,
    /// True when this frame started the contour afresh (first frame, after a loss).
    pub restarted: bool,
    /// The Hough circle of a restart.
    pub circle: Option<Circle>,
    /// How the Snake ended.
    pub snake: Option<SnakeOutcome>,
    /// What the rim refinement did.
    pub rim: RimStats,
    /// Time per step.
    pub timings: StepTimings,
    /// Everything that failed in this frame, in order (the run goes on).
    pub failures: Vec<DeformError>,
}

impl FrameResult {
    /// The dimple angle α, degrees, when measured.
    pub fn alpha_deg(&self) -> Option<f64> {
        self.dimple.map(|d| d.alpha_deg)
    }

    /// True when nothing failed.
    pub fn is_ok(&self) -> bool {
        self.failures.is_empty()
    }

    fn clear(&mut self, frame_index: u64, d_um: f64) {
        self.frame_index = frame_index;
        self.d_um = d_um;
        self.pipette = None;
        self.contour_px.clear();
        self.area_px = 0.0;
        self.perimeter_px = 0.0;
        self.in_contact = false;
        self.dimple = None;
        self.restarted = false;
        self.circle = None;
        self.snake = None;
        self.rim = RimStats::default();
        self.timings = StepTimings::default();
        self.failures.clear();
    }
}

/// Shape of the previous frame's contour, for the collapse test.
#[derive(Clone, Copy, Debug)]
struct Shape {
    area_px: f64,
    perimeter_px: f64,
    centroid: Point2<Px>,
}

/// The deformation tracker: every step's state and buffers, reused from frame to frame.
#[derive(Debug)]
pub struct DeformTracker<C: Clock = RealClock> {
    config: TrackerConfig,
    clock: C,
    pipette: Option<PipetteDetector>,
    enhancer: Enhancer,
    hough: HoughCircles,
    field: GradientField,
    snake: Snake,
    rim: RimRefiner,
    contour: Vec<Point2<Px>>,
    resampled: Vec<Point2<Px>>,
    dense: Vec<Point2<Px>>,
    dimple: DimpleFitter,
    previous: Option<Shape>,
    frames: u64,
}

impl DeformTracker<RealClock> {
    /// A tracker timing its steps with the wall clock.
    pub fn new(config: TrackerConfig) -> Result<Self, DeformError> {
        Self::with_clock(config, RealClock::new())
    }
}

impl<C: Clock> DeformTracker<C> {
    /// A tracker timing its steps with `clock`.
    pub fn with_clock(config: TrackerConfig, clock: C) -> Result<Self, DeformError> {
        config.validate()?;
        Ok(Self {
            enhancer: Enhancer::new(config.enhance)?,
            snake: Snake::new(config.snake)?,
            config,
            clock,
            pipette: None,
            hough: HoughCircles::new(),
            field: GradientField::new(),
            rim: RimRefiner::new(),
            contour: Vec::new(),
            resampled: Vec::new(),
            dense: Vec::new(),
            dimple: DimpleFitter::new(),
            previous: None,
            frames: 0,
        })
    }

    /// Uses `template` for the pipette instead of building one from the first frame.
    pub fn set_pipette_template(&mut self, template: PipetteTemplate) -> Result<(), DeformError> {
        self.pipette = Some(PipetteDetector::new(template, self.config.pipette)?);
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Forgets the contour: the next frame starts afresh (the pipette template is kept).
    pub fn restart(&mut self) {
        self.previous = None;
        self.contour.clear();
    }

    /// Processes one 8-bit grey frame taken at pipette displacement `d_um` (see the module
    /// docs). Allocates the result; [`DeformTracker::process_into`] reuses one.
    pub fn process(&mut self, frame: ImageView<'_, u8>, d_um: f64) -> FrameResult {
        let mut out = FrameResult::default();
        self.process_into(frame, d_um, &mut out);
        out
    }

    /// [`DeformTracker::process`] into `out`, reusing its buffers: with a warmed-up tracker
    /// and result, a tracking frame does not allocate.
    pub fn process_into(&mut self, frame: ImageView<'_, u8>, d_um: f64, out: &mut FrameResult) {
        let start = self.clock.now();
        out.clear(self.frames, d_um);
        self.frames += 1;
        if frame.channels() != 1 {
            out.failures.push(DeformError::InvalidParameter {
                name: "frame channels",
                value: f64::from(frame.channels()),
                reason: "the tracker takes 8-bit grey frames",
            });
            return;
        }
        out.pipette = match self.detect_pipette(frame) {
            Ok(pose) => Some(pose),
            Err(e) => {
                out.failures.push(e);
                None
            }
        };
        let after_pipette = self.clock.now();
        out.timings.pipette_ns = nanos(start, after_pipette);

        let tracked = self.track(frame, out);
        let after_track = self.clock.now();
        if let Err(e) = tracked {
            out.failures.push(e);
            self.restart();
        }
        out.timings.track_ns = nanos(after_pipette, after_track).saturating_sub(out.timings.enhance_ns);

        if !self.contour.is_empty() {
            out.contour_px.extend_from_slice(&self.contour);
            if let Some(pose) = out.pipette {
                self.measure_dimple(pose, out);
            }
        }
        let end = self.clock.now();
        out.timings.dimple_ns = nanos(after_track, end);
        out.timings.total_ns = nanos(start, end);
    }

    fn detect_pipette(&mut self, frame: ImageView<'_, u8>) -> Result<PipettePose, DeformError> {
        if let Some(detector) = self.pipette.as_mut() {
            return detector.detect(frame);
        }
        let (template, pose) = PipetteTemplate::from_frame(frame, &self.config.pipette)?;
        self.pipette = Some(PipetteDetector::new(template, self.config.pipette)?);
        Ok(pose)
    }

    fn footprint(&self, pose: Option<PipettePose>) -> Option<PipetteFootprint> {
        pose.map(|p| PipetteFootprint {
            tip_x_px: p.tip_px.x,
            axis_y_px: p.axis_y_px,
            half_width_px: self.config.pipette.half_width_px,
        })
    }

    /// Enhancement and tracking; timings of the enhancement go into `out`.
    fn track(&mut self, frame: ImageView<'_, u8>, out: &mut FrameResult) -> Result<(), DeformError> {
        let t0 = self.clock.now();
        let (w, h) = (frame.width(), frame.height());
        let roi = match self.previous {
            Some(_) => Roi::around(&self.contour, self.config.roi_margin_px, w, h).unwrap_or(Roi::full(w, h)),
            None => Roi::full(w, h),
        };
        let footprint = self.footprint(out.pipette);
        let enhanced =
            self.enhancer
                .enhance(frame, roi, self.previous.map(|p| p.centroid), footprint.as_ref());
        out.timings.enhance_ns = nanos(t0, self.clock.now());
        let blob = enhanced?;
        if self.previous.is_none() {
            out.restarted = true;
            // The enhanced image holds the embryo alone: its bounding box (plus room for the
            // blur) is all the Hough transform needs to see.
            let mask = self.enhancer.enhanced();
            let (bx, by, bw, bh) = bounding_box(mask, HOUGH_MARGIN_PX);
            let circle = self.hough.find(
                mask.sub(bx, by, bw, bh)?,
                roi.x + bx,
                roi.y + by,
                &self.config.hough,
            )?;
            out.circle = Some(circle);
            self.seed_from_circle(circle, roi);
        }
        self.field.compute(
            self.enhancer.enhanced(),
            roi.x,
            roi.y,
            self.config.edge_blur_passes,
            self.config.w_line,
            self.config.w_edge,
        )?;
        out.snake = Some(self.snake.evolve(&mut self.contour, &self.field)?);
        if let Some(fp) = footprint {
            for p in &mut self.contour {
                *p = fp.push_out(*p);
            }
        }
        out.rim = self.rim.refine(
            &mut self.contour,
            self.enhancer.flat(),
            (roi.x, roi.y),
            footprint.as_ref(),
            &self.config.rim,
        );
        let on_rim = out.rim.refined + out.rim.on_face;
        if (on_rim as f64) < self.config.min_on_rim_share * self.contour.len() as f64 {
            return Err(DeformError::RimLost {
                on_rim,
                points: self.contour.len(),
                min_share: self.config.min_on_rim_share,
            });
        }
        resample_closed(
            &self.contour,
            self.config.point_spacing_px,
            MIN_CONTOUR_POINTS,
            MAX_CONTOUR_POINTS,
            &mut self.resampled,
        );
        std::mem::swap(&mut self.contour, &mut self.resampled);
        // Resampling cuts the corners of the contact segment; points it put inside the
        // pipette go back onto the end face.
        if let Some(fp) = footprint {
            for p in &mut self.contour {
                if fp.contains(*p, 0.0) {
                    *p = Point2::new(fp.tip_x_px, p.y);
                }
            }
        }
        let shape = Shape {
            area_px: area(&self.contour),
            perimeter_px: perimeter(&self.contour),
            centroid: vertex_mean(&self.contour).unwrap_or(blob.centroid_px),
        };
        out.area_px = shape.area_px;
        out.perimeter_px = shape.perimeter_px;
        if let Some(prev) = self.previous {
            let (area_ratio, perimeter_ratio) = (
                shape.area_px / prev.area_px,
                shape.perimeter_px / prev.perimeter_px,
            );
            let c = &self.config;
            if !(area_ratio >= c.collapse_area_ratio && perimeter_ratio >= c.collapse_perimeter_ratio) {
                return Err(DeformError::SnakeCollapsed {
                    area_ratio,
                    perimeter_ratio,
                    min_area_ratio: c.collapse_area_ratio,
                    min_perimeter_ratio: c.collapse_perimeter_ratio,
                });
            }
        }
        self.previous = Some(shape);
        Ok(())
    }

    /// Seeds the contour with the Hough circle snapped radially onto the enhanced outline:
    /// along each ray from the centre, the first step off the embryo (a deep dimple is
    /// star-shaped from the centre, the circle alone would miss it).
    fn seed_from_circle(&mut self, circle: Circle, roi: Roi) {
        let mask = self.enhancer.enhanced();
        let inside = |p: Point2<Px>| {
            let (u, v) = ((p.x - f64::from(roi.x)).round(), (p.y - f64::from(roi.y)).round());
            u >= 0.0 && v >= 0.0 && mask.get(u as u32, v as u32, 0).is_some_and(|&m| m > 127)
        };
        let c = circle.centre_px;
        let count = ((std::f64::consts::TAU * circle.radius_px / self.config.point_spacing_px).round()
            as usize)
            .clamp(MIN_CONTOUR_POINTS, MAX_CONTOUR_POINTS);
        self.contour.clear();
        let centre_inside = inside(c);
        for k in 0..count {
            let t = k as f64 / count as f64 * std::f64::consts::TAU;
            let (dx, dy) = (t.cos(), -t.sin());
            let mut r = circle.radius_px;
            if centre_inside {
                let limit = 1.5 * circle.radius_px;
                let mut s = 0.0;
                while s < limit && inside(Point2::new(c.x + s * dx, c.y + s * dy)) {
                    s += SNAP_STEP_PX;
                }
                if s < limit {
                    r = s - 0.5 * SNAP_STEP_PX;
                }
            }
            self.contour.push(Point2::new(c.x + r * dx, c.y + r * dy));
        }
    }

    fn measure_dimple(&mut self, pose: PipettePose, out: &mut FrameResult) {
        let w = self.config.pipette.half_width_px;
        // Contact: the contour reaches the end face somewhere across the pipette's width.
        let gap = axis_gap(&self.contour, pose, w);
        out.in_contact = gap.is_some_and(|g| g <= self.config.contact_gap_px);
        if !out.in_contact {
            return;
        }
        // The tangents need the free membrane next to the edges densely: the contour there is
        // resampled finely and those points are refined onto the rim again.
        resample_closed(
            &self.contour,
            DIMPLE_SPACING_PX,
            MIN_CONTOUR_POINTS,
            4 * MAX_CONTOUR_POINTS,
            &mut self.dense,
        );
        let corners = [
            Point2::new(pose.tip_px.x, pose.axis_y_px - w),
            Point2::new(pose.tip_px.x, pose.axis_y_px + w),
        ];
        let reach = self.config.dimple.fit_length_px + DIMPLE_REFINE_MARGIN_PX;
        let roi = self.enhancer.roi();
        let footprint = self.footprint(Some(pose));
        self.rim.refine_where(
            &mut self.dense,
            self.enhancer.flat(),
            (roi.x, roi.y),
            footprint.as_ref(),
            &self.config.rim,
            |p| corners.iter().any(|c| c.distance(&p) <= reach),
        );
        out.dimple = self
            .dimple
            .measure(&self.dense, pose.axis_y_px, w, pose.tip_px.x, &self.config.dimple);
        if out.dimple.is_none() {
            out.failures.push(DeformError::DimpleUndefined {
                axis_y_px: pose.axis_y_px,
                half_width_px: w,
            });
        }
    }
}

/// From the contour's crossing of the axis nearest the tip to the tip, px (negative when the
/// contour reaches past it); `None` when the contour does not cross the axis.
fn axis_gap(contour: &[Point2<Px>], pose: PipettePose, half_width_px: f64) -> Option<f64> {
    // Across the end face (axis, half-way, edges): where the membrane comes closest, since
    // near the axis the contour can stand off the face the pipette hides.
    let n = contour.len();
    [-1.0, -0.5, 0.0, 0.5, 1.0]
        .iter()
        .filter_map(|&k| {
            let y = pose.axis_y_px + k * half_width_px;
            (0..n)
                .filter_map(|i| {
                    let (a, b) = (contour[i], contour[(i + 1) % n]);
                    let (da, db) = (a.y - y, b.y - y);
                    (da != 0.0 && da * db <= 0.0).then(|| a.x + da / (da - db) * (b.x - a.x))
                })
                .map(|x| pose.tip_px.x - x)
                .min_by(|a, b| a.abs().total_cmp(&b.abs()))
        })
        .min_by(|a, b| a.total_cmp(b))
}

/// The bounding box `(x, y, width, height)` of the non-zero pixels of `mask` grown by
/// `margin`, clipped to it (the whole mask when it is empty).
fn bounding_box(mask: ImageView<'_, u8>, margin: u32) -> (u32, u32, u32, u32) {
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0u32, 0u32);
    for (y, row) in mask.rows().enumerate() {
        if let (Some(first), Some(last)) = (
            row.iter().position(|&v| v != 0),
            row.iter().rposition(|&v| v != 0),
        ) {
            x0 = x0.min(first as u32);
            x1 = x1.max(last as u32);
            y0 = y0.min(y as u32);
            y1 = y as u32;
        }
    }
    if x0 == u32::MAX {
        return (0, 0, mask.width(), mask.height());
    }
    let (x0, y0) = (x0.saturating_sub(margin), y0.saturating_sub(margin));
    let (x1, y1) = (
        (x1 + margin).min(mask.width() - 1),
        (y1 + margin).min(mask.height() - 1),
    );
    (x0, y0, x1 - x0 + 1, y1 - y0 + 1)
}

fn nanos(from: Timestamp, to: Timestamp) -> u64 {
    to.nanos.saturating_sub(from.nanos)
}
