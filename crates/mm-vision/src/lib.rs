//! # mm-vision: seeing the tool
//!
//! ## Overview
//! Image primitives and the vision methods of the papers: template matching (normalised SSD,
//! zero-mean NCC), Harris corners, motion-cue tip detection, and the constant-velocity Kalman
//! filter. Depends on `mm-core` only; it never sees the simulator's ground truth.
//!
//! ## Entry points
//! - [`matching::Matcher`] with a [`matching::Template`]: exact `TM_CCOEFF_NORMED` /
//!   `TM_SQDIFF_NORMED` score maps (full frame or window) and the best match, coarse to fine.
//! - [`detect::TipDetector`]: one trait for the three detectors —
//!   [`detect::MotionCueTipDetector`] (DFTS frame difference + Harris),
//!   [`detect::TemplateDetector`] (NCC over the frame), [`geometric::GeometricDetector`] (the
//!   whole tool segmented, its far end refined; also transparent glass pipettes).
//! - [`tracker::Tracker`]: window search around the Kalman prediction, `Lost` below a score,
//!   sub-pixel by direct alignment ([`subpixel::SubpixelAligner`]).
//! - [`kalman::KalmanFilter`]: the 2-D constant-velocity filter (dissection paper eq. 8–10).
//! - [`background::Darkening`]: leaky-maximum background and darkening image `1 − G/B`, which
//!   removes a static specimen's texture so the tracker follows the tool (tissue at 40x).
//! - [`tool_axis::shank_direction`]: which way the tool's shank runs from its tip.
//! - [`focus::FocusMeasure`]: how sharp a region of interest is — DFTS's histogram variance,
//!   normalised variance, Tenengrad, Brenner, Laplacian variance ([`focus::FocusMeasureKind`]).
//! - [`segment::segment`] with [`segment::SegmentParams`] (`cells_40x()`, `nuclei()`): built-in
//!   instance segmentation of H&E images (whole cells or nuclei) to a [`mm_core::LabelImage`];
//!   [`segment::score_masks`]: AP@0.5, precision, recall, mean IoU against ground truth.
//! - [`filters`] (5x5 Gaussian as OpenCV, Sobel, differences), [`harris::Harris`] (as
//!   `cv2.cornerHarris`), [`integral::IntegralImage`], [`pyramid::Pyramid`]: the primitives.
//!
//! ## Conventions
//! Images are [`mm_core::ImageView`]s of 8-bit grey samples; positions are
//! [`mm_core::Point2<mm_core::Px>`] in the image frame (x right, y down, origin at the centre of
//! the top-left pixel). Buffers are owned by the operators and reused, so per-frame calls do not
//! allocate once warmed up.
//!
//! ## Example
//! ```
//! use mm_core::{ImageView, Point2, Timestamp};
//! use mm_vision::tracker::{Tracker, TrackerParams};
//!
//! // A bright spot on a dark field, moving right by 1.5 px.
//! let spot = |cx: f64| -> Vec<u8> {
//!     (0..96 * 64)
//!         .map(|i| {
//!             let (x, y) = ((i % 96) as f64, (i / 96) as f64);
//!             (20.0 + 200.0 * (-((x - cx).powi(2) + (y - 30.0).powi(2)) / 18.0).exp()) as u8
//!         })
//!         .collect()
//! };
//! let params = TrackerParams { template_size_px: 16, window_size_px: 40, ..TrackerParams::default() };
//! let first = spot(40.0);
//! let view = ImageView::from_slice(&first, 96, 64, 1).unwrap();
//! let mut tracker = Tracker::start(view, Timestamp::ZERO, Point2::new(40.0, 30.0), params).unwrap();
//! let next = spot(41.5);
//! let update = tracker.step(ImageView::from_slice(&next, 96, 64, 1).unwrap(), Timestamp::from_nanos(33_000_000)).unwrap();
//! assert!(update.measured.unwrap().distance(&Point2::new(41.5, 30.0)) < 0.05);
//! ```
#![deny(missing_docs)]

pub mod background;
pub mod detect;
pub mod error;
pub mod filters;
pub mod focus;
pub mod geometric;
pub mod harris;
pub mod integral;
pub mod kalman;
pub mod matching;
pub mod morphology;
pub mod motion_cue;
pub mod pyramid;
pub mod segment;
pub mod subpixel;
pub mod tool_axis;
pub mod tracker;

pub use error::VisionError;
