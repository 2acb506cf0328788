//! The command line's observers: the terminal (progress bar, warnings, cell results) and the
//! run folder's per-frame files (`trace.csv`, `commands.csv`), fed by the run's events on
//! their own threads (`mm_workflow::observer`).

use std::fs;
use std::io::{BufWriter, IsTerminal};
use std::path::{Path, PathBuf};
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use mm_rig::Command;
use mm_workflow::event::{Ending, Event};
use mm_workflow::trace::TraceRow;
use mm_workflow::{Delivery, Observer, ObserverError, Observers};
use serde::Serialize;

/// Progress, warnings and results on the terminal (standard error).
#[derive(Debug)]
pub struct Terminal {
    bar: ProgressBar,
    interactive: bool,
    phase: &'static str,
    frames: u64,
}

impl Terminal {
    /// A progress bar when standard error is a terminal; plain lines otherwise.
    pub fn new() -> Self {
        let interactive = std::io::stderr().is_terminal();
        let bar = if interactive {
            ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr())
        } else {
            ProgressBar::hidden()
        };
        let style = ProgressStyle::with_template(
            "{spinner} {prefix:>10} [{bar:28}] {pos}/{len} {msg} · {elapsed} · ETA {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
        bar.set_style(style);
        bar.enable_steady_tick(Duration::from_millis(200));
        Self {
            bar,
            interactive,
            phase: "setup",
            frames: 0,
        }
    }

    fn line(&self, text: &str) {
        if self.interactive {
            self.bar.println(text);
        } else {
            eprintln!("{text}");
        }
    }
}

impl Default for Terminal {
    fn default() -> Self {
        Self::new()
    }
}

impl Observer for Terminal {
    fn name(&self) -> String {
        "terminal".into()
    }

    fn delivery(&self) -> Delivery {
        Delivery::BestEffort
    }

    fn on_event(&mut self, event: &Event) -> Result<(), ObserverError> {
        match event {
            Event::Phase { phase } => {
                self.phase = phase.name();
                self.bar.set_prefix(self.phase);
            }
            Event::Frame(_) => {
                self.frames += 1;
                if self.frames.is_multiple_of(30) {
                    self.bar.set_message(format!("frame {}", self.frames));
                }
            }
            Event::Progress(p) => {
                self.bar.set_length(p.total);
                self.bar.set_position(p.done);
                self.bar
                    .set_message(format!("{} · frame {}", p.unit.name(), self.frames));
            }
            Event::Info { message } => self.line(message),
            Event::Warning { message } => self.line(&format!("warning: {message}")),
            Event::CellStarted { cell, index, count } => {
                self.line(&format!(
                    "cell {cell} ({} of {count}): moving to the start",
                    index + 1
                ));
            }
            Event::CellFinished {
                cell,
                completed,
                outcome,
                path_error_mean_um,
            } => self.line(&format!(
                "cell {cell}: {}{}; path error mean {}",
                if *completed { "cut" } else { "not completed" },
                outcome.as_deref().map_or(String::new(), |o| format!(", {o}")),
                path_error_mean_um.map_or("n/a".into(), |e| format!("{e:.3} µm"))
            )),
            Event::Calibrated {
                method,
                residual_mean_um,
                points,
                ..
            } => self.line(&format!(
                "calibrated ({method}) on {points} points: residual mean {residual_mean_um:.3} µm"
            )),
            Event::Aborted { phase, reason, .. } => {
                self.line(&format!("stopping during {}: {reason}", phase.name()));
            }
            Event::SafeExit(report) => self.line(&format!("safe exit: {}", report.summary())),
            Event::Finished { ending } => {
                self.bar.finish_and_clear();
                if let Ending::Stopped { .. } = ending {
                    self.line("the run stopped early; the report says why");
                }
            }
            _ => {}
        }
        Ok(())
    }
}

/// `trace.csv`: the run's trace rows, one a frame, flushed row by row.
#[derive(Debug)]
pub struct TraceCsv {
    path: PathBuf,
    writer: Option<csv::Writer<BufWriter<fs::File>>>,
}

impl TraceCsv {
    /// Writes to `path` once the first row arrives.
    pub fn new(path: PathBuf) -> Self {
        Self { path, writer: None }
    }

