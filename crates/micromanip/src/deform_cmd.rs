//! `micromanip deform`: embryo deformation during microinjection (Karimirad et al.): per frame
//! the pipette, the membrane contour and the dimple angle α; then the regression of ln α on
//! d and d² (eq. 2) and with the embryo radius r (eq. 3), as the paper's Table 2.
//!
//! Input: the simulator's `embryo` scene (`--sim embryo`, one or more embryos from consecutive
//! seeds) or a folder of frames with a displacement CSV. The radius r of eq. 3 is measured: the
//! equivalent radius `√(A/π)` of the first contour found before contact (or at the smallest
//! d), in µm.
//!
//! The run folder: `frames.csv` (embryo, frame, d, α, status and reason, per-step times, the
//! contour points), `regression.md` and the regression in `report.json`, `alpha_vs_d.svg`
//! (Figs. 7–8), `fit_vs_measured.svg` (Fig. 9), `ln_alpha_vs_r.svg` (Fig. 10, several embryos),
//! `overlay/` (every `--overlay-every`th frame with contour, tip and tangent rays),
//! `report.html`. On the simulator the truth is compared per frame (evaluation only): α error,
//! mean distance of the contour to the true membrane.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use mm_core::{Frame, Point2, Px, SimClock};
use mm_deform::regress::Regression;
use mm_deform::FrameResult;
use mm_rig::ReplayCamera;
use mm_sim::embryo::{default_displacements_um, EmbryoConfig};
use mm_workflow::deform::{regressions, run_deform, status, DeformConfig, DeformRow};
use mm_workflow::follow::ToolKind;
use mm_workflow::sim::{embryo_rig, EmbryoTruthSummary};
use mm_workflow::{Ending, NoFocus, NoManipulator, Observers, RealTime, Rig, RigInfo, Run, Workflow};
use serde::Serialize;
use serde_json::{json, Value};

use crate::cli::{DeformArgs, EmbryoSceneArg};
use crate::draw::Canvas;
use crate::html_report::HtmlReport;
use crate::observers::Terminal;
use crate::output::write_png;
use crate::run_folder::RunFolder;
use crate::runner::{cancel_on_interrupt, conclude, failure_reason, flag_error, write_json};
use crate::svg_plot::{plot, Series, Style, PALETTE};

/// Pre-contact displacements prepended to the simulator's default run, µm: the pipette
/// template and the undeformed circle come from these frames.
const APPROACH_UM: [f64; 2] = [-100.0, -50.0];
/// One processed frame, as written to `frames.csv`.
#[derive(Serialize)]
struct CsvRow {
    embryo: u32,
    frame: usize,
    d_um: f64,
    alpha_deg: Option<f64>,
    status: &'static str,
    reason: String,
    tip_x_px: Option<f64>,
    tip_y_px: Option<f64>,
    true_alpha_deg: Option<f64>,
    alpha_error_deg: Option<f64>,
    contour_error_px: Option<f64>,
    pipette_ms: f64,
    enhance_ms: f64,
    track_ms: f64,
    dimple_ms: f64,
    total_ms: f64,
    contour_px: String,
}

/// Where frames come from.
enum Source {
    Sim {
        config: EmbryoConfig,
        first_seed: u64,
        embryos: u32,
        displacements: Vec<f64>,
    },
    Frames {
        dir: PathBuf,
        displacements: Vec<f64>,
    },
}

/// Reads `--displacements`: one displacement in µm per row, the last column; a header is
/// skipped, every row must be as wide as the first.
pub fn read_displacements(path: &Path) -> Result<Vec<f64>> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .from_path(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let mut out = Vec::new();
    let mut fields = None;
    for (i, record) in reader.records().enumerate() {
        let record = record.with_context(|| format!("cannot read {}", path.display()))?;
        let line = record.position().map_or(i as u64 + 1, csv::Position::line);
        // Every row as wide as the first: with a field more, "the last column" would silently
        // be another column.
        match fields {
            None => fields = Some(record.len()),
            Some(n) if n != record.len() => bail!(
                "{} line {line} has {} fields, but the first line has {n}",
                path.display(),
                record.len()
            ),
            Some(_) => {}
        }
        let Some(last) = record.iter().next_back() else {
            continue;
        };
        match last.parse::<f64>() {
            Ok(d) if d.is_finite() => out.push(d),
            _ if out.is_empty() && i == 0 => {} // a header
            _ => bail!(
                "{} line {line}: {last:?} is not a displacement in µm",
                path.display()
            ),
        }
    }
    if out.is_empty() {
        bail!("{} holds no displacement", path.display());
    }
    Ok(out)
}

