//! `micromanip detect-tip`: the tool tip in one image, as JSON.

use anyhow::{bail, Context, Result};
use mm_vision::detect::Detection;
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector};
use mm_workflow::follow::{DetectorKind, ToolKind};

use crate::cli::{DetectTipArgs, DetectorArg};
use crate::input::read_frame;

/// Runs `detect-tip`.
pub fn run(args: &DetectTipArgs) -> Result<()> {
    let frame = read_frame(&args.image)?;
    let detection: Option<Detection> = match args.method {
        DetectorArg::MotionCue => {
            let Some(previous) = &args.previous else {
                bail!("--method motion-cue needs --previous B.png (the earlier frame)")
            };
            let earlier = read_frame(previous)?;
            if (earlier.width(), earlier.height()) != (frame.width(), frame.height()) {
                bail!(
                    "--previous is {}x{} but --image is {}x{}: {}",
                    earlier.width(),
                    earlier.height(),
                    frame.width(),
                    frame.height(),
                    previous.display()
                );
            }
            // One pair gives this pair's estimate (the consensus needs a sequence).
            let mut detector = MotionCueDetector::new(MotionCueConfig::default())?;
            let (mut a, mut b) = (Vec::new(), Vec::new());
            earlier.luma8_into(&mut a);
            frame.luma8_into(&mut b);
            let va = mm_core::ImageView::from_slice(&a, frame.width(), frame.height(), 1)?;
            let vb = mm_core::ImageView::from_slice(&b, frame.width(), frame.height(), 1)?;
            detector.push(&va, mm_core::Timestamp::ZERO)?;
            detector.push(&vb, mm_core::Timestamp::from_nanos(1))?.estimate
        }
        method => {
            let template = match &args.template {
                Some(p) => Some(read_frame(p)?),
                None if method == DetectorArg::Template => {
                    bail!("--method template needs --template T.png (its centre is the tip)")
                }
                None => None,
            };
            let kind = DetectorKind::from(method);
            let mut detector = kind
                .build(ToolKind::from(args.tool), None, template.as_ref())
                .context("--template")?;
            detector
                .detect(&frame)
                .with_context(|| format!("{} detection in {}", kind.name(), args.image.display()))?
        }
    };
    let Some(d) = detection else {
        bail!("no tool tip found in {}", args.image.display());
    };
    let json = serde_json::json!({
        "x_px": (d.position.x * 1000.0).round() / 1000.0,
        "y_px": (d.position.y * 1000.0).round() / 1000.0,
        "confidence": (d.confidence * 1000.0).round() / 1000.0,
    });
    println!("{json}");
    Ok(())
}
