//! Cost of tip detection at the DFTS camera size (1280×1024), single thread.
//!
//! Budgets: the motion-cue detector ≤ 3 ms a frame (OpenCV's `absdiff` + `cornerHarris` +
//! `argmax` ≈ 6 ms on this kind of machine, `bench/baselines`); the 5×5 blur near OpenCV's
//! 0.3–0.6 ms. Inputs are simulator frames of the clean DFTS scene with the needle moving (and,
//! for the high-magnification preset, of the 40x tissue scene), built here; the detector is fed
//! them in order, cycling, as a camera would.
#![allow(clippy::unwrap_used)]

use divan::{black_box, Bencher};
use mm_core::{Frame, ImageView, PixelFormat, Point2, Timestamp, Vector3};
use mm_rig::{Camera, Manipulator};
use mm_sim::{Scene, SimConfig, Simulator};
use mm_vision::filters::{abs_diff_into, gaussian_blur_5x5_into, BlurScratch, Plane};
use mm_vision::harris::{strongest_corner, Harris, HarrisParams, PeakSearch};
use mm_vision::kalman::{KalmanFilter, KalmanParams, ProcessNoise};
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector, TipRefinement};

fn main() {
    divan::main();
}

/// Frames in the cycled sequence.
const FRAMES: usize = 24;
/// Frame interval at 30 fps, ns.
const FRAME_NS: u64 = 33_333_333;
/// Frame interval at 60 fps, ns.
const TISSUE_FRAME_NS: u64 = 16_666_667;

/// A 1280×1024 DFTS sequence with the needle moving at 200 µm/s (≈ 2 px a frame).
fn dfts_sequence() -> Vec<Vec<u8>> {
    let sim = Simulator::new(SimConfig::for_scene(Scene::Dfts), 7).unwrap();
    let mut camera = sim.camera();
    let mut arm = sim.manipulator();
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    camera.grab(&mut frame).unwrap();
    arm.move_by(Vector3::new(-300.0, 150.0, 0.0), 200.0).unwrap();
    // Let the move start (latency, acceleration).
    for _ in 0..5 {
        camera.grab(&mut frame).unwrap();
    }
    (0..FRAMES)
        .map(|_| {
            camera.grab(&mut frame).unwrap();
            frame.gray8().unwrap().rows().flatten().copied().collect()
        })
        .collect()
}

/// A 1280×1024 tissue sequence at 40x (luma of the colour camera), the tip near focus moving
/// at 30 µm/s (≈ 2.5 px a frame at 60 fps).
fn tissue_sequence() -> Vec<Vec<u8>> {
    let mut config = SimConfig::for_scene(Scene::Tissue);
    config.manipulator.start_focus_offset_um = 0.0;
    let sim = Simulator::new(config, 7).unwrap();
    let mut camera = sim.camera();
    let mut arm = sim.manipulator();
    let mut frame = Frame::new(1, 1, PixelFormat::Rgb8).unwrap();
    camera.grab(&mut frame).unwrap();
    arm.move_by(Vector3::new(-30.0, 15.0, 0.0), 30.0).unwrap();
    for _ in 0..5 {
        camera.grab(&mut frame).unwrap();
    }
    let mut luma = Vec::new();
    (0..FRAMES)
        .map(|_| {
            camera.grab(&mut frame).unwrap();
            frame.luma8_into(&mut luma);
            luma.clone()
        })
        .collect()
}

fn view(data: &[u8]) -> ImageView<'_, u8> {
    ImageView::from_slice(data, 1280, 1024, 1).unwrap()
}

#[divan::bench(args = ["silhouette", "harris_corner"])]
fn motion_cue_1280x1024(bencher: Bencher, refinement: &str) {
    let refinement = match refinement {
        "silhouette" => TipRefinement::Silhouette,
        _ => TipRefinement::HarrisCorner,
    };
    let frames = dfts_sequence();
    let mut detector = MotionCueDetector::new(MotionCueConfig {
        refinement,
        ..MotionCueConfig::default()
    })
    .unwrap();
    // Warm up the background model with one pass.
    for (i, f) in frames.iter().enumerate() {
        detector
            .push(&view(f), Timestamp::from_nanos(i as u64 * FRAME_NS))
            .unwrap();
    }
    let mut index = FRAMES;
    bencher.bench_local(|| {
        let f = &frames[index % FRAMES];
        let report = detector
            .push(&view(f), Timestamp::from_nanos(index as u64 * FRAME_NS))
            .unwrap();
        index += 1;
        black_box(report)
    });
}