fn frame_paths(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut paths: Vec<PathBuf> = fs::read_dir(dir)
        .with_context(|| format!("cannot read the frame folder {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                matches!(
                    e.to_ascii_lowercase().as_str(),
                    "png" | "tif" | "tiff" | "jpg" | "jpeg"
                )
            })
        })
        .collect();
    paths.sort();
    if paths.is_empty() {
        bail!("no PNG, TIFF or JPEG frames in {}", dir.display());
    }
    Ok(paths)
}

fn open_source(args: &DeformArgs) -> Result<(Source, f64, String)> {
    match (&args.sim, &args.frames) {
        (Some(_), Some(_)) => bail!("give either --sim embryo or --frames DIR, not both"),
        (None, None) => bail!("give --sim embryo or --frames DIR"),
        (Some(EmbryoSceneArg::Embryo), None) => {
            if args.embryos == 0 {
                bail!("--embryos must be at least 1");
            }
            let config = match &args.config {
                Some(p) => EmbryoConfig::load(p)?,
                None => EmbryoConfig::default(),
            };
            let displacements = match &args.displacements {
                Some(p) => read_displacements(p)?,
                None => APPROACH_UM
                    .iter()
                    .copied()
                    .chain(default_displacements_um())
                    .collect(),
            };
            let upp = config.um_per_px();
            let what = format!(
                "simulator scene embryo, seeds {}..={}",
                args.seed,
                args.seed + u64::from(args.embryos) - 1
            );
            Ok((
                Source::Sim {
                    config,
                    first_seed: args.seed,
                    embryos: args.embryos,
                    displacements,
                },
                upp,
                what,
            ))
        }
        (None, Some(dir)) => {
            let Some(dpath) = &args.displacements else {
                bail!("--frames needs --displacements CSV (one displacement in µm per frame, in name order)");
            };
            let paths = frame_paths(dir)?;
            // Every frame's header now (sizes, formats), so a bad sequence is refused before
            // the run folder is made.
            ReplayCamera::open(dir)?;
            let displacements = read_displacements(dpath)?;
            if displacements.len() != paths.len() {
                bail!(
                    "{} gives {} displacements for {} frames in {}",
                    dpath.display(),
                    displacements.len(),
                    paths.len(),
                    dir.display()
                );
            }
            let upp = args.um_per_px.unwrap_or(mm_deform::config::PAPER_UM_PER_PX);
            if !(upp.is_finite() && upp > 0.0) {
                bail!("--um-per-px must be a positive number, not {upp}");
            }
            Ok((
                Source::Frames {
                    dir: dir.clone(),
                    displacements,
                },
                upp,
                format!("frames in {}", dir.display()),
            ))
        }
    }
}

fn reason_text(result: &FrameResult) -> String {
    result
        .failures
        .iter()
        .map(|f| f.to_string())
        .collect::<Vec<_>>()
        .join("; ")
}

fn overlay(frame: &Frame, result: &FrameResult) -> Result<Frame> {
    let mut canvas = Canvas::from_frame(frame);
    canvas.polyline(&result.contour_px, true, 0, [0, 220, 0]);
    if let Some(dimple) = &result.dimple {
        for (edge, ray) in [
            (dimple.upper_edge_px, dimple.upper_ray),
            (dimple.lower_edge_px, dimple.lower_ray),
        ] {
            let end = Point2::<Px>::new(edge.x + 40.0 * ray[0], edge.y + 40.0 * ray[1]);
            canvas.line(edge, end, 0, [40, 120, 255]);
        }
    }
    if let Some(p) = &result.pipette {
        canvas.dot(p.tip_px, 2, [255, 40, 40]);
    }
    canvas.into_frame()
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x;
        n += 1;
    }
    (n > 0).then(|| s / n as f64)
}

