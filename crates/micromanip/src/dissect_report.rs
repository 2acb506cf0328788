//! `dissect`'s report page: the section with the planned paths coloured by outcome and the
//! grooves the simulator cut, the path error of each cut against time, and the report's
//! numbers in tables.

use std::path::Path;

use anyhow::{Context, Result};
use mm_core::{Frame, Point2, Px};
use mm_workflow::dissect::DissectReport;
use mm_workflow::event::Ending;

use crate::draw::Canvas;
use crate::html_report::HtmlReport;
use crate::output::write_png;
use crate::svg_plot::{plot, Series, Style, PALETTE};

fn outcome_colour(outcome: Option<&str>) -> [u8; 3] {
    match outcome {
        Some("intact") => [40, 200, 60],
        Some("damaged") => [230, 40, 40],
        Some("not_freed") => [255, 160, 0],
        _ => [160, 160, 160],
    }
}

/// `overlay.png`: `section` with the grooves (ground truth, drawn blue where at least half a
/// pixel is cut) and every planned path in its outcome's colour.
fn overlay(section: &Frame, report: &DissectReport) -> Result<Frame> {
    let mut canvas = Canvas::from_frame(section);
    let w = section.width() as usize;
    for (i, &c) in report.grooves.iter().flatten().enumerate() {
        if c >= 0.5 {
            let p = Point2::<Px>::new((i % w) as f64, (i / w) as f64);
            canvas.dot(p, 0, [60, 90, 255]);
        }
    }
    for cut in report.plan.iter().flat_map(|p| &p.cuts) {
        let outcome = report
            .cells
            .iter()
            .find(|c| c.cell == cut.cell)
            .and_then(|c| c.outcome.as_deref());
        canvas.polyline(&cut.points, true, 0, outcome_colour(outcome));
        canvas.dot(cut.start, 2, [255, 255, 255]);
    }
    canvas.into_frame()
}

fn number(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".to_owned(), |x| format!("{x:.digits$}"))
}

/// Writes `overlay.png`, `path_error.svg` and `report.html` into `out`.
pub fn write(out: &Path, report: &DissectReport, section: &Frame) -> Result<()> {
    write_png(&overlay(section, report)?, &out.join("overlay.png"))?;
    let series: Vec<Series> = report
        .error_traces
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

    let rows: Vec<Vec<String>> = report
        .cells
        .iter()
        .map(|c| {
            vec![
                c.cell.to_string(),
                c.true_cell.map_or("–".into(), |t| t.to_string()),
                number(c.mask_iou, 2),
                c.outcome.clone().unwrap_or_else(|| "–".into()),
                if c.completed {
                    "whole".into()
                } else {
                    "stopped".into()
                },
                number(c.path_error_um.map(|s| s.mean), 3),
                number(c.path_error_um.map(|s| s.max), 3),
                number(Some(c.time_s), 1),
                c.odometry_gated_frames.to_string(),
                number(c.loop_time.map(|l| l.p99_us), 0),
            ]
        })
        .collect();
    let mut page = HtmlReport::new("micromanip dissect")
        .paragraph(&format!(
            "{}: {} of {} cut cells intact ({} selected).",
            report.source,
            report.intact,
            report.attempted,
            report.selected.len()
        ))
        .heading("Cells")
        .table(
            &[
                "cell",
                "true cell",
                "mask IoU",
                "outcome",
                "lap",
                "path error mean (µm)",
                "max (µm)",
                "time (s)",
                "gated frames",
                "loop time p99 (µs)",
            ],
            &rows,
        );
    if let Ending::Stopped {
        phase,
        reason,
        safe_exit,
        ..
    } = &report.ending
    {
        page = page.heading("Stopped early").paragraph(&format!(
            "During {}: {reason}. Safe exit: {}.",
            phase.name(),
            safe_exit.summary()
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
                    number(
                        report
                            .calibration
                            .as_ref()
                            .and_then(|c| c.residual_um.map(|s| s.mean)),
                        3,
                    ),
                ],
                vec![
                    "cutting depth below the plane (µm)".into(),
                    number(report.cut_depth_um_below_plane, 2),
                ],
                vec![
                    "slot behind the apex (µm)".into(),
                    number(report.slot.as_ref().map(|s| s.length_um), 2),
                ],
                vec![
                    "path speed (µm/s)".into(),
                    number(Some(report.config.speed_um_per_s), 1),
                ],
                vec![
                    "frames (lost)".into(),
                    format!("{} ({})", report.frames, report.frames_lost),
                ],
            ],
        );
    page.write(&out.join("report.html"))
}
