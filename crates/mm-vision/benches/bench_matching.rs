//! Template matching benchmarks, on the inputs OpenCV is timed on by
//! `bench/baselines/baseline_cv.py` (`match_template_*`): a 1280×1024 tissue-like bright-field
//! frame with a dark tapered needle, and the 64×64 template cut around the needle tip in frame 0.
//! The scene model mirrors `bench/baselines/make_inputs.py` (vignetted illumination, band-limited
//! texture, cells with membranes and nuclei, the needle with its halo, blur, gain and noise),
//! built here deterministically from fixed seeds rather than read from its PNGs.
//!
//! As in the OpenCV harness, frames cycle from call to call (the needle moves 1–4 px a frame),
//! and the tracking window is 128×128 centred on the previous frame's rounded tip.
//!
//! Run: `cargo bench -p mm-vision --bench bench_matching`. The allocation profiler shows that
//! the steady-state calls allocate nothing.

use mm_core::{ImageView, Point2, Px};
use mm_vision::matching::{Matcher, Method, ScoreMap, SearchWindow, Template};

#[global_allocator]
static ALLOC: divan::AllocProfiler = divan::AllocProfiler::system();

fn main() {
    divan::main();
}

const WIDTH: u32 = 1280;
const HEIGHT: u32 = 1024;
const TEMPLATE_SIDE: u32 = 64;
const WINDOW_SIDE: u32 = 128;
/// Frames cycled through; the OpenCV harness cycles 99.
const FRAMES: usize = 8;

const SEED_SCENE: u64 = 1001;
const SEED_TRAJECTORY: u64 = 2001;
const SEED_NOISE: u64 = 3001;

