//! Deformation-tracking benchmarks.
//!
//! - `tracking_frame`: the whole per-frame pipeline (pipette → enhancement → Snake and rim →
//!   dimple angle) at 1280×1024 on simulator frames (`mm_sim::embryo`, seed 1), steady state:
//!   the tracker is warmed up, then each call processes the next frame of a back-and-forth
//!   sweep d = 300, 310, …, 370, 360, … µm (10 µm a frame, as in the paper's run).
//! - `snake_skimage`: the scikit-image-compatible Snake on the benchmark's 400×400 embryo
//!   frame (the fixture of `tests/snake_matches_skimage.rs`): `field` builds the force
//!   (sobel + quadratic spline), `converge` runs the 55 iterations to convergence, `total` both
//!   — the scope of `snake/active_contour/converge0.1` in `bench/baselines/baseline_cv.py`.
//!
//! Run: `CARGO_TARGET_DIR=/tmp/target-b cargo bench -p mm-deform --bench bench_deform`. The
//! allocation profiler shows the steady-state tracking frame allocates nothing.

use mm_core::{Frame, ImageView, PixelFormat, Point2, Px};
use mm_deform::snake::skimage::{gaussian, unit_from_u8, SkimageField};
use mm_deform::snake::{Snake, SnakeParams};
use mm_deform::{DeformTracker, FrameResult, TrackerConfig};
use mm_sim::embryo::{EmbryoConfig, EmbryoScene};

#[global_allocator]
static ALLOC: divan::AllocProfiler = divan::AllocProfiler::system();

fn main() {
    divan::main();
}

const SEED: u64 = 1;
/// The sweep: 300..=370 µm and back, 10 µm a frame.
const SWEEP_UM: [f64; 14] = [
    300.0, 310.0, 320.0, 330.0, 340.0, 350.0, 360.0, 370.0, 360.0, 350.0, 340.0, 330.0, 320.0, 310.0,
];
const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/snake_skimage.json");
const FRAME: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/embryo_400x400.png");

#[divan::bench(sample_count = 100, sample_size = 14)]
fn tracking_frame(bencher: divan::Bencher) {
    let mut scene = EmbryoScene::new(EmbryoConfig::default(), SEED).expect("scene");
    let frames: Vec<Frame> = SWEEP_UM
        .iter()
        .map(|&d| {
            let mut f = Frame::new(1, 1, PixelFormat::Gray8).expect("frame");
            scene.render(d, &mut f);
            f
        })
        .collect();
    let mut tracker = DeformTracker::new(TrackerConfig::default()).expect("tracker");
    let mut out = FrameResult::default();
    // Warm up: approach from before contact, then two sweeps, so buffers have their size.
    let mut warm = Frame::new(1, 1, PixelFormat::Gray8).expect("frame");
    for d in (-4..30).map(|i| f64::from(i) * 10.0) {
        scene.render(d, &mut warm);
        tracker.process_into(warm.gray8().expect("grey"), d, &mut out);
    }
    for _ in 0..2 {
        for (f, &d) in frames.iter().zip(&SWEEP_UM) {
            tracker.process_into(f.gray8().expect("grey"), d, &mut out);
        }
    }
    assert!(
        out.is_ok() && out.dimple.is_some(),
        "warm-up failed: {:?}",
        out.failures
    );
    let mut k = 0usize;
    bencher.bench_local(|| {
        let i = k % frames.len();
        k += 1;
        tracker.process_into(frames[i].gray8().expect("grey"), SWEEP_UM[i], &mut out);
        divan::black_box(out.dimple);
    });
}

struct SnakeInputs {
    smooth: Vec<f64>,
    width: usize,
    height: usize,
    init: Vec<Point2<Px>>,
    params: SnakeParams,
}

fn snake_inputs() -> SnakeInputs {
    let fixture: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(FIXTURE).expect("fixture")).expect("json");
    let img = image::open(FRAME).expect("frame").to_luma8();
    let (w, h) = img.dimensions();
    let mut unit = Vec::new();
    unit_from_u8(
        ImageView::from_slice(img.as_raw(), w, h, 1).expect("view"),
        &mut unit,
    );
    let smooth = gaussian(&unit, w as usize, h as usize, 2.0).expect("gaussian");
    let init = fixture["init_rc"]
        .as_array()
        .expect("init")
        .iter()
        .map(|rc| Point2::new(rc[1].as_f64().expect("x"), rc[0].as_f64().expect("y")))
        .collect();
    SnakeInputs {
        smooth,
        width: w as usize,
        height: h as usize,
        init,
        params: SnakeParams::default(),
    }
}

mod snake_skimage {
    use super::*;

    #[divan::bench]
    fn field(bencher: divan::Bencher) {
        let s = snake_inputs();
        bencher.bench_local(|| SkimageField::new(&s.smooth, s.width, s.height, 0.0, 1.0).expect("field"));
    }

    #[divan::bench]
    fn converge(bencher: divan::Bencher) {
        let s = snake_inputs();
        let field = SkimageField::new(&s.smooth, s.width, s.height, 0.0, 1.0).expect("field");
        let mut snake = Snake::new(s.params).expect("snake");
        let mut pts = s.init.clone();
        bencher.bench_local(|| {
            pts.copy_from_slice(&s.init);
            snake.evolve(&mut pts, &field).expect("evolve")
        });
    }

    #[divan::bench]
    fn total(bencher: divan::Bencher) {
        let s = snake_inputs();
        let mut snake = Snake::new(s.params).expect("snake");
        let mut pts = s.init.clone();
        bencher.bench_local(|| {
            let field = SkimageField::new(&s.smooth, s.width, s.height, 0.0, 1.0).expect("field");
            pts.copy_from_slice(&s.init);
            snake.evolve(&mut pts, &field).expect("evolve")
        });
    }
}
