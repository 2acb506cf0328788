//! The user's path for `micromanip dfts`: reading it from CSV or SVG, naming its segments,
//! checking it against the field of view, and timing it as a servo reference.
//!
//! ## Input
//! - **CSV**: a header naming the unit, then one vertex per row. `x_px,y_px`: image pixels
//!   (x right, y down, origin at the centre of the top-left pixel), where the tip should go on
//!   the display. `x_um,y_um` (or `x_µm,y_µm`): micrometres along the image axes, relative to
//!   where the tip is when the servo starts, so `0,0` is the focused tip and a file describes a
//!   shape wherever the tip happens to be. Blank lines and lines starting with `#` are skipped.
//! - **SVG**: exactly one `<path>`, `<polyline>`, `<polygon>`, `<line>` or `<rect>` element
//!   (outside `<defs>` and similar containers), its user units read as image pixels (draw
//!   over a frame placed at 0,0 at one unit per pixel). Path data may use `M`/`m`, `L`/`l`,
//!   `H`/`h`, `V`/`v` and `Z`/`z` (absolute and relative); curves (`C`, `S`, `Q`, `T`, `A`),
//!   a second subpath, rounded rectangle corners and `transform` attributes are refused with
//!   the element and the file named (flatten curves and transforms in the drawing program).
//!
//! A path is a polyline of at least two vertices; its segments are named `A`, `B`, `C`, … in
//! order (the DFTS paper's square is four linear paths A–D). It is *closed* when it ends where
//! it started (SVG `Z`, `<polygon>`, `<rect>`, or a CSV whose last row repeats the first).

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use mm_calib::{ImageUm, PixelScale};
use mm_core::{Point2, Px, Um, Vector2};

/// Consecutive vertices closer than this (in the file's unit) would make a segment without a
/// direction.
const MIN_SEGMENT_LENGTH: f64 = 1e-6;

/// The vertices as given, in the file's unit.
#[derive(Clone, Debug, PartialEq)]
pub enum Vertices {
    /// Image pixels, absolute.
    Px(Vec<Point2<Px>>),
    /// Micrometres along the image axes from the tip at the start of the servo.
    UmFromTip(Vec<Vector2<ImageUm>>),
}

/// A path read from a file.
#[derive(Clone, Debug, PartialEq)]
pub struct UserPath {
    /// The file it came from (for messages).
    pub source: PathBuf,
    /// What in the file it came from: `CSV` or the SVG element, e.g. `<path id="square">`.
    pub element: String,
    /// The vertices in order.
    pub vertices: Vertices,
}

impl UserPath {
    /// Reads a `.csv` or `.svg` path file (see the module docs); every error names the file.
    pub fn read(path: &Path) -> Result<Self> {
        let extension = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or_default()
            .to_ascii_lowercase();
        if !matches!(extension.as_str(), "csv" | "svg") {
            bail!(
                "a path file must be .csv (x_px,y_px or x_um,y_um) or .svg, not {:?}: {}",
                extension,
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
            let (element, points) =
                parse_svg(&text).map_err(|e| anyhow::anyhow!("{e}: {}", path.display()))?;
            (element, Vertices::Px(points))
        };
        let user = Self {
            source: path.to_path_buf(),
            element,
            vertices,
        };
        user.check_shape()?;
        Ok(user)
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        match &self.vertices {
            Vertices::Px(v) => v.len(),
            Vertices::UmFromTip(v) => v.len(),
        }
    }

    /// The unit's name as written in the report.
    pub fn unit_name(&self) -> &'static str {
        match self.vertices {
            Vertices::Px(_) => "px",
            Vertices::UmFromTip(_) => "um_from_tip",
        }
    }

    /// Whether the path ends where it started.
    pub fn is_closed(&self) -> bool {
        let raw = self.raw();
        raw.len() > 2 && distance(raw[0], raw[raw.len() - 1]) < MIN_SEGMENT_LENGTH
    }