/// The high-magnification preset (grey-level noise test, axis from the silhouette) on tissue.
#[divan::bench]
fn motion_cue_tissue_40x_1280x1024(bencher: Bencher) {
    let frames = tissue_sequence();
    let mut detector = MotionCueDetector::new(MotionCueConfig::high_magnification()).unwrap();
    for (i, f) in frames.iter().enumerate() {
        detector
            .push(&view(f), Timestamp::from_nanos(i as u64 * TISSUE_FRAME_NS))
            .unwrap();
    }
    let mut index = FRAMES;
    bencher.bench_local(|| {
        let f = &frames[index % FRAMES];
        let report = detector
            .push(&view(f), Timestamp::from_nanos(index as u64 * TISSUE_FRAME_NS))
            .unwrap();
        index += 1;
        black_box(report)
    });
}

/// The same work as the OpenCV baseline `motion_cue/absdiff+cornerHarris+argmax`: absolute
/// difference, Harris (block 2, k = 0.04) and the strongest response.
#[divan::bench]
fn absdiff_harris_argmax_1280x1024(bencher: Bencher) {
    let frames = dfts_sequence();
    let mut harris = Harris::new(HarrisParams::OPENCV_BASELINE).unwrap();
    let (mut diff, mut response) = (Plane::default(), Plane::default());
    let search = PeakSearch {
        border_margin_px: 0,
        min_response: f32::NEG_INFINITY,
        centre_offset_px: 0.0,
    };
    let mut index = 1;
    bencher.bench_local(|| {
        let (a, b) = (&frames[index % FRAMES], &frames[(index - 1) % FRAMES]);
        abs_diff_into(&view(a), &view(b), &mut diff).unwrap();
        harris.response_u8_into(&diff.view(), &mut response).unwrap();
        index += 1;
        black_box(strongest_corner(&response, &search))
    });
}

#[divan::bench]
fn gaussian_blur_5x5_1280x1024(bencher: Bencher) {
    let frames = dfts_sequence();
    let (mut out, mut scratch) = (Plane::default(), BlurScratch::default());
    let mut index = 0;
    bencher.bench_local(|| {
        gaussian_blur_5x5_into(&view(&frames[index % FRAMES]), &mut out, &mut scratch).unwrap();
        index += 1;
        black_box(out.as_slice()[0])
    });
}

/// One predict + update, with the baseline's model (discrete white acceleration, dt = 1).
#[divan::bench]
fn kalman_predict_update(bencher: Bencher) {
    let mut kf = KalmanFilter::new(KalmanParams {
        process_noise: ProcessNoise::DiscreteWhiteAcceleration {
            acceleration_std_px_per_s2: 0.5f64.sqrt(),
        },
        measurement_noise_px2: 0.25,
        initial_velocity_variance_px2_per_s2: 10.0,
    })
    .unwrap();
    kf.update(Point2::new(100.0, 100.0)).unwrap();
    let mut step = 0u32;
    bencher.bench_local(|| {
        step = step.wrapping_add(1);
        let t = f64::from(step % 1000);
        kf.predict(1.0).unwrap();
        kf.update(black_box(Point2::new(100.0 + 0.5 * t, 100.0 - 0.25 * t)))
            .unwrap();
        black_box(kf.state())
    });
}

/// Harris response alone (block 3, k = 0.04) on an 8-bit frame.
#[divan::bench]
fn harris_response_1280x1024(bencher: Bencher) {
    let frames = dfts_sequence();
    let mut harris = Harris::new(HarrisParams::default()).unwrap();
    let mut response = Plane::default();
    let mut index = 0;
    bencher.bench_local(|| {
        harris
            .response_u8_into(&view(&frames[index % FRAMES]), &mut response)
            .unwrap();
        index += 1;
        black_box(response.as_slice()[0])
    });
}