fn regression_json(r: &Regression) -> Value {
    json!({
        "terms": r.terms.iter().map(|t| json!({"name": t.name, "coef": t.coef, "std_error": t.std_error, "t": t.t, "p": t.p})).collect::<Vec<_>>(),
        "S": r.s, "r_squared": r.r_squared, "adj_r_squared": r.adj_r_squared, "n": r.n,
    })
}

fn regression_table(r: &Regression) -> (Vec<&'static str>, Vec<Vec<String>>) {
    let rows = r
        .terms
        .iter()
        .map(|t| {
            vec![
                t.name.clone(),
                format!("{:.6e}", t.coef),
                format!("{:.4}", t.t),
                format!("{:.3}", t.p),
            ]
        })
        .collect();
    (vec!["Term", "Coef.", "T", "P"], rows)
}

fn regression_md(title: &str, r: &Regression) -> String {
    let mut s = format!("### {title}\n\n| Term | Coef. | T | P |\n|---|---|---|---|\n");
    for t in &r.terms {
        s += &format!("| {} | {:.6e} | {:.4} | {:.3} |\n", t.name, t.coef, t.t, t.p);
    }
    s += &format!(
        "\nS = {:.6}, R-Sq = {:.2} %, R-Sq(adj) = {:.2} %, n = {}\n\n",
        r.s,
        100.0 * r.r_squared,
        100.0 * r.adj_r_squared,
        r.n
    );
    s
}

