//! Where each focus measure peaks on the simulated DFTS needle, and how the ROI's placement
//! moves the peak: the tool is swept through the focal plane (robot z, 10 µm steps, ±300 µm),
//! and each measure scored on a square ROI at the true tip (this characterises the measures;
//! the self-focus workflow test in `mm-control` places its ROI from a detection).
//!
//! Measured (2026-12-15, 5x/0.12, depth of field 67 µm, seeds 1–3; the apex's height above
//! the focal plane at each measure's maximum, µm, mean of the seeds, on the 10 µm grid):
//!
//! | ROI | histogram var. | normalised var. | Tenengrad | Brenner | Laplacian var. |
//! |---|---|---|---|---|---|
//! | 24 px, a quarter ahead of the tip | −11 | −11 | −11 | −7 | −4 |
//! | 24 px, centred | −21 | −21 | −21 | −21 | −14 |
//! | 64 px, centred | −45 | −45 | −41 | −45 | −45 |
//!
//! The needle rises away from its tip (40° elevation: 2.9 µm per px of shank), so every shank
//! pixel in the ROI is in focus higher up and pulls the maximum below the apex (negative: the
//! tip under the focal plane); an ROI pushed ahead of the tip keeps the maximum within a sixth
//! of the depth of field. Maximum over the larger of the two ends of the sweep (±300 µm), 24 px
//! ahead: 5–6× for the variances, 22–28× for Tenengrad and Brenner, 10–12× for the Laplacian
//! variance; the gradient measures separate focus from the tails best.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use mm_core::{Frame, PixelFormat, Vector3};
use mm_rig::{Camera, Manipulator};
use mm_sim::{Scene, SimConfig, Simulator};
use mm_vision::focus::FocusMeasureKind;

const SWEEP_UM: f64 = 300.0;
const STEP_UM: f64 = 10.0;

/// (side px, centre ahead of the tip in sides).
const PLACEMENTS: [(u32, f64); 3] = [(24, 0.25), (24, 0.0), (64, 0.0)];

/// For each placement and measure: the apex's focus offset at the maximum, and the ratio of
/// the maximum to the score at the sweep's ends.
fn sweep(seed: u64) -> Vec<Vec<(f64, f64)>> {
    let mut config = SimConfig::for_scene(Scene::Dfts);
    config.camera.width_px = 640;
    config.camera.height_px = 512;
    config.manipulator.start_focus_offset_um = -SWEEP_UM;
    // The needle's direction in the image is part of the set-up (tip → shank).
    let azimuth = config.needle.azimuth_deg.to_radians();
    let towards_tip = (-azimuth.cos(), -azimuth.sin());
    let sim = Simulator::new(config, seed).unwrap();
    let truth = sim.ground_truth();
    let mut camera = sim.camera();
    let mut arm = sim.manipulator();
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    let steps = (2.0 * SWEEP_UM / STEP_UM) as usize;
    // scores[placement][measure][step], offsets[step]
    let mut scores = vec![vec![Vec::new(); FocusMeasureKind::ALL.len()]; PLACEMENTS.len()];
    let mut offsets = Vec::new();
    let mut measures: Vec<_> = FocusMeasureKind::ALL.iter().map(|k| k.build()).collect();
    for step in 0..=steps {
        if step > 0 {
            arm.move_by(Vector3::new(0.0, 0.0, STEP_UM), 1000.0).unwrap();
        }
        camera.grab(&mut frame).unwrap();
        while arm.status().unwrap().moving {
            camera.grab(&mut frame).unwrap();
        }
        camera.grab(&mut frame).unwrap();
        let tip = truth.last_frame_tip().unwrap();
        offsets.push(tip.focus_offset_um);
        let view = frame.gray8().unwrap();
        for (p, &(side, ahead)) in PLACEMENTS.iter().enumerate() {
            let shift = ahead * f64::from(side);
            let cx = tip.tip_px.x + shift * towards_tip.0;
            let cy = tip.tip_px.y + shift * towards_tip.1;
            let x = (cx - f64::from(side) / 2.0).round() as u32;
            let y = (cy - f64::from(side) / 2.0).round() as u32;
            let roi = view.sub(x, y, side, side).unwrap();
            for (m, measure) in measures.iter_mut().enumerate() {
                scores[p][m].push(measure.score(roi).unwrap());
            }
        }
    }
    scores
        .iter()
        .map(|per_measure| {
            per_measure
                .iter()
                .map(|s| {
                    let best = (0..s.len()).fold(0, |b, i| if s[i] > s[b] { i } else { b });
                    let ends = s[0].max(s[s.len() - 1]);
                    (offsets[best], s[best] / ends)
                })
                .collect()
        })
        .collect()
}

#[test]
fn measures_peak_near_the_apex_when_the_roi_leads_the_tip() {
    let runs: Vec<_> = [1u64, 2, 3].into_iter().map(sweep).collect();
    let dof_um = SimConfig::for_scene(Scene::Dfts);
    let na = dof_um.optics.numerical_aperture;
    let dof_um = dof_um.optics.wavelength_um / (na * na)
        + dof_um.camera.pixel_pitch_um / (dof_um.optics.magnification * dof_um.optics.camera_adapter * na);
    for (p, &(side, ahead)) in PLACEMENTS.iter().enumerate() {
        for (m, kind) in FocusMeasureKind::ALL.iter().enumerate() {
            let peaks: Vec<f64> = runs.iter().map(|r| r[p][m].0).collect();
            let contrast: Vec<f64> = runs.iter().map(|r| r[p][m].1).collect();
            let mean = peaks.iter().sum::<f64>() / peaks.len() as f64;
            eprintln!(
                "{side} px, {ahead} ahead, {:20}: maximum at apex offset {peaks:?} (mean {mean:.0} µm), \
                 max / ends {:.1?}",
                kind.name(),
                contrast
            );
            if (side, ahead) == (24, 0.25) {
                for &peak in &peaks {
                    assert!(peak.abs() <= dof_um / 4.0, "{}: {peaks:?}", kind.name());
                }
            }
            if side == 64 && *kind != FocusMeasureKind::LaplacianVariance {
                assert!(
                    mean < -dof_um / 4.0,
                    "{}: the shank should pull the maximum down: {peaks:?}",
                    kind.name()
                );
            }
            if *kind != FocusMeasureKind::LaplacianVariance && side == 24 {
                assert!(
                    contrast.iter().all(|&c| c >= 3.0),
                    "{}: {contrast:?}",
                    kind.name()
                );
            }
        }
    }
}
