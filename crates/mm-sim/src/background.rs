//! The fixed-pattern background of the optics: what a camera sees in every frame at the same
//! place, whatever the stage or the focus does (`[background]` in the configuration).
//!
//! * **Uneven illumination**: a mottled field, a fractal sum of value noise whose largest
//!   blotches are `unevenness_scale_um` across, scaled to a relative standard deviation
//!   `unevenness` (the holypipette frames: 1.5 %, 2.5 grey levels on 162, after a 5×5 px
//!   box filter has taken out the camera's noise, in blotches 2–5 µm across).
//! * **Out-of-focus dust**: motes on a lens or window far from the focal plane, imaged through
//!   the same optics as the glass pipette ([`crate::glass`]): a small disc of optical density
//!   and phase delay `dust_density`, `dust_defocus_um` from focus, so it appears as a faint ring
//!   pattern whose size is set by the aperture cone, the condenser blur and its own size.
//!
//! Both multiply the illumination. They are drawn once per scene from their own stream of the
//! seed, so frames stay identical for a seed and config, and a config without either costs
//! nothing.

use crate::config::SimConfig;
use crate::glass::{defocused_mote, GlassOptics};
use crate::rng::SimRng;
use crate::specimen::noise::Fbm;

/// Octaves of the unevenness (each twice as fine, half as strong).
const UNEVENNESS_OCTAVES: usize = 3;
/// Motes drawn at most per frame (their images cost an FFT each at start-up).
const MAX_MOTES: usize = 64;

/// The factor (1 = untouched) by which the optics scale the illumination of each pixel, or None
/// when the background adds nothing.
pub(crate) fn fixed_pattern(
    config: &SimConfig,
    width: usize,
    height: usize,
    rng: &mut SimRng,
) -> Option<Vec<f32>> {
    let b = &config.background;
    if b.unevenness == 0.0 && b.dust_per_mm2 == 0.0 {
        return None;
    }
    let upp = config.um_per_px();
    let mut factor = vec![1.0f32; width * height];
    if b.unevenness > 0.0 {
        let fbm = Fbm::new(
            rng,
            width.max(height) as f64,
            (b.unevenness_scale_um / upp).max(1.0),
            UNEVENNESS_OCTAVES,
        );
        let noise: Vec<f64> = (0..width * height)
            .map(|i| fbm.sample((i % width) as f64, (i / width) as f64))
            .collect();
        // Normalised to zero mean and the asked standard deviation over this image.
        let n = noise.len() as f64;
        let mean = noise.iter().sum::<f64>() / n;
        let sd = (noise.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n)
            .sqrt()
            .max(1e-12);
        for (f, v) in factor.iter_mut().zip(&noise) {
            *f = (1.0 + b.unevenness * (v - mean) / sd) as f32;
        }
    }
    let area_mm2 = width as f64 * height as f64 * upp * upp * 1e-6;
    // The expected count, its fraction kept by chance (so 0.5 motes a frame means one in every
    // other seed).
    let expected = b.dust_per_mm2 * area_mm2;
    let motes = (expected.floor() as usize + usize::from(rng.uniform() < expected.fract())).min(MAX_MOTES);
    if motes > 0 {
        let optics = GlassOptics::new(config);
        for _ in 0..motes {
            let (x, y) = (rng.range(0.0, width as f64), rng.range(0.0, height as f64));
            let delta = rng.range(b.dust_defocus_um[0], b.dust_defocus_um[1]);
            let diameter = rng.range(b.dust_diameter_um[0], b.dust_diameter_um[1]);
            let (image, n) = defocused_mote(&optics, diameter, b.dust_density, delta);
            let (x0, y0) = (
                x.round() as i64 - (n / 2) as i64,
                y.round() as i64 - (n / 2) as i64,
            );
            for j in 0..n {
                let Some(yy) = usize::try_from(y0 + j as i64).ok().filter(|&v| v < height) else {
                    continue;
                };
                for i in 0..n {
                    let Some(xx) = usize::try_from(x0 + i as i64).ok().filter(|&v| v < width) else {
                        continue;
                    };
                    factor[yy * width + xx] *= image[j * n + i];
                }
            }
        }
    }
    Some(factor)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Scene;

    #[test]
    fn nothing_configured_costs_nothing() {
        let c = SimConfig::for_scene(Scene::Tissue);
        assert!(fixed_pattern(&c, 64, 48, &mut SimRng::new(1, 5)).is_none());
    }

    #[test]
    fn unevenness_has_the_asked_amplitude_and_dust_makes_rings() {
        let mut c = SimConfig::for_scene(Scene::Pipette);
        c.background.dust_per_mm2 = 0.0;
        let (w, h) = (400, 300);
        let f = fixed_pattern(&c, w, h, &mut SimRng::new(2, 5)).unwrap();
        let mean = f.iter().map(|&v| f64::from(v)).sum::<f64>() / f.len() as f64;
        let sd = (f.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / f.len() as f64).sqrt();
        assert!((mean - 1.0).abs() < 1e-4, "{mean}");
        assert!((sd - c.background.unevenness).abs() < 1e-4, "{sd}");
        // One mote alone: a dark centre or ring around its place, background far away.
        c.background.unevenness = 0.0;
        c.background.dust_per_mm2 = 1.0 / (w as f64 * h as f64 * c.um_per_px().powi(2) * 1e-6);
        let f = fixed_pattern(&c, w, h, &mut SimRng::new(2, 5)).unwrap();
        let deviation = f.iter().map(|&v| (1.0 - v).abs()).fold(0.0f32, f32::max);
        assert!(deviation > 0.01, "{deviation}");
        let untouched = f.iter().filter(|&&v| (v - 1.0).abs() < 1e-3).count();
        assert!(untouched > f.len() / 2, "{untouched}");
    }

    #[test]
    fn the_same_seed_draws_the_same_background() {
        let c = SimConfig::for_scene(Scene::Pipette);
        let a = fixed_pattern(&c, 200, 160, &mut SimRng::new(9, 5));
        let b = fixed_pattern(&c, 200, 160, &mut SimRng::new(9, 5));
        assert_eq!(a, b);
    }
}
