//! `dfts`'s report page and pictures: per-segment errors (the paper's Fig. 11), the steps, the
//! plots and the overlays.

use std::fs;
use std::path::Path;

use anyhow::{Context, Result};
use mm_workflow::dfts::report::{DftsReport, ErrorFigure, Figures};
use mm_workflow::event::Ending;

use super::plots;
use crate::html_report::HtmlReport;
use crate::output::write_png;

fn f(v: Option<f64>) -> String {
    v.map_or("–".to_owned(), |x| format!("{x:.3}"))
}

fn figure_cells(figures: &Figures) -> Vec<String> {
    let pick = |e: Option<ErrorFigure>| [f(e.map(|e| e.mean_px)), f(e.map(|e| e.max_px))];
    let mut cells = Vec::new();
    cells.extend(pick(figures.tracked_to_path));
    cells.extend(pick(figures.tracking_error));
    cells.extend(pick(figures.path_error));
    cells
}

/// Writes `report.html`, the plots and the overlays; returns every file of the run folder.
pub fn write(out: &Path, report: &DftsReport) -> Result<Vec<&'static str>> {
    let mut files = vec!["report.json", "report.html", "trace.csv", "commands.csv"];
    let upp = report.um_per_px_nominal;
    let summary = match &report.ending {
        Ending::Completed => format!(
            "Completed {} segment(s) under {} on {}.",
            report.segments.len(),
            report.config.controller.name(),
            report.source
        ),
        Ending::Stopped {
            phase,
            reason,
            safe_exit,
            ..
        } => format!(
            "Stopped during {}: {reason}. Safe exit: {}.",
            phase.name(),
            safe_exit.summary()
        ),
    };
    let mut html = HtmlReport::new(&format!("micromanip dfts: {}", report.path.source)).paragraph(&summary);
    let mut rows: Vec<Vec<String>> = Vec::new();
    for s in &report.segments {
        let mut row = vec![s.name.clone(), s.figures.frames.to_string(), f(Some(s.length_um))];
        row.extend(figure_cells(&s.figures));
        rows.push(row);
    }
    if let Some(o) = &report.overall {
        let mut row = vec!["overall".into(), o.frames.to_string(), String::new()];
        row.extend(figure_cells(o));
        rows.push(row);
    }
    html = html
        .heading("Orthogonal errors per segment (px)")
        .table(
            &[
                "segment",
                "frames",
                "length µm",
                "tracked→path mean",
                "max",
                "tracking error mean",
                "max",
                "true→path mean",
                "max",
            ],
            &rows,
        )
        .paragraph(&format!(
            "The DFTS paper's Fig. 11: mean orthogonal error 0.31, 0.41, 0.23, 0.26 px for paths A–D. \
             {upp:.3} µm per pixel. tracked→path: the tracked tip's distance to the segment's line; tracking \
             error: tracked minus true tip across the segment; true→path: the true tip's distance to the \
             line (simulator ground truth, evaluation only)."
        ));
    let phase_rows = vec![
        vec![
            "detect: frames".to_owned(),
            report
                .detect
                .as_ref()
                .map_or("–".into(), |d| d.frames.to_string()),
        ],
        vec![
            "focus: moves".to_owned(),
            report.focus.as_ref().map_or("–".into(), |d| d.moves.to_string()),
        ],
        vec![
            "focus: final distance from focus (µm, truth)".to_owned(),
            f(report.focus.as_ref().and_then(|d| d.truth.final_focus_offset_um)),
        ],
        vec![
            "calibration: points".to_owned(),
            report
                .calibration
                .as_ref()
                .map_or("–".into(), |c| c.points.to_string()),
        ],
        vec![
            "calibration: residual mean (µm)".to_owned(),
            f(report
                .calibration
                .as_ref()
                .and_then(|c| c.residual_um.map(|s| s.mean))),
        ],
        vec!["servo frames".to_owned(), report.frames.servo.to_string()],
        vec!["simulated time (s)".to_owned(), f(Some(report.time_s.simulated))],
    ];
    html = html.heading("Workflow").table(&["", "value"], &phase_rows);
    if !report.drawn.is_empty() {
        files.extend(["path.svg", "error.svg"]);
        let path_svg = plots::path_svg(&report.drawn, &report.records);
        let error_svg = plots::error_svg(&report.drawn, &report.records);
        for (name, svg) in [("path.svg", &path_svg), ("error.svg", &error_svg)] {
            let p = out.join(name);
            fs::write(&p, svg).with_context(|| format!("cannot write {}", p.display()))?;
        }
        if let Some(frame) = &report.last_servo_frame {
            files.extend(["overlay.png", "overlay_zoom.png"]);
            write_png(
                &plots::overlay(frame, &report.drawn, &report.records)?,
                &out.join("overlay.png"),
            )?;
            write_png(
                &plots::overlay_zoom(frame, &report.drawn, &report.records)?,
                &out.join("overlay_zoom.png"),
            )?;
        }
        html = html
            .heading("Tracked tip over the path (Fig. 11)")
            .svg(&path_svg)
            .heading("Errors against time")
            .svg(&error_svg)
            .heading("Overlay")
            .image(
                "overlay_zoom.png",
                "the last servo frame around the path, magnified: the path in white, the tracked tip per segment",
            )
            .image("overlay.png", "the whole frame");
    }
    html.write(&out.join("report.html"))?;
    Ok(files)
}
