//! The run's outputs: `report.json` (per-segment and overall errors), `commands.csv`, the plots,
//! the overlays and `report.html`.

use std::fs;

use anyhow::{Context, Result};
use mm_calib::ErrorStats;
use mm_core::Clock;
use mm_sim::Scene;
use serde_json::{json, Value};

use super::record::{write_commands, FrameRecord};
use super::{plots, point_json, Run, DWELL_FRAMES, PAPER_FIG11_PX, TRANSIT_SPEED_OVER_SPEED};
use crate::cli::DftsArgs;
use crate::html_report::HtmlReport;
use crate::output::write_png;

pub(super) fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

pub(super) fn stats_json(errors: &[f64]) -> Value {
    match ErrorStats::from_errors(errors) {
        Ok(s) => json!({
            "count": s.count, "mean": s.mean, "median": s.median, "min": s.min, "max": s.max, "rms": s.rms,
        }),
        Err(_) => Value::Null,
    }
}

/// Mean and max of a per-frame error in px and µm.
pub(super) fn error_json(values: &[f64], um_per_px: f64) -> Value {
    if values.is_empty() {
        return Value::Null;
    }
    let m = values.iter().sum::<f64>() / values.len() as f64;
    let max = values.iter().copied().fold(0.0, f64::max);
    json!({ "mean_px": m, "max_px": max, "mean_um": m * um_per_px, "max_um": max * um_per_px })
}

/// The per-segment (or overall) figures over `records`.
pub(super) fn figures_json(records: &[&FrameRecord], um_per_px: f64, dt_s: f64) -> Value {
    let pick =
        |f: fn(&FrameRecord) -> Option<f64>| -> Vec<f64> { records.iter().filter_map(|r| f(r)).collect() };
    json!({
        "frames": records.len(),
        "tracked_frames": records.iter().filter(|r| r.tracked_px.is_some()).count(),
        "time_s": records.len() as f64 * dt_s,
        "tracked_to_path": error_json(&pick(|r| r.tracked_to_path_px), um_per_px),
        "tracking_error": error_json(&pick(|r| r.tracking_error_px), um_per_px),
        "tracking_error_euclidean": error_json(&pick(|r| r.tracking_error_euclidean_px), um_per_px),
        "path_error": error_json(&pick(|r| r.path_error_px), um_per_px),
    })
}

