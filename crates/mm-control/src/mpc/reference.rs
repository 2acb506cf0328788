//! The MPC reference `r(k)`: a closed path sampled every control period at a speed that
//! slows in curves.
//!
//! The path is resampled at a fine arc-length step `h`; at each sample the turning angle `θ`
//! between the neighbouring chords gives the radius `R = h / θ` (exact on a circle of radius
//! ≫ h; a polygon's corner gets `R ≈ h/θ`, i.e. a near stop). The speed is limited by lateral
//! acceleration, `v ≤ min(v_nom, √(a_max·R))`, then smoothed by a forward and a backward pass
//! so that it changes by at most `a_max` along the path (`v² ≤ v_prev² + 2·a_max·h`). Time
//! along the path is integrated from that profile and the path is sampled every `Δt`.

use mm_core::{Point2, Um};

use crate::error::{positive, ControlError};

/// How to time a path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceParams {
    /// Speed on straight stretches, µm/s.
    pub speed_um_per_s: f64,
    /// Acceleration limit, lateral and along the path, µm/s².
    pub accel_um_per_s2: f64,
    /// Control period `Δt`, s.
    pub dt_s: f64,
    /// Arc-length step of the resampling that measures curvature, µm.
    pub resample_um: f64,
}

/// One lap of a closed reference, sampled every `Δt`; indexing wraps around.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedReference {
    /// `r(k)` for `k = 0 .. len`, µm; `r(len) = r(0)`.
    pub points: Vec<Point2<Um>>,
}

impl ClosedReference {
    /// `r(k)`, wrapping after a lap.
    pub fn at(&self, k: usize) -> Point2<Um> {
        self.points[k % self.points.len()]
    }

    /// Fills `out` with `r(start), r(start + 1), …` (wrapping); no allocation.
    pub fn window_into(&self, start: usize, out: &mut [Point2<Um>]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.at(start + i);
        }
    }
}