    fn write<R: Serialize>(&mut self, row: &R) -> Result<(), ObserverError> {
        let path = &self.path;
        let fail =
            |e: &dyn std::fmt::Display| ObserverError::new(format!("cannot write {}: {e}", path.display()));
        if self.writer.is_none() {
            let file = fs::File::create(path).map_err(|e| fail(&e))?;
            self.writer = Some(csv::Writer::from_writer(BufWriter::new(file)));
        }
        let Some(w) = self.writer.as_mut() else {
            return Ok(());
        };
        w.serialize(row).map_err(|e| fail(&e))?;
        w.flush().map_err(|e| fail(&e))
    }
}

impl Observer for TraceCsv {
    fn name(&self) -> String {
        file_name(&self.path)
    }

    fn on_event(&mut self, event: &Event) -> Result<(), ObserverError> {
        match event {
            Event::Trace(TraceRow::Track(r)) => self.write(r),
            Event::Trace(TraceRow::Dissect(r)) => self.write(r),
            Event::Trace(TraceRow::Dfts(r)) => self.write(r),
            _ => Ok(()),
        }
    }
}

/// A command row of `commands.csv`.
#[derive(Serialize)]
struct CommandRow {
    after_frame: Option<u64>,
    time_s: f64,
    command: &'static str,
    x_um: Option<f64>,
    y_um: Option<f64>,
    z_um: Option<f64>,
    speed_um_per_s: Option<f64>,
    accepted: bool,
}

/// `commands.csv`: every command that reached the manipulator, after the guard.
#[derive(Debug)]
pub struct CommandsCsv {
    path: PathBuf,
    writer: Option<csv::Writer<BufWriter<fs::File>>>,
}

impl CommandsCsv {
    /// Writes to `path`.
    pub fn new(path: PathBuf) -> Self {
        Self { path, writer: None }
    }
}

impl Observer for CommandsCsv {
    fn name(&self) -> String {
        file_name(&self.path)
    }

    fn on_event(&mut self, event: &Event) -> Result<(), ObserverError> {
        let Event::Command(c) = event else {
            return Ok(());
        };
        let path = &self.path;
        let fail =
            |e: &dyn std::fmt::Display| ObserverError::new(format!("cannot write {}: {e}", path.display()));
        if self.writer.is_none() {
            let file = fs::File::create(path).map_err(|e| fail(&e))?;
            self.writer = Some(csv::Writer::from_writer(BufWriter::new(file)));
        }
        let Some(w) = self.writer.as_mut() else {
            return Ok(());
        };
        let (command, target, speed) = match c.sent.unwrap_or(c.requested) {
            Command::MoveTo {
                target,
                speed_um_per_s,
            } => ("move_to", Some(target.to_array()), Some(speed_um_per_s)),
            Command::Velocity { velocity_um_per_s: v } => ("velocity", Some([v.x, v.y, v.z]), Some(v.norm())),
            Command::Stop => ("stop", None, None),
        };
        w.serialize(CommandRow {
            after_frame: c.after_frame,
            time_s: c.time_s,
            command,
            x_um: target.map(|t| t[0]),
            y_um: target.map(|t| t[1]),
            z_um: target.map(|t| t[2]),
            speed_um_per_s: speed,
            accepted: c.accepted,
        })
        .map_err(|e| fail(&e))
    }

    fn finish(&mut self) -> Result<(), ObserverError> {
        if let Some(w) = self.writer.as_mut() {
            w.flush()
                .map_err(|e| ObserverError::new(format!("cannot write {}: {e}", self.path.display())))?;
        }
        Ok(())
    }
}

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// The observers of a command-line run writing into `folder`: the terminal, `trace.csv` and
/// `commands.csv`, and with `record` the recorder (`record/`).
pub fn standard(folder: &Path, record: bool) -> anyhow::Result<Observers> {
    let mut observers = Observers::default();
    observers.add(Box::new(Terminal::new()))?;
    observers.add(Box::new(TraceCsv::new(folder.join("trace.csv"))))?;
    observers.add(Box::new(CommandsCsv::new(folder.join("commands.csv"))))?;
    if record {
        observers.add(Box::new(crate::record::Recorder::create(folder)?))?;
    }
    Ok(observers)
}
