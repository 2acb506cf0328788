//! Reading the user's DFTS path from a file: CSV (with the `csv` crate) or SVG (the document
//! with `roxmltree`, path data and point lists with `svgtypes`).
//!
//! - **CSV**: a header naming the unit, then one vertex per row. `x_px,y_px`: image pixels
//!   (x right, y down, origin at the centre of the top-left pixel), where the tip should go on
//!   the display. `x_um,y_um` (or `x_µm,y_µm`): micrometres along the image axes, relative to
//!   where the tip is when the servo starts, so `0,0` is the focused tip and a file describes a
//!   shape wherever the tip happens to be. Lines starting with `#` are comments.
//! - **SVG**: exactly one `<path>`, `<polyline>`, `<polygon>`, `<line>` or `<rect>` element
//!   (outside `<defs>` and similar containers), its user units read as image pixels (draw over
//!   a frame placed at 0,0 at one unit per pixel). Path data may use `M`/`m`, `L`/`l`,
//!   `H`/`h`, `V`/`v` and `Z`/`z`; curves (`C`, `S`, `Q`, `T`, `A`), a second subpath,
//!   rounded rectangle corners and `transform` attributes are refused with the element and the
//!   file named (flatten curves and transforms in the drawing program).

use std::fs;
use std::path::Path;

use anyhow::{bail, Context, Result};
use mm_core::{Point2, Px, Vector2};
use mm_workflow::dfts::{DftsPath, Vertices};
use svgtypes::{PathParser, PathSegment, PointsParser};

use crate::runner::flag_error;

/// Reads a `.csv` or `.svg` path file; every error names the file.
pub fn read(path: &Path) -> Result<DftsPath> {
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    if !matches!(extension.as_str(), "csv" | "svg") {
        bail!(
            "a path file must be .csv (x_px,y_px or x_um,y_um) or .svg, not {extension:?}: {}",
            path.display()
        );
    }
    let text =
        fs::read_to_string(path).with_context(|| format!("cannot read path file {}", path.display()))?;
    let (element, vertices) = if extension == "csv" {
        (
            "CSV".to_owned(),
            parse_csv(&text).map_err(|e| anyhow::anyhow!("{e}: {}", path.display()))?,
        )
    } else {
        let (element, points) = parse_svg(&text).map_err(|e| anyhow::anyhow!("{e}: {}", path.display()))?;
        (element, Vertices::Px(points))
    };
    DftsPath::new(format!("{element} in {}", path.display()), vertices).map_err(flag_error)
}

/// Parses a CSV path; the error says what is wrong, the caller adds the file.
fn parse_csv(text: &str) -> Result<Vertices, String> {
    let mut reader = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(text.as_bytes());
    let header = reader.headers().map_err(|e| e.to_string())?.clone();
    if header.is_empty() || header.iter().all(str::is_empty) {
        return Err(
            "the path file is empty (expected a header x_px,y_px or x_um,y_um and one row per vertex)".into(),
        );
    }
    let line_of = |p: Option<&csv::Position>| p.map_or(0, |p| p.line());
    let names: Vec<String> = header.iter().map(str::to_lowercase).collect();
    if names.iter().all(|n| n.parse::<f64>().is_ok()) {
        return Err(format!(
            "line {} holds numbers, but the first line must be a header naming the unit: x_px,y_px (image \
             pixels) or x_um,y_um (µm from the tip)",
            line_of(header.position())
        ));
    }
    if names.len() != 2 {
        return Err(format!(
            "the header {:?} has {} columns; expected two: x_px,y_px or x_um,y_um",
            header.iter().collect::<Vec<_>>().join(","),
            names.len()
        ));
    }
    let unit_of = |name: &str, axis: &str| -> Result<&'static str, String> {
        let Some(unit) = name.strip_prefix(axis).and_then(|r| r.strip_prefix('_')) else {
            return Err(format!(
                "header column {name:?} is not {axis}_px or {axis}_um (the header names the unit: x_px,y_px for \
                 image pixels, x_um,y_um for µm from the tip)"
            ));
        };
        match unit {
            "px" => Ok("px"),
            "um" | "µm" | "μm" => Ok("um"),
            other => Err(format!(
                "unknown unit {other:?} in header column {name:?}: use px (image pixels) or um (µm from the tip)"
            )),
        }
    };
    let (x_unit, y_unit) = (unit_of(&names[0], "x")?, unit_of(&names[1], "y")?);
    if x_unit != y_unit {
        return Err(format!(
            "the header mixes units ({x_unit} and {y_unit}); both columns must be px or both um"
        ));
    }
    let mut points = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| e.to_string())?;
        let line = line_of(record.position());
        if record.len() != 2 {
            return Err(format!(
                "line {line} has {} fields ({:?}); expected two numbers",
                record.len(),
                record.iter().collect::<Vec<_>>().join(",")
            ));
        }
        let mut xy = [0.0; 2];
        for (value, field) in xy.iter_mut().zip(record.iter()) {
            *value = field
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("line {line}: {field:?} is not a number"))?;
        }
        points.push((xy[0], xy[1]));
    }
    Ok(if x_unit == "px" {
        Vertices::Px(points.into_iter().map(|(x, y)| Point2::new(x, y)).collect())
    } else {
        Vertices::UmFromTip(points.into_iter().map(|(x, y)| Vector2::new(x, y)).collect())
    })
}

