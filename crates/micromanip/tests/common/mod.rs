//! Helpers shared by the command-line tests.
#![allow(dead_code, clippy::unwrap_used)] // each test file uses a subset; test code

use std::path::Path;
use std::process::{Command, Output};

/// Runs the built `micromanip` binary with `args`.
pub fn micromanip(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_micromanip"))
        .args(args)
        .output()
        .unwrap()
}

/// The run's standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Writes `text` to `dir/name` and returns the path as a string for the command line.
pub fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}