/// SplitMix64: small, fast and deterministic.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
    fn normal(&mut self) -> f64 {
        // Box–Muller.
        let u1 = self.uniform(f64::MIN_POSITIVE, 1.0);
        let u2 = self.uniform(0.0, 1.0);
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// One pass of a box blur of radius `r` along rows (`step` 1) or columns, clamping at edges.
fn box_pass(src: &[f32], dst: &mut [f32], w: usize, h: usize, r: usize, along_rows: bool) {
    let (lines, len) = if along_rows { (h, w) } else { (w, h) };
    let at = |line: usize, i: usize| if along_rows { line * w + i } else { i * w + line };
    let norm = 1.0 / (2 * r + 1) as f32;
    for line in 0..lines {
        let sample = |i: isize| src[at(line, i.clamp(0, len as isize - 1) as usize)];
        let mut acc: f32 = (-(r as isize)..=r as isize).map(sample).sum();
        for i in 0..len {
            dst[at(line, i)] = acc * norm;
            acc += sample(i as isize + r as isize + 1) - sample(i as isize - r as isize);
        }
    }
}

/// Gaussian blur approximated by three box blurs of matching variance.
fn blur(img: &mut [f32], w: usize, h: usize, sigma: f64) {
    let r = (((12.0 * sigma * sigma / 3.0 + 1.0).sqrt() - 1.0) / 2.0)
        .round()
        .max(1.0) as usize;
    let mut tmp = vec![0.0; img.len()];
    for _ in 0..3 {
        box_pass(img, &mut tmp, w, h, r, true);
        box_pass(&tmp, img, w, h, r, false);
    }
}

fn band_noise(rng: &mut Rng, w: usize, h: usize, sigma: f64) -> Vec<f32> {
    let mut n: Vec<f32> = (0..w * h).map(|_| rng.normal() as f32).collect();
    blur(&mut n, w, h, sigma);
    let mean = n.iter().map(|&v| f64::from(v)).sum::<f64>() / n.len() as f64;
    let var = n.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n.len() as f64;
    let scale = 1.0 / var.sqrt().max(1e-6) as f32;
    n.iter_mut().for_each(|v| *v *= scale);
    n
}

/// Static bright-field tissue: vignetting, multi-scale texture and cells (make_inputs.py).
fn tissue(w: usize, h: usize, rng: &mut Rng) -> Vec<f32> {
    let mut img: Vec<f32> = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let r2 = ((x - 0.5 * w as f64) / (0.8 * w as f64)).powi(2)
                + ((y - 0.5 * h as f64) / (0.8 * h as f64)).powi(2);
            (168.0 * (1.0 - 0.22 * r2)) as f32
        })
        .collect();
    for (amplitude, sigma) in [(7.0, 60.0), (4.0, 1.2), (5.0, 3.5), (5.0, 10.0)] {
        let n = band_noise(rng, w, h, sigma);
        img.iter_mut().zip(&n).for_each(|(p, &v)| *p += amplitude * v);
    }
    for _ in 0..(w * h) / (52 * 52) {
        let (cx, cy) = (rng.uniform(0.0, w as f64), rng.uniform(0.0, h as f64));
        let a = rng.uniform(10.0, 24.0);
        let b = a * rng.uniform(0.6, 1.0);
        let th = rng.uniform(0.0, std::f64::consts::PI);
        let (inner, membrane, nucleus) = (
            rng.uniform(-6.0, 10.0),
            rng.uniform(16.0, 28.0),
            rng.uniform(8.0, 18.0),
        );
        let (nx, ny) = (rng.uniform(-0.25, 0.25) * a, rng.uniform(-0.25, 0.25) * b);
        let nr = 0.38 * b;
        let reach = (a * 1.6).ceil() + 3.0;
        let (c, s) = (th.cos(), th.sin());
        let x0 = (cx - reach).max(0.0) as usize;
        let x1 = ((cx + reach + 1.0) as usize).min(w);
        let y0 = (cy - reach).max(0.0) as usize;
        let y1 = ((cy + reach + 1.0) as usize).min(h);
        for y in y0..y1 {
            for x in x0..x1 {
                let (px, py) = (x as f64 - cx, y as f64 - cy);
                let (u, v) = (c * px + s * py, -s * px + c * py);
                let d = (((u / a).powi(2) + (v / b).powi(2)).sqrt() - 1.0) * b;
                let mut patch = inner / (1.0 + d.exp());
                patch -= membrane * (-0.5 * (d / 1.1).powi(2)).exp();
                patch += 6.0 * (-0.5 * ((d - 3.0) / 1.8).powi(2)).exp();
                let r2n = (u - nx).powi(2) + (v - ny).powi(2);
                patch -= nucleus / (1.0 + ((r2n.sqrt() - nr) / 1.2).exp());
                patch -= 10.0 * (-0.5 * r2n / 2.0).exp();
                img[y * w + x] += patch as f32;
            }
        }
    }
    blur(&mut img, w, h, 0.7);
    img
}

/// The dark tapered needle with its tip at `tip` (make_inputs.py's NEEDLE).
fn render_needle(bg: &[f32], w: usize, tip: (f64, f64)) -> Vec<f32> {
    let th = 155f64.to_radians();
    let (dx, dy) = (th.cos(), th.sin());
    let (tip_radius, tan_half, max_half, soft) = (1.8, 3.5f64.to_radians().tan(), 34.0, 0.8);
    let (core, edge, halo) = (58.0, 26.0, 14.0);
    bg.iter()
        .enumerate()
        .map(|(i, &b)| {
            let (rx, ry) = ((i % w) as f64 - tip.0, (i / w) as f64 - tip.1);
            let s = -(rx * dx + ry * dy);
            let t = (rx * dy - ry * dx).abs();
            let half = (tip_radius + s.max(0.0) * tan_half).min(max_half);
            let sd = if s >= 0.0 {
                t - half
            } else {
                rx.hypot(ry) - tip_radius
            };
            let alpha = (0.5 - sd / (2.0 * soft)).clamp(0.0, 1.0);
            let trel = (t / half.max(1e-3)).clamp(0.0, 1.0);
            let grow = 1.0 - (-s.max(0.0) / 25.0).exp();
            let tone = edge + (core - edge) * (1.0 - trel * trel) * grow;
            let mut out = f64::from(b) * (1.0 - alpha) + tone * alpha;
            if sd > 0.0 {
                out += halo * (-0.5 * ((sd - 1.6) / 1.0).powi(2)).exp();
            }
            out as f32
        })
        .collect()
}

