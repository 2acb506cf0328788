//! The run's pictures: the tracked points over the path per segment (the DFTS paper's Fig. 11),
//! the errors against time, both as standalone SVG, and an overlay on the last servo frame.

use anyhow::Result;
use mm_core::{Frame, Pixels, Point2, Px};

use mm_workflow::dfts::report::DrawnSegment;
use mm_workflow::trace::DftsRow as FrameRecord;

use crate::html_report::escape;

/// The segment a row belongs to, 0 = A.
fn segment_of(r: &FrameRecord) -> Option<usize> {
    r.segment.map(|s| s.0)
}

/// The tracked tip of a row.
fn tracked_of(r: &FrameRecord) -> Option<Point2<Px>> {
    Some(Point2::new(r.tracked_x_px?, r.tracked_y_px?))
}

/// Colours the segments cycle through.
const COLOURS: [&str; 8] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf",
];
/// The same colours for the overlay.
const RGB: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];

/// Reads one error of a frame.
type Metric = fn(&FrameRecord) -> Option<f64>;

fn colour(i: usize) -> &'static str {
    COLOURS[i % COLOURS.len()]
}

/// Fig. 11: the commanded segments and the tracked tip of every frame on them, coloured per
/// segment, in image pixels (y down, as on the display), equal scale on both axes.
pub fn path_svg(segments: &[DrawnSegment], records: &[FrameRecord]) -> String {
    const SIZE: f64 = 520.0;
    const PAD: f64 = 50.0;
    let on_segments: Vec<(usize, Point2<Px>)> = records
        .iter()
        .filter_map(|r| Some((segment_of(r)?, tracked_of(r)?)))
        .collect();
    let mut xs: Vec<f64> = segments.iter().flat_map(|s| [s.from.x, s.to.x]).collect();
    let mut ys: Vec<f64> = segments.iter().flat_map(|s| [s.from.y, s.to.y]).collect();
    xs.extend(on_segments.iter().map(|(_, p)| p.x));
    ys.extend(on_segments.iter().map(|(_, p)| p.y));
    let lo_x = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let hi_x = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lo_y = ys.iter().copied().fold(f64::INFINITY, f64::min);
    let hi_y = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = (hi_x - lo_x).max(hi_y - lo_y).max(1.0) * 1.1;
    let (cx, cy) = ((lo_x + hi_x) / 2.0, (lo_y + hi_y) / 2.0);
    let scale = (SIZE - 2.0 * PAD) / span;
    let x = |v: f64| SIZE / 2.0 + (v - cx) * scale;
    let y = |v: f64| SIZE / 2.0 + (v - cy) * scale;
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{SIZE}\" height=\"{}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{PAD}\" y=\"20\" font-size=\"14\">tracked tip over the path (image px)</text>\n",
        SIZE + 20.0
    );
    if segments.is_empty() || !lo_x.is_finite() {
        svg.push_str("<text x=\"50\" y=\"60\">no path</text>\n</svg>\n");
        return svg;
    }
    // Axis ticks along the bottom and left, in image pixels.
    let step = nice_step(span / 5.0);
    let first = |lo: f64| (lo / step).ceil() * step;
    let mut t = first(cx - span / 2.0);
    while t <= cx + span / 2.0 {
        svg.push_str(&format!(
            "<line x1=\"{0:.1}\" y1=\"{1}\" x2=\"{0:.1}\" y2=\"{2}\" stroke=\"#eee\"/><text x=\"{0:.1}\" y=\"{3}\" text-anchor=\"middle\" fill=\"#666\">{t}</text>\n",
            x(t),
            PAD - 10.0,
            SIZE - PAD + 10.0,
            SIZE - PAD + 24.0
        ));
        t += step;
    }
    let mut t = first(cy - span / 2.0);
    while t <= cy + span / 2.0 {
        svg.push_str(&format!(
            "<line x1=\"{1}\" y1=\"{0:.1}\" x2=\"{2}\" y2=\"{0:.1}\" stroke=\"#eee\"/><text x=\"{3}\" y=\"{4:.1}\" text-anchor=\"end\" fill=\"#666\">{t}</text>\n",
            y(t),
            PAD - 10.0,
            SIZE - PAD + 10.0,
            PAD - 14.0,
            y(t) + 4.0
        ));
        t += step;
    }
    for s in segments {
        svg.push_str(&format!(
            "<line x1=\"{:.2}\" y1=\"{:.2}\" x2=\"{:.2}\" y2=\"{:.2}\" stroke=\"black\" stroke-width=\"1\"/>\n",
            x(s.from.x),
            y(s.from.y),
            x(s.to.x),
            y(s.to.y)
        ));
    }
    for (i, p) in &on_segments {
        svg.push_str(&format!(
            "<circle cx=\"{:.2}\" cy=\"{:.2}\" r=\"1.3\" fill=\"{}\" fill-opacity=\"0.6\"/>\n",
            x(p.x),
            y(p.y),
            colour(*i)
        ));
    }
    for (i, s) in segments.iter().enumerate() {
        let label = match s.mean_px {
            Some(m) => format!("{} {m:.2} px", s.name),
            None => s.name.clone(),
        };
        svg.push_str(&format!(
            "<rect x=\"{}\" y=\"{}\" width=\"10\" height=\"10\" fill=\"{}\"/><text x=\"{}\" y=\"{}\">{}</text>\n",
            PAD + 120.0 * (i % 4) as f64,
            SIZE - 4.0 + 16.0 * (i / 4) as f64 - 8.0,
            colour(i),
            PAD + 14.0 + 120.0 * (i % 4) as f64,
            SIZE - 4.0 + 16.0 * (i / 4) as f64,
            escape(&label)
        ));
        let (mx, my) = ((s.from.x + s.to.x) / 2.0, (s.from.y + s.to.y) / 2.0);
        svg.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" font-weight=\"bold\" fill=\"{}\">{}</text>\n",
            x(mx) + 6.0,
            y(my) - 6.0,
            colour(i),
            escape(&s.name)
        ));
    }
    svg.push_str("</svg>\n");
    svg
}

