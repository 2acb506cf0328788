//! Raster primitives every stage shares: the exact Euclidean distance transform by lower
//! envelopes of parabolas, with reusable buffers.

/// Stand-in for "no site" on a line: larger than any squared distance.
pub const FAR: f64 = f64::INFINITY;

/// Exact Euclidean distance transform by lower envelopes of parabolas (Felzenszwalb &
/// Huttenlocher, "Distance transforms of sampled functions", 2012), with reusable buffers.
#[derive(Debug, Default)]
pub struct DistanceTransform {
    line_in: Vec<f64>,
    line_out: Vec<f64>,
    vertices: Vec<usize>,
    bounds: Vec<f64>,
}

impl DistanceTransform {
    /// Replaces `field` (0 at sites, [`FAR`] elsewhere; row-major `nx × ny`) by the squared
    /// distance, in grid steps, from every point to the nearest site; [`FAR`] where there is
    /// none. Columns outside `site_columns` must hold no site (they are skipped in the first
    /// pass).
    pub fn squared(&mut self, field: &mut [f64], nx: usize, ny: usize, site_columns: std::ops::Range<usize>) {
        debug_assert_eq!(field.len(), nx * ny);
        self.line_in.resize(nx.max(ny), FAR);
        self.line_out.resize(nx.max(ny), FAR);
        for x in site_columns.start..site_columns.end.min(nx) {
            for y in 0..ny {
                self.line_in[y] = field[y * nx + x];
            }
            lower_envelope(
                &self.line_in[..ny],
                &mut self.line_out[..ny],
                &mut self.vertices,
                &mut self.bounds,
            );
            for y in 0..ny {
                field[y * nx + x] = self.line_out[y];
            }
        }
        for row in field.chunks_exact_mut(nx) {
            self.line_in[..nx].copy_from_slice(row);
            lower_envelope(&self.line_in[..nx], row, &mut self.vertices, &mut self.bounds);
        }
    }
}

/// `out[q] = min_p (q − p)² + f[p]` over the finite `f[p]` (1-D step of the transform).
fn lower_envelope(f: &[f64], out: &mut [f64], vertices: &mut Vec<usize>, bounds: &mut Vec<f64>) {
    vertices.clear();
    bounds.clear();
    for (q, &fq) in f.iter().enumerate() {
        if !fq.is_finite() {
            continue;
        }
        let qf = q as f64;
        loop {
            let Some(&p) = vertices.last() else {
                vertices.push(q);
                bounds.push(f64::NEG_INFINITY);
                break;
            };
            let pf = p as f64;
            // Where the parabola rooted at q overtakes the one rooted at p.
            let s = ((fq + qf * qf) - (f[p] + pf * pf)) / (2.0 * (qf - pf));
            if bounds.last().is_some_and(|&b| s <= b) {
                vertices.pop();
                bounds.pop();
            } else {
                vertices.push(q);
                bounds.push(s);
                break;
            }
        }
    }
    if vertices.is_empty() {
        out.fill(FAR);
        return;
    }
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        let qf = q as f64;
        while k + 1 < vertices.len() && bounds[k + 1] < qf {
            k += 1;
        }
        let p = vertices[k] as f64;
        *o = (qf - p) * (qf - p) + f[vertices[k]];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squared_distances_match_brute_force() {
        let (nx, ny) = (9usize, 7usize);
        let sites = [(1usize, 1usize), (7, 5), (4, 3)];
        let mut field = vec![FAR; nx * ny];
        for &(x, y) in &sites {
            field[y * nx + x] = 0.0;
        }
        DistanceTransform::default().squared(&mut field, nx, ny, 0..nx);
        for y in 0..ny {
            for x in 0..nx {
                let brute = sites
                    .iter()
                    .map(|&(sx, sy)| (x as f64 - sx as f64).powi(2) + (y as f64 - sy as f64).powi(2))
                    .fold(f64::INFINITY, f64::min);
                assert_eq!(field[y * nx + x], brute, "({x}, {y})");
            }
        }
        let mut none = vec![FAR; 6];
        DistanceTransform::default().squared(&mut none, 3, 2, 0..3);
        assert!(none.iter().all(|v| *v == FAR));
    }
}