    fn raw(&self) -> Vec<(f64, f64)> {
        match &self.vertices {
            Vertices::Px(v) => v.iter().map(|p| (p.x, p.y)).collect(),
            Vertices::UmFromTip(v) => v.iter().map(|p| (p.x, p.y)).collect(),
        }
    }

    fn check_shape(&self) -> Result<()> {
        let raw = self.raw();
        if raw.len() < 2 {
            bail!(
                "the path in {} has {} vertex(es); it needs at least 2 (one segment): {}",
                self.element,
                raw.len(),
                self.source.display()
            );
        }
        for (i, w) in raw.windows(2).enumerate() {
            if distance(w[0], w[1]) < MIN_SEGMENT_LENGTH {
                bail!(
                    "vertices {} and {} of the path in {} are the same point ({}, {}): segment {} has no length: {}",
                    i + 1,
                    i + 2,
                    self.element,
                    w[0].0,
                    w[0].1,
                    segment_name(i),
                    self.source.display()
                );
            }
        }
        Ok(())
    }

    /// The vertices in image pixels: as given, or the tip at `tip_px` plus the µm offsets at the
    /// nominal pixel size.
    pub fn to_px(&self, tip_px: Point2<Px>, scale: PixelScale) -> Vec<Point2<Px>> {
        match &self.vertices {
            Vertices::Px(v) => v.clone(),
            Vertices::UmFromTip(v) => {
                let px_from_um = scale.px_from_image_um();
                v.iter()
                    .map(|d| tip_px + px_from_um.transform_vector(*d))
                    .collect()
            }
        }
    }

    /// Checks that every vertex in pixels lies inside a `width × height` image at least
    /// `margin_px` from its edges (the tracker's template must fit around the tip). A
    /// polyline inside the (convex) margin rectangle stays inside it.
    pub fn check_in_view(
        &self,
        vertices_px: &[Point2<Px>],
        width: u32,
        height: u32,
        margin_px: f64,
    ) -> Result<()> {
        let (w, h) = (f64::from(width), f64::from(height));
        for (i, p) in vertices_px.iter().enumerate() {
            let inside = p.x >= margin_px - 0.5
                && p.y >= margin_px - 0.5
                && p.x <= w - 0.5 - margin_px
                && p.y <= h - 0.5 - margin_px;
            if !inside {
                let given = match &self.vertices {
                    Vertices::Px(_) => String::new(),
                    Vertices::UmFromTip(v) => {
                        format!(" (given as {:.1}, {:.1} µm from the tip)", v[i].x, v[i].y)
                    }
                };
                bail!(
                    "vertex {} of the path lies at ({:.1}, {:.1}) px{given}, outside the {width}x{height} px \
                     field of view less a {margin_px:.0} px margin for the tracker's template: {}",
                    i + 1,
                    p.x,
                    p.y,
                    self.source.display()
                );
            }
        }
        Ok(())
    }

    /// Checks what can be checked before the tip is found: pixel vertices inside the view, µm
    /// offsets spanning no more than the view.
    pub fn check_fits_view(&self, width: u32, height: u32, margin_px: f64, scale: PixelScale) -> Result<()> {
        match &self.vertices {
            Vertices::Px(v) => self.check_in_view(v, width, height, margin_px),
            Vertices::UmFromTip(v) => {
                let span = |f: fn(&Vector2<ImageUm>) -> f64| {
                    let lo = v.iter().map(f).fold(f64::INFINITY, f64::min);
                    let hi = v.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
                    hi - lo
                };
                let upp = scale.um_per_px();
                let (max_w, max_h) = (
                    (f64::from(width) - 1.0 - 2.0 * margin_px) * upp,
                    (f64::from(height) - 1.0 - 2.0 * margin_px) * upp,
                );
                let (sx, sy) = (span(|p| p.x), span(|p| p.y));
                if sx > max_w || sy > max_h {
                    bail!(
                        "the path spans {sx:.1} x {sy:.1} µm but the field of view less the tracker's margin is \
                         {max_w:.1} x {max_h:.1} µm ({width}x{height} px at {upp:.3} µm/px): {}",
                        self.source.display()
                    );
                }
                Ok(())
            }
        }
    }
}

