//! Template matching against OpenCV's `cv2.matchTemplate` (`TM_CCOEFF_NORMED`,
//! `TM_SQDIFF_NORMED`), on the fixtures in `tests/data` made by
//! `scripts/make_vision_fixtures.py` (OpenCV 5.1.0, fixed seed): 160×120 frames of tissue with a
//! needle, smooth gradients with a constant and a black patch, and white noise; 15×13 and 32×32
//! templates.
//!
//! Tolerance: every score within 1e-4 of OpenCV's. Measured maximum absolute difference over
//! the 12 maps: 3.4e-5 for `TM_CCOEFF_NORMED` (flat 32×32; it is OpenCV's own rounding: our map
//! is within 3.0e-8 of a float64 evaluation of the textbook formula, OpenCV's is not) and 1.2e-7
//! for `TM_SQDIFF_NORMED`. Flat and black windows agree exactly (0 and 1).
//!
//! The reference maps come from OpenCV's float path (float32 copies of the 8-bit images, IPP
//! off), where its correlation runs in float64. Its default 8-bit path correlates in float32 and
//! its `TM_CCOEFF_NORMED` is off the exact scores by up to 7.4e-4 in low-texture windows (28.6%
//! of the tissue 15×13 entries exceed 1e-4; `tests/data/README.md` lists every case), so no exact
//! implementation can match that path to 1e-4.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use mm_core::ImageView;
use mm_vision::matching::{Matcher, Method, PixelOffset, ScoreMap, SearchWindow, Template};

/// Largest accepted difference from OpenCV's score.
const TOLERANCE: f32 = 1e-4;
/// Largest accepted difference from the float64 textbook evaluation: the map's float32 rounding.
const ORACLE_TOLERANCE: f64 = 1e-6;

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("data")
}

/// A grey image read from a binary PGM ("P5", maxval 255).
struct Grey {
    width: u32,
    height: u32,
    pixels: Vec<u8>,
}

impl Grey {
    fn view(&self) -> ImageView<'_, u8> {
        ImageView::from_slice(&self.pixels, self.width, self.height, 1).unwrap()
    }
}

fn read_pgm(name: &str) -> Grey {
    let bytes = std::fs::read(data_dir().join(name)).unwrap();
    // Header: magic, width, height, maxval, separated by single whitespace characters.
    let mut fields = Vec::new();
    let mut start = 0;
    let mut pos = 0;
    while fields.len() < 4 {
        if bytes[pos].is_ascii_whitespace() {
            if pos > start {
                fields.push(std::str::from_utf8(&bytes[start..pos]).unwrap().to_owned());
            }
            start = pos + 1;
        }
        pos += 1;
    }
    assert_eq!(fields[0], "P5", "{name}: binary PGM expected");
    assert_eq!(fields[3], "255", "{name}: 8-bit PGM expected");
    let (width, height): (u32, u32) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    let pixels = bytes[pos..].to_vec();
    assert_eq!(pixels.len(), (width * height) as usize, "{name}: truncated");
    Grey {
        width,
        height,
        pixels,
    }
}

fn read_f32(name: &str) -> Vec<f32> {
    let bytes = std::fs::read(data_dir().join(name)).unwrap();
    bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

struct Case {
    frame: String,
    template: String,
    method: Method,
    width: u32,
    height: u32,
    map: String,
}

fn cases() -> Vec<Case> {
    let text = std::fs::read_to_string(data_dir().join("manifest.csv")).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            let method = match f[2] {
                "ccoeff_normed" => Method::CcoeffNormed,
                "sqdiff_normed" => Method::SqdiffNormed,
                other => panic!("unknown method {other}"),
            };
            Case {
                frame: f[0].to_owned(),
                template: f[1].to_owned(),
                method,
                width: f[3].parse().unwrap(),
                height: f[4].parse().unwrap(),
                map: f[5].to_owned(),
            }
        })
        .collect()
}

/// The scores by the textbook formulas (DFTS eq. 4, injection paper eq. 1) in float64, with
/// OpenCV's conventions for flat (0) and black (1) windows and its cap of normalised SSD at 1.
fn oracle_map(method: Method, frame: &Grey, template: &Grey) -> Vec<f64> {
    let (tw, th) = (template.width as usize, template.height as usize);
    let n = (tw * th) as f64;
    let t: Vec<f64> = template.pixels.iter().map(|&v| f64::from(v)).collect();
    let t_mean = t.iter().sum::<f64>() / n;
    let t_zero_sq: f64 = t.iter().map(|v| (v - t_mean).powi(2)).sum();
    let t_sq: f64 = t.iter().map(|v| v * v).sum();
    let (fw, fh) = (frame.width as usize, frame.height as usize);
    let mut out = Vec::new();
    for v in 0..=fh - th {
        for u in 0..=fw - tw {
            let window = |p: usize, q: usize| f64::from(frame.pixels[(v + q) * fw + u + p]);
            let i_mean = (0..th)
                .flat_map(|q| (0..tw).map(move |p| (p, q)))
                .map(|(p, q)| window(p, q))
                .sum::<f64>()
                / n;
            let (mut cross, mut i_zero_sq, mut ssd, mut i_sq) = (0.0, 0.0, 0.0, 0.0);
            for q in 0..th {
                for p in 0..tw {
                    let (a, b) = (t[q * tw + p], window(p, q));
                    cross += (a - t_mean) * (b - i_mean);
                    i_zero_sq += (b - i_mean).powi(2);
                    ssd += (a - b).powi(2);
                    i_sq += b * b;
                }
            }
            out.push(match method {
                Method::CcoeffNormed if i_zero_sq < 1e-9 => 0.0,
                Method::CcoeffNormed => cross / (t_zero_sq * i_zero_sq).sqrt(),
                Method::SqdiffNormed if i_sq == 0.0 => 1.0,
                Method::SqdiffNormed => (ssd / (t_sq * i_sq).sqrt()).min(1.0),
            });
        }
    }
    out
}