/// report.json, commands.csv, the plots, the overlay and report.html.
pub(super) fn write_outputs(
    run: &mut Run<'_>,
    args: &DftsArgs,
    scene: Scene,
    stop: &Value,
    outcome: &str,
    wall_s: f64,
) -> Result<()> {
    let settings = run.settings;
    let upp = run.um_per_px;
    let mut segments_json = Vec::new();
    for (i, segment) in run.segments.iter_mut().enumerate() {
        let on: Vec<&FrameRecord> = run.records.iter().filter(|r| r.segment == Some(i)).collect();
        let mut figures = figures_json(&on, upp, run.dt_s);
        segment.mean_px = figures["tracked_to_path"]["mean_px"].as_f64();
        let reached = run
            .records
            .iter()
            .any(|r| r.segment == Some(i) && r.phase == "dwell")
            && run
                .records
                .iter()
                .any(|r| r.segment.is_some_and(|s| s > i) || r.phase == "end");
        if let Some(map) = figures.as_object_mut() {
            map.insert("name".into(), json!(segment.name));
            map.insert("from_px".into(), point_json(segment.from));
            map.insert("to_px".into(), point_json(segment.to));
            map.insert("length_px".into(), json!(segment.from.distance(&segment.to)));
            map.insert(
                "length_um".into(),
                json!(segment.from.distance(&segment.to) * upp),
            );
            map.insert("completed".into(), json!(reached || outcome == "completed"));
        }
        segments_json.push(figures);
    }
    let all: Vec<&FrameRecord> = run.records.iter().filter(|r| r.segment.is_some()).collect();
    let servo_frames = run
        .records
        .iter()
        .filter(|r| matches!(r.phase, "transit" | "segment" | "dwell"))
        .count();
    let servo_lost = run
        .records
        .iter()
        .filter(|r| r.state == "lost" && r.phase != "lift" && r.phase != "stop")
        .count();
    let mut files = vec!["report.json", "report.html", "trace.csv", "commands.csv"];
    if !run.segments.is_empty() {
        files.extend(["path.svg", "error.svg", "overlay.png", "overlay_zoom.png"]);
    }
    let mut report = serde_json::Map::new();
    report.insert(
        "source".into(),
        json!(format!("simulator scene {} seed {}", scene.name(), args.seed)),
    );
    report.insert(
        "path".into(),
        json!({
            "file": settings.path.source.display().to_string(),
            "element": settings.path.element,
            "unit": settings.path.unit_name(),
            "vertices": settings.path.len(),
            "segments": settings.path.len() - 1,
            "closed": settings.path.is_closed(),
        }),
    );
    report.insert(
        "settings".into(),
        json!({
            "controller": settings.controller,
            "gain_per_s": settings.gain_per_s,
            "horizon": settings.horizon,
            "speed_um_per_s": settings.speed_um_per_s,
            "transit_speed_um_per_s": TRANSIT_SPEED_OVER_SPEED * settings.speed_um_per_s,
            "dwell_frames": DWELL_FRAMES,
            "start_offset_um": settings.start_offset_um,
            "focus": settings.focus,
            "depth_compensation": settings.depth,
            "lift_um": settings.lift_um,
            "sim_fault": args.sim_fault,
            "sim_defocus_um": args.sim_defocus_um,
        }),
    );
    report.insert("um_per_px_nominal".into(), json!(upp));
    report.insert("depth_of_field_um".into(), json!(run.dof_um));
    report.insert("fps".into(), json!(1.0 / run.dt_s));
    for (key, value) in std::mem::take(&mut run.report) {
        report.insert(key, value);
    }
    report.insert("segments".into(), Value::Array(segments_json));
    report.insert("overall".into(), figures_json(&all, upp, run.dt_s));
    report.insert(
        "paper_fig11_mean_orthogonal_px".into(),
        Value::Object(
            PAPER_FIG11_PX
                .iter()
                .map(|(k, v)| ((*k).to_owned(), json!(v)))
                .collect(),
        ),
    );
    report.insert(
        "frames".into(),
        json!({ "total": run.rig.frames, "servo": servo_frames, "servo_lost": servo_lost, "traced": run.records.len() }),
    );
    report.insert(
        "time_s".into(),
        json!({
            "simulated": run.clock.now().as_secs_f64(),
            "servo_simulated": servo_frames as f64 * run.dt_s,
            "wall": wall_s,
        }),
    );
    report.insert("outcome".into(), json!(outcome));
    report.insert("stop".into(), stop.clone());
    report.insert("files".into(), json!(files));
    report.insert(
        "notes".into(),
        json!("per segment, over the frames its reference (moving or dwelling at its end) is in force: tracked_to_path = tracked tip to the segment's line (the DFTS paper's Fig. 11 measure); tracking_error = tracked minus true tip across the segment (ground truth); path_error = true tip to the segment's line (ground truth); µm at the nominal pixel size. Ground truth is for evaluation only."),
    );
    let report = Value::Object(report);
    let report_path = args.out.join("report.json");
    fs::write(&report_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", report_path.display()))?;
    write_commands(&run.log.borrow(), &args.out.join("commands.csv"))?;

    let mut html = HtmlReport::new(&format!("micromanip dfts: {}", settings.path.source.display()));
    let summary = match outcome {
        "completed" => format!(
            "Completed {} segment(s) under {} on {}.",
            run.segments.len(),
            settings.controller,
            report["source"].as_str().unwrap_or_default()
        ),
        _ => format!(
            "Stopped during {}: {}",
            stop["phase"].as_str().unwrap_or_default(),
            stop["reason"].as_str().unwrap_or_default()
        ),
    };
    html = html.paragraph(&summary);
    let f = |v: &Value| v.as_f64().map_or("–".to_owned(), |x| format!("{x:.3}"));
    let mut rows: Vec<Vec<String>> = Vec::new();
    for s in report["segments"].as_array().into_iter().flatten() {
        rows.push(vec![
            s["name"].as_str().unwrap_or_default().to_owned(),
            s["frames"].to_string(),
            f(&s["length_um"]),
            f(&s["tracked_to_path"]["mean_px"]),
            f(&s["tracked_to_path"]["max_px"]),
            f(&s["tracking_error"]["mean_px"]),
            f(&s["tracking_error"]["max_px"]),
            f(&s["path_error"]["mean_px"]),
            f(&s["path_error"]["max_px"]),
        ]);
    }
    let o = &report["overall"];
    rows.push(vec![
        "overall".into(),
        o["frames"].to_string(),
        String::new(),
        f(&o["tracked_to_path"]["mean_px"]),
        f(&o["tracked_to_path"]["max_px"]),
        f(&o["tracking_error"]["mean_px"]),
        f(&o["tracking_error"]["max_px"]),
        f(&o["path_error"]["mean_px"]),
        f(&o["path_error"]["max_px"]),
    ]);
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
            report["detect"]["frames"].to_string(),
        ],
        vec!["focus: moves".to_owned(), report["focus"]["moves"].to_string()],
        vec![
            "focus: final distance from focus (µm, truth)".to_owned(),
            f(&report["focus"]["truth"]["final_focus_offset_um"]),
        ],
        vec![
            "calibration: points".to_owned(),
            report["calibration"]["points"].to_string(),
        ],
        vec![
            "calibration: residual mean (µm)".to_owned(),
            f(&report["calibration"]["residual_um"]["mean"]),
        ],
        vec!["servo frames".to_owned(), servo_frames.to_string()],
        vec!["simulated time (s)".to_owned(), f(&report["time_s"]["simulated"])],
    ];
    html = html.heading("Workflow").table(&["", "value"], &phase_rows);
    if !run.segments.is_empty() {
        let path_svg = plots::path_svg(&run.segments, &run.records);
        let error_svg = plots::error_svg(&run.segments, &run.records);
        for (name, svg) in [("path.svg", &path_svg), ("error.svg", &error_svg)] {
            let p = args.out.join(name);
            fs::write(&p, svg).with_context(|| format!("cannot write {}", p.display()))?;
        }
        if let Some(frame) = &run.last_servo_frame {
            write_png(
                &plots::overlay(frame, &run.segments, &run.records)?,
                &args.out.join("overlay.png"),
            )?;
            write_png(
                &plots::overlay_zoom(frame, &run.segments, &run.records)?,
                &args.out.join("overlay_zoom.png"),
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
    if !stop.is_null() {
        html = html
            .heading("Early stop")
            .paragraph(&serde_json::to_string_pretty(stop).unwrap_or_default());
    }
    html.write(&args.out.join("report.html"))?;
    eprintln!(
        "dfts {outcome}: overall tracked tip to path mean {} px; wrote {} to {}",
        f(&report["overall"]["tracked_to_path"]["mean_px"]),
        files.join(", "),
        args.out.display()
    );
    Ok(())
}
