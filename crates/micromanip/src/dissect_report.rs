//! `dissect`'s report page: the section with the planned paths coloured by outcome and the
//! grooves the simulator cut, the path error of each cut against time, and the numbers of
//! `report.json` in tables.

use std::path::Path;

use anyhow::{Context, Result};
use mm_core::{Frame, Point2, Px};
use mm_plan::Plan;
use serde_json::Value;

use crate::draw::Canvas;
use crate::html_report::HtmlReport;
use crate::output::write_png;
use crate::svg_plot::{plot, Series, Style, PALETTE};

/// The path error of one cut over its following frames: (seconds since the lap started, µm).
#[derive(Debug, Default)]
pub struct ErrorTrace {
    /// Segmented cell label.
    pub cell: u32,
    /// (time, error) per frame.
    pub points: Vec<(f64, f64)>,
}

fn outcome_colour(outcome: Option<&str>) -> [u8; 3] {
    match outcome {
        Some("intact") => [40, 200, 60],
        Some("damaged") => [230, 40, 40],
        Some("not_freed") => [255, 160, 0],
        _ => [160, 160, 160],
    }
}

/// `overlay.png`: `section` with the grooves (`coverage`, simulator truth, drawn blue where
/// at least half a pixel is cut) and every planned path in its outcome's colour.
fn overlay(section: &Frame, coverage: &[f32], plan: &Plan, report: &Value) -> Result<Frame> {
    let mut canvas = Canvas::from_frame(section);
    let w = section.width() as usize;
    for (i, &c) in coverage.iter().enumerate() {
        if c >= 0.5 {
            let p = Point2::<Px>::new((i % w) as f64, (i / w) as f64);
            canvas.dot(p, 0, [60, 90, 255]);
        }
    }
    let cells = report["cells"].as_array().cloned().unwrap_or_default();
    for cut in &plan.cuts {
        let outcome = cells
            .iter()
            .find(|c| c["cell"].as_u64() == Some(u64::from(cut.cell)))
            .and_then(|c| c["outcome"].as_str());
        canvas.polyline(&cut.points, true, 0, outcome_colour(outcome));
        canvas.dot(cut.start, 2, [255, 255, 255]);
    }
    canvas.into_frame()
}

fn number(v: &Value, digits: usize) -> String {
    v.as_f64().map_or("–".to_owned(), |x| format!("{x:.digits$}"))
}

/// Writes `overlay.png`, `path_error.svg` and `report.html` into `out`.
pub fn write(
    out: &Path,
    report: &Value,
    section: &Frame,
    coverage: &[f32],
    plan: &Plan,
    traces: &[ErrorTrace],
) -> Result<()> {
    write_png(
        &overlay(section, coverage, plan, report)?,
        &out.join("overlay.png"),
    )?;
    let series: Vec<Series> = traces
        .iter()
        .enumerate()
        .map(|(i, t)| Series {
            name: format!("cell {}", t.cell),
            colour: PALETTE[i % PALETTE.len()],
            style: Style::Line,
            points: t.points.clone(),
        })
        .collect();
    let error_svg = plot(
        "Path error while cutting",
        "time in the lap (s)",
        "true tip to the path (µm)",
        &series,
    );
    std::fs::write(out.join("path_error.svg"), &error_svg).context("cannot write path_error.svg")?;

    let rows: Vec<Vec<String>> = report["cells"]
        .as_array()
        .map(|cells| {
            cells
                .iter()
                .map(|c| {
                    vec![
                        c["cell"].to_string(),
                        c["true_cell"].to_string(),
                        number(&c["mask_iou"], 2),
                        c["outcome"].as_str().unwrap_or("–").to_owned(),
                        number(&c["path_error_um"]["mean"], 3),
                        number(&c["path_error_um"]["max"], 3),
                        number(&c["time_s"], 1),
                        c["odometry_gated_frames"].to_string(),
                    ]
                })
                .collect()
        })
        .unwrap_or_default();
    let mut page = HtmlReport::new("micromanip dissect")
        .paragraph(&format!(
            "{}: {} of {} cut cells intact ({} selected).",
            report["source"].as_str().unwrap_or(""),
            report["intact"],
            report["attempted"],
            report["selected"].as_array().map_or(0, Vec::len)
        ))
        .heading("Cells")
        .table(
            &[
                "cell",
                "true cell",
                "mask IoU",
                "outcome",
                "path error mean (µm)",
                "max (µm)",
                "time (s)",
                "gated frames",
            ],
            &rows,
        );
    if let Some(reason) = report["aborted"]["reason"].as_str() {
        page = page.heading("Stopped early").paragraph(&format!(
            "At cell {}: {reason}. Motion was stopped and the tool lifted.",
            report["aborted"]["cell"]
        ));
    }
    page = page
        .heading("Section, paths and grooves")
        .paragraph(
            "Paths in green (intact), red (damaged), orange (not freed), grey (not cut); white dots \
             mark the starts; blue: the grooves the simulator cut (ground truth).",
        )
        .image(
            "overlay.png",
            "the section with the planned paths and the grooves",
        )
        .heading("Path error")
        .svg(&error_svg)
        .heading("Calibration and cutting")
        .table(
            &["quantity", "value"],
            &[
                vec![
                    "calibration residual mean (µm)".into(),
                    number(&report["calibration"]["residual_um"]["mean"], 3),
                ],
                vec![
                    "cutting depth below the plane (µm)".into(),
                    number(&report["cut_depth_um_below_plane"], 2),
                ],
                vec![
                    "slot behind the apex (µm)".into(),
                    number(&report["slot"]["length_um"], 2),
                ],
                vec!["path speed (µm/s)".into(), number(&report["speed_um_per_s"], 1)],
                vec![
                    "frames (lost)".into(),
                    format!("{} ({})", report["frames"], report["frames_lost"]),
                ],
            ],
        );
    page.write(&out.join("report.html"))
}