/// Samples one lap of the closed `path` (vertices in order, the last joined to the first)
/// every `params.dt_s`, slowing in curves (module docs). Errors name the bad parameter; the
/// path needs at least 3 vertices and a positive length.
pub fn sample_closed_path(
    path: &[Point2<Um>],
    params: &ReferenceParams,
) -> Result<ClosedReference, ControlError> {
    positive("speed_um_per_s", params.speed_um_per_s)?;
    positive("accel_um_per_s2", params.accel_um_per_s2)?;
    positive("dt_s", params.dt_s)?;
    positive("resample_um", params.resample_um)?;
    if path.len() < 3 {
        return Err(ControlError::InvalidParameter {
            name: "path.len()",
            value: path.len() as f64,
            reason: "a closed path needs at least 3 vertices",
        });
    }
    if let Some(p) = path.iter().find(|p| !(p.x.is_finite() && p.y.is_finite())) {
        return Err(ControlError::InvalidParameter {
            name: "path",
            value: if p.x.is_finite() { p.y } else { p.x },
            reason: "vertices must be finite",
        });
    }
    let count = path.len();
    let perimeter: f64 = (0..count).map(|i| path[i].distance(&path[(i + 1) % count])).sum();
    positive("path perimeter", perimeter)?;
    // Resample at an arc-length step that divides the perimeter.
    let samples = ((perimeter / params.resample_um).ceil() as usize).max(3);
    let h = perimeter / samples as f64;
    let mut fine = Vec::with_capacity(samples);
    let mut segment = 0;
    let mut segment_start = 0.0;
    for i in 0..samples {
        let s = i as f64 * h;
        let mut length = path[segment].distance(&path[(segment + 1) % count]);
        while s > segment_start + length && segment + 1 < count {
            segment_start += length;
            segment += 1;
            length = path[segment].distance(&path[(segment + 1) % count]);
        }
        let a = path[segment];
        let b = path[(segment + 1) % count];
        let t = if length > 0.0 {
            ((s - segment_start) / length).clamp(0.0, 1.0)
        } else {
            0.0
        };
        fine.push(a + (b - a) * t);
    }
    // Curvature-limited speed at every sample.
    let v_nom = params.speed_um_per_s;
    let a_max = params.accel_um_per_s2;
    let mut speed: Vec<f64> = (0..samples)
        .map(|i| {
            let prev = fine[(i + samples - 1) % samples];
            let next = fine[(i + 1) % samples];
            let d_in = fine[i] - prev;
            let d_out = next - fine[i];
            let turn = d_in.cross(&d_out).atan2(d_in.dot(&d_out)).abs();
            if turn <= f64::EPSILON {
                v_nom
            } else {
                v_nom.min((a_max * h / turn).sqrt())
            }
        })
        .collect();
    // Acceleration passes, twice around so the lap's wrap is respected.
    for _ in 0..2 {
        for i in 1..=samples {
            let prev = speed[(i - 1) % samples];
            let cap = (prev * prev + 2.0 * a_max * h).sqrt();
            let v = &mut speed[i % samples];
            *v = v.min(cap);
        }
        for i in (0..samples).rev() {
            let next = speed[(i + 1) % samples];
            let cap = (next * next + 2.0 * a_max * h).sqrt();
            speed[i] = speed[i].min(cap);
        }
    }
    // Time at every sample (trapezoid in 1/v would blow up at a stop; mean speed does not).
    let mut time = Vec::with_capacity(samples + 1);
    time.push(0.0);
    for i in 0..samples {
        let mean = 0.5 * (speed[i] + speed[(i + 1) % samples]);
        let last = time[i];
        time.push(last + h / mean.max(f64::MIN_POSITIVE));
    }
    let lap_s = time[samples];
    let steps = (lap_s / params.dt_s).round().max(1.0) as usize;
    // Stretch time slightly so the lap is a whole number of periods.
    let stretch = steps as f64 * params.dt_s / lap_s;
    let mut points = Vec::with_capacity(steps);
    let mut i = 0;
    for k in 0..steps {
        let t = k as f64 * params.dt_s / stretch;
        while i + 1 < samples && time[i + 1] < t {
            i += 1;
        }
        let span = time[i + 1] - time[i];
        let frac = if span > 0.0 {
            ((t - time[i]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let a = fine[i];
        let b = fine[(i + 1) % samples];
        points.push(a + (b - a) * frac);
    }
    Ok(ClosedReference { points })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn params() -> ReferenceParams {
        ReferenceParams {
            speed_um_per_s: 20.0,
            accel_um_per_s2: 200.0,
            dt_s: 1.0 / 60.0,
            resample_um: 0.25,
        }
    }

    fn step_lengths(r: &ClosedReference) -> Vec<f64> {
        (0..r.points.len())
            .map(|k| r.at(k).distance(&r.at(k + 1)))
            .collect()
    }

    #[test]
    fn circle_runs_at_constant_speed() {
        let path: Vec<Point2<Um>> = (0..400)
            .map(|i| {
                let a = i as f64 / 400.0 * std::f64::consts::TAU;
                Point2::new(25.0 * a.cos(), 25.0 * a.sin())
            })
            .collect();
        let r = sample_closed_path(&path, &params()).unwrap();
        let expected = 20.0 / 60.0;
        for d in step_lengths(&r) {
            assert!((d - expected).abs() < 0.01 * expected, "step {d} µm");
        }
        let lap = r.points.len() as f64 / 60.0;
        assert!(
            (lap - std::f64::consts::TAU * 25.0 / 20.0).abs() < 0.05,
            "lap {lap} s"
        );
    }

    #[test]
    fn rectangle_slows_at_corners() {
        let path = [
            Point2::new(0.0, 0.0),
            Point2::new(50.0, 0.0),
            Point2::new(50.0, 50.0),
            Point2::new(0.0, 50.0),
        ];
        let r = sample_closed_path(&path, &params()).unwrap();
        let steps = step_lengths(&r);
        let nominal = 20.0 / 60.0;
        let near_corner = |p: Point2<Um>| path.iter().any(|c| c.distance(&p) < 0.2);
        let mut corner_steps = 0;
        for (k, d) in steps.iter().enumerate() {
            let p = r.at(k);
            if near_corner(p) {
                corner_steps += 1;
                assert!(*d < 0.6 * nominal, "step {d} µm at corner {p:?}");
            } else if path.iter().all(|c| c.distance(&p) > 3.0) {
                // Within the lap's stretch to a whole number of periods.
                assert!(
                    (d - nominal).abs() < 0.01 * nominal,
                    "step {d} µm on a side at {p:?}"
                );
            }
        }
        assert!(corner_steps >= 4);
        assert!(sample_closed_path(&path[..2], &params()).is_err());
        let bad = ReferenceParams {
            dt_s: 0.0,
            ..params()
        };
        assert!(matches!(
            sample_closed_path(&path, &bad),
            Err(ControlError::InvalidParameter { name: "dt_s", .. })
        ));
    }
}
