//! `micromanip detect-tip`: the tool tip in one image, as JSON.

use anyhow::{bail, Context, Result};
use mm_vision::geometric::{GeometricDetector, GeometricParams};

use crate::cli::DetectTipArgs;
use crate::input::read_frame;

/// Detection methods `detect-tip` knows.
const METHODS: &str = "geometric";

/// Runs `detect-tip`.
pub fn run(args: &DetectTipArgs) -> Result<()> {
    let frame = read_frame(&args.image)?;
    let detection = match args.method.as_str() {
        "geometric" => {
            let mut detector = GeometricDetector::new(GeometricParams::default())?;
            detector
                .detect(&frame)
                .with_context(|| format!("geometric detection in {}", args.image.display()))?
        }
        other => bail!("--method {other:?} is not a detection method; choose one of {METHODS}"),
    };
    let Some(d) = detection else {
        bail!("no tool found in {}", args.image.display());
    };
    let json = serde_json::json!({
        "x_px": (d.tip.x * 1000.0).round() / 1000.0,
        "y_px": (d.tip.y * 1000.0).round() / 1000.0,
        "confidence": (d.confidence * 1000.0).round() / 1000.0,
    });
    println!("{json}");
    Ok(())
}