fn distance(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// The name of segment `index` (0-based): A … Z, then AA, AB, ….
pub fn segment_name(index: usize) -> String {
    let mut n = index + 1;
    let mut name = Vec::new();
    while n > 0 {
        let rem = (n - 1) % 26;
        name.push(b'A' + rem as u8);
        n = (n - 1) / 26;
    }
    name.reverse();
    String::from_utf8_lossy(&name).into_owned()
}

/// Parses a CSV path (module docs); the error says what is wrong, the caller adds the file.
fn parse_csv(text: &str) -> Result<Vertices, String> {
    let mut rows = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((header_line, header)) = rows.next() else {
        return Err(
            "the path file is empty (expected a header x_px,y_px or x_um,y_um and one row per vertex)".into(),
        );
    };
    let names: Vec<String> = header
        .split(',')
        .map(|n| n.trim().trim_matches('"').to_lowercase())
        .collect();
    if names.iter().all(|n| n.parse::<f64>().is_ok()) {
        return Err(format!(
            "line {header_line} holds numbers, but the first line must be a header naming the unit: \
             x_px,y_px (image pixels) or x_um,y_um (µm from the tip)"
        ));
    }
    if names.len() != 2 {
        return Err(format!(
            "the header {header:?} has {} columns; expected two: x_px,y_px or x_um,y_um",
            names.len()
        ));
    }
    let unit_of = |name: &str, axis: &str| -> Result<String, String> {
        let Some(unit) = name.strip_prefix(axis).and_then(|r| r.strip_prefix('_')) else {
            return Err(format!(
                "header column {name:?} is not {axis}_px or {axis}_um (the header names the unit: \
                 x_px,y_px for image pixels, x_um,y_um for µm from the tip)"
            ));
        };
        match unit {
            "px" => Ok("px".into()),
            "um" | "µm" | "μm" => Ok("um".into()),
            other => Err(format!(
                "unknown unit {other:?} in header column {name:?}: use px (image pixels) or um (µm from the tip)"
            )),
        }
    };
    let (x_unit, y_unit) = (unit_of(&names[0], "x")?, unit_of(&names[1], "y")?);
    if x_unit != y_unit {
        return Err(format!(
            "the header {header:?} mixes units ({x_unit} and {y_unit}); both columns must be px or both um"
        ));
    }
    let mut points = Vec::new();
    for (line, row) in rows {
        let fields: Vec<&str> = row.split(',').map(str::trim).collect();
        if fields.len() != 2 {
            return Err(format!(
                "line {line} has {} fields ({row:?}); expected two numbers",
                fields.len()
            ));
        }
        let mut xy = [0.0; 2];
        for (value, field) in xy.iter_mut().zip(&fields) {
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
    "defs", "clippath", "mask", "marker", "pattern", "symbol", "metadata",
];

/// One start tag: its name (namespace prefix dropped, lower case), attributes and line.
#[derive(Debug)]
struct Tag {
    name: String,
    attributes: Vec<(String, String)>,
    line: usize,
}

impl Tag {
    fn get(&self, name: &str) -> Option<&str> {
        self.attributes
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    fn describe(&self) -> String {
        match self.get("id") {
            Some(id) => format!("<{} id=\"{id}\"> at line {}", self.name, self.line),
            None => format!("<{}> at line {}", self.name, self.line),
        }
    }
}

/// Parses an SVG path (module docs): the one shape element's description and its vertices.
fn parse_svg(text: &str) -> Result<(String, Vec<Point2<Px>>), String> {
    let mut shapes: Vec<Tag> = Vec::new();
    // Open elements: (name, has a transform).
    let mut open: Vec<(String, bool)> = Vec::new();
    let mut saw_svg = false;
    let mut i = 0;
    while let Some(offset) = text[i..].find('<') {
        let start = i + offset;
        let rest = &text[start..];
        let line = text[..start].matches('\n').count() + 1;
        let skip_to = |end: &str| -> Result<usize, String> {
            rest.find(end)
                .map(|e| start + e + end.len())
                .ok_or_else(|| format!("unterminated markup starting at line {line}"))
        };
        if rest.starts_with("<!--") {
            i = skip_to("-->")?;
            continue;
        }
        if rest.starts_with("<![CDATA[") {
            i = skip_to("]]>")?;
            continue;
        }
        if rest.starts_with("<?") {
            i = skip_to("?>")?;
            continue;
        }
        if rest.starts_with("<!") {
            i = skip_to(">")?;
            continue;
        }
        let end = tag_end(rest).ok_or_else(|| format!("unterminated tag starting at line {line}"))?;
        let inner = &rest[1..end];
        i = start + end + 1;
        if let Some(closing) = inner.strip_prefix('/') {
            let name = local_name(closing.trim());
            match open.iter().rposition(|(n, _)| *n == name) {
                Some(at) => open.truncate(at),
                None => {
                    return Err(format!(
                        "closing tag </{name}> at line {line} without an opening tag"
                    ))
                }
            }
            continue;
        }
        let self_closing = inner.trim_end().ends_with('/');
        let body = inner.trim_end().trim_end_matches('/');
        let tag = parse_tag(body, line)?;
        if tag.name == "svg" {
            saw_svg = true;
        }
        let hidden = open.iter().any(|(n, _)| HIDDEN.contains(&n.as_str()));
        let has_transform = tag.get("transform").is_some();
        if SHAPES.contains(&tag.name.as_str()) && !hidden {
            if has_transform || open.iter().any(|(_, t)| *t) {
                return Err(format!(
                    "{} is under a transform attribute, which is not supported; apply the transform to \
                     the coordinates first (e.g. Inkscape: Path > Object to Path, then ungroup)",
                    tag.describe()
                ));
            }
            shapes.push(tag);
            continue;
        }
        if !self_closing {
            open.push((tag.name, has_transform));
        }
    }
    if !saw_svg {
        return Err("not an SVG file (no <svg> element)".into());
    }
    let shape = match shapes.len() {
        1 => &shapes[0],
        0 => return Err(
            "no <path>, <polyline>, <polygon>, <line> or <rect> element found; draw the path as one of them"
                .into(),
        ),
        n => {
            let list: Vec<String> = shapes.iter().map(Tag::describe).collect();
            return Err(format!(
                "{n} shape elements ({}); the path must be a single element",
                list.join(", ")
            ));
        }
    };
    let what = shape.describe();
    let missing = |attr: &str| format!("{what} has no {attr} attribute");
    let number = |attr: &str| -> Result<f64, String> {
        let value = shape.get(attr).ok_or_else(|| missing(attr))?;
        let trimmed = value.trim().strip_suffix("px").unwrap_or(value.trim());
        trimmed
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{what}: {attr}={value:?} is not a number of user units"))
    };
    let points = match shape.name.as_str() {
        "path" => parse_path_data(shape.get("d").ok_or_else(|| missing("d"))?)
            .map_err(|e| format!("{what}: {e}"))?,
        "polyline" | "polygon" => {
            let numbers = parse_numbers(shape.get("points").ok_or_else(|| missing("points"))?)
                .map_err(|e| format!("{what}: {e}"))?;
            if numbers.len() % 2 != 0 {
                return Err(format!(
                    "{what}: points holds {} numbers, not x,y pairs",
                    numbers.len()
                ));
            }
            let mut points: Vec<Point2<Px>> =
                numbers.chunks_exact(2).map(|c| Point2::new(c[0], c[1])).collect();
            if shape.name == "polygon" {
                close(&mut points);
            }
            points
        }
        "line" => vec![
            Point2::new(number("x1")?, number("y1")?),
            Point2::new(number("x2")?, number("y2")?),
        ],
        "rect" => {
            for corner in ["rx", "ry"] {
                if shape
                    .get(corner)
                    .is_some_and(|v| v.trim().parse::<f64>() != Ok(0.0))
                {
                    return Err(format!("{what} has rounded corners ({corner}); rounded corners are curves, which are not supported"));
                }
            }
            let x = shape.get("x").map_or(Ok(0.0), |_| number("x"))?;
            let y = shape.get("y").map_or(Ok(0.0), |_| number("y"))?;
            let (w, h) = (number("width")?, number("height")?);
            if w <= 0.0 || h <= 0.0 {
                return Err(format!("{what} has no area ({w} x {h})"));
            }
            vec![
                Point2::new(x, y),
                Point2::new(x + w, y),
                Point2::new(x + w, y + h),
                Point2::new(x, y + h),
                Point2::new(x, y),
            ]
        }
        _ => unreachable!("only shape names are collected"),
    };
    Ok((what, points))
}

/// Appends the first point unless the path already ends there.
fn close(points: &mut Vec<Point2<Px>>) {
    if let (Some(&first), Some(&last)) = (points.first(), points.last()) {
        if points.len() > 1 && first.distance(&last) >= MIN_SEGMENT_LENGTH {
            points.push(first);
        }
    }
}

/// The end of the tag starting at `rest[0] == '<'`: the index of its `>`, quotes respected.
fn tag_end(rest: &str) -> Option<usize> {
    let mut quote: Option<char> = None;
    for (i, c) in rest.char_indices() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '>') => return Some(i),
            _ => {}
        }
    }
    None
}

fn local_name(name: &str) -> String {
    let name = name.rsplit(':').next().unwrap_or(name);
    name.to_ascii_lowercase()
}

fn parse_tag(body: &str, line: usize) -> Result<Tag, String> {
    let body = body.trim();
    let name_end = body.find(char::is_whitespace).unwrap_or(body.len());
    let name = local_name(&body[..name_end]);
    let mut attributes = Vec::new();
    let mut rest = body[name_end..].trim_start();
    while !rest.is_empty() {
        let eq = rest
            .find('=')
            .ok_or_else(|| format!("malformed attribute {rest:?} in <{name}> at line {line}"))?;
        let attr = local_name(rest[..eq].trim());
        let after = rest[eq + 1..].trim_start();
        let quote = after
            .chars()
            .next()
            .filter(|c| *c == '"' || *c == '\'')
            .ok_or_else(|| format!("attribute {attr} of <{name}> at line {line} is not quoted"))?;
        let close = after[1..]
            .find(quote)
            .ok_or_else(|| format!("attribute {attr} of <{name}> at line {line} is not terminated"))?;
        attributes.push((attr, decode_entities(&after[1..1 + close])));
        rest = after[close + 2..].trim_start();
    }
    Ok(Tag {
        name,
        attributes,
        line,
    })
}

fn decode_entities(s: &str) -> String {
    if !s.contains('&') {
        return s.to_owned();
    }
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(at) = rest.find('&') {
        out.push_str(&rest[..at]);
        let tail = &rest[at..];
        let Some(semi) = tail.find(';') else {
            out.push_str(tail);
            return out;
        };
        let entity = &tail[1..semi];
        let decoded = match entity {
            "amp" => Some('&'),
            "lt" => Some('<'),
            "gt" => Some('>'),
            "quot" => Some('"'),
            "apos" => Some('\''),
            e if e.starts_with("#x") => u32::from_str_radix(&e[2..], 16).ok().and_then(char::from_u32),
            e if e.starts_with('#') => e[1..].parse::<u32>().ok().and_then(char::from_u32),
            _ => None,
        };
        match decoded {
            Some(c) => out.push(c),
            None => out.push_str(&tail[..=semi]),
        }
        rest = &tail[semi + 1..];
    }
    out.push_str(rest);
    out
}

/// A scanner over SVG number lists and path data.
struct Scanner<'a> {
    text: &'a [u8],
    at: usize,
}

