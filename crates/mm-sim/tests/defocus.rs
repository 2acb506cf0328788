//! Defocus blur grows with the tip's distance from the focal plane (steel needle), a glass
//! pipette's tip contrast dips near focus between two halo peaks (as the holypipette stack does
//! around its nominal plane), and the specimen blurs when the objective's focus leaves it.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::{luma, small, tenengrad};
use mm_core::{Frame, PixelFormat};
use mm_rig::{Camera, Focus};
use mm_sim::config::SpecimenKind;
use mm_sim::{Scene, Simulator};

const W: u32 = 320;
const H: u32 = 256;

/// Tenengrad in a window of half-size `half` whose centre lies `behind` px behind the apex
/// along the needle, for a tip `dz` µm above the focal plane, on a clear specimen so only the
/// tool is measured.
fn tip_sharpness(scene: Scene, dz: f64, half: usize, behind: f64) -> f64 {
    let mut c = small(scene, W, H);
    c.manipulator.start_focus_offset_um = dz;
    c.manipulator.position_noise_um = 0.0;
    c.specimen.kind = SpecimenKind::Blank;
    let azimuth = c.needle.azimuth_deg.to_radians();
    let sim = Simulator::new(c, 3).unwrap();
    let mut f = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    sim.camera().grab(&mut f).unwrap();
    let tip = sim.ground_truth().last_frame_tip().unwrap();
    let (cx, cy) = (
        tip.tip_px.x + behind * azimuth.cos(),
        tip.tip_px.y + behind * azimuth.sin(),
    );
    tenengrad(&luma(&f), W as usize, H as usize, cx, cy, half)
}

#[test]
fn steel_tip_sharpness_falls_monotonically_with_defocus() {
    // Steps of about one depth of field and more (5x: ~60 µm, 40x: ~1.6 µm). The shank rises
    // behind the tip, so the window is centred on the apex itself.
    let cases = [
        (Scene::Dfts, [0.0, 60.0, 120.0, 240.0, 480.0]),
        (Scene::Tissue, [0.0, 1.5, 3.0, 6.0, 12.0]),
    ];
    for (scene, steps) in cases {
        for sign in [1.0, -1.0] {
            let m: Vec<f64> = steps
                .iter()
                .map(|&dz| tip_sharpness(scene, sign * dz, 6, 0.0))
                .collect();
            for pair in m.windows(2) {
                assert!(pair[1] < pair[0], "{} sign {sign}: {m:?}", scene.name());
            }
        }
    }
}

/// The tip's contrast through focus: Tenengrad over 32×32 px around the apex (the ROI of
/// `mm-control`'s `focus_holypipette.rs`). On the real stack it has a deep dip at the nominal
/// plane between halo peaks 1 and 2 µm either side, 4–5× higher; the model puts the dip
/// 1–2 µm from the apex's geometric focus, with the focal plane downstream of the apex (above
/// it, on the upright `pipette` scene): a phase object's contrast is lowest where its strongest
/// refraction and the pupil's loss balance, not exactly at the glass's axis
/// (`pipette_realism.rs` prints both curves).
#[test]
fn glass_pipette_tip_contrast_dips_near_focus_between_two_halo_peaks() {
    let offsets: Vec<f64> = (-12..=8).map(|k| f64::from(k) * 0.5).collect();
    let curve: Vec<f64> = offsets
        .iter()
        .map(|&dz| tip_sharpness(Scene::Pipette, dz, 16, 0.0))
        .collect();
    // The dip: a local minimum within 3 µm of focus, between peaks within 2.5 µm on either
    // side; the deepest such (depth = the lower peak over the minimum) must be at least 2.
    let peak = |range: std::ops::Range<usize>| range.map(|i| curve[i]).fold(0.0, f64::max);
    let reach = 5; // samples: 2.5 µm
    let (depth, dip) = (1..offsets.len() - 1)
        .filter(|&i| offsets[i].abs() <= 3.0 && curve[i] < curve[i - 1] && curve[i] < curve[i + 1])
        .map(|i| {
            let before = peak(i.saturating_sub(reach)..i);
            let after = peak(i + 1..(i + 1 + reach).min(offsets.len()));
            (before.min(after) / curve[i], i)
        })
        .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a });
    let table: Vec<String> = offsets
        .iter()
        .zip(&curve)
        .map(|(dz, m)| format!("{dz:+.1}: {m:.0}"))
        .collect();
    assert!(
        depth >= 2.0,
        "deepest dip {depth:.2}× at {:+.1} µm: {}",
        offsets[dip],
        table.join(", ")
    );
}

#[test]
fn tissue_blurs_as_the_focal_plane_leaves_the_section() {
    let mut c = small(Scene::Tissue, W, H);
    c.manipulator.start_in_view = [0.0, 0.0]; // tool out of the way, in the corner
    let sim = Simulator::new(c, 3).unwrap();
    let mut focus = sim.focus();
    let mid_section = focus.z_um().unwrap();
    let mut cam = sim.camera();
    let mut f = Frame::new(1, 1, PixelFormat::Rgb8).unwrap();
    let sharpness: Vec<f64> = [0.0, 1.0, 3.0, 8.0, 20.0]
        .iter()
        .map(|dz| {
            focus.move_z_to(mid_section + dz).unwrap();
            cam.grab(&mut f).unwrap();
            tenengrad(&luma(&f), W as usize, H as usize, 200.0, 160.0, 50)
        })
        .collect();
    for pair in sharpness.windows(2) {
        assert!(pair[1] < pair[0], "{sharpness:?}");
    }
}
