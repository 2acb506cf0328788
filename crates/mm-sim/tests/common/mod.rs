//! Shared helpers for the simulator's integration tests.
#![allow(dead_code)]

use mm_core::{Frame, PixelFormat, Pixels};
use mm_rig::Camera;
use mm_sim::{Scene, SimConfig, Simulator};

/// A scene shrunk to `w`×`h` so tests stay fast; the physics is unchanged.
pub fn small(scene: Scene, w: u32, h: u32) -> SimConfig {
    let mut c = SimConfig::for_scene(scene);
    c.camera.width_px = w;
    c.camera.height_px = h;
    c
}

/// FNV-1a over a frame's samples.
pub fn hash_frame(frame: &Frame) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |b: u8| {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    };
    match frame.pixels() {
        Pixels::Gray8(v) | Pixels::Rgb8(v) => v.iter().for_each(|&b| eat(b)),
        Pixels::Gray16(v) => v
            .iter()
            .for_each(|&s| s.to_le_bytes().into_iter().for_each(&mut eat)),
    }
    h
}

/// Grabs `n` frames and returns their hashes.
pub fn grab_hashes(sim: &Simulator, n: usize) -> Vec<u64> {
    let mut cam = sim.camera();
    let mut f = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    (0..n)
        .map(|_| {
            cam.grab(&mut f).unwrap();
            hash_frame(&f)
        })
        .collect()
}

/// Luminance of a frame as f64, row-major.
pub fn luma(frame: &Frame) -> Vec<f64> {
    let mut v = Vec::new();
    frame.luma8_into(&mut v);
    v.into_iter().map(f64::from).collect()
}

/// Tenengrad (mean squared Sobel gradient) in a square window around (cx, cy).
pub fn tenengrad(img: &[f64], w: usize, h: usize, cx: f64, cy: f64, half: usize) -> f64 {
    let (cx, cy) = (cx.round() as i64, cy.round() as i64);
    let mut sum = 0.0;
    let mut n = 0.0;
    for y in (cy - half as i64).max(1)..(cy + half as i64).min(h as i64 - 1) {
        for x in (cx - half as i64).max(1)..(cx + half as i64).min(w as i64 - 1) {
            let p = |dx: i64, dy: i64| img[((y + dy) as usize) * w + (x + dx) as usize];
            let gx = p(1, -1) + 2.0 * p(1, 0) + p(1, 1) - p(-1, -1) - 2.0 * p(-1, 0) - p(-1, 1);
            let gy = p(-1, 1) + 2.0 * p(0, 1) + p(1, 1) - p(-1, -1) - 2.0 * p(0, -1) - p(1, -1);
            sum += gx * gx + gy * gy;
            n += 1.0;
        }
    }
    sum / n
}
