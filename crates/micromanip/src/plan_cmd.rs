//! `micromanip plan`: cutting paths for selected cells of a label image (dissection paper
//! Algorithm 1), in pixels and, with a calibration file, in µm.
//!
//! Cells come from a label image (`--masks`, verified against it) and/or from outlines clicked
//! by hand (`--clicks`, the paper's manual mode: each outline's points are interpolated by a
//! closed spline and the path encloses them with the same margin and turning radius; manual
//! paths are not checked against other selected cells). Writes `plan.json` (the whole plan:
//! ordered cuts, transits, refusals with reasons, the mask plan's verifier measurements, and
//! the µm plan when calibrated), `paths.csv` (one row per path
//! point, in cutting order), `refused.csv` and `overlay.png` (the paths drawn on the image).

use std::fs;
use std::path::Path;

use anyhow::{bail, Context, Result};
use mm_calib::CalibrationFile;
use mm_core::{Frame, Point2, Px};
use mm_plan::{
    mask_parts, plan, plan_manual, verify_plan, well_separated_cells, Plan, PlanError, PlanParams, Refusal,
    RefusalReason, Selection,
};
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::cli::PlanArgs;
use crate::draw::Canvas;
use crate::input::{check_labels_fit, read_frame, read_labels};
use crate::output::write_png;
use crate::run_folder::RunFolder;

/// Relative disagreement between `--um-per-px` and the calibration's measured pixel size above
/// which the two are refused as conflicting. The calibration measures robot µm per pixel, which
/// carries the actuators' own scale errors of a few per cent (the simulator draws them too:
/// 0.2054 against the optics' 0.2031 on the tissue scene), so the bound is 5 %; a wrong
/// magnification is off by far more.
const SCALE_AGREEMENT: f64 = 0.05;

/// Colours the cuts cycle through on the overlay.
const PATH_COLOURS: [[u8; 3]; 4] = [[230, 40, 40], [40, 200, 60], [40, 90, 230], [240, 170, 20]];

fn selection(args: &PlanArgs) -> Result<Option<Selection>> {
    let chosen = [args.cells.is_some(), args.all, args.separated]
        .iter()
        .filter(|&&b| b)
        .count();
    if chosen != 1 {
        bail!("choose the cells to cut with exactly one of --cells 3,7 / --all / --separated");
    }
    if let Some(list) = &args.cells {
        let ids = list
            .split(',')
            .map(|t| {
                t.trim()
                    .parse::<u32>()
                    .with_context(|| format!("--cells: {t:?} is not a cell label (a positive integer)"))
            })
            .collect::<Result<Vec<u32>>>()?;
        return Ok(Some(Selection::Cells(ids)));
    }
    Ok(args.all.then_some(Selection::All))
}

/// A planner parameter error named by the flags that set it: the planner's parameters are in
/// pixels, derived from the µm flags and the pixel size.
fn plan_flag_error(e: PlanError, args: &PlanArgs, um_per_px: f64) -> anyhow::Error {
    let PlanError::InvalidParameter { name, value, .. } = &e else {
        return anyhow::anyhow!("planning parameters: {e}");
    };
    let um = value * um_per_px;
    match *name {
        "margin_px" => anyhow::anyhow!(
            "--needle-width-um {} plus --clearance-um {} is {um} µm ({value:.3} px at {um_per_px} µm/px); \
             it must be above 0 and at most {:.1} µm (500 px)",
            args.needle_width_um,
            args.clearance_um,
            500.0 * um_per_px
        ),
        // The control points are at least 1 px apart and at most twice the radius apart.
        "min_turn_radius_px" | "control_spacing_px" => anyhow::anyhow!(
            "--min-turn-radius-um {} is {:.3} px at {um_per_px} µm/px; it must be from {:.4} µm (0.5 px) to {:.1} µm \
             (500 px)",
            args.min_turn_radius_um,
            args.min_turn_radius_um / um_per_px,
            0.5 * um_per_px,
            500.0 * um_per_px
        ),
        _ => anyhow::anyhow!("planning parameters: {e}"),
    }
}

/// One clicked point of `--clicks`.
#[derive(Debug, Deserialize)]
struct Click {
    outline: String,
    x_px: String,
    y_px: String,
}

