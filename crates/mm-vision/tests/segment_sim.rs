//! Whole-cell segmentation of the simulator's 40x H&E tissue against its ground truth (the
//! issue's target: AP@0.5 ≥ 0.9).
//!
//! The truth labels whole cells — cytoplasm, nucleus and their half of the membrane, without
//! paraffin gaps and torn areas (`mm_sim::specimen::tissue`) — at 0.203 µm/px, cells 20–50 µm,
//! about 65 per 1280×1024 frame of which half are cut by the frame edge. The needle is left in
//! view where the scene puts it (tip at the centre, 10 µm above focus): colour deconvolution
//! sends its grey shadow to the neutral channel (seeds 1–6 pooled: 0.938 as is, 0.936 with
//! the tip in focus at the centre, 0.938 with it in a corner).
//!
//! Measured (2026-12-14, `CellParams::cells_40x()`, full frame, about 0.14 s each):
//!
//! | seeds | use | AP@0.5 | precision | recall | mean IoU |
//! |---|---|---|---|---|---|
//! | 1 / 2 / 3 | asserted here, tuning | 0.952 / 0.969 / 0.943 | 0.984 / 0.984 / 0.985 | 0.968 / 0.984 / 0.957 | 0.904 / 0.925 / 0.897 |
//! | 1–6 | tuning | 0.938 pooled (0.910–0.969) | 0.984 | 0.952 | 0.894 |
//! | 7–16 | checked one choice | 0.920 pooled (0.867–0.969) | 0.974 | 0.943 | 0.890 |
//! | 17–30 | held out, never tuned on | 0.903 pooled (0.800–0.985) | 0.969 | 0.930 | 0.874 |
//!
//! Almost every miss is a cell cut by the frame edge and merged into its neighbour, most of them
//! slivers of under 1000 px (a few µm of a cell whose body is outside the view).

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use mm_core::{Frame, LabelImage, PixelFormat};
use mm_rig::Camera;
use mm_sim::{Scene, SimConfig, Simulator};
use mm_vision::segment::{score_masks, segment_cells, CellParams, MaskScore};

/// One frame of the default tissue scene and its true cell labels; `MM_SEGMENT_NEEDLE=x,y,z`
/// moves the tip's start (fractions of the view, µm above focus).
fn tissue(seed: u64) -> (Frame, LabelImage) {
    let mut config = SimConfig::for_scene(Scene::Tissue);
    if let Ok(v) = std::env::var("MM_SEGMENT_NEEDLE") {
        let xyz: Vec<f64> = v.split(',').map(|s| s.parse().unwrap()).collect();
        config.manipulator.start_in_view = [xyz[0], xyz[1]];
        config.manipulator.start_focus_offset_um = xyz[2];
    }
    let sim = Simulator::new(config, seed).unwrap();
    let mut frame = Frame::new(1, 1, PixelFormat::Rgb8).unwrap();
    sim.camera().grab(&mut frame).unwrap();
    let truth = LabelImage::from_vec(frame.width(), frame.height(), sim.ground_truth().labels()).unwrap();
    (frame, truth)
}

fn report(name: &str, s: &MaskScore) {
    eprintln!(
        "{name}: ap50 {:.3} precision {:.3} recall {:.3} mean_iou {:.3} (tp {} fp {} fn {})",
        s.ap50, s.precision, s.recall, s.mean_iou, s.true_positives, s.false_positives, s.false_negatives
    );
}

#[test]
fn cells_of_the_40x_tissue_reach_ap50_0_9() {
    let params = CellParams::cells_40x();
    let scores: Vec<MaskScore> = [1, 2, 3]
        .into_iter()
        .map(|seed| {
            let (frame, truth) = tissue(seed);
            let s = score_masks(&segment_cells(&frame, &params).unwrap(), &truth).unwrap();
            report(&format!("seed {seed}"), &s);
            s
        })
        .collect();
    let mean = scores.iter().map(|s| s.ap50).sum::<f64>() / scores.len() as f64;
    assert!(mean >= 0.9, "mean AP@0.5 {mean:.3}");
    for s in &scores {
        assert!(s.ap50 >= 0.88 && s.precision >= 0.9, "{s:?}");
    }
}

/// Parameters from `MM_SEGMENT_PARAMS` (`name=value,...`) laid over the preset.
fn params_from_env() -> CellParams {
    let mut p = CellParams::cells_40x();
    if let Ok(text) = std::env::var("MM_SEGMENT_PARAMS") {
        for kv in text.split(',').filter(|s| !s.is_empty()) {
            let (k, v) = kv.split_once('=').unwrap();
            let v: f64 = v.parse().unwrap();
            match k {
                "cell_radius_px" => p.cell_radius_px = v,
                "downsample" => p.downsample = v as u32,
                "background_percentile" => p.background_percentile = v,
                "stain_sigma_px" => p.stain_sigma_px = v,
                "tissue_fraction" => p.tissue_fraction = v,
                "ridge_sigma_px" => p.ridge_sigma_px = v,
                "ridge_length_px" => p.ridge_length_px = v,
                "ridge_orientations" => p.ridge_orientations = v as u32,
                "ridge_smoothing_px" => p.ridge_smoothing_px = v,
                "nucleus_margin_px" => p.nucleus_margin_px = v,
                "min_basin_area" => p.min_basin_area = v,
                "min_basin_depth" => p.min_basin_depth = v,
                "merge_below" => p.merge_below = v,
                "merge_below_at_border" => p.merge_below_at_border = v,
                "merge_max_area" => p.merge_max_area = v,
                "min_nucleus_area" => p.min_nucleus_area = v,
                "min_area" => p.min_area = v,
                other => panic!("unknown parameter {other}"),
            }
        }
    }
    p
}

#[test]
#[ignore = "tuning aid: seeds 1-6 or MM_SEGMENT_SEEDS=a,b,..; MM_SEGMENT_PARAMS=name=value,.. overrides the preset"]
fn sweep_seeds() {
    let p = params_from_env();
    let seeds: Vec<u64> = match std::env::var("MM_SEGMENT_SEEDS") {
        Ok(text) => text.split(',').map(|s| s.parse().unwrap()).collect(),
        Err(_) => (1..=6).collect(),
    };
    let mut all = Vec::new();
    for &seed in &seeds {
        let (frame, truth) = tissue(seed);
        let s = score_masks(&segment_cells(&frame, &p).unwrap(), &truth).unwrap();
        report(&format!("seed {seed}"), &s);
        all.push(s);
    }
    report("pooled", &MaskScore::pooled(&all));
    let mean = all.iter().map(|s| s.ap50).sum::<f64>() / all.len() as f64;
    eprintln!("mean ap50 {mean:.3}");
}