impl Scanner<'_> {
    fn skip_separators(&mut self) {
        while self.at < self.text.len()
            && (self.text[self.at].is_ascii_whitespace() || self.text[self.at] == b',')
        {
            self.at += 1;
        }
    }

    fn peek(&mut self) -> Option<u8> {
        self.skip_separators();
        self.text.get(self.at).copied()
    }

    /// The next number: sign, digits, one decimal point, exponent (SVG's grammar, so `1.5.5`
    /// is 1.5 then .5 and `10-5` is 10 then −5).
    fn number(&mut self) -> Result<f64, String> {
        self.skip_separators();
        let start = self.at;
        let bytes = self.text;
        let mut i = self.at;
        if i < bytes.len() && (bytes[i] == b'+' || bytes[i] == b'-') {
            i += 1;
        }
        let mut digits = 0;
        while i < bytes.len() && bytes[i].is_ascii_digit() {
            i += 1;
            digits += 1;
        }
        if i < bytes.len() && bytes[i] == b'.' {
            i += 1;
            while i < bytes.len() && bytes[i].is_ascii_digit() {
                i += 1;
                digits += 1;
            }
        }
        if digits == 0 {
            let found = String::from_utf8_lossy(&bytes[start..bytes.len().min(start + 12)]).into_owned();
            return Err(format!("expected a number at {found:?}"));
        }
        if i < bytes.len() && (bytes[i] == b'e' || bytes[i] == b'E') {
            let mut j = i + 1;
            if j < bytes.len() && (bytes[j] == b'+' || bytes[j] == b'-') {
                j += 1;
            }
            if j < bytes.len() && bytes[j].is_ascii_digit() {
                while j < bytes.len() && bytes[j].is_ascii_digit() {
                    j += 1;
                }
                i = j;
            }
        }
        self.at = i;
        let text = String::from_utf8_lossy(&bytes[start..i]).into_owned();
        text.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{text:?} is not a number"))
    }
}

