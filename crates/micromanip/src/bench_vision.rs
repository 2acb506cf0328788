//! `micromanip bench vision` (being written).

use anyhow::Result;

use crate::cli::BenchVisionArgs;

/// Runs `bench vision`.
pub fn run(_args: &BenchVisionArgs) -> Result<()> {
    anyhow::bail!("bench vision is not written yet")
}
