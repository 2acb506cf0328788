//! # mm-rig: the devices of a microscope rig, as small traits
//!
//! ## Overview
//! Workflows are written once against these traits, so the same code drives the simulator
//! (`mm-sim`), a recorded sequence ([`ReplayCamera`]) and real hardware. Every driver maps its
//! faults to a [`RigErrorKind`], so a workflow can stop motion safely without knowing the driver.
//!
//! ## Entry points
//! - [`Camera`]: grab the next frame into a caller-owned [`mm_core::Frame`].
//! - [`Manipulator`]: position, absolute/relative/velocity moves, stop, limits, status.
//! - [`Focus`]: the objective's z (the tool's z moves through the manipulator).
//! - [`Guarded`]: wraps a manipulator so every command is clamped to configured workspace and
//!   speed limits before it reaches the device.
//! - [`ReplayCamera`]: plays a folder of PNG/TIFF frames (8- or 16-bit) in name order.
//! - [`FolderCamera`]: follows a folder another program is writing frames into (live).
//! - [`RecordingManipulator`]: a fake that logs commands, for safety tests.
//! - [`script::MotionScript`]: scripted motions (line, square, circle, steps) by frame.
//!
//! ## Conventions
//! Positions are [`mm_core::Point3<Um>`] in the robot frame; speeds in µm/s along the path;
//! focus z in µm.
//!
//! ## Example
//! ```
//! use mm_core::Point3;
//! use mm_rig::{Command, Guarded, Manipulator, MotionLimits, RecordingManipulator, Workspace};
//!
//! let limits = MotionLimits {
//!     workspace: Workspace { min: Point3::new(0.0, 0.0, 0.0), max: Point3::new(100.0, 100.0, 100.0) },
//!     max_speed_um_per_s: 50.0,
//! };
//! let mut arm = Guarded::new(RecordingManipulator::new(limits), limits).unwrap();
//! arm.move_to(Point3::new(120.0, 10.0, 10.0), 80.0).unwrap();
//! assert_eq!(
//!     arm.inner().commands()[0],
//!     Command::MoveTo { target: Point3::new(100.0, 10.0, 10.0), speed_um_per_s: 50.0 }
//! );
//! ```
#![deny(missing_docs)]

pub mod camera;
pub mod error;
pub mod focus;
pub mod folder;
pub mod limits;
pub mod manipulator;
pub mod recording;
pub mod replay;
pub mod script;

pub use camera::{Camera, CameraFormat};
pub use error::{DeviceError, RigError, RigErrorKind};
pub use focus::Focus;
pub use folder::{FolderCamera, FolderConfig};
pub use limits::{Adjustment, GuardError, Guarded};
pub use manipulator::{Command, Manipulator, ManipulatorStatus, MotionLimits, Workspace};
pub use recording::RecordingManipulator;
pub use replay::ReplayCamera;