fn finish(mut img: Vec<f32>, w: usize, h: usize, rng: &mut Rng) -> Vec<u8> {
    blur(&mut img, w, h, 0.6);
    let gain = 1.0 + 0.01 * rng.normal();
    img.iter()
        .map(|&v| {
            (f64::from(v) * gain + 1.5 * rng.normal())
                .round()
                .clamp(0.0, 255.0) as u8
        })
        .collect()
}

struct Scene {
    frames: Vec<Vec<u8>>,
    tips: Vec<(f64, f64)>,
    template: Template,
}

impl Scene {
    fn frame(&self, k: usize) -> ImageView<'_, u8> {
        ImageView::from_slice(&self.frames[k], WIDTH, HEIGHT, 1).expect("frame buffer matches its size")
    }
}

fn scene() -> &'static Scene {
    static SCENE: std::sync::OnceLock<Scene> = std::sync::OnceLock::new();
    SCENE.get_or_init(|| {
        let (w, h) = (WIDTH as usize, HEIGHT as usize);
        let bg = tissue(w, h, &mut Rng(SEED_SCENE));
        // Smooth random walk of 1–4 px a frame near the start (make_inputs.py's tip_trajectory).
        let mut rng = Rng(SEED_TRAJECTORY);
        let p0 = (0.42 * w as f64, 0.55 * h as f64);
        let mut p = (p0.0 + rng.uniform(-0.5, 0.5), p0.1 + rng.uniform(-0.5, 0.5));
        let mut v = (0.0f64, 0.0f64);
        let mut tips = Vec::new();
        for _ in 0..FRAMES {
            tips.push(p);
            v.0 = 0.85 * v.0 + rng.normal() - 0.01 * (p.0 - p0.0);
            v.1 = 0.85 * v.1 + rng.normal() - 0.01 * (p.1 - p0.1);
            let speed = v.0.hypot(v.1);
            let limit = speed.clamp(1.0, 4.0) / speed.max(1e-9);
            v = (v.0 * limit, v.1 * limit);
            p = (p.0 + v.0, p.1 + v.1);
        }
        let mut noise = Rng(SEED_NOISE);
        let frames: Vec<Vec<u8>> = tips
            .iter()
            .map(|&tip| finish(render_needle(&bg, w, tip), w, h, &mut noise))
            .collect();
        let half = i64::from(TEMPLATE_SIDE / 2);
        let tx = (tips[0].0.round() as i64 - half) as u32;
        let ty = (tips[0].1.round() as i64 - half) as u32;
        let frame0 =
            ImageView::from_slice(&frames[0], WIDTH, HEIGHT, 1).expect("frame buffer matches its size");
        let cut = frame0
            .sub(tx, ty, TEMPLATE_SIDE, TEMPLATE_SIDE)
            .expect("template inside frame 0");
        let template = Template::new(cut).expect("the needle tip is textured");
        let scene = Scene {
            frames,
            tips,
            template,
        };
        check_against_the_exact_map(&scene);
        scene
    })
}

/// The correctness oracle for the timed searches: on every frame, the coarse-to-fine best and
/// the tracked best are the argmax of the exact score map.
fn check_against_the_exact_map(scene: &Scene) {
    for method in [Method::CcoeffNormed, Method::SqdiffNormed] {
        let mut matcher = Matcher::new(method);
        let mut map = ScoreMap::new();
        for k in 1..FRAMES {
            let frame = scene.frame(k);
            matcher
                .score_map_full(frame, &scene.template, &mut map)
                .expect("valid inputs");
            let peak = map.peak().expect("non-empty map");
            let best = matcher
                .find_best_full(frame, &scene.template)
                .expect("valid inputs");
            assert_eq!(
                best.top_left, peak.top_left,
                "{method:?} frame {k}: coarse to fine vs exact map"
            );
            let tracked = matcher
                .best_in_window(frame, &scene.template, window_for_tips(&scene.tips, k))
                .expect("valid inputs");
            assert_eq!(
                tracked.top_left, peak.top_left,
                "{method:?} frame {k}: window vs exact map"
            );
        }
    }
}

