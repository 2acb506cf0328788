//! `micromanip plan`: cutting paths for selected cells of a label image (dissection paper
//! Algorithm 1), in pixels and, with a calibration file, in µm.
//!
//! Writes `plan.json` (the whole plan: ordered cuts, transits, refusals with reasons, the
//! verifier's measurements, and the µm plan when calibrated), `paths.csv` (one row per path
//! point, in cutting order), `refused.csv` and `overlay.png` (the paths drawn on the image).

use std::fs;
use std::io::Write;

use anyhow::{bail, Context, Result};
use mm_calib::CalibrationFile;
use mm_core::{Frame, PixelFormat, Pixels};
use mm_plan::{plan, verify_plan, well_separated_cells, PlanParams, Selection};
use serde_json::json;

use crate::cli::PlanArgs;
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

/// Runs `plan`.
pub fn run(args: &PlanArgs) -> Result<()> {
    let image = read_frame(&args.image)?;
    let labels = read_labels(&args.masks)?;
    check_labels_fit(&labels, image.width(), image.height(), &args.masks)?;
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
    let selection = match selection(args)? {
        Some(s) => s,
        None => Selection::Cells(well_separated_cells(&labels, &params)?),
    };
    prepare_dir(&args.out, args.overwrite)?;
    let plan = plan(&labels, &selection, &params, None)?;
    let check = verify_plan(&labels, &plan);
    if !check.passes(&plan.params) {
        bail!("a planned path failed verification (a bug, please report it): {check:?}");
    }
    let robot = calibration.as_ref().map(|c| plan.to_robot(&c.robot_from_image()));

    let plan_path = args.out.join("plan.json");
    let document = json!({
        "image": args.image.display().to_string(),
        "masks": args.masks.display().to_string(),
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
    let mut csv = std::io::BufWriter::new(
        fs::File::create(&csv_path).with_context(|| format!("cannot create {}", csv_path.display()))?,
    );
    writeln!(csv, "order,cell,point,x_px,y_px,x_um,y_um")?;
    for (order, cut) in plan.cuts.iter().enumerate() {
        let um = robot.as_ref().map(|r| &r.cuts[order].points);
        for (i, p) in cut.points.iter().enumerate() {
            let (xu, yu) = um
                .and_then(|pts| pts.get(i))
                .map_or((String::new(), String::new()), |q| {
                    (format!("{:.4}", q.x), format!("{:.4}", q.y))
                });
            writeln!(csv, "{order},{},{i},{:.4},{:.4},{xu},{yu}", cut.cell, p.x, p.y)?;
        }
    }
    csv.flush()
        .with_context(|| format!("cannot write {}", csv_path.display()))?;

    let refused_path = args.out.join("refused.csv");
    let mut refused = String::from("cell,reason\n");
    for r in &plan.refused {
        refused.push_str(&format!(
            "{},\"{}\"\n",
            r.cell,
            r.reason.to_string().replace('"', "'")
        ));
    }
    fs::write(&refused_path, refused).with_context(|| format!("cannot write {}", refused_path.display()))?;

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
fn overlay(image: &Frame, plan: &mm_plan::Plan) -> Result<Frame> {
    let (w, h) = (image.width(), image.height());
    let mut rgb = Vec::with_capacity(w as usize * h as usize * 3);
    match image.pixels() {
        Pixels::Rgb8(v) => rgb.extend_from_slice(v),
        _ => {
            let mut luma = Vec::new();
            image.luma8_into(&mut luma);
            rgb.extend(luma.iter().flat_map(|&g| [g, g, g]));
        }
    }
    let mut paint = |x: f64, y: f64, radius: i64, colour: [u8; 3]| {
        let (cx, cy) = (x.round() as i64, y.round() as i64);
        for dy in -radius..=radius {
            for dx in -radius..=radius {
                let (px, py) = (cx + dx, cy + dy);
                if px >= 0 && py >= 0 && px < i64::from(w) && py < i64::from(h) {
                    let i = 3 * (py as usize * w as usize + px as usize);
                    rgb[i..i + 3].copy_from_slice(&colour);
                }
            }
        }
    };
    for (order, cut) in plan.cuts.iter().enumerate() {
        let colour = PATH_COLOURS[order % PATH_COLOURS.len()];
        for p in &cut.points {
            paint(p.x, p.y, 1, colour);
        }
        paint(cut.start.x, cut.start.y, 3, [255, 255, 255]);
    }
    let mut frame = Frame::new(w, h, PixelFormat::Rgb8)?;
    if let Pixels::Rgb8(out) = frame.pixels_mut() {
        out.copy_from_slice(&rgb);
    }
    Ok(frame)
}
