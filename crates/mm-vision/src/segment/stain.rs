//! Bright-field optical density and colour deconvolution of H&E stains.
//!
//! Beer–Lambert: a stain of density `d` along the unit optical-density vector `s` transmits
//! `I_c / I0_c = exp(−d·s_c)` in channel `c`, so `OD_c = −ln(I_c / I0_c)` is linear in the stain
//! densities. Colour deconvolution (Ruifrok & Johnston, "Quantification of histochemical
//! staining by color deconvolution", *Anal. Quant. Cytol. Histol.* 23:291, 2001) inverts `OD = M·(h, e, n)` for the haematoxylin, eosin and a third, neutral
//! vector `(1, 1, 1)/√3`: a grey absorber (the steel needle's shadow, paraffin, vignetting, a
//! wrong `I0` brightness) goes to `n` and leaves `h` and `e` unchanged.

use super::flood::percentile;

/// Haematoxylin optical density per unit stain, (R, G, B), Ruifrok & Johnston (2001).
pub const HAEMATOXYLIN_OD_RGB: [f64; 3] = [0.650, 0.704, 0.286];
/// Eosin optical density per unit stain, (R, G, B), Ruifrok & Johnston (2001).
pub const EOSIN_OD_RGB: [f64; 3] = [0.072, 0.990, 0.105];

/// Densities below `exp(-MAX_OD)` of the background are clipped (8-bit data resolve no more).
const MAX_OD: f32 = 6.9;

/// Optical density of every sample of `plane` against the background level `i0`:
/// `−ln((v + 1) / (i0 + 1))`, clipped to `[0, MAX_OD]` (the `+1` keeps black pixels finite).
pub(super) fn optical_density(plane: &[f32], i0: f32) -> Vec<f32> {
    let inv = 1.0 / (i0 + 1.0);
    plane
        .iter()
        .map(|&v| (-((v + 1.0) * inv).ln()).clamp(0.0, MAX_OD))
        .collect()
}

/// The background (unstained) level of a plane: its `background_percentile`-th percentile.
pub(super) fn background_level(plane: &[f32], background_percentile: f64) -> f32 {
    percentile(plane.to_vec(), background_percentile).unwrap_or(255.0)
}

fn unit(v: [f64; 3]) -> [f64; 3] {
    let n = v.iter().map(|c| c * c).sum::<f64>().sqrt();
    v.map(|c| c / n)
}

/// Rows of the inverse of the stain matrix whose columns are the unit H, E and neutral vectors:
/// `(h, e, n) = inverse · OD`.
fn unmixing_matrix() -> [[f64; 3]; 3] {
    let (h, e) = (unit(HAEMATOXYLIN_OD_RGB), unit(EOSIN_OD_RGB));
    let g = 1.0 / 3f64.sqrt();
    // Columns h, e, n.
    let m = [[h[0], e[0], g], [h[1], e[1], g], [h[2], e[2], g]];
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let cof = |r: usize, c: usize| {
        let (r0, r1) = ((r + 1) % 3, (r + 2) % 3);
        let (c0, c1) = ((c + 1) % 3, (c + 2) % 3);
        m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
    };
    // inverse[i][j] = cofactor(j, i) / det.
    let mut inv = [[0.0; 3]; 3];
    for (i, row) in inv.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = cof(j, i) / det;
        }
    }
    inv
}

/// Haematoxylin and eosin densities of every pixel from the three optical-density planes.
pub(super) fn deconvolve_he(od: &[Vec<f32>]) -> (Vec<f32>, Vec<f32>) {
    let inv = unmixing_matrix().map(|r| r.map(|v| v as f32));
    let (r, g, b) = (&od[0], &od[1], &od[2]);
    let mut h = vec![0.0f32; r.len()];
    let mut e = vec![0.0f32; r.len()];
    for i in 0..r.len() {
        h[i] = inv[0][0] * r[i] + inv[0][1] * g[i] + inv[0][2] * b[i];
        e[i] = inv[1][0] * r[i] + inv[1][1] * g[i] + inv[1][2] * b[i];
    }
    (h, e)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deconvolution_recovers_stain_densities_and_ignores_grey() {
        let (h, e) = (unit(HAEMATOXYLIN_OD_RGB), unit(EOSIN_OD_RGB));
        let (dh, de, grey) = (0.8f64, 0.3, 0.5);
        let od: Vec<Vec<f32>> = (0..3)
            .map(|c| vec![(dh * h[c] + de * e[c] + grey) as f32])
            .collect();
        let (rh, re) = deconvolve_he(&od);
        assert!(
            (rh[0] - 0.8).abs() < 1e-5 && (re[0] - 0.3).abs() < 1e-5,
            "{rh:?} {re:?}"
        );
    }

    #[test]
    fn optical_density_is_zero_at_background_and_clipped() {
        let od = optical_density(&[200.0, 300.0, 0.0, 99.5], 200.0);
        assert_eq!(od[0], 0.0);
        assert_eq!(od[1], 0.0);
        assert!((od[2] - (201.0f32).ln()).abs() < 1e-5);
        assert!((od[3] - 2.0f32.ln()).abs() < 1e-5);
    }
}