fn parse_numbers(text: &str) -> Result<Vec<f64>, String> {
    let mut s = Scanner {
        text: text.as_bytes(),
        at: 0,
    };
    let mut out = Vec::new();
    while s.peek().is_some() {
        out.push(s.number()?);
    }
    Ok(out)
}

/// Parses path data with M/L/H/V/Z, absolute and relative, into the polyline's vertices.
fn parse_path_data(d: &str) -> Result<Vec<Point2<Px>>, String> {
    let mut s = Scanner {
        text: d.as_bytes(),
        at: 0,
    };
    let mut points: Vec<Point2<Px>> = Vec::new();
    let mut command: Option<u8> = None;
    let mut closed = false;
    let mut current = (0.0, 0.0);
    while let Some(c) = s.peek() {
        if c.is_ascii_alphabetic() {
            s.at += 1;
            if closed {
                return Err(format!(
                    "command '{}' after Z: the path must be a single open or closed polyline",
                    c as char
                ));
            }
            match c {
                b'M' | b'm' | b'L' | b'l' | b'H' | b'h' | b'V' | b'v' => {
                    if points.is_empty() && !matches!(c, b'M' | b'm') {
                        return Err(format!("the path data must start with M, not '{}'", c as char));
                    }
                    if matches!(c, b'M' | b'm') && !points.is_empty() {
                        return Err(
                            "a second M starts another subpath; the path must be one connected polyline"
                                .into(),
                        );
                    }
                    command = Some(c);
                }
                b'Z' | b'z' => {
                    if points.is_empty() {
                        return Err("Z before any M".into());
                    }
                    close(&mut points);
                    closed = true;
                    command = None;
                }
                b'C' | b'c' | b'S' | b's' | b'Q' | b'q' | b'T' | b't' | b'A' | b'a' => {
                    return Err(format!(
                        "curve command '{}' is not supported; flatten curves into line segments first \
                         (e.g. Inkscape: Extensions > Modify Path > Flatten Beziers) or draw a polyline",
                        c as char
                    ))
                }
                other => return Err(format!("unknown path command '{}'", other as char)),
            }
            continue;
        }
        let Some(cmd) = command else {
            return Err(if closed {
                "numbers after Z: the path must be a single open or closed polyline".into()
            } else {
                "the path data must start with M".into()
            });
        };
        let relative = cmd.is_ascii_lowercase();
        let (bx, by) = if relative && !points.is_empty() {
            current
        } else {
            (0.0, 0.0)
        };
        current = match cmd.to_ascii_uppercase() {
            b'M' | b'L' => (bx + s.number()?, by + s.number()?),
            b'H' => (bx + s.number()?, current.1),
            b'V' => (current.0, by + s.number()?),
            _ => unreachable!("only drawing commands are kept"),
        };
        points.push(Point2::new(current.0, current.1));
        // Pairs after a moveto are implicit linetos.
        if cmd == b'M' {
            command = Some(b'L');
        } else if cmd == b'm' {
            command = Some(b'l');
        }
    }
    Ok(points)
}

