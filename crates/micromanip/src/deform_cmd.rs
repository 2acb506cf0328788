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
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use mm_core::{Frame, ImageView, PixelFormat, Point2, Px};
use mm_deform::contour::mean_distance_to_polygon;
use mm_deform::dimple::DimpleModel;
use mm_deform::regress::{fit_eq2, fit_eq3, Regression};
use mm_deform::{DeformTracker, FrameResult, TrackerConfig};
use mm_sim::embryo::{default_displacements_um, EmbryoConfig, EmbryoScene};
use serde_json::{json, Value};

use crate::cli::DeformArgs;
use crate::draw::Canvas;
use crate::html_report::HtmlReport;
use crate::input::read_frame;
use crate::output::{prepare_dir, write_png};
use crate::svg_plot::{plot, Series, Style, PALETTE};

/// Pre-contact displacements prepended to the simulator's default run, µm: the pipette
/// template and the undeformed circle come from these frames.
const APPROACH_UM: [f64; 2] = [-100.0, -50.0];
/// Embryo radii searched, µm (zebrafish, with chorion).
const RADIUS_RANGE_UM: [f64; 2] = [180.0, 480.0];
/// The paper's quadratic fits the membrane this far from each edge, px: its best window on the
/// simulator (`mm-deform/tests/accuracy_on_sim.rs`).
const QUADRATIC_FIT_LENGTH_PX: f64 = 25.0;
/// Progress line every this many frames.
const PROGRESS_EVERY: usize = 20;

/// One processed frame, as written to `frames.csv`.
struct Row {
    embryo: u32,
    frame: usize,
    result: FrameResult,
    true_alpha: Option<f64>,
    contour_error_px: Option<f64>,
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
        paths: Vec<PathBuf>,
        displacements: Vec<f64>,
    },
}

fn read_displacements(path: &Path) -> Result<Vec<f64>> {
    let text = fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let last = line.rsplit(',').next().unwrap_or(line).trim();
        match last.parse::<f64>() {
            Ok(d) if d.is_finite() => out.push(d),
            _ if out.is_empty() && i == 0 => {} // a header
            _ => bail!(
                "{} line {}: {last:?} is not a displacement in µm",
                path.display(),
                i + 1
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
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "tif" | "tiff"))
        })
        .collect();
    paths.sort();
    if paths.is_empty() {
        bail!("no PNG or TIFF frames in {}", dir.display());
    }
    Ok(paths)
}

