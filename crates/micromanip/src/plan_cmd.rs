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
    plan, plan_manual, verify_plan, well_separated_cells, Plan, PlanError, PlanParams, Refusal, Selection,
};
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::cli::PlanArgs;
use crate::draw::Canvas;
use crate::input::{check_labels_fit, read_frame, read_labels};
use crate::output::{prepare_dir, write_png};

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

/// One clicked point of `--clicks`.
#[derive(Debug, Deserialize)]
struct Click {
    outline: String,
    x_px: String,
    y_px: String,
}

/// Reads `outline,x_px,y_px` rows (any column order, other columns ignored) into outlines by
/// id, in first-appearance order.
fn read_clicks(path: &Path) -> Result<Vec<(u32, Vec<Point2<Px>>)>> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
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
        (Some(c), None) => c.measured_um_per_px(),
        (_, Some(u)) if u.is_finite() && u > 0.0 => u,
        (_, Some(u)) => bail!("--um-per-px must be a positive number, not {u}"),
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
    params.validate().context("planning parameters")?;
    let (mut selected, mut paths, mut refused, mut check) = (Vec::new(), Vec::new(), Vec::new(), None);
    if let Some(labels) = &labels {
        let selection = match selection(args)? {
            Some(s) => s,
            None => Selection::Cells(well_separated_cells(labels, &params)?),
        };
        let masks_plan = plan(labels, &selection, &params, None)?;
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
    prepare_dir(&args.out, args.overwrite)?;
    let plan = Plan::assemble(params, (width, height), selected, paths, refused, None);
    let robot = calibration.as_ref().map(|c| plan.to_robot(&c.robot_from_image()));

    let plan_path = args.out.join("plan.json");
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

    let csv_path = args.out.join("paths.csv");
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

    let refused_path = args.out.join("refused.csv");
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

    write_png(&overlay(&image, &plan)?, &args.out.join("overlay.png"))?;
    eprintln!(
        "{} of {} selected cells planned ({} refused, reasons in refused.csv); travel {:.1} px; wrote plan.json, \
         paths.csv, refused.csv, overlay.png to {}",
        plan.cuts.len(),
        plan.selected.len(),
        plan.refused.len(),
        plan.travel_px,
        args.out.display()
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