/// A round step (1, 2 or 5 times a power of ten) near `raw`.
fn nice_step(raw: f64) -> f64 {
    let power = 10f64.powf(raw.max(1e-9).log10().floor());
    let m = raw / power;
    power
        * if m < 1.5 {
            1.0
        } else if m < 3.5 {
            2.0
        } else if m < 7.5 {
            5.0
        } else {
            10.0
        }
}

/// The orthogonal errors against time over the segment frames: tracked tip to the path (what
/// a rig measures), and with ground truth the tracking error and the true tip to the path.
pub fn error_svg(segments: &[DrawnSegment], records: &[FrameRecord]) -> String {
    const W: f64 = 640.0;
    const H: f64 = 300.0;
    const LEFT: f64 = 56.0;
    const RIGHT: f64 = 16.0;
    const TOP: f64 = 58.0;
    const BOTTOM: f64 = 44.0;
    let on: Vec<&FrameRecord> = records.iter().filter(|r| r.segment.is_some()).collect();
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{LEFT}\" y=\"18\" font-size=\"14\">orthogonal error against time (px)</text>\n"
    );
    let (Some(first), Some(last)) = (on.first(), on.last()) else {
        svg.push_str("<text x=\"56\" y=\"80\">no frame on the path</text>\n</svg>\n");
        return svg;
    };
    let (t0, t1) = (first.time_s, last.time_s.max(first.time_s + 1e-3));
    let series: [(&str, &str, Metric); 3] = [
        ("tracked tip to path", "#1f77b4", |r| r.tracked_to_path_px),
        ("tracking error (truth)", "#ff7f0e", |r| r.tracking_error_px),
        ("true tip to path (truth)", "#2ca02c", |r| r.path_error_px),
    ];
    let top = on
        .iter()
        .flat_map(|r| series.iter().filter_map(|(_, _, f)| f(r)))
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(0.1);
    let top = nice_step(top / 4.0) * (top / nice_step(top / 4.0)).ceil();
    let x = |t: f64| LEFT + (W - LEFT - RIGHT) * (t - t0) / (t1 - t0);
    let y = |v: f64| TOP + (H - TOP - BOTTOM) * (1.0 - (v / top).clamp(0.0, 1.0));
    for k in 0..=4 {
        let v = top * f64::from(k) / 4.0;
        svg.push_str(&format!(
            "<line x1=\"{LEFT}\" x2=\"{:.1}\" y1=\"{1:.1}\" y2=\"{1:.1}\" stroke=\"#ddd\"/><text x=\"{2:.1}\" y=\"{3:.1}\" text-anchor=\"end\">{v:.2}</text>\n",
            W - RIGHT,
            y(v),
            LEFT - 6.0,
            y(v) + 4.0
        ));
    }
    // Segment starts.
    let mut previous = None;
    for r in &on {
        if segment_of(r) != previous {
            if let Some(i) = segment_of(r) {
                let name = segments.get(i).map_or(String::new(), |s| s.name.clone());
                svg.push_str(&format!(
                    "<line x1=\"{0:.1}\" x2=\"{0:.1}\" y1=\"{TOP}\" y2=\"{1:.1}\" stroke=\"#999\" stroke-dasharray=\"3,3\"/><text x=\"{2:.1}\" y=\"{3:.1}\">{4}</text>\n",
                    x(r.time_s),
                    H - BOTTOM,
                    x(r.time_s) + 3.0,
                    TOP - 4.0,
                    escape(&name)
                ));
            }
            previous = segment_of(r);
        }
    }
    for (k, (name, colour, f)) in series.iter().enumerate() {
        // A new polyline wherever the series has a gap or the segment changes.
        let mut runs: Vec<Vec<String>> = Vec::new();
        let mut segment = None;
        for r in &on {
            match f(r).filter(|v| v.is_finite()) {
                Some(v) => {
                    if runs.is_empty() || segment != segment_of(r) {
                        runs.push(Vec::new());
                        segment = segment_of(r);
                    }
                    if let Some(run) = runs.last_mut() {
                        run.push(format!("{:.1},{:.1}", x(r.time_s), y(v)));
                    }
                }
                None => segment = None,
            }
        }
        if runs.is_empty() {
            continue;
        }
        for run in &runs {
            svg.push_str(&format!(
                "<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"1\" points=\"{}\"/>\n",
                run.join(" ")
            ));
        }
        svg.push_str(&format!(
            "<rect x=\"{0:.1}\" y=\"{1}\" width=\"10\" height=\"3\" fill=\"{colour}\"/><text x=\"{2:.1}\" y=\"{3}\">{4}</text>\n",
            LEFT + 190.0 * k as f64,
            TOP - 26.0,
            LEFT + 14.0 + 190.0 * k as f64,
            TOP - 22.0,
            escape(name)
        ));
    }
    let step = nice_step((t1 - t0) / 6.0);
    let mut t = (t0 / step).ceil() * step;
    while t <= t1 {
        svg.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{t}</text>\n",
            x(t),
            H - BOTTOM + 16.0
        ));
        t += step;
    }
    svg.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">simulated time, s</text>\n</svg>\n",
        (LEFT + W - RIGHT) / 2.0,
        H - 8.0
    ));
    svg
}

