//! What every workflow command does around the library's run: stop on Ctrl-C through the
//! safe exit, name config errors by their flags, write the report, and conclude the run
//! folder (complete, or marked `FAILED` with the reason and a non-zero exit).

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use mm_workflow::event::Ending;
use mm_workflow::observer::ObserverSummary;
use mm_workflow::{CancelToken, ConfigError};
use serde::Serialize;
use signal_hook::consts::SIGINT;
use signal_hook::iterator::Signals;

use crate::run_folder::RunFolder;

/// A cancel token that Ctrl-C trips: the run stops and lifts within one frame. A second
/// Ctrl-C after the first has been seen is handled the same way (the safe exit is running).
pub fn cancel_on_interrupt() -> CancelToken {
    let token = CancelToken::new();
    let tripped = token.clone();
    if let Ok(mut signals) = Signals::new([SIGINT]) {
        // Without the handler Ctrl-C ends the process at once, which is worse but not unsafe
        // for the simulator; on a real rig the manipulator keeps its last command.
        let _ = std::thread::Builder::new().name("ctrl-c".into()).spawn(move || {
            if signals.forever().next().is_some() {
                tripped.cancel("Ctrl-C at the terminal");
            }
        });
    }
    token
}

/// A library config error, named by the command-line flag that sets it.
pub fn flag_error(e: ConfigError) -> anyhow::Error {
    anyhow!("--{}: {}", e.parameter.replace('_', "-"), e.reason)
}

/// Writes `value` as pretty JSON to `dir/name`.
pub fn write_json<T: Serialize>(dir: &Path, name: &str, value: &T) -> Result<()> {
    let path = dir.join(name);
    let text = serde_json::to_string_pretty(value).with_context(|| format!("cannot serialise {name}"))?;
    fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// Why the run must be reported as failed, if it must.
pub fn failure_reason(ending: &Ending, observers: &ObserverSummary) -> Option<String> {
    match (ending, &observers.failure) {
        (
            Ending::Stopped {
                phase,
                reason,
                safe_exit,
                ..
            },
            _,
        ) => Some(format!(
            "stopped during {}: {reason} ({})",
            phase.name(),
            safe_exit.summary()
        )),
        (Ending::Completed, Some(f)) => Some(format!("{} could not be written: {}", f.observer, f.message)),
        (Ending::Completed, None) => None,
    }
}

/// Moves the run folder into place; a run that failed gets `FAILED` and an error naming why.
pub fn conclude(folder: RunFolder, failure: Option<String>) -> Result<PathBuf> {
    match failure {
        None => folder.finish(),
        Some(reason) => {
            let path = folder.fail(&reason)?;
            bail!("{reason}; outputs and report in {}", path.display())
        }
    }
}