fn open_source(args: &DeformArgs) -> Result<(Source, f64, String)> {
    match (&args.sim, &args.frames) {
        (Some(_), Some(_)) => bail!("give either --sim embryo or --frames DIR, not both"),
        (None, None) => bail!("give --sim embryo or --frames DIR"),
        (Some(scene), None) => {
            if scene != "embryo" {
                bail!("--sim {scene:?}: deform runs on the embryo scene only (--sim embryo)");
            }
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
                Source::Frames { paths, displacements },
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

fn status(result: &FrameResult) -> &'static str {
    if result.contour_px.is_empty() {
        "lost"
    } else if !result.failures.is_empty() {
        "partial"
    } else if result.dimple.is_some() {
        "measured"
    } else {
        "no_contact"
    }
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
    if args.overlay_every == 0 {
        bail!("--overlay-every must be at least 1");
    }
    let mut tracker_config =
        TrackerConfig::for_optics(um_per_px, args.pipette_outer_diameter_um, RADIUS_RANGE_UM);
    match args.dimple_fit.as_str() {
        "circle" => {}
        "quadratic" => {
            tracker_config.dimple.model = DimpleModel::Quadratic;
            tracker_config.dimple.fit_length_px = QUADRATIC_FIT_LENGTH_PX;
        }
        other => bail!("--dimple-fit {other:?}: expected circle or quadratic"),
    }
    tracker_config
        .validate()
        .context("deformation tracker configuration")?;
    prepare_dir(&args.out, args.overwrite)?;
    let overlay_dir = args.out.join("overlay");
    fs::create_dir_all(&overlay_dir).with_context(|| format!("cannot create {}", overlay_dir.display()))?;
    let csv_path = args.out.join("frames.csv");
    let mut csv = std::io::BufWriter::new(
        fs::File::create(&csv_path).with_context(|| format!("cannot create {}", csv_path.display()))?,
    );
    writeln!(
        csv,
        "embryo,frame,d_um,alpha_deg,status,reason,tip_x_px,tip_y_px,true_alpha_deg,alpha_error_deg,contour_error_px,pipette_ms,enhance_ms,track_ms,dimple_ms,total_ms,contour_px"
    )?;
    let mut rows: Vec<Row> = Vec::new();
    let mut radii_um: Vec<Option<f64>> = Vec::new();
    let mut truths: Vec<(u64, mm_sim::embryo::AlphaLaw, f64)> = Vec::new();
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8)?;
    let mut luma = Vec::new();
    let embryo_count = match &source {
        Source::Sim { embryos, .. } => *embryos,
        Source::Frames { .. } => 1,
    };
    for embryo in 0..embryo_count {
        let mut tracker = DeformTracker::new(tracker_config)?;
        let (mut scene, displacements, paths) = match &source {
            Source::Sim {
                config,
                first_seed,
                displacements,
                ..
            } => {
                let seed = first_seed + u64::from(embryo);
                let scene = EmbryoScene::new(config.clone(), seed)?;
                truths.push((seed, scene.law(), scene.radius_um()));
                (Some(scene), displacements.clone(), None)
            }
            Source::Frames { paths, displacements } => (None, displacements.clone(), Some(paths)),
        };
        let mut radius: Option<(f64, f64)> = None; // (d, r µm) of the earliest contour
        for (index, &d) in displacements.iter().enumerate() {
            let truth = match (&mut scene, paths) {
                (Some(s), _) => Some(s.render(d, &mut frame)),
                (None, Some(p)) => {
                    frame = read_frame(&p[index])?;
                    None
                }
                (None, None) => None,
            };
            frame.luma8_into(&mut luma);
            let view = ImageView::from_slice(&luma, frame.width(), frame.height(), 1)?;
            let result = tracker.process(view, d);
            if !result.contour_px.is_empty() && radius.is_none_or(|(d0, _)| d < d0) {
                radius = Some((d, um_per_px * (result.area_px / std::f64::consts::PI).sqrt()));
            }
            let (true_alpha, contour_error_px) = match &truth {
                Some(t) => (
                    t.alpha_deg,
                    (!result.contour_px.is_empty())
                        .then(|| mean_distance_to_polygon(&result.contour_px, &t.contour_px)),
                ),
                None => (None, None),
            };
            if index % args.overlay_every as usize == 0 || index + 1 == displacements.len() {
                let path = overlay_dir.join(format!("embryo{embryo:02}_frame{index:04}.png"));
                write_png(&overlay(&frame, &result)?, &path)?;
            }
            let ms = |ns: u64| ns as f64 * 1e-6;
            let contour: Vec<String> = result
                .contour_px
                .iter()
                .map(|p| format!("{:.2}:{:.2}", p.x, p.y))
                .collect();
            let alpha = result.alpha_deg();
            let error = alpha.zip(true_alpha).map(|(a, t)| a - t);
            let opt = |v: Option<f64>, digits: usize| v.map_or(String::new(), |v| format!("{v:.digits$}"));
            writeln!(
                csv,
                "{embryo},{index},{d},{},{},\"{}\",{},{},{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{}",
                opt(alpha, 3),
                status(&result),
                reason_text(&result).replace('"', "'"),
                opt(result.pipette.as_ref().map(|p| p.tip_px.x), 2),
                opt(result.pipette.as_ref().map(|p| p.tip_px.y), 2),
                opt(true_alpha, 3),
                opt(error, 3),
                opt(contour_error_px, 3),
                ms(result.timings.pipette_ns),
                ms(result.timings.enhance_ns),
                ms(result.timings.track_ns),
                ms(result.timings.dimple_ns),
                ms(result.timings.total_ns),
                contour.join(" ")
            )?;
            if index % PROGRESS_EVERY == 0 {
                eprintln!(
                    "embryo {embryo} frame {index}/{}: d {d:.0} µm, α {}, {}",
                    displacements.len(),
                    opt(alpha, 1),
                    status(&result)
                );
            }
            rows.push(Row {
                embryo,
                frame: index,
                result,
                true_alpha,
                contour_error_px,
            });
        }
        radii_um.push(radius.map(|r| r.1));
    }
    csv.flush()
        .with_context(|| format!("cannot write {}", csv_path.display()))?;

    // Regression on the frames in contact with a measured angle, d ≥ 0.
    let measured: Vec<&Row> = rows
        .iter()
        .filter(|r| r.result.d_um >= 0.0 && r.result.alpha_deg().is_some())
        .collect();
    let d: Vec<f64> = measured.iter().map(|r| r.result.d_um).collect();
    let alpha: Vec<f64> = measured.iter().filter_map(|r| r.result.alpha_deg()).collect();
    let eq2 = fit_eq2(&d, &alpha).ok();
    let r_per_row: Option<Vec<f64>> = measured.iter().map(|r| radii_um[r.embryo as usize]).collect();
    let eq3 = match (&r_per_row, embryo_count > 1) {
        (Some(r), true) => fit_eq3(&d, r, &alpha).ok(),
        _ => None,
    };
    let mut md = String::from("# Regression of ln α (paper Table 2)\n\n");
    if let Some(r) = &eq3 {
        md += &regression_md("(a) ln α on d², d and r (eq. 3)", r);
    }
    match &eq2 {
        Some(r) => md += &regression_md("(b) ln α on d² and d (eq. 2)", r),
        None => md += "Too few measured frames for eq. 2.\n",
    }
    fs::write(args.out.join("regression.md"), &md).context("cannot write regression.md")?;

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
        "dimple_fit": {"model": args.dimple_fit, "fit_length_px": tracker_config.dimple.fit_length_px},
        "frames": rows.len(),
        "embryos": embryo_count,
        "measured_frames": measured.len(),
        "failures_by_reason": failures,
        "radius_um_measured": radii_um,
        "truth": truths.iter().map(|(seed, law, r)| json!({"seed": seed, "c0": law.c0, "c1": law.c1, "c2": law.c2, "radius_um": r})).collect::<Vec<_>>(),
        "accuracy": if truths.is_empty() { Value::Null } else { json!({
            "contact_frames": contact_frames,
            "alpha_abs_error_deg": {"mean": mean(alpha_errors.iter().copied()), "max": max_abs(&alpha_errors), "count": alpha_errors.len()},
            "alpha_within_2deg_fraction": alpha_errors.iter().filter(|e| **e <= 2.0).count() as f64 / alpha_errors.len().max(1) as f64,
            "contour_error_px": {"mean": mean(contour_errors.iter().copied()), "max": max_abs(&contour_errors), "count": contour_errors.len()},
        })},
        "regression_eq2": eq2.as_ref().map(regression_json),
        "regression_eq3": eq3.as_ref().map(regression_json),
        "timing": timing,
    });
    fs::write(
        args.out.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )
    .context("cannot write report.json")?;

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
    fs::write(args.out.join("alpha_vs_d.svg"), &alpha_svg).context("cannot write alpha_vs_d.svg")?;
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
        fs::write(args.out.join("fit_vs_measured.svg"), svg).context("cannot write fit_vs_measured.svg")?;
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
        fs::write(args.out.join("ln_alpha_vs_r.svg"), svg).context("cannot write ln_alpha_vs_r.svg")?;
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
    page.write(&args.out.join("report.html"))?;
    eprintln!(
        "{} frames, {} measured; wrote frames.csv, regression.md, report.json, report.html to {}",
        rows.len(),
        measured.len(),
        args.out.display()
    );
    Ok(())
}