/// Reads `outline,x_px,y_px` rows (any column order, other columns ignored) into outlines by
/// id, in first-appearance order.
pub fn read_clicks(path: &Path) -> Result<Vec<(u32, Vec<Point2<Px>>)>> {
    // Flexible, so a row with a field more or less than the header gets our message with its
    // line number rather than the csv crate's; every row is checked against the header below.
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(true)
        .from_path(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let headers = reader
        .headers()
        .with_context(|| format!("cannot read the header of {}", path.display()))?
        .clone();
    for name in ["outline", "x_px", "y_px"] {
        if !headers.iter().any(|h| h == name) {
            bail!(
                "no column {name} (expected the header outline,x_px,y_px): {}",
                path.display()
            );
        }
    }
    let mut outlines: Vec<(u32, Vec<Point2<Px>>)> = Vec::new();
    for record in reader.records() {
        let record = record.with_context(|| format!("cannot read {}", path.display()))?;
        let line = record.position().map_or(0, csv::Position::line);
        let bad = |what: &str| format!("line {line}: {what}: {}", path.display());
        if record.len() != headers.len() {
            bail!(
                "line {line} has {} fields, but the header {:?} has {}: {}",
                record.len(),
                headers.iter().collect::<Vec<_>>().join(","),
                headers.len(),
                path.display()
            );
        }
        let click: Click = record
            .deserialize(Some(&headers))
            .map_err(|e| anyhow::anyhow!(bad(&e.to_string())))?;
        let id: u32 = click.outline.parse().ok().filter(|&i| i > 0).with_context(|| {
            bad(&format!(
                "outline {:?} is not a positive integer id",
                click.outline
            ))
        })?;
        let coordinate = |text: &str, name: &str| {
            text.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| bad(&format!("{name} {text:?} is not a number")))
        };
        let p = Point2::new(coordinate(&click.x_px, "x_px")?, coordinate(&click.y_px, "y_px")?);
        match outlines.iter_mut().find(|(i, _)| *i == id) {
            Some((_, points)) => points.push(p),
            None => outlines.push((id, vec![p])),
        }
    }
    if outlines.is_empty() {
        bail!("no clicked points: {}", path.display());
    }
    Ok(outlines)
}

/// One row of `paths.csv`.
#[derive(Serialize)]
struct PathRow {
    order: usize,
    cell: u32,
    point: usize,
    x_px: f64,
    y_px: f64,
    x_um: Option<f64>,
    y_um: Option<f64>,
}

