//! What a run records: every command that reached the device (`commands.csv`) and every
//! frame of the servo, the stop and the lift (`trace.csv`, flushed row by row).

use std::cell::{Cell, RefCell};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use anyhow::{Context, Result};
use mm_core::{Clock, Point2, Point3, Px, SimClock, Um, Vector3};
use mm_rig::{Command, Manipulator, ManipulatorStatus, MotionLimits};

use super::path::segment_name;

/// A command as it reached the device.
#[derive(Clone, Copy, Debug)]
pub(super) struct SentCommand {
    pub(super) after_frame: Option<u64>,
    pub(super) time_s: f64,
    pub(super) command: Command,
    pub(super) accepted: bool,
}

/// A manipulator that logs every command it passes on (inside the guard: what the device got).
#[derive(Debug)]
pub(super) struct Logged<M: Manipulator> {
    pub(super) inner: M,
    pub(super) clock: SimClock,
    pub(super) last_frame: Rc<Cell<Option<u64>>>,
    pub(super) log: Rc<RefCell<Vec<SentCommand>>>,
}

impl<M: Manipulator> Logged<M> {
    fn record<T, E>(&self, command: Command, result: Result<T, E>) -> Result<T, E> {
        self.log.borrow_mut().push(SentCommand {
            after_frame: self.last_frame.get(),
            time_s: self.clock.now().as_secs_f64(),
            command,
            accepted: result.is_ok(),
        });
        result
    }
}

impl<M: Manipulator> Manipulator for Logged<M> {
    type Error = M::Error;

    fn position(&mut self) -> Result<Point3<Um>, Self::Error> {
        self.inner.position()
    }

    fn move_to(&mut self, target: Point3<Um>, speed_um_per_s: f64) -> Result<(), Self::Error> {
        let result = self.inner.move_to(target, speed_um_per_s);
        self.record(
            Command::MoveTo {
                target,
                speed_um_per_s,
            },
            result,
        )
    }

    fn move_velocity(&mut self, velocity_um_per_s: Vector3<Um>) -> Result<(), Self::Error> {
        let result = self.inner.move_velocity(velocity_um_per_s);
        self.record(Command::Velocity { velocity_um_per_s }, result)
    }

    fn stop(&mut self) -> Result<(), Self::Error> {
        let result = self.inner.stop();
        self.record(Command::Stop, result)
    }

    fn limits(&self) -> MotionLimits {
        self.inner.limits()
    }

    fn status(&mut self) -> Result<ManipulatorStatus, Self::Error> {
        self.inner.status()
    }
}

/// One frame of the servo (and of the stop and lift after it).
#[derive(Clone, Debug, Default)]
pub(super) struct FrameRecord {
    pub(super) frame: u64,
    /// Simulated time of the frame (exposure start), s.
    pub(super) time_s: f64,
    pub(super) phase: &'static str,
    /// The path segment whose reference is in force (None in transit, stop, lift).
    pub(super) segment: Option<usize>,
    pub(super) state: &'static str,
    pub(super) score: Option<f64>,
    pub(super) tracked_px: Option<Point2<Px>>,
    pub(super) true_px: Option<Point2<Px>>,
    pub(super) true_focus_offset_um: Option<f64>,
    pub(super) ref_px: Option<Point2<Px>>,
    pub(super) ref_um: Option<Point2<Um>>,
    pub(super) tracked_to_path_px: Option<f64>,
    pub(super) tracking_error_px: Option<f64>,
    pub(super) tracking_error_euclidean_px: Option<f64>,
    pub(super) path_error_px: Option<f64>,
    pub(super) z_offset_um: f64,
    pub(super) command: Option<Vector3<Um>>,
}

/// `trace.csv`, a row per frame, flushed every row.
pub(super) struct Trace {
    pub(super) file: std::io::BufWriter<fs::File>,
    pub(super) path: PathBuf,
}

impl Trace {
    pub(super) fn create(path: PathBuf) -> Result<Self> {
        let mut file = std::io::BufWriter::new(
            fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?,
        );
        writeln!(
            file,
            "frame,time_s,phase,segment,state,score,tracked_x_px,tracked_y_px,true_x_px,true_y_px,\
             ref_x_px,ref_y_px,ref_x_um,ref_y_um,tracked_to_path_px,tracking_error_px,path_error_px,\
             true_focus_offset_um,z_offset_um,u_x_um_per_s,u_y_um_per_s,u_z_um_per_s"
        )
        .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(Self { file, path })
    }

    pub(super) fn write(&mut self, r: &FrameRecord) -> Result<()> {
        let f = |v: Option<f64>, digits: usize| v.map_or(String::new(), |v| format!("{v:.digits$}"));
        let segment = r.segment.map_or(String::new(), segment_name);
        writeln!(
            self.file,
            "{},{:.5},{},{segment},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3},{},{},{}",
            r.frame,
            r.time_s,
            r.phase,
            r.state,
            f(r.score, 5),
            f(r.tracked_px.map(|p| p.x), 4),
            f(r.tracked_px.map(|p| p.y), 4),
            f(r.true_px.map(|p| p.x), 4),
            f(r.true_px.map(|p| p.y), 4),
            f(r.ref_px.map(|p| p.x), 4),
            f(r.ref_px.map(|p| p.y), 4),
            f(r.ref_um.map(|p| p.x), 4),
            f(r.ref_um.map(|p| p.y), 4),
            f(r.tracked_to_path_px, 4),
            f(r.tracking_error_px, 4),
            f(r.path_error_px, 4),
            f(r.true_focus_offset_um, 2),
            r.z_offset_um,
            f(r.command.map(|c| c.x), 3),
            f(r.command.map(|c| c.y), 3),
            f(r.command.map(|c| c.z), 3),
        )
        .and_then(|()| self.file.flush())
        .with_context(|| format!("cannot write {}", self.path.display()))
    }
}

/// `commands.csv`: every command the workflow sent through the guard.
pub(super) fn write_commands(log: &[SentCommand], path: &Path) -> Result<()> {
    let mut text = String::from("after_frame,time_s,command,x_um,y_um,z_um,speed_um_per_s,accepted\n");
    for c in log {
        let frame = c.after_frame.map_or(String::new(), |f| f.to_string());
        let row = match c.command {
            Command::MoveTo {
                target,
                speed_um_per_s,
            } => format!(
                "move_to,{:.4},{:.4},{:.4},{speed_um_per_s:.3}",
                target.x, target.y, target.z
            ),
            Command::Velocity { velocity_um_per_s: v } => {
                format!("velocity,{:.4},{:.4},{:.4},{:.3}", v.x, v.y, v.z, v.norm())
            }
            Command::Stop => "stop,,,,".to_owned(),
        };
        text.push_str(&format!("{frame},{:.5},{row},{}\n", c.time_s, c.accepted));
    }
    fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}