/// Runs `deform`.
pub fn run(args: &DeformArgs) -> Result<()> {
    let (source, um_per_px, what) = open_source(args)?;
    let config = DeformConfig {
        pipette_outer_diameter_um: args.pipette_outer_diameter_um,
        dimple_fit: args.dimple_fit.into(),
        overlay_every: args.overlay_every,
    };
    let tracker_config = config.tracker(um_per_px).map_err(flag_error)?;
    let mut inputs: Vec<&Path> = args.config.iter().map(|p| p.as_path()).collect();
    inputs.extend(args.frames.iter().map(|p| p.as_path()));
    inputs.extend(args.displacements.iter().map(|p| p.as_path()));
    let folder = RunFolder::create(&args.out, args.overwrite, &inputs)?;
    let overlay_dir = folder.path().join("overlay");
    fs::create_dir_all(&overlay_dir).with_context(|| format!("cannot create {}", overlay_dir.display()))?;
    let mut rows: Vec<DeformRow> = Vec::new();
    let mut radii_um: Vec<Option<f64>> = Vec::new();
    let mut truths: Vec<EmbryoTruthSummary> = Vec::new();
    let mut ending = Ending::Completed;
    let mut failure = None;
    let cancel = cancel_on_interrupt();
    let embryo_count = match &source {
        Source::Sim { embryos, .. } => *embryos,
        Source::Frames { .. } => 1,
    };
    for embryo in 0..embryo_count {
        let mut observers = Observers::default();
        observers.add(Box::new(Terminal::new()))?;
        if args.record {
            let dir = folder.path().join(format!("embryo{embryo:02}"));
            observers.add(Box::new(crate::record::Recorder::create(&dir)?))?;
        }
        let measured = match &source {
            Source::Sim {
                config: embryo_config,
                first_seed,
                displacements,
                ..
            } => {
                let seed = first_seed + u64::from(embryo);
                let (mut rig, truth) = embryo_rig(embryo_config.clone(), seed, displacements.clone())?;
                truths.push(truth);
                let mut run = Run::start(&mut rig, Workflow::Deform, observers, cancel.clone());
                let out = run_deform(&mut run, &config, embryo, displacements).map_err(flag_error)?;
                (out, run.close())
            }
            Source::Frames { dir, displacements } => {
                let camera = ReplayCamera::open(dir)?;
                let info = RigInfo {
                    source: what.clone(),
                    um_per_px: Some(um_per_px),
                    tool: ToolKind::Glass,
                    tool_elevation_deg: None,
                    has_manipulator: false,
                    depth_of_field_um: None,
                };
                let mut rig = Rig::new(
                    camera,
                    NoManipulator,
                    None,
                    None::<NoFocus>,
                    info,
                    Arc::new(SimClock::new()),
                    Box::new(RealTime),
                )?;
                let mut run = Run::start(&mut rig, Workflow::Deform, observers, cancel.clone());
                let out = run_deform(&mut run, &config, embryo, displacements).map_err(flag_error)?;
                (out, run.close())
            }
        };
        let (out, summary) = measured;
        for (index, frame) in &out.overlays {
            let path = overlay_dir.join(format!("embryo{embryo:02}_frame{index:04}.png"));
            if let Some(row) = out.rows.get(*index) {
                write_png(&overlay(frame, &row.result)?, &path)?;
            }
        }
        rows.extend(out.rows);
        radii_um.push(out.radius_um);
        if failure.is_none() {
            failure = failure_reason(&out.ending, &summary);
            ending = out.ending;
        }
    }
    let _ = &tracker_config;
    write_frames_csv(&folder.path().join("frames.csv"), &rows)?;
    let out = folder.path().to_path_buf();
    let (eq2, eq3) = regressions(&rows, &radii_um);
    let measured: Vec<&DeformRow> = rows
        .iter()
        .filter(|r| r.result.d_um >= 0.0 && r.result.alpha_deg().is_some())
        .collect();
    let d: Vec<f64> = measured.iter().map(|r| r.result.d_um).collect();
    let mut md = String::from("# Regression of ln α (paper Table 2)\n\n");
    if let Some(r) = &eq3 {
        md += &regression_md("(a) ln α on d², d and r (eq. 3)", r);
    }
    match &eq2 {
        Some(r) => md += &regression_md("(b) ln α on d² and d (eq. 2)", r),
        None => md += "Too few measured frames for eq. 2.\n",
    }
    fs::write(out.join("regression.md"), &md).context("cannot write regression.md")?;

    // Accuracy against the truth (simulator only).
    let alpha_errors: Vec<f64> = rows
        .iter()
        .filter_map(|r| r.result.alpha_deg().zip(r.true_alpha).map(|(a, t)| (a - t).abs()))
        .collect();
    let contour_errors: Vec<f64> = rows.iter().filter_map(|r| r.contour_error_px).collect();
    let contact_frames = rows.iter().filter(|r| r.true_alpha.is_some()).count();
    let total_ms: Vec<f64> = rows
        .iter()
        .map(|r| r.result.timings.total_ns as f64 * 1e-6)
        .collect();
    let step_mean =
        |f: fn(&FrameResult) -> u64| mean(rows.iter().skip(1).map(|r| f(&r.result) as f64 * 1e-6));
    let timing = json!({
        "pipette_detection_ms": step_mean(|r| r.timings.pipette_ns),
        "enhancement_ms": step_mean(|r| r.timings.enhance_ns),
        "tracking_ms": step_mean(|r| r.timings.track_ns),
        "dimple_ms": step_mean(|r| r.timings.dimple_ns),
        "total_ms": step_mean(|r| r.timings.total_ns),
        "first_frame_ms": total_ms.first(),
        "note": "means over every frame but the first (which builds the template and fits the circle on the whole frame); wall clock of this run, see `micromanip bench deform` for medians",
    });
    let mut failures = std::collections::BTreeMap::<String, usize>::new();
    for r in &rows {
        for f in &r.result.failures {
            let key = f.to_string();
            let key = key.split(':').next().unwrap_or(&key).to_owned();
            *failures.entry(key).or_default() += 1;
        }
    }
    let max_abs = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
    let report = json!({
        "source": what,
        "um_per_px": um_per_px,
        "dimple_fit": {"model": config.dimple_fit, "fit_length_px": tracker_config.dimple.fit_length_px},
        "frames": rows.len(),
        "embryos": embryo_count,
        "measured_frames": measured.len(),
        "failures_by_reason": failures,
        "radius_um_measured": radii_um,
        "truth": truths.iter().map(|t| json!({"seed": t.seed, "c0": t.law.c0, "c1": t.law.c1, "c2": t.law.c2, "radius_um": t.radius_um})).collect::<Vec<_>>(),
        "accuracy": if truths.is_empty() { Value::Null } else { json!({
            "contact_frames": contact_frames,
            "alpha_abs_error_deg": {"mean": mean(alpha_errors.iter().copied()), "max": max_abs(&alpha_errors), "count": alpha_errors.len()},
            "alpha_within_2deg_fraction": alpha_errors.iter().filter(|e| **e <= 2.0).count() as f64 / alpha_errors.len().max(1) as f64,
            "contour_error_px": {"mean": mean(contour_errors.iter().copied()), "max": max_abs(&contour_errors), "count": contour_errors.len()},
        })},
        "regression_eq2": eq2.as_ref().map(regression_json),
        "regression_eq3": eq3.as_ref().map(regression_json),
        "timing": timing,
        "ending": ending,
    });
    write_json(&out, "report.json", &report)?;

    // Plots.
    let mut by_embryo: Vec<Series> = (0..embryo_count)
        .map(|e| Series {
            name: format!("embryo {e}"),
            colour: PALETTE[e as usize % PALETTE.len()],
            style: Style::Points,
            points: measured
                .iter()
                .filter(|r| r.embryo == e)
                .filter_map(|r| r.result.alpha_deg().map(|a| (r.result.d_um, a)))
                .collect(),
        })
        .collect();
    let d_max = d.iter().copied().fold(0.0, f64::max);
    if let Some(r) = &eq2 {
        by_embryo.push(Series {
            name: "fit (eq. 2)".into(),
            colour: "#000000",
            style: Style::Line,
            points: (0..=100)
                .map(|k| d_max * f64::from(k) / 100.0)
                .map(|x| (x, r.predict(&[x * x, x]).exp()))
                .collect(),
        });
    }
    let alpha_svg = plot("Dimple angle against displacement", "d (µm)", "α (°)", &by_embryo);
    fs::write(out.join("alpha_vs_d.svg"), &alpha_svg).context("cannot write alpha_vs_d.svg")?;
    let fit_svg = eq2.as_ref().map(|r| {
        let pts = measured
            .iter()
            .filter_map(|m| {
                m.result
                    .alpha_deg()
                    .map(|a| (r.predict(&[m.result.d_um.powi(2), m.result.d_um]), a.ln()))
            })
            .collect();
        plot(
            "Fitted against measured (Fig. 9)",
            "fitted ln α",
            "measured ln α",
            &[Series {
                name: "frames".into(),
                colour: PALETTE[0],
                style: Style::Points,
                points: pts,
            }],
        )
    });
    if let Some(svg) = &fit_svg {
        fs::write(out.join("fit_vs_measured.svg"), svg).context("cannot write fit_vs_measured.svg")?;
    }
    let r_svg = (embryo_count > 1).then(|| {
        let pts = measured
            .iter()
            .filter_map(|m| {
                radii_um[m.embryo as usize]
                    .zip(m.result.alpha_deg())
                    .map(|(r, a)| (r, a.ln()))
            })
            .collect();
        plot(
            "ln α against embryo radius (Fig. 10)",
            "r (µm)",
            "ln α",
            &[Series {
                name: "frames".into(),
                colour: PALETTE[1],
                style: Style::Points,
                points: pts,
            }],
        )
    });
    if let Some(svg) = &r_svg {
        fs::write(out.join("ln_alpha_vs_r.svg"), svg).context("cannot write ln_alpha_vs_r.svg")?;
    }

    // The page.
    let mut page = HtmlReport::new("micromanip deform").paragraph(&format!(
        "{what}: {} frames, {} with a measured dimple angle.",
        rows.len(),
        measured.len()
    ));
    if let Some(acc) = report["accuracy"].as_object() {
        let row = |label: &str, key: &str| {
            vec![
                label.to_owned(),
                format!("{:.3}", acc[key]["mean"].as_f64().unwrap_or(f64::NAN)),
                format!("{:.3}", acc[key]["max"].as_f64().unwrap_or(f64::NAN)),
                acc[key]["count"].to_string(),
            ]
        };
        page = page.heading("Accuracy against the simulator's truth").table(
            &["measure", "mean", "max", "frames"],
            &[
                row("|α − α_true| (°), every contact frame", "alpha_abs_error_deg"),
                row("contour to true membrane (px)", "contour_error_px"),
            ],
        );
        if let Some(f) = acc["alpha_within_2deg_fraction"].as_f64() {
            page = page.paragraph(&format!(
                "{:.1} % of contact frames within 2° of the true α.",
                100.0 * f
            ));
        }
    }
    for (title, r) in [
        ("Regression (a): ln α on d², d, r (eq. 3)", &eq3),
        ("Regression (b): ln α on d², d (eq. 2)", &eq2),
    ] {
        if let Some(r) = r {
            let (headers, table) = regression_table(r);
            page = page.heading(title).table(&headers, &table).paragraph(&format!(
                "S = {:.6}, R² = {:.2} %, adjusted R² = {:.2} %, n = {}",
                r.s,
                100.0 * r.r_squared,
                100.0 * r.adj_r_squared,
                r.n
            ));
        }
    }
    page = page.heading("Dimple angle").svg(&alpha_svg);
    if let Some(svg) = &fit_svg {
        page = page.svg(svg);
    }
    if let Some(svg) = &r_svg {
        page = page.svg(svg);
    }
    let ms = |key: &str| {
        report["timing"][key]
            .as_f64()
            .map_or("-".to_owned(), |v| format!("{v:.2}"))
    };
    page = page
        .heading("Time per frame (paper Table 1: 26.31 / 15.68 / 28.85 ms, total 70.84)")
        .table(
            &["step", "mean (ms)"],
            &[
                vec!["pipette detection".into(), ms("pipette_detection_ms")],
                vec!["image enhancement".into(), ms("enhancement_ms")],
                vec!["tracking (Snake)".into(), ms("tracking_ms")],
                vec!["dimple angle".into(), ms("dimple_ms")],
                vec!["total".into(), ms("total_ms")],
            ],
        );
    let last = rows.len().saturating_sub(1);
    let last_name = format!(
        "overlay/embryo{:02}_frame{:04}.png",
        rows.last().map_or(0, |r| r.embryo),
        rows.last().map_or(0, |r| r.frame)
    );
    if last > 0 {
        page = page
            .heading("Overlay (last frame)")
            .image(&last_name, "contour, tip and tangent rays");
    }
    page.write(&out.join("report.html"))?;
    let (frames, measured_frames) = (rows.len(), measured.len());
    if failure.is_none() && measured_frames == 0 {
        // A run with no dimple angle has no result: its regression and plots are empty.
        let reasons: Vec<String> = failures.iter().map(|(k, n)| format!("{k} ({n})")).collect();
        failure = Some(format!(
            "no frame measured: 0 of {frames} frames gave a dimple angle{}",
            if reasons.is_empty() {
                String::new()
            } else {
                format!(" ({})", reasons.join(", "))
            }
        ));
    }
    let path = conclude(folder, failure)?;
    println!(
        "{frames} frames, {measured_frames} measured; wrote frames.csv, regression.md, report.json, report.html to {}",
        path.display()
    );
    Ok(())
}