/// What a reference sample belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Leg {
    /// Getting from where the tip is to the path's first vertex.
    Transit,
    /// Segment `index` of the path (0 = A).
    Segment(usize),
}

/// One control period of the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefSample {
    /// Where the tip should be, robot µm.
    pub point: Point2<Um>,
    /// The leg it belongs to.
    pub leg: Leg,
    /// True while holding at the leg's end (the servo catches up before the next leg).
    pub dwell: bool,
}

/// How the reference is timed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timing {
    /// Path speed on the segments, µm/s.
    pub speed_um_per_s: f64,
    /// Speed of the transit to the first vertex, µm/s.
    pub transit_speed_um_per_s: f64,
    /// Acceleration of the speed profile, µm/s².
    pub accel_um_per_s2: f64,
    /// Control period, s.
    pub dt_s: f64,
    /// Periods held at the end of every leg.
    pub dwell_periods: usize,
}

/// Samples the legs (straight lines in robot µm: the transit, if any, then each segment)
/// every control period with a trapezoidal speed profile that starts and ends at rest, and
/// holds at every leg's end for the dwell. The tip is taken to be at the first leg's start, so
/// the first sample is one period along.
pub fn sample_legs(legs: &[(Point2<Um>, Point2<Um>, Leg)], timing: &Timing) -> Vec<RefSample> {
    let mut samples = Vec::new();
    for &(from, to, leg) in legs {
        let speed = match leg {
            Leg::Transit => timing.transit_speed_um_per_s,
            Leg::Segment(_) => timing.speed_um_per_s,
        };
        let length = from.distance(&to);
        let a = timing.accel_um_per_s2;
        // Trapezoid, or a triangle when the leg is too short to reach `speed`.
        let peak = speed.min((length * a).sqrt());
        let ramp_s = peak / a;
        let ramp_um = 0.5 * peak * ramp_s;
        let cruise_s = if peak > 0.0 {
            (length - 2.0 * ramp_um).max(0.0) / peak
        } else {
            0.0
        };
        let total_s = 2.0 * ramp_s + cruise_s;
        let along = |t: f64| -> f64 {
            if t <= ramp_s {
                0.5 * a * t * t
            } else if t <= ramp_s + cruise_s {
                ramp_um + peak * (t - ramp_s)
            } else {
                let left = (total_s - t).max(0.0);
                length - 0.5 * a * left * left
            }
        };
        let periods = (total_s / timing.dt_s).ceil().max(1.0) as usize;
        let direction = if length > 0.0 {
            (to - from) / length
        } else {
            Vector2::zero()
        };
        for k in 1..=periods {
            let s = if k == periods {
                length
            } else {
                along(k as f64 * timing.dt_s).min(length)
            };
            samples.push(RefSample {
                point: from + direction * s,
                leg,
                dwell: false,
            });
        }
        samples.extend((0..timing.dwell_periods).map(|_| RefSample {
            point: to,
            leg,
            dwell: true,
        }));
    }
    samples
}

