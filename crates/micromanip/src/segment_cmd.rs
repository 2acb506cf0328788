//! `micromanip segment` and `micromanip score-masks`: built-in H&E segmentation to a label
//! image, and scoring any label image against true masks.

use anyhow::{bail, Context, Result};
use mm_vision::segment::{
    score_masks, segment, CellParams, NucleusParams, SegmentParams, CELL_DIAMETER_40X_UM, SIM_40X_UM_PER_PX,
};

use crate::cli::{ScoreMasksArgs, SegmentArgs, TargetArg};
use crate::input::{read_frame, read_labels};
use crate::output::{check_file, check_not_input, write_labels_png};

/// The segmenter's parameters from the command line.
fn params(args: &SegmentArgs) -> Result<SegmentParams> {
    let positive = |name: &str, v: Option<f64>| -> Result<Option<f64>> {
        match v {
            Some(x) if !(x.is_finite() && x > 0.0) => bail!("{name} must be a positive number, not {x}"),
            other => Ok(other),
        }
    };
    let params = match args.target {
        TargetArg::Cells => {
            let um_per_px = positive("--um-per-px", args.um_per_px)?;
            let diameter = positive("--cell-diameter-um", args.cell_diameter_um)?;
            match (um_per_px, diameter) {
                (None, None) => SegmentParams::cells_40x(),
                (u, d) => SegmentParams::Cells(CellParams::for_optics(
                    u.unwrap_or(SIM_40X_UM_PER_PX),
                    d.unwrap_or(CELL_DIAMETER_40X_UM),
                )),
            }
        }
        TargetArg::Nuclei => {
            let radius = positive("--nucleus-radius-px", args.nucleus_radius_px)?;
            SegmentParams::Nuclei(NucleusParams {
                nucleus_radius_px: radius,
                ..NucleusParams::default()
            })
        }
    };
    params.validate().context("segmentation parameters")?;
    Ok(params)
}

/// Runs `segment`.
pub fn run_segment(args: &SegmentArgs) -> Result<()> {
    let params = params(args)?;
    check_not_input(&args.out, &[&args.image])?;
    check_file(&args.out, args.overwrite)?;
    let frame = read_frame(&args.image)?;
    let labels = segment(&frame, &params)
        .with_context(|| format!("segmenting {}", args.image.display()))?
        .relabelled_sequential();
    write_labels_png(&labels, &args.out)?;
    println!(
        "{} objects in {}x{}; wrote {}",
        labels.ids().len(),
        labels.width(),
        labels.height(),
        args.out.display()
    );
    Ok(())
}

/// Runs `score-masks`: prints the scores as one JSON object.
pub fn run_score(args: &ScoreMasksArgs) -> Result<()> {
    let pred = read_labels(&args.pred)?;
    let truth = read_labels(&args.truth)?;
    if pred.max_label() == 0 && truth.max_label() == 0 {
        // TP/(TP+FP+FN) is 0/0: reporting 1.0 (or 0.0) would be a made-up score.
        bail!(
            "no objects in either mask: AP undefined (both {} and {} are all background 0)",
            args.pred.display(),
            args.truth.display()
        );
    }
    let score = score_masks(&pred, &truth)
        .with_context(|| format!("scoring {} against {}", args.pred.display(), args.truth.display()))?;
    println!("{}", serde_json::to_string(&score)?);
    Ok(())
}
