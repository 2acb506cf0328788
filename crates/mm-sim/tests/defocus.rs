//! Defocus blur grows with the tip's distance from the focal plane (steel needle), a glass
//! pipette has its lowest contrast at focus (as the holypipette stacks show), and the specimen
//! blurs when the objective's focus leaves it.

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

#[test]
fn glass_pipette_contrast_is_lowest_at_focus() {
    let at_focus = tip_sharpness(Scene::Pipette, 0.0, 6, 6.0);
    for dz in [-6.0, -4.0, -2.0, 2.0, 4.0, 6.0] {
        let m = tip_sharpness(Scene::Pipette, dz, 6, 6.0);
        assert!(m > 1.5 * at_focus, "dz {dz}: {m} vs focus {at_focus}");
    }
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