/// Unsigned distance from `p` to the infinite line through `a` and `b` (`a ≠ b`): the DFTS
/// paper's orthogonal error (§V-B, Fig. 11).
pub fn distance_to_line<S: mm_core::Space>(p: Point2<S>, a: Point2<S>, b: Point2<S>) -> f64 {
    let ab = b - a;
    let length = ab.norm();
    if length == 0.0 {
        return p.distance(&a);
    }
    ab.cross(&(p - a)).abs() / length
}

/// The component of `v` across the line through `a` and `b` (its unsigned orthogonal part).
pub fn across_line<S: mm_core::Space>(v: Vector2<S>, a: Point2<S>, b: Point2<S>) -> f64 {
    let ab = b - a;
    let length = ab.norm();
    if length == 0.0 {
        return v.norm();
    }
    ab.cross(&v).abs() / length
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
        assert!(parse_csv("x_px,y_px\n1,2\n3,abc\n")
            .unwrap_err()
            .contains("line 3"));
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
            .contains("curve command 'C'"));
        assert!(parse_path_data("L0 0").unwrap_err().contains("start with M"));
        assert!(parse_path_data("M0 0 L1 1 M5 5 L6 6")
            .unwrap_err()
            .contains("subpath"));
        assert!(parse_path_data("M0 0 L1 1 Z L3 3")
            .unwrap_err()
            .contains("after Z"));
        assert!(parse_path_data("M0 0 L1")
            .unwrap_err()
            .contains("expected a number"));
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
            curve.contains("<path id=\"c\">") && curve.contains("curve command 'Q'"),
            "{curve}"
        );
        assert!(parse_svg("<svg><path d='M0 0 L1 1'")
            .unwrap_err()
            .contains("unterminated"));
        assert!(parse_svg("<html></html>").unwrap_err().contains("not an SVG"));
    }

    #[test]
    fn segment_names_run_past_z() {
        assert_eq!(segment_name(0), "A");
        assert_eq!(segment_name(3), "D");
        assert_eq!(segment_name(25), "Z");
        assert_eq!(segment_name(26), "AA");
    }

    #[test]
    fn legs_start_and_end_at_rest_and_dwell() {
        let timing = Timing {
            speed_um_per_s: 30.0,
            transit_speed_um_per_s: 60.0,
            accel_um_per_s2: 200.0,
            dt_s: 1.0 / 30.0,
            dwell_periods: 5,
        };
        let a = Point2::<Um>::new(0.0, 0.0);
        let b = Point2::new(100.0, 0.0);
        let samples = sample_legs(
            &[
                (a, b, Leg::Segment(0)),
                (b, Point2::new(100.0, 2.0), Leg::Segment(1)),
            ],
            &timing,
        );
        let first: Vec<&RefSample> = samples.iter().filter(|s| s.leg == Leg::Segment(0)).collect();
        // 100 µm at 30 µm/s plus the ramps (0.15 s each, half the distance at speed): ≈ 3.48 s.
        let moving = first.iter().filter(|s| !s.dwell).count();
        assert!((103..=106).contains(&moving), "{moving}");
        assert_eq!(first.len() - moving, 5);
        let steps: Vec<f64> = first
            .windows(2)
            .map(|w| w[0].point.distance(&w[1].point))
            .collect();
        assert!(steps.iter().all(|&d| d <= 30.0 / 30.0 + 1e-9));
        // From rest (the first period covers a·Δt²/2 = 0.11 µm) to rest.
        let first_step = first[0].point.distance(&a);
        assert!(
            first_step < 0.2 && steps[moving - 2] < 0.3,
            "{first_step} {}",
            steps[moving - 2]
        );
        assert_eq!(first.last().unwrap().point, b);
        // A 2 µm leg never reaches the speed.
        let short: Vec<&RefSample> = samples
            .iter()
            .filter(|s| s.leg == Leg::Segment(1) && !s.dwell)
            .collect();
        assert!(short.len() >= 2);
        assert_eq!(short.last().unwrap().point, Point2::new(100.0, 2.0));
    }

    #[test]
    fn orthogonal_distances() {
        let (a, b) = (Point2::<Px>::new(0.0, 0.0), Point2::new(10.0, 0.0));
        assert_eq!(distance_to_line(Point2::new(25.0, -3.0), a, b), 3.0);
        assert_eq!(across_line(Vector2::new(4.0, 0.5), a, b), 0.5);
    }
}
