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

/// Checks the run folder's per-frame loop time (issue 18): `trace.csv` has a `loop_time_us`
/// column whose filled values are positive and finite, and the report's distribution
/// (`loop_time`) is of those values (count, largest) with its quantiles in order. Timing
/// itself is not asserted (it is this machine's). Returns the column's filled values.
pub fn check_loop_time(folder: &Path, loop_time: &serde_json::Value) -> Vec<f64> {
    let mut reader = csv::Reader::from_path(folder.join("trace.csv")).unwrap();
    let column = reader
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == "loop_time_us")
        .unwrap_or_else(|| panic!("trace.csv has no loop_time_us column"));
    let values: Vec<f64> = reader
        .records()
        .filter_map(|r| {
            let cell = r.unwrap()[column].to_owned();
            (!cell.is_empty()).then(|| cell.parse::<f64>().unwrap())
        })
        .collect();
    assert!(!values.is_empty(), "no loop times in trace.csv");
    for v in &values {
        assert!(v.is_finite() && *v > 0.0, "loop time {v} µs");
    }
    let q = |k: &str| {
        loop_time[k]
            .as_f64()
            .unwrap_or_else(|| panic!("loop_time.{k} missing: {loop_time}"))
    };
    assert_eq!(
        loop_time["count"].as_u64(),
        Some(values.len() as u64),
        "{loop_time}"
    );
    let largest = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let smallest = values.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(
        (q("max_us") - largest).abs() <= 1e-6 * largest,
        "{loop_time} vs {largest}"
    );
    assert!(
        smallest <= q("p50_us") && q("p50_us") <= q("p95_us") && q("p95_us") <= q("p99_us"),
        "{loop_time}"
    );
    assert!(q("p99_us") <= q("max_us"), "{loop_time}");
    assert!(smallest <= q("mean_us") && q("mean_us") <= largest, "{loop_time}");
    values
}