/// Runs `plan`.
pub fn run(args: &PlanArgs) -> Result<()> {
    let image = read_frame(&args.image)?;
    let (width, height) = (image.width(), image.height());
    let labels = match &args.masks {
        Some(path) => {
            let labels = read_labels(path)?;
            check_labels_fit(&labels, width, height, path)?;
            Some(labels)
        }
        None => None,
    };
    let clicks = match &args.clicks {
        Some(path) => Some(read_clicks(path)?),
        None => None,
    };
    if labels.is_none() && clicks.is_none() {
        bail!("give --masks labels.png (cells from a segmentation) and/or --clicks clicks.csv (manual outlines)");
    }
    let calibration = match &args.calib {
        Some(path) => Some(CalibrationFile::load(path)?),
        None => None,
    };
    let um_per_px = match (&calibration, args.um_per_px) {
        (_, Some(u)) if !(u.is_finite() && u > 0.0) => {
            bail!("--um-per-px must be a positive number, not {u}")
        }
        (Some(c), Some(u)) => {
            let measured = c.measured_um_per_px();
            if (u - measured).abs() > SCALE_AGREEMENT * measured {
                bail!(
                    "--um-per-px {u} conflicts with the calibration's pixel size {measured:.4} µm/px \
                     (measured_um_per_px in {}); give one of them",
                    args.calib
                        .as_ref()
                        .map_or(String::new(), |p| p.display().to_string())
                );
            }
            measured
        }
        (Some(c), None) => c.measured_um_per_px(),
        (None, Some(u)) => u,
        (None, None) => bail!("give --um-per-px (the image's pixel size) or --calib calib.toml"),
    };
    for (name, v) in [
        ("--needle-width-um", args.needle_width_um),
        ("--clearance-um", args.clearance_um),
        ("--min-turn-radius-um", args.min_turn_radius_um),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{name} must be zero or a positive number of µm, not {v}");
        }
    }
    let params = PlanParams::for_needle(
        args.needle_width_um / um_per_px,
        args.clearance_um / um_per_px,
        args.min_turn_radius_um / um_per_px,
    );
    params
        .validate()
        .map_err(|e| plan_flag_error(e, args, um_per_px))?;
    let (mut selected, mut paths, mut refused, mut check) = (Vec::new(), Vec::new(), Vec::new(), None);
    if let Some(labels) = &labels {
        let selection = match selection(args)? {
            Some(s) => s,
            None => Selection::Cells(well_separated_cells(labels, &params)?),
        };
        // A label in several blobs is refused, not bridged: one path around all of them would
        // cut through whatever lies between.
        let parts: std::collections::BTreeMap<u32, usize> = mask_parts(labels).into_iter().collect();
        let wanted: Vec<u32> = match &selection {
            Selection::All => parts.keys().copied().collect(),
            Selection::Cells(ids) => ids.clone(),
        };
        let (split, whole): (Vec<u32>, Vec<u32>) = wanted
            .into_iter()
            .partition(|id| parts.get(id).is_some_and(|&n| n > 1));
        let selection = Selection::Cells(whole);
        let mut masks_plan = plan(labels, &selection, &params, None)?;
        for cell in split {
            masks_plan.selected.push(cell);
            masks_plan.refused.push(Refusal {
                cell,
                reason: RefusalReason::SplitIntoParts { parts: parts[&cell] },
            });
        }
        masks_plan.selected.sort_unstable();
        masks_plan.selected.dedup();
        masks_plan.refused.sort_by_key(|r| r.cell);
        masks_plan.refused.dedup_by_key(|r| r.cell);
        let masks_check = verify_plan(labels, &masks_plan);
        if !masks_check.passes(&masks_plan.params) {
            bail!("a planned path failed verification (a bug, please report it): {masks_check:?}");
        }
        selected = masks_plan.selected;
        paths = masks_plan.cuts;
        refused = masks_plan.refused;
        check = Some(masks_check);
    }
    for (id, points) in clicks.into_iter().flatten() {
        if selected.contains(&id) || labels.as_ref().is_some_and(|l| l.stats().contains_key(&id)) {
            bail!("--clicks outline {id} is also a label of --masks; give manual outlines ids of their own");
        }
        selected.push(id);
        match plan_manual(id, &points, width, height, &params) {
            Ok(path) => paths.push(path),
            Err(PlanError::Unplannable { cell, reason }) => refused.push(Refusal { cell, reason }),
            Err(e) => return Err(e).with_context(|| format!("--clicks outline {id}")),
        }
    }
    // Planning takes well under a second; the folder is made once the inputs are known good,
    // so a refused input leaves nothing behind.
    let inputs: Vec<&Path> = [
        Some(&args.image),
        args.masks.as_ref(),
        args.clicks.as_ref(),
        args.calib.as_ref(),
    ]
    .into_iter()
    .flatten()
    .map(|p| p.as_path())
    .collect();
    let folder = RunFolder::create(&args.out, args.overwrite, &inputs)?;
    let out = folder.path().to_path_buf();
    let plan = Plan::assemble(params, (width, height), selected, paths, refused, None);
    let robot = calibration.as_ref().map(|c| plan.to_robot(&c.robot_from_image()));

    let plan_path = out.join("plan.json");
    let document = json!({
        "image": args.image.display().to_string(),
        "masks": args.masks.as_ref().map(|p| p.display().to_string()),
        "clicks": args.clicks.as_ref().map(|p| p.display().to_string()),
        "um_per_px": um_per_px,
        "plan": plan,
        "steps": plan.steps(),
        "check": check,
        "robot_um": robot,
        "calibration": args.calib.as_ref().map(|p| p.display().to_string()),
    });
    fs::write(&plan_path, serde_json::to_string_pretty(&document)?)
        .with_context(|| format!("cannot write {}", plan_path.display()))?;

    let csv_path = out.join("paths.csv");
    let cannot = |path: &Path| format!("cannot write {}", path.display());
    let mut csv = csv::Writer::from_path(&csv_path).with_context(|| cannot(&csv_path))?;
    for (order, cut) in plan.cuts.iter().enumerate() {
        let um = robot.as_ref().map(|r| &r.cuts[order].points);
        for (i, p) in cut.points.iter().enumerate() {
            let q = um.and_then(|pts| pts.get(i));
            csv.serialize(PathRow {
                order,
                cell: cut.cell,
                point: i,
                x_px: p.x,
                y_px: p.y,
                x_um: q.map(|q| q.x),
                y_um: q.map(|q| q.y),
            })
            .with_context(|| cannot(&csv_path))?;
        }
    }
    csv.flush().with_context(|| cannot(&csv_path))?;

    let refused_path = out.join("refused.csv");
    let mut refused = csv::Writer::from_path(&refused_path).with_context(|| cannot(&refused_path))?;
    // The header even when nothing was refused.
    refused
        .write_record(["cell", "reason"])
        .with_context(|| cannot(&refused_path))?;
    for r in &plan.refused {
        refused
            .write_record([r.cell.to_string(), r.reason.to_string()])
            .with_context(|| cannot(&refused_path))?;
    }
    refused.flush().with_context(|| cannot(&refused_path))?;

    write_png(&overlay(&image, &plan)?, &out.join("overlay.png"))?;
    let out = folder.finish()?;
    println!(
        "{} of {} selected cells planned ({} refused, reasons in refused.csv); travel {:.1} px; wrote plan.json, \
         paths.csv, refused.csv, overlay.png to {}",
        plan.cuts.len(),
        plan.selected.len(),
        plan.refused.len(),
        plan.travel_px,
        out.display()
    );
    Ok(())
}

/// The image in colour with every path drawn 3 px wide and its start marked.
fn overlay(image: &Frame, plan: &Plan) -> Result<Frame> {
    let mut canvas = Canvas::from_frame(image);
    for (order, cut) in plan.cuts.iter().enumerate() {
        let colour = PATH_COLOURS[order % PATH_COLOURS.len()];
        for &p in &cut.points {
            canvas.dot(p, 1, colour);
        }
        canvas.dot(cut.start, 3, [255, 255, 255]);
    }
    canvas.into_frame()
}