/// Frame index for call `k`: frames 1.., as the OpenCV harness (frame 0 gave the template).
fn cycle(k: usize) -> usize {
    1 + k % (FRAMES - 1)
}

#[divan::bench(args = [Method::CcoeffNormed, Method::SqdiffNormed])]
fn full_map_and_peak(bencher: divan::Bencher, method: Method) {
    let scene = scene();
    let mut matcher = Matcher::new(method);
    let mut map = ScoreMap::new();
    let mut k = 0;
    bencher.bench_local(|| {
        k += 1;
        matcher
            .score_map_full(scene.frame(cycle(k)), &scene.template, &mut map)
            .expect("valid inputs");
        map.peak()
    });
}

#[divan::bench(args = [Method::CcoeffNormed, Method::SqdiffNormed])]
fn full_coarse_to_fine_best(bencher: divan::Bencher, method: Method) {
    let scene = scene();
    let mut matcher = Matcher::new(method);
    let mut k = 0;
    bencher.bench_local(|| {
        k += 1;
        matcher
            .find_best_full(scene.frame(cycle(k)), &scene.template)
            .expect("valid inputs")
    });
}

/// The 128×128 window around the previous frame's rounded tip, as the OpenCV harness.
fn window_for_tips(tips: &[(f64, f64)], k: usize) -> SearchWindow {
    let (x, y) = tips[k - 1];
    SearchWindow::centred(Point2::<Px>::new(x.round(), y.round()), WINDOW_SIDE, WINDOW_SIDE)
        .expect("finite tip")
}

fn window_for(k: usize) -> SearchWindow {
    window_for_tips(&scene().tips, k)
}

#[divan::bench(args = [Method::CcoeffNormed, Method::SqdiffNormed])]
fn window128_best(bencher: divan::Bencher, method: Method) {
    let scene = scene();
    let mut matcher = Matcher::new(method);
    let mut k = 0;
    bencher.bench_local(|| {
        k += 1;
        let f = cycle(k);
        matcher
            .best_in_window(scene.frame(f), &scene.template, window_for(f))
            .expect("valid inputs")
    });
}

#[divan::bench]
fn window128_exact_map_and_peak(bencher: divan::Bencher) {
    let scene = scene();
    let mut matcher = Matcher::new(Method::CcoeffNormed);
    let mut map = ScoreMap::new();
    let mut k = 0;
    bencher.bench_local(|| {
        k += 1;
        let f = cycle(k);
        matcher
            .score_map_window(scene.frame(f), &scene.template, window_for(f), &mut map)
            .expect("valid inputs");
        map.peak()
    });
}

/// The scalar oracle: every placement scored directly, one at a time (exact, slow). On the
/// tracking window only; the full frame would take seconds.
#[divan::bench(sample_count = 10)]
fn window128_direct_scalar(bencher: divan::Bencher) {
    let scene = scene();
    let matcher = Matcher::new(Method::CcoeffNormed);
    let template = &scene.template;
    bencher.bench_local(|| {
        let f = cycle(0);
        let w = window_for(f);
        let frame = scene.frame(f);
        let mut best = (f64::NEG_INFINITY, 0, 0);
        for y in 0..=(WINDOW_SIDE - TEMPLATE_SIDE) {
            for x in 0..=(WINDOW_SIDE - TEMPLATE_SIDE) {
                let at = mm_vision::matching::PixelOffset {
                    x: w.x as u32 + x,
                    y: w.y as u32 + y,
                };
                let s = matcher.score_at(frame, template, at).expect("inside the frame");
                if s > best.0 {
                    best = (s, x, y);
                }
            }
        }
        best
    });
}
