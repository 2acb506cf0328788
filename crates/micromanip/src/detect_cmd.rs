//! `micromanip detect-tip`: the tool tip in one image, as JSON.

use anyhow::{bail, Context, Result};
use mm_core::Frame;
use mm_vision::detect::{Detection, MotionCueTipDetector, TemplateDetector, TipDetector};
use mm_vision::geometric::{GeometricDetector, GeometricParams};
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector};

use crate::cli::DetectTipArgs;
use crate::input::read_frame;

/// Detection methods `detect-tip` knows.
const METHODS: &str = "geometric, template, motion-cue";

/// Geometric detector parameters for a tool kind (`--tool`).
pub fn geometric_params_for(tool: &str) -> Result<GeometricParams> {
    match tool {
        "steel" => Ok(GeometricParams::default()),
        "glass" => Ok(GeometricParams::glass_pipette()),
        other => bail!("--tool {other:?} is not a tool kind; choose steel or glass"),
    }
}

/// A detector by name; `template` needs the template image, `tool` (steel or glass) tunes the
/// geometric detector, and the pixel size (when known) picks the motion cue's preset.
pub fn detector_by_name(
    name: &str,
    template: Option<&Frame>,
    tool: &str,
    um_per_px: Option<f64>,
) -> Result<Box<dyn TipDetector>> {
    let params = geometric_params_for(tool)?;
    let cue = match um_per_px.filter(|u| u.is_finite() && *u > 0.0) {
        Some(u) => MotionCueConfig::for_pixel_size(u)?,
        None => MotionCueConfig::default(),
    };
    Ok(match name {
        "geometric" => Box::new(GeometricDetector::new(params)?),
        "motion-cue" => Box::new(MotionCueTipDetector::new(cue)?),
        "template" => {
            let Some(t) = template else {
                bail!("--method template needs --template T.png")
            };
            let mut luma = Vec::new();
            t.luma8_into(&mut luma);
            let view = mm_core::ImageView::from_slice(&luma, t.width(), t.height(), 1)?;
            Box::new(TemplateDetector::new(view, None).context("--template")?)
        }
        other => bail!("{other:?} is not a detection method; choose one of {METHODS}"),
    })
}

/// Runs `detect-tip`.
pub fn run(args: &DetectTipArgs) -> Result<()> {
    let frame = read_frame(&args.image)?;
    let detection: Option<Detection> = match args.method.as_str() {
        "motion-cue" => {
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
        name => {
            let template = match &args.template {
                Some(p) => Some(read_frame(p)?),
                None => None,
            };
            let mut detector = detector_by_name(name, template.as_ref(), &args.tool, None)?;
            detector
                .detect(&frame)
                .with_context(|| format!("{name} detection in {}", args.image.display()))?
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
