//! # mm-workflow: the workflows as a library over any rig
//!
//! ## Overview
//! Each workflow of micromanip (`calibrate`, `track`, `focus`, `dissect`, `dfts`, `deform`)
//! is a function over the rig traits of `mm-rig` (`Camera`, `Manipulator`, `Focus`): a typed
//! config in, a typed report out. The command line, the web UI and the tests are only its
//! callers (ripgrep's searcher and its `Sink` are the model): a workflow knows nothing about
//! terminals or files. What happens during a run goes to [`Observer`]s as typed [`Event`]s;
//! a [`CancelToken`] stops it within one frame; and every way a run can end early goes
//! through one safe exit that stops the tool and lifts it clear ([`Run::finish`]).
//!
//! ## Entry points
//! - [`Rig`]: the devices behind the workspace and speed guard, with optional ground truth
//!   ([`Evaluator`]) and fault injection ([`Disturbance`]) plugged in from outside.
//! - [`Run`]: one workflow's run on a rig: frame loop services, events, cancel, safe exit.
//! - [`Observers`], [`Observer`]: watchers on their own threads; they never stall the loop.
//! - [`sim::sim_rig`]: the simulator as a rig (the only place that names `mm-sim` types).
//! - [`follow::TipFollower`]: detector + tracker, the tip in every frame.
//!
//! ## Conventions
//! Image points are `Point2<Px>`, robot points `Point3<Um>`; configs name their units
//! (`speed_um_per_s`); ground truth reaches a workflow only through the [`Evaluator`] and
//! only for the report's `true_*` figures.
//!
//! ## Example
//! ```
//! use mm_workflow::{CancelToken, Observers, Run, Workflow};
//! use mm_workflow::sim::sim_rig;
//! use mm_sim::{Scene, SimConfig};
//!
//! let mut config = SimConfig::for_scene(Scene::Dfts);
//! config.camera.width_px = 160;
//! config.camera.height_px = 128;
//! let (mut rig, _sim) = sim_rig(config, 7, "dfts", Vec::new()).unwrap();
//! let mut run = Run::start(&mut rig, Workflow::Track, Observers::default(), CancelToken::new());
//! let result = (|| {
//!     for _ in 0..3 {
//!         run.grab()?;
//!     }
//!     Err(mm_workflow::Abort::failed("stopping here"))
//! })();
//! let ending = run.finish(result);
//! assert!(!ending.is_completed());
//! run.close();
//! ```
#![deny(missing_docs)]

mod abort;
pub mod calibrate;
pub mod cancel;
pub mod config;
pub mod deform;
pub mod dfts;
pub mod dissect;
pub mod event;
pub mod focus;
pub mod follow;
pub mod hooks;
pub mod latch;
pub mod metrics;
pub mod moves;
pub mod observer;
pub mod replay;
pub mod rig;
pub mod run;
mod safe_exit;
pub mod servo;
pub mod sim;
pub mod trace;
pub mod track;

pub use cancel::CancelToken;
pub use config::ConfigError;
pub use event::{AbortCause, Ending, Event, Phase, SafeExitReport, Workflow};
pub use hooks::{Disturbance, Evaluator, Pace, RealTime, RecordedTruth, TrueTip};
pub use latch::StopLatch;
pub use observer::{Delivery, FrameInterest, Observer, ObserverError, Observers};
pub use rig::{JogError, NoFocus, NoManipulator, Rig, RigInfo};
pub use run::{Abort, Run, SafeExitPlan};