/// An RGB image to draw on.
struct Canvas {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl Canvas {
    /// The crop `x0..x0 + width`, `y0..y0 + height` of `image` in colour, each pixel `zoom`
    /// times wider and higher.
    fn from_frame(image: &Frame, (x0, y0, width, height): (u32, u32, u32, u32), zoom: u32) -> Self {
        let w = image.width() as usize;
        let rgb_source: Vec<u8> = match image.pixels() {
            Pixels::Rgb8(v) => v.clone(),
            _ => {
                let mut luma = Vec::new();
                image.luma8_into(&mut luma);
                luma.iter().flat_map(|&g| [g, g, g]).collect()
            }
        };
        let (zw, zh) = (width * zoom, height * zoom);
        let mut rgb = Vec::with_capacity(zw as usize * zh as usize * 3);
        for y in 0..zh {
            let sy = (y0 + y / zoom) as usize;
            for x in 0..zw {
                let i = 3 * (sy * w + (x0 + x / zoom) as usize);
                rgb.extend_from_slice(&rgb_source[i..i + 3]);
            }
        }
        Self {
            width: zw,
            height: zh,
            rgb,
        }
    }

    /// Paints a `side`-pixel square centred at (x, y) canvas pixels.
    fn dot(&mut self, x: f64, y: f64, side: i64, colour: [u8; 3]) {
        let (cx, cy) = (x.round() as i64, y.round() as i64);
        let lo = -(side - 1) / 2;
        for dy in lo..lo + side {
            for dx in lo..lo + side {
                let (px, py) = (cx + dx, cy + dy);
                if px >= 0 && py >= 0 && px < i64::from(self.width) && py < i64::from(self.height) {
                    let i = 3 * (py as usize * self.width as usize + px as usize);
                    self.rgb[i..i + 3].copy_from_slice(&colour);
                }
            }
        }
    }

