//! Run folders written atomically: a run works in a hidden sibling folder and moves it into
//! place when it ends, so no half-written folder ever looks complete.
//!
//! - The work folder is made before the run starts, so an output that cannot be written is
//!   found before anything moves.
//! - `--out` may not be (or lie inside) an input of the run.
//! - A run that ends early (an error, a stop) still moves its folder into place, with a
//!   `FAILED` file saying why beside what it measured.
//! - `--overwrite` replaces the whole old folder (no stale files), and only once the new one
//!   is complete; without it an existing non-empty folder is refused.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

/// The marker a failed run leaves in its folder.
pub const FAILED_FILE: &str = "FAILED";

/// A run folder being written.
#[derive(Debug)]
pub struct RunFolder {
    target: PathBuf,
    work: PathBuf,
    overwrite: bool,
    done: bool,
}

fn canonical_or_self(p: &Path) -> PathBuf {
    fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

impl RunFolder {
    /// Prepares `out` for a run: refuses a non-empty folder without `overwrite`, refuses an
    /// `out` that is one of `inputs` (or holds one), and makes the work folder beside it.
    pub fn create(out: &Path, overwrite: bool, inputs: &[&Path]) -> Result<Self> {
        if out.exists() && !out.is_dir() {
            bail!("output exists and is not a folder: {}", out.display());
        }
        let target = if out.is_absolute() {
            out.to_path_buf()
        } else {
            std::env::current_dir()
                .context("cannot read the current folder")?
                .join(out)
        };
        let out_canonical = canonical_or_self(&target);
        for input in inputs {
            let input = canonical_or_self(input);
            if input == out_canonical || input.starts_with(&out_canonical) {
                bail!(
                    "--out would replace an input of the run ({}); choose another output folder: {}",
                    input.display(),
                    out.display()
                );
            }
        }
        if target.is_dir() {
            let non_empty = fs::read_dir(&target)
                .with_context(|| format!("cannot list {}", target.display()))?
                .next()
                .is_some();
            if non_empty && !overwrite {
                bail!(
                    "output folder is not empty (pass --overwrite to replace it): {}",
                    out.display()
                );
            }
        }
        let parent = target
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        fs::create_dir_all(&parent).with_context(|| format!("cannot create folder {}", parent.display()))?;
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into());
        let work = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if work.exists() {
            fs::remove_dir_all(&work).with_context(|| format!("cannot clear {}", work.display()))?;
        }
        fs::create_dir(&work).with_context(|| {
            format!(
                "cannot write the output folder (is {} writable?): {}",
                parent.display(),
                out.display()
            )
        })?;
        Ok(Self {
            target,
            work,
            overwrite,
            done: false,
        })
    }

    /// Where to write while the run goes on.
    pub fn path(&self) -> &Path {
        &self.work
    }

    /// Where the folder will be once finished.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// The run completed: moves the folder into place.
    pub fn finish(mut self) -> Result<PathBuf> {
        self.done = true;
        self.move_into_place()
    }

    /// The run ended early: writes `FAILED` with `reason` beside what it measured and moves
    /// the folder into place.
    pub fn fail(mut self, reason: &str) -> Result<PathBuf> {
        self.done = true;
        let marker = self.work.join(FAILED_FILE);
        fs::write(&marker, format!("{reason}\n"))
            .with_context(|| format!("cannot write {}", marker.display()))?;
        self.move_into_place()
    }

    fn move_into_place(&self) -> Result<PathBuf> {
        let old = if self.target.exists() {
            let is_empty = fs::read_dir(&self.target)
                .map(|mut d| d.next().is_none())
                .unwrap_or(false);
            if !is_empty && !self.overwrite {
                bail!(
                    "output folder was filled by someone else during the run; the run is in {}",
                    self.work.display()
                );
            }
            let aside = self.work.with_extension("old");
            fs::rename(&self.target, &aside).with_context(|| {
                format!(
                    "cannot move the old {} aside; the new run is in {}",
                    self.target.display(),
                    self.work.display()
                )
            })?;
            Some(aside)
        } else {
            None
        };
        fs::rename(&self.work, &self.target).with_context(|| {
            format!(
                "cannot move the run into {}; it is in {}",
                self.target.display(),
                self.work.display()
            )
        })?;
        if let Some(aside) = old {
            fs::remove_dir_all(&aside)
                .with_context(|| format!("cannot remove the old run {}", aside.display()))?;
        }
        Ok(self.target.clone())
    }
}

impl Drop for RunFolder {
    fn drop(&mut self) {
        if !self.done {
            // The command returned early: keep what was written, marked as incomplete.
            let _ = fs::write(
                self.work.join(FAILED_FILE),
                "the run ended before its outputs were complete\n",
            );
            let _ = self.move_into_place();
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_finished_run_replaces_the_old_folder_whole_and_a_failed_one_is_marked() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        fs::create_dir(&out).unwrap();
        fs::write(out.join("stale.json"), "old").unwrap();
        assert!(
            RunFolder::create(&out, false, &[]).is_err(),
            "non-empty without --overwrite"
        );
        let folder = RunFolder::create(&out, true, &[]).unwrap();
        fs::write(folder.path().join("report.json"), "{}").unwrap();
        assert!(
            out.join("stale.json").exists(),
            "the old run stays until the new one is complete"
        );
        folder.finish().unwrap();
        assert!(out.join("report.json").exists());
        assert!(
            !out.join("stale.json").exists(),
            "a stale file survived --overwrite"
        );

        let folder = RunFolder::create(&out, true, &[]).unwrap();
        fs::write(folder.path().join("trace.csv"), "a,b\n").unwrap();
        folder.fail("the tracker lost the tip").unwrap();
        assert!(fs::read_to_string(out.join(FAILED_FILE))
            .unwrap()
            .contains("lost the tip"));
        assert!(out.join("trace.csv").exists(), "what was measured is kept");
        let leftovers: Vec<_> = fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(leftovers.len(), 1, "work folders left behind: {leftovers:?}");
    }

    #[test]
    fn out_may_not_be_an_input() {
        let dir = tempfile::tempdir().unwrap();
        let frames = dir.path().join("frames");
        fs::create_dir(&frames).unwrap();
        let e = RunFolder::create(&frames, true, &[&frames]).unwrap_err();
        assert!(e.to_string().contains("replace an input"), "{e}");
        let inside = frames.join("a.png");
        fs::write(&inside, "x").unwrap();
        assert!(RunFolder::create(&frames, true, &[&inside]).is_err());
    }
}