/// `frames.csv`: every frame of every embryo.
fn write_frames_csv(path: &Path, rows: &[DeformRow]) -> Result<()> {
    let mut csv =
        csv::Writer::from_path(path).with_context(|| format!("cannot create {}", path.display()))?;
    let ms = |ns: u64| ns as f64 * 1e-6;
    for r in rows {
        let result = &r.result;
        let alpha = result.alpha_deg();
        csv.serialize(CsvRow {
            embryo: r.embryo,
            frame: r.frame,
            d_um: result.d_um,
            alpha_deg: alpha,
            status: status(result),
            reason: reason_text(result),
            tip_x_px: result.pipette.as_ref().map(|p| p.tip_px.x),
            tip_y_px: result.pipette.as_ref().map(|p| p.tip_px.y),
            true_alpha_deg: r.true_alpha,
            alpha_error_deg: alpha.zip(r.true_alpha).map(|(a, t)| a - t),
            contour_error_px: r.contour_error_px,
            pipette_ms: ms(result.timings.pipette_ns),
            enhance_ms: ms(result.timings.enhance_ns),
            track_ms: ms(result.timings.track_ns),
            dimple_ms: ms(result.timings.dimple_ns),
            total_ms: ms(result.timings.total_ns),
            contour_px: result
                .contour_px
                .iter()
                .map(|p| format!("{:.2}:{:.2}", p.x, p.y))
                .collect::<Vec<_>>()
                .join(" "),
        })
        .with_context(|| format!("cannot write {}", path.display()))?;
    }
    csv.flush()
        .with_context(|| format!("cannot write {}", path.display()))
}
