//! Run-folder plots of accuracy: the success rate against tolerance (DFTS Fig. 6) and box
//! plots of validation errors (the dissection paper's Fig. 9). The figures themselves are
//! computed in `mm_workflow::metrics`.

use mm_workflow::metrics::{AccuracyMetrics, TOLERANCES_PX};

/// The success-rate curve as a small self-contained SVG (DFTS Fig. 6 style).
pub fn success_svg(metrics: &AccuracyMetrics, title: &str) -> String {
    const W: f64 = 480.0;
    const H: f64 = 300.0;
    const LEFT: f64 = 56.0;
    const BOTTOM: f64 = 44.0;
    const TOP: f64 = 30.0;
    const RIGHT: f64 = 16.0;
    let max_tol = TOLERANCES_PX[TOLERANCES_PX.len() - 1];
    let x = |tol: f64| LEFT + (W - LEFT - RIGHT) * tol / max_tol;
    let y = |rate: f64| TOP + (H - TOP - BOTTOM) * (1.0 - rate);
    let points: Vec<String> = metrics
        .success
        .iter()
        .filter(|s| s.success_rate.is_finite())
        .map(|s| format!("{:.1},{:.1}", x(s.tolerance_px), y(s.success_rate)))
        .collect();
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{LEFT}\" y=\"18\" font-size=\"14\">{}</text>\n",
        escape(title)
    );
    for k in 0..=4 {
        let rate = k as f64 / 4.0;
        svg.push_str(&format!(
            "<line x1=\"{LEFT}\" x2=\"{:.1}\" y1=\"{y:.1}\" y2=\"{y:.1}\" stroke=\"#ddd\"/><text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}%</text>\n",
            W - RIGHT,
            LEFT - 6.0,
            y(rate) + 4.0,
            (rate * 100.0) as u32,
            y = y(rate)
        ));
    }
    for tol in [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0] {
        svg.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{tol}</text>\n",
            x(tol),
            H - BOTTOM + 16.0
        ));
    }
    svg.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">tolerance (px)</text>\n\
         <polyline fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"2\" points=\"{}\"/>\n</svg>\n",
        (LEFT + W - RIGHT) / 2.0,
        H - 8.0,
        points.join(" ")
    ));
    svg
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Box plots, one per row: `[min, q1, median, q3, max]` on a shared linear axis from 0 (the
/// dissection paper's Fig. 9 style), as a self-contained SVG.
pub fn boxplot_svg(rows: &[(String, [f64; 5])], title: &str) -> String {
    const W: f64 = 560.0;
    const LEFT: f64 = 130.0;
    const RIGHT: f64 = 20.0;
    const TOP: f64 = 30.0;
    const ROW: f64 = 26.0;
    const BOTTOM: f64 = 40.0;
    let h = TOP + ROW * rows.len() as f64 + BOTTOM;
    let top_value = rows
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-3);
    let x = |v: f64| LEFT + (W - LEFT - RIGHT) * (v / top_value).clamp(0.0, 1.0);
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"11\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{}\" y=\"18\" text-anchor=\"middle\" font-size=\"13\">{}</text>\n",
        W / 2.0,
        escape(title)
    );
    for (i, (name, [min, q1, median, q3, max])) in rows.iter().enumerate() {
        let y = TOP + ROW * i as f64 + ROW / 2.0;
        svg.push_str(&format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text>\n\
             <line x1=\"{:.1}\" y1=\"{y}\" x2=\"{:.1}\" y2=\"{y}\" stroke=\"black\"/>\n\
             <rect x=\"{:.1}\" y=\"{}\" width=\"{:.1}\" height=\"{}\" fill=\"#9ecae1\" stroke=\"black\"/>\n\
             <line x1=\"{:.1}\" y1=\"{}\" x2=\"{:.1}\" y2=\"{}\" stroke=\"black\" stroke-width=\"2\"/>\n",
            LEFT - 8.0,
            y + 4.0,
            escape(name),
            x(*min),
            x(*max),
            x(*q1),
            y - 8.0,
            (x(*q3) - x(*q1)).max(1.0),
            16.0,
            x(*median),
            y - 8.0,
            x(*median),
            y + 8.0,
        ));
    }
    let axis_y = TOP + ROW * rows.len() as f64 + 6.0;
    svg.push_str(&format!(
        "<line x1=\"{LEFT}\" y1=\"{axis_y}\" x2=\"{}\" y2=\"{axis_y}\" stroke=\"black\"/>\n",
        W - RIGHT
    ));
    for k in 0..=4 {
        let v = top_value * f64::from(k) / 4.0;
        svg.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{v:.2}</text>\n",
            x(v),
            axis_y + 16.0
        ));
    }
    svg.push_str(&format!(
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">error, µm</text>\n</svg>\n",
        (LEFT + W - RIGHT) / 2.0,
        axis_y + 32.0
    ));
    svg
}

#[cfg(test)]
mod tests {
    use mm_core::{Point2, Px};
    use mm_workflow::metrics::accuracy;

    use super::*;

    #[test]
    fn the_success_plot_escapes_its_title() {
        let truth = vec![Point2::<Px>::new(0.0, 0.0); 2];
        let m = accuracy(&[Some(Point2::new(0.5, 0.0)), None], &truth, 1.0);
        assert!(success_svg(&m, "a <test>").contains("&lt;test&gt;"));
    }
}
