//! # mm-plan: cutting paths from cell masks or clicked outlines
//!
//! ## Overview
//! Trajectory planning of the dissection paper (§III-C, Algorithm 1): for every selected cell of
//! an instance label image, a closed, smooth path for the needle that encloses the whole cell,
//! keeps a margin from it and from every other selected cell, never crosses another cell's
//! path, and turns no tighter than the needle can follow; then an order of the cuts that keeps
//! the travel between them short, with lift-and-move transits. Cells that cannot be enclosed
//! safely are listed with a reason, never dropped. A verifier measures any path against the
//! mask. Depends on `mm-core` only.
//!
//! Per cell (Algorithm 1's steps; the construction is documented in `src/offset.rs`):
//! 1. `findContours` + `Enclose`: the exact Euclidean distance field of the cell's pixels; the
//!    region within the offset distance, closed and then opened morphologically by a disc a
//!    little larger than the turning radius (so it bends no tighter either way), traced at
//!    sub-pixel precision. Pieces are bridged and holes filled, so the cell is enclosed as a
//!    whole. A cell touching the image border is refused (it continues out of view; a contour
//!    closed along the border would cut through the unseen part).
//! 2. `Split`: near another selected cell, the region is cut back to this cell's side of the
//!    bisector, shifted so the two paths keep `separation_px` apart, and rounded again (open,
//!    close, open). A selected neighbour nearer than two margins and the separation is refused
//!    before any geometry ([`RefusalReason::NeighbourTooClose`]).
//! 3. `Sample`: uniform resampling to control points every `control_spacing_px`.
//! 4. `BezierSpline`: a closed uniform cubic B-spline, each segment a cubic Bézier curve
//!    (eq. 11–13); see [`smooth`] for why not one Bézier curve of degree n.
//! 5. Verify ([`verify`]); a path failing any requirement is refused with the measured values.
//!
//! The minimum turning radius is enforced three ways: the morphology gives the region radius
//! ≥ 1.12 × the limit on both sides; the spline only averages its control points (it never
//! overshoots as an interpolating spline would), and control points are ≥ 3 grid steps apart,
//! so grid ripple adds ≲ 6 % curvature; and the verifier measures the closed-form curvature
//! every ≤ 0.2 px and refuses the cell if it still exceeds the limit.
//!
//! ## Entry points
//! - [`plan`]: label image + [`Selection`] + [`PlanParams`] → [`Plan`] (ordered cuts,
//!   transits, refusals).
//! - [`mask_parts`]: the number of separate blobs of each label, so a caller planning a user's
//!   label image can refuse a split label ([`RefusalReason::SplitIntoParts`]) rather than let
//!   [`plan`] bridge its pieces (`micromanip plan` does).
//! - [`plan_manual`]: clicked outline points → one [`CellPath`] with the same guarantees;
//!   [`manual_outline_labels`] gives the mask it is planned and verified against.
//! - [`verify_path`], [`verify_plan`], [`Verifier`]: measured clearance, curvature, enclosure,
//!   self-crossings and view inset; [`PathCheck::failure`] names the first unmet requirement.
//! - [`well_separated_cells`]: a selection whose cells can each be planned as if alone.
//! - [`swept_for_slot`]: cells extended so a tilted needle's slot behind its apex stays clear of them.
//! - [`Plan::assemble`] / [`cut_order`]: order paths from several sources (nearest neighbour,
//!   then 2-opt and Or-opt); [`Plan::steps`]: move-above / lower / cut / lift steps for a
//!   controller.
//! - [`Plan::to_robot`]: the plan in µm through an `Affine2<Um, Px>` (e.g. from calibration);
//!   [`CellPath::points`] are the px points for a CSV.
//!
//! ## Conventions
//! - Image frame, pixels: x right, y down, origin at the centre of the top-left pixel; pixel
//!   `(c, r)` covers `[c − 0.5, c + 0.5] × [r − 0.5, r + 0.5]`, and clearances are measured to
//!   those squares. Label 0 is background.
//! - Every path runs **clockwise on screen** (positive shoelace area in image coordinates) and
//!   starts at its **topmost point** (smallest y, leftmost of equals), heading +x; it ends where
//!   it starts, and [`CellPath::points`] repeats the start at the end.
//! - Lengths are in px ([`PlanParams`]); curvature in 1/px; µm only after [`Plan::to_robot`].
//! - Serde: points are `[x, y]`; plans, checks and refusals serialise to JSON.
//!
//! ## Example
//! ```
//! use mm_core::{Affine2, LabelImage, Point2, Px, Um, Vector2};
//! use mm_plan::{plan, verify_plan, PlanParams, Selection};
//!
//! // Two round cells, far apart, in a 120 × 80 mask.
//! let mut labels = LabelImage::zeros(120, 80).unwrap();
//! for (label, cx, cy) in [(1, 30, 40), (2, 85, 35)] {
//!     for y in cy - 8..=cy + 8 {
//!         for x in cx - 8..=cx + 8 {
//!             if (x - cx) * (x - cx) + (y - cy) * (y - cy) <= 64 {
//!                 labels.set(x as u32, y as u32, label);
//!             }
//!         }
//!     }
//! }
//! let params = PlanParams::new(3.0, 4.0); // 3 px margin, 4 px turning radius
//! let plan = plan(&labels, &Selection::All, &params, Some(Point2::new(0.0, 0.0))).unwrap();
//! assert_eq!(plan.cuts.len(), 2);
//! assert!(plan.refused.is_empty());
//!
//! let check = verify_plan(&labels, &plan);
//! assert!(check.passes(&params));
//! assert!(check.paths.iter().all(|p| p.min_clearance_px >= 3.0 && p.cell_pixels_outside == 0));
//!
//! // 0.2 µm per pixel into the robot frame.
//! let robot_from_image = Affine2::<Um, Px>::new([[0.2, 0.0], [0.0, 0.2]], Vector2::new(0.0, 0.0));
//! let robot = plan.to_robot(&robot_from_image);
//! assert!((robot.cuts[0].length_um - 0.2 * plan.cuts[0].length_px).abs() < 0.1);
//! ```
#![deny(missing_docs)]

mod contour;
pub mod error;
mod field;
pub mod geometry;
pub mod manual;
mod offset;
pub mod order;
pub mod params;
pub mod path;
pub mod planner;
pub mod refusal;
pub mod robot;
mod serde_px;
pub mod slot;
pub mod smooth;
pub mod verify;

pub use error::PlanError;
pub use manual::{manual_outline_labels, plan_manual};
pub use offset::mask_parts;
pub use order::{cut_order, travel_length, Step, Transit};
pub use params::PlanParams;
pub use path::{path_from_outline, CellPath, PathSource};
pub use planner::{plan, well_separated_cells, Plan, Selection};
pub use refusal::{Refusal, RefusalReason};
pub use robot::{RobotCut, RobotPlan, RobotTransit};
pub use slot::swept_for_slot;
pub use smooth::ClosedBSpline;
pub use verify::{
    verify_path, verify_plan, NeighbourClearance, PathCheck, PathSeparation, PlanCheck, Verifier,
};
