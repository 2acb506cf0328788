//! # mm-deform: tracking and describing an embryo's deformation during injection
//!
//! ## Overview
//! The analysis of Karimirad et al., "A vision-based methodology to dynamically track and
//! describe cell deformation during cell micromanipulation" (paper Fig. 3): per frame, the
//! injection pipette is found by template matching (eq. 1), the image is enhanced (flattened
//! illumination, threshold, morphology, the embryo redrawn), the membrane is tracked by a
//! Kass–Witkin–Terzopoulos Snake initialised from a Hough circle on the first frame and from
//! the previous contour afterwards, and the dimple angle α is measured where the pipette
//! presses on the membrane; over a run, `ln α` is regressed on the displacement (eq. 2) and the
//! radius (eq. 3), reported as in the paper's Table 2. Depends on `mm-core` and `mm-vision`
//! only; it never sees the simulator's ground truth.
//!
//! ## Entry points
//! - [`DeformTracker`] with a [`TrackerConfig`] ([`TrackerConfig::for_optics`]): the whole
//!   per-frame pipeline, `process(frame, d_um) -> FrameResult` (contour, tip, α, per-step
//!   timings from an injected [`mm_core::Clock`], failures that do not stop the run);
//!   `process_into` reuses the result and does not allocate once warmed up.
//! - [`pipette::PipetteDetector`] with a [`pipette::PipetteTemplate`] (automatic from a frame,
//!   or a user template with its tip offset): the tip and axis in every frame.
//! - [`enhance::Enhancer`]: flattened, binarised, morphologically cleaned embryo redrawn on
//!   black, in a region of interest; [`illumination::Illumination`] the background estimate.
//! - [`hough::HoughCircles`]: the gradient Hough circle of the undeformed embryo.
//! - [`snake::Snake`]: the semi-implicit active contour (cyclic pentadiagonal system factored
//!   once per size and parameters), in a [`snake::field::GradientField`] (bilinear, for
//!   tracking) or a [`snake::skimage::SkimageField`] (the same iteration as scikit-image's
//!   `active_contour`, for comparison).
//! - [`rim::RimRefiner`]: snake points moved onto the membrane's dark rim, kept off the pipette.
//! - [`dimple::DimpleFitter`] (or [`dimple::dimple_angle`] with fresh buffers): α from the
//!   contour and the pipette, a circle fitted to the free membrane next to each edge.
//! - [`regress::fit_eq2`], [`regress::fit_eq3`], [`regress::ols`]: the regression with
//!   standard errors, t and P values (Student t from [`stats`]), `S`, `R²`, adjusted `R²`.
//! - [`contour`]: area, perimeter, even resampling, distance between contours;
//!   [`morphology::Morphology`]: disk morphology, hole filling and labelling with reused buffers.
//!
//! ## Conventions
//! Image frame in pixels (x right, y down, origin at the centre of the top-left pixel; points
//! are [`mm_core::Point2<mm_core::Px>`]); the injection pipette enters horizontally from the
//! right border; displacements and radii in µm where named so; the dimple angle in degrees
//! (the paper's unit); timings in nanoseconds of the injected clock. Contours are closed
//! (the last point joins the first) and evenly spaced.
//!
//! ## Example
//! ```
//! use mm_deform::regress::fit_eq2;
//!
//! // Dimple angles following the paper's eq. 2 exactly: the regression recovers it.
//! let d: Vec<f64> = (0..=80).map(|i| f64::from(i) * 10.0).collect();
//! let alpha: Vec<f64> = d.iter().map(|d| (1.573e-6 * d * d - 0.00275147 * d + 5.29055).exp()).collect();
//! let fit = fit_eq2(&d, &alpha).unwrap();
//! assert!((fit.term("d").unwrap().coef + 0.00275147).abs() < 1e-9);
//! assert!(fit.r_squared > 0.999_999);
//!
//! // The tracker takes 8-bit grey frames and reports failures per frame, not panics.
//! let mut tracker = mm_deform::DeformTracker::new(mm_deform::TrackerConfig::default()).unwrap();
//! let blank = vec![190u8; 320 * 240];
//! let frame = mm_core::ImageView::from_slice(&blank, 320, 240, 1).unwrap();
//! let result = tracker.process(frame, 0.0);
//! assert!(result.contour_px.is_empty() && !result.failures.is_empty());
//! ```
#![deny(missing_docs)]

pub mod config;
pub mod contour;
pub mod dimple;
pub mod enhance;
pub mod error;
pub mod hough;
pub mod illumination;
/// Disk morphology, hole filling and labelling (shared with the segmentation: `mm-vision`'s).
pub use mm_vision::morphology;
pub mod pipette;
pub mod regress;
pub mod rim;
pub mod snake;
pub mod stats;
pub mod tracker;

pub use config::TrackerConfig;
pub use error::DeformError;
pub use tracker::{DeformTracker, FrameResult, StepTimings};