/// Elements that draw a path.
const SHAPES: [&str; 5] = ["path", "polyline", "polygon", "line", "rect"];
/// Containers whose content is not drawn where it stands.
const HIDDEN: [&str; 7] = [
    "defs", "clipPath", "mask", "marker", "pattern", "symbol", "metadata",
];

/// An element as a person would find it in the file.
fn describe(node: roxmltree::Node<'_, '_>, text: &str) -> String {
    let line = text[..node.range().start].matches('\n').count() + 1;
    match node.attribute("id") {
        Some(id) => format!("<{} id=\"{id}\"> at line {line}", node.tag_name().name()),
        None => format!("<{}> at line {line}", node.tag_name().name()),
    }
}

fn number(node: roxmltree::Node<'_, '_>, name: &str) -> Result<f64, String> {
    let value = node.attribute(name).unwrap_or("0");
    value
        .trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| format!("attribute {name}={value:?} is not a number"))
}

/// Closes a polyline: its last vertex joins the first (once).
fn close(points: &mut Vec<Point2<Px>>) {
    if let (Some(first), Some(last)) = (points.first().copied(), points.last().copied()) {
        if first.distance(&last) > 1e-9 {
            points.push(first);
        }
    }
}

/// Parses an SVG path: the one shape element's description and its vertices.
fn parse_svg(text: &str) -> Result<(String, Vec<Point2<Px>>), String> {
    let document =
        roxmltree::Document::parse(text).map_err(|e| format!("not a readable SVG document: {e}"))?;
    let root = document.root_element();
    if root.tag_name().name() != "svg" {
        return Err(format!(
            "not an SVG document (its root element is <{}>)",
            root.tag_name().name()
        ));
    }
    let shapes: Vec<roxmltree::Node> = root
        .descendants()
        .filter(|n| n.is_element() && SHAPES.contains(&n.tag_name().name()))
        .filter(|n| !n.ancestors().any(|a| HIDDEN.contains(&a.tag_name().name())))
        .collect();
    let node = match shapes.as_slice() {
        [one] => *one,
        [] => return Err("the SVG has no <path>, <polyline>, <polygon>, <line> or <rect> to follow".into()),
        many => {
            return Err(format!(
                "the SVG has {} shape elements ({}); keep exactly one path to follow",
                many.len(),
                many.iter()
                    .map(|n| describe(*n, text))
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        }
    };
    let what = describe(node, text);
    if let Some(t) = node.ancestors().find(|a| a.attribute("transform").is_some()) {
        return Err(format!(
            "{what}: a transform on {} is not supported; apply transforms in the drawing program first",
            describe(t, text)
        ));
    }
    let in_element = |e: String| format!("{what}: {e}");
    let mut points = match node.tag_name().name() {
        "path" => parse_path_data(node.attribute("d").unwrap_or("")).map_err(in_element)?,
        "polyline" | "polygon" => {
            let mut p: Vec<Point2<Px>> = PointsParser::from(node.attribute("points").unwrap_or(""))
                .map(|(x, y)| Point2::new(x, y))
                .collect();
            if node.tag_name().name() == "polygon" {
                close(&mut p);
            }
            p
        }
        "line" => vec![
            Point2::new(
                number(node, "x1").map_err(in_element)?,
                number(node, "y1").map_err(in_element)?,
            ),
            Point2::new(
                number(node, "x2").map_err(in_element)?,
                number(node, "y2").map_err(in_element)?,
            ),
        ],
        _ => {
            if node.attribute("rx").is_some() || node.attribute("ry").is_some() {
                return Err(format!(
                    "{what}: rounded corners (rx, ry) are not supported; draw the corners as a path"
                ));
            }
            let (x, y) = (
                number(node, "x").map_err(in_element)?,
                number(node, "y").map_err(in_element)?,
            );
            let (w, h) = (
                number(node, "width").map_err(in_element)?,
                number(node, "height").map_err(in_element)?,
            );
            let mut p = vec![
                Point2::new(x, y),
                Point2::new(x + w, y),
                Point2::new(x + w, y + h),
                Point2::new(x, y + h),
            ];
            close(&mut p);
            p
        }
    };
    points.dedup_by(|a, b| a.distance(b) < 1e-12);
    Ok((what, points))
}

/// Parses one open or closed polyline of path data.
fn parse_path_data(d: &str) -> Result<Vec<Point2<Px>>, String> {
    let mut points: Vec<Point2<Px>> = Vec::new();
    let (mut current, mut closed) = ((0.0, 0.0), false);
    for segment in PathParser::from(d) {
        let segment = segment.map_err(|e| format!("path data: {e}"))?;
        if closed {
            return Err("a command after Z: the path must be a single open or closed polyline".into());
        }
        let base = |abs: bool| if abs { (0.0, 0.0) } else { current };
        current = match segment {
            PathSegment::MoveTo { abs, x, y } => {
                if !points.is_empty() {
                    return Err(
                        "a second subpath (M): the path must be a single open or closed polyline".into(),
                    );
                }
                let b = base(abs);
                (b.0 + x, b.1 + y)
            }
            PathSegment::LineTo { abs, x, y } => {
                let b = base(abs);
                (b.0 + x, b.1 + y)
            }
            PathSegment::HorizontalLineTo { abs, x } => (base(abs).0 + x, current.1),
            PathSegment::VerticalLineTo { abs, y } => (current.0, base(abs).1 + y),
            PathSegment::ClosePath { .. } => {
                close(&mut points);
                closed = true;
                continue;
            }
            curve => {
                let (letter, abs) = match curve {
                    PathSegment::CurveTo { abs, .. } => ('C', abs),
                    PathSegment::SmoothCurveTo { abs, .. } => ('S', abs),
                    PathSegment::Quadratic { abs, .. } => ('Q', abs),
                    PathSegment::SmoothQuadratic { abs, .. } => ('T', abs),
                    PathSegment::EllipticalArc { abs, .. } => ('A', abs),
                    _ => ('?', true),
                };
                let letter = if abs { letter } else { letter.to_ascii_lowercase() };
                return Err(format!(
                    "curve command '{letter}' is not supported; flatten curves into line segments first (e.g. \
                     Inkscape: Extensions > Modify Path > Flatten Beziers) or draw a polyline"
                ));
            }
        };
        points.push(Point2::new(current.0, current.1));
    }
    if points.is_empty() {
        return Err("the path data is empty".into());
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn px(points: &Vertices) -> Vec<(f64, f64)> {
        match points {
            Vertices::Px(v) => v.iter().map(|p| (p.x, p.y)).collect(),
            Vertices::UmFromTip(_) => panic!("expected px"),
        }
    }

    #[test]
    fn csv_in_both_units_with_comments() {
        let v = parse_csv("# square\nx_px, y_px\n10,20\n\n30.5,20\n").unwrap();
        assert_eq!(px(&v), vec![(10.0, 20.0), (30.5, 20.0)]);
        let v = parse_csv("X_UM,Y_UM\n0,0\n-50,1e1\n").unwrap();
        assert_eq!(
            v,
            Vertices::UmFromTip(vec![Vector2::new(0.0, 0.0), Vector2::new(-50.0, 10.0)])
        );
        assert!(parse_csv("x_µm,y_µm\n0,0\n1,1\n").is_ok());
    }

    #[test]
    fn csv_errors_say_what_is_wrong() {
        let unknown = parse_csv("x_mm,y_mm\n0,0\n1,1\n").unwrap_err();
        assert!(unknown.contains("unknown unit \"mm\""), "{unknown}");
        assert!(parse_csv("1,2\n3,4\n").unwrap_err().contains("header"));
        assert!(parse_csv("x,y\n1,2\n").unwrap_err().contains("x_px"));
        assert!(parse_csv("x_px,y_um\n1,2\n").unwrap_err().contains("mixes units"));
        let bad = parse_csv("x_px,y_px\n1,2\n3,abc\n").unwrap_err();
        assert!(bad.contains("line 3"), "{bad}");
        assert!(parse_csv("x_px,y_px\n1,2,3\n").unwrap_err().contains("3 fields"));
        assert!(parse_csv("").unwrap_err().contains("empty"));
    }

    #[test]
    fn path_data_absolute_relative_and_closed() {
        let p = parse_path_data("M10,10 L20,10 l0,10 H10 v-10 Z").unwrap();
        let xy: Vec<(f64, f64)> = p.iter().map(|p| (p.x, p.y)).collect();
        assert_eq!(
            xy,
            vec![
                (10.0, 10.0),
                (20.0, 10.0),
                (20.0, 20.0),
                (10.0, 20.0),
                (10.0, 10.0)
            ]
        );
        // Implicit linetos after m are relative; compact numbers.
        let p = parse_path_data("m5 5 10 0 0-10h-1.5.5").unwrap();
        let xy: Vec<(f64, f64)> = p.iter().map(|p| (p.x, p.y)).collect();
        assert_eq!(
            xy,
            vec![(5.0, 5.0), (15.0, 5.0), (15.0, -5.0), (13.5, -5.0), (14.0, -5.0)]
        );
        assert!(parse_path_data("M0 0 C1 1 2 2 3 3")
            .unwrap_err()
            .contains("curve"));
        assert!(parse_path_data("L0 0").is_err(), "must start with M");
        assert!(parse_path_data("M0 0 L1 1 M5 5 L6 6")
            .unwrap_err()
            .contains("subpath"));
        assert!(parse_path_data("M0 0 L1 1 Z L3 3")
            .unwrap_err()
            .contains("after Z"));
        assert!(parse_path_data("M0 0 L1").is_err());
    }

    #[test]
    fn svg_shapes_and_refusals() {
        let svg = r#"<?xml version="1.0"?>
<!-- a square -->
<svg xmlns="http://www.w3.org/2000/svg" width="640" height="512">
  <defs><path d="M0 0 L1 1"/></defs>
  <polygon id="sq" points="100,100 120,100 120,120 100,120"/>
</svg>"#;
        let (what, p) = parse_svg(svg).unwrap();
        assert!(what.contains("<polygon id=\"sq\"> at line 5"), "{what}");
        assert_eq!(p.len(), 5);
        assert_eq!(p[4], p[0]);
        let rect = parse_svg(r#"<svg><rect x="1" y="2" width="3" height="4"/></svg>"#)
            .unwrap()
            .1;
        assert_eq!(rect.len(), 5);
        let two = parse_svg(r#"<svg><path d="M0 0 L1 1"/><line x1="0" y1="0" x2="1" y2="1"/></svg>"#);
        assert!(two.unwrap_err().contains("2 shape elements"));
        let none = parse_svg("<svg><circle r='3'/></svg>").unwrap_err();
        assert!(none.contains("no <path>"), "{none}");
        let transformed = parse_svg(r#"<svg><g transform="scale(2)"><path d="M0 0 L1 1"/></g></svg>"#);
        assert!(transformed.unwrap_err().contains("transform"));
        let curve = parse_svg(r#"<svg><path id="c" d="M0 0 Q 1 1 2 0"/></svg>"#).unwrap_err();
        assert!(
            curve.contains("<path id=\"c\">") && curve.contains("curve"),
            "{curve}"
        );
        assert!(parse_svg("<svg><path d='M0 0 L1 1'").is_err(), "unterminated");
        assert!(parse_svg("<html></html>").unwrap_err().contains("not an SVG"));
    }
}