#[test]
fn full_maps_match_opencv() {
    let cases = cases();
    assert_eq!(cases.len(), 12);
    let mut worst = [0f32; 2];
    let mut worst_oracle = 0f64;
    for case in &cases {
        let frame = read_pgm(&case.frame);
        let template = Template::new(read_pgm(&case.template).view()).unwrap();
        let reference = read_f32(&case.map);
        let mut matcher = Matcher::new(case.method);
        let mut map = ScoreMap::new();
        matcher.score_map_full(frame.view(), &template, &mut map).unwrap();
        assert_eq!(
            (map.width(), map.height()),
            (case.width, case.height),
            "{}",
            case.map
        );
        let diff = map
            .scores()
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(diff <= TOLERANCE, "{}: max difference {diff:e}", case.map);
        let slot = usize::from(case.method == Method::SqdiffNormed);
        worst[slot] = worst[slot].max(diff);
        let oracle = oracle_map(case.method, &frame, &read_pgm(&case.template));
        let from_oracle = map
            .scores()
            .iter()
            .zip(&oracle)
            .map(|(&a, &b)| (f64::from(a) - b).abs())
            .fold(0f64, f64::max);
        assert!(
            from_oracle <= ORACLE_TOLERANCE,
            "{}: {from_oracle:e} from the oracle",
            case.map
        );
        worst_oracle = worst_oracle.max(from_oracle);

        // The best placement is OpenCV's best (up to its rounding).
        let best = matcher.find_best_full(frame.view(), &template).unwrap();
        let at = (best.top_left.y * case.width + best.top_left.x) as usize;
        let opencv_best = match case.method {
            Method::CcoeffNormed => reference.iter().copied().fold(f32::MIN, f32::max),
            Method::SqdiffNormed => reference.iter().copied().fold(f32::MAX, f32::min),
        };
        assert!(
            (reference[at] - opencv_best).abs() <= TOLERANCE,
            "{}: best {best:?}",
            case.map
        );
    }
    println!(
        "max |ours - OpenCV|: ccoeff_normed {:e}, sqdiff_normed {:e}; max |ours - f64 oracle| {worst_oracle:e}",
        worst[0], worst[1]
    );
}

#[test]
fn window_maps_on_strided_views_match_opencv() {
    for case in cases() {
        let frame = read_pgm(&case.frame);
        let template = Template::new(read_pgm(&case.template).view()).unwrap();
        let reference = read_f32(&case.map);
        let mut matcher = Matcher::new(case.method);
        let mut map = ScoreMap::new();
        // Windows inside, across the edges of, and around the whole frame.
        for window in [
            SearchWindow::new(20, 10, 60, 50),
            SearchWindow::new(-15, 70, 70, 80),
            SearchWindow::new(120, -5, 50, 50),
            SearchWindow::new(-1, -1, 200, 200),
        ] {
            matcher
                .score_map_window(frame.view(), &template, window, &mut map)
                .unwrap();
            let PixelOffset { x: ox, y: oy } = map.origin();
            for y in 0..map.height() {
                for x in 0..map.width() {
                    let want = reference[((oy + y) * case.width + ox + x) as usize];
                    let got = map.get(x, y).unwrap();
                    assert!(
                        (got - want).abs() <= TOLERANCE,
                        "{} {window:?} ({x}, {y}): {got} vs {want}",
                        case.map
                    );
                }
            }
        }
    }
}

#[test]
fn flat_and_black_windows_score_as_opencv() {
    let frame = read_pgm("frame_flat.pgm");
    let template = Template::new(read_pgm("tpl_flat_32x32.pgm").view()).unwrap();
    let width = 160 - 32 + 1;
    // Top-left (100, 10) puts the 32x32 window inside the constant patch; (10, 78) inside the
    // black one.
    let ccoeff = read_f32("flat_32x32_ccoeff_normed.f32");
    let sqdiff = read_f32("flat_32x32_sqdiff_normed.f32");
    assert_eq!(ccoeff[10 * width + 100], 0.0);
    assert_eq!(sqdiff[78 * width + 10], 1.0);
    for (method, x, y, want) in [
        (Method::CcoeffNormed, 100, 10, 0.0),
        (Method::SqdiffNormed, 10, 78, 1.0),
    ] {
        let matcher = Matcher::new(method);
        let score = matcher
            .score_at(frame.view(), &template, PixelOffset { x, y })
            .unwrap();
        assert_eq!(score, want, "{method:?}");
    }
}