    fn line(&mut self, a: (f64, f64), b: (f64, f64), colour: [u8; 3]) {
        let steps = (2.0 * (b.0 - a.0).hypot(b.1 - a.1)).ceil().max(1.0) as usize;
        for k in 0..=steps {
            let t = k as f64 / steps as f64;
            self.dot(a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t, 1, colour);
        }
    }

    fn into_frame(self) -> Result<Frame> {
        Ok(Frame::from_pixels(
            self.width,
            self.height,
            Pixels::Rgb8(self.rgb),
        )?)
    }
}

/// Draws the path (white) and the tracked tip of every segment frame (segment colours) on the
/// crop `region` of `image` magnified `zoom` times.
fn draw(
    image: &Frame,
    segments: &[DrawnSegment],
    records: &[FrameRecord],
    region: (u32, u32, u32, u32),
    zoom: u32,
) -> Result<Frame> {
    let mut canvas = Canvas::from_frame(image, region, zoom);
    let z = f64::from(zoom);
    // Image coordinates (pixel centres at integers) to canvas pixels.
    let map = |p: Point2<Px>| {
        (
            (p.x - f64::from(region.0) + 0.5) * z - 0.5,
            (p.y - f64::from(region.1) + 0.5) * z - 0.5,
        )
    };
    for s in segments {
        canvas.line(map(s.from), map(s.to), [255, 255, 255]);
    }
    let side = if zoom >= 4 { 2 } else { 1 };
    for r in records {
        if let (Some(i), Some(p)) = (segment_of(r), tracked_of(r)) {
            let (x, y) = map(p);
            canvas.dot(x, y, side, RGB[i % RGB.len()]);
        }
    }
    canvas.into_frame()
}

/// The whole frame with the path and the tracked points.
pub fn overlay(image: &Frame, segments: &[DrawnSegment], records: &[FrameRecord]) -> Result<Frame> {
    draw(image, segments, records, (0, 0, image.width(), image.height()), 1)
}

/// The path's surroundings (its bounding box and 12 px more) magnified to about 480 px, so
/// sub-pixel deviations of the tracked points show.
pub fn overlay_zoom(image: &Frame, segments: &[DrawnSegment], records: &[FrameRecord]) -> Result<Frame> {
    const MARGIN_PX: f64 = 12.0;
    const TARGET_PX: f64 = 480.0;
    let (w, h) = (f64::from(image.width()), f64::from(image.height()));
    let xs = segments.iter().flat_map(|s| [s.from.x, s.to.x]);
    let ys = segments.iter().flat_map(|s| [s.from.y, s.to.y]);
    let lo_x = xs.clone().fold(f64::INFINITY, f64::min) - MARGIN_PX;
    let hi_x = xs.fold(f64::NEG_INFINITY, f64::max) + MARGIN_PX;
    let lo_y = ys.clone().fold(f64::INFINITY, f64::min) - MARGIN_PX;
    let hi_y = ys.fold(f64::NEG_INFINITY, f64::max) + MARGIN_PX;
    let x0 = lo_x.floor().clamp(0.0, w - 1.0);
    let y0 = lo_y.floor().clamp(0.0, h - 1.0);
    let x1 = hi_x.ceil().clamp(x0 + 1.0, w);
    let y1 = hi_y.ceil().clamp(y0 + 1.0, h);
    let zoom = (TARGET_PX / (x1 - x0).max(y1 - y0)).floor().clamp(1.0, 16.0) as u32;
    let region = (x0 as u32, y0 as u32, (x1 - x0) as u32, (y1 - y0) as u32);
    draw(image, segments, records, region, zoom)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_steps() {
        assert_eq!(nice_step(0.9), 1.0);
        assert_eq!(nice_step(2.6), 2.0);
        assert_eq!(nice_step(6.0), 5.0);
        assert_eq!(nice_step(80.0), 100.0);
    }
}
