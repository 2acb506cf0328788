//! Calibration and validation trajectories: robot targets, pure geometry.
//!
//! The paper moves the tip through points 50 µm apart: two orthogonal directions (§III), a
//! rectangle (#1) and a circle (#2) for calibration, and a fresh 50 µm rectangle (#3) and circle
//! (#4) for validation (§IV, Fig. 8). All targets lie in one robot plane `z = z_um` (kept in
//! focus), so robot (x, y) ↦ image (x, y) is a 2-D map.
//!
//! Before calibration nobody knows how the robot axes are rotated against the camera (the
//! simulator draws any angle), so a shape is fitted into the disc inscribed in the field of view,
//! shrunk by `fov_fill` to leave room for per-axis scale errors and the tip's offset: when the
//! shape at the requested step does not fit, the step is scaled down (point count and shape
//! stay).

use mm_core::{Point2, Point3, Um};

use crate::error::CalibError;

/// The paper's spacing between consecutive calibration points, µm.
pub const DEFAULT_STEP_UM: f64 = 50.0;
/// Fraction of the inscribed disc's radius a fitted trajectory may use.
pub const DEFAULT_FOV_FILL: f64 = 0.8;
/// Side of the validation rectangle and diameter of the validation circle (#3, #4), µm.
pub const VALIDATION_SIZE_UM: f64 = 50.0;
/// Spacing of the validation rectangle's points, µm (10 per side).
pub const VALIDATION_RECTANGLE_STEP_UM: f64 = 5.0;
/// Points on the validation circle.
pub const VALIDATION_CIRCLE_POINTS: u32 = 32;

/// A trajectory's shape, in steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// Two orthogonal lines through the centre (the paper's "two orthogonal directions"): along
    /// robot x from `−arm_steps` to `+arm_steps`, then along robot y; `4·arm_steps + 1` points.
    Cross {
        /// Steps from the centre to each end.
        arm_steps: u32,
    },
    /// The perimeter of a `width_steps × height_steps` rectangle, walked counter-clockwise (in
    /// robot axes) from the corner at −x, −y; `2·(width_steps + height_steps)` points.
    Rectangle {
        /// Steps along x.
        width_steps: u32,
        /// Steps along y.
        height_steps: u32,
    },
    /// `points` points on a circle, consecutive ones one step apart (chord), starting on +x.
    Circle {
        /// Number of points (at least 3).
        points: u32,
    },
    /// A `columns × rows` lattice, rows walked alternately left and right (boustrophedon).
    Grid {
        /// Points per row (at least 2).
        columns: u32,
        /// Rows (at least 2).
        rows: u32,
    },
}

impl Shape {
    /// A 17-point cross, 4 steps each way (400 µm across at 50 µm).
    pub fn cross() -> Self {
        Shape::Cross { arm_steps: 4 }
    }
    /// A 16-point square, 4 steps a side (200 µm at 50 µm).
    pub fn rectangle() -> Self {
        Shape::Rectangle {
            width_steps: 4,
            height_steps: 4,
        }
    }
    /// A 16-point circle (radius ≈ 128 µm at 50 µm chords).
    pub fn circle() -> Self {
        Shape::Circle { points: 16 }
    }
    /// A 5 × 5 grid (200 µm square at 50 µm).
    pub fn grid() -> Self {
        Shape::Grid { columns: 5, rows: 5 }
    }

    fn validate(&self) -> Result<(), CalibError> {
        let bad = |name, value: u32, reason| {
            Err(CalibError::InvalidParameter {
                name,
                value: f64::from(value),
                reason,
            })
        };
        match *self {
            Shape::Cross { arm_steps: 0 } => bad("arm_steps", 0, "must be at least 1"),
            Shape::Rectangle { width_steps: 0, .. } => bad("width_steps", 0, "must be at least 1"),
            Shape::Rectangle { height_steps: 0, .. } => bad("height_steps", 0, "must be at least 1"),
            Shape::Circle { points } if points < 3 => bad("points", points, "a circle needs at least 3"),
            Shape::Grid { columns, .. } if columns < 2 => bad(
                "columns",
                columns,
                "must be at least 2 (else the points are collinear)",
            ),
            Shape::Grid { rows, .. } if rows < 2 => {
                bad("rows", rows, "must be at least 2 (else the points are collinear)")
            }
            _ => Ok(()),
        }
    }

    /// The points at unit step, centred on the origin, in walking order.
    fn unit_points(&self) -> Vec<(f64, f64)> {
        match *self {
            Shape::Cross { arm_steps } => {
                let a = i64::from(arm_steps);
                let along_x = (-a..=a).map(|k| (k as f64, 0.0));
                let along_y = (-a..=a).filter(|&k| k != 0).map(|k| (0.0, k as f64));
                along_x.chain(along_y).collect()
            }
            Shape::Rectangle {
                width_steps,
                height_steps,
            } => {
                let (w, h) = (f64::from(width_steps), f64::from(height_steps));
                let (x0, y0) = (-w / 2.0, -h / 2.0);
                let bottom = (0..width_steps).map(|k| (x0 + f64::from(k), y0));
                let right = (0..height_steps).map(|k| (x0 + w, y0 + f64::from(k)));
                let top = (0..width_steps).map(|k| (x0 + w - f64::from(k), y0 + h));
                let left = (0..height_steps).map(|k| (x0, y0 + h - f64::from(k)));
                bottom.chain(right).chain(top).chain(left).collect()
            }
            Shape::Circle { points } => {
                let n = f64::from(points);
                let radius = 0.5 / (std::f64::consts::PI / n).sin();
                (0..points)
                    .map(|k| {
                        let angle = std::f64::consts::TAU * f64::from(k) / n;
                        (radius * angle.cos(), radius * angle.sin())
                    })
                    .collect()
            }
            Shape::Grid { columns, rows } => {
                let (cx, cy) = (f64::from(columns - 1) / 2.0, f64::from(rows - 1) / 2.0);
                (0..rows)
                    .flat_map(|row| {
                        let y = f64::from(row) - cy;
                        let xs: Vec<f64> = if row.is_multiple_of(2) {
                            (0..columns).map(|c| f64::from(c) - cx).collect()
                        } else {
                            (0..columns).rev().map(|c| f64::from(c) - cx).collect()
                        };
                        xs.into_iter().map(move |x| (x, y))
                    })
                    .collect()
            }
        }
    }
}

/// The camera's field of view on the specimen, µm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FieldOfView {
    /// Width, µm (image width in px × µm/px).
    pub width_um: f64,
    /// Height, µm.
    pub height_um: f64,
}

impl FieldOfView {
    /// Radius of the disc inscribed in the view, µm. If the tip (the trajectory's centre) is
    /// not at the image centre, pass a view twice its distance to the nearest edge instead.
    pub fn inscribed_radius_um(&self) -> f64 {
        0.5 * self.width_um.min(self.height_um)
    }
}

/// What to generate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectorySpec {
    /// The shape.
    pub shape: Shape,
    /// Requested spacing between consecutive points, µm.
    pub step_um: f64,
    /// Robot position of the shape's centre (x, y), µm: where the tip is now.
    pub centre: Point2<Um>,
    /// Robot z of every target, µm: the plane kept in focus.
    pub z_um: f64,
    /// When given, the step shrinks so the shape fits in this view.
    pub fov: Option<FieldOfView>,
    /// Fraction of the inscribed disc's radius the shape may reach.
    pub fov_fill: f64,
}

impl TrajectorySpec {
    /// `shape` at the paper's 50 µm step around `centre` at height `z_um`, not fitted to a view.
    pub fn new(shape: Shape, centre: Point2<Um>, z_um: f64) -> Self {
        Self {
            shape,
            step_um: DEFAULT_STEP_UM,
            centre,
            z_um,
            fov: None,
            fov_fill: DEFAULT_FOV_FILL,
        }
    }

    /// The same, scaled down if needed to fit in `fov`.
    pub fn fitted_to(self, fov: FieldOfView) -> Self {
        Self {
            fov: Some(fov),
            ..self
        }
    }

    /// The paper's validation rectangle #3: a 50 µm square, points every 5 µm (40 points).
    pub fn validation_rectangle(centre: Point2<Um>, z_um: f64) -> Self {
        let steps = (VALIDATION_SIZE_UM / VALIDATION_RECTANGLE_STEP_UM).round() as u32;
        Self {
            step_um: VALIDATION_RECTANGLE_STEP_UM,
            ..Self::new(
                Shape::Rectangle {
                    width_steps: steps,
                    height_steps: steps,
                },
                centre,
                z_um,
            )
        }
    }

    /// The paper's validation circle #4: 50 µm diameter, 32 points.
    pub fn validation_circle(centre: Point2<Um>, z_um: f64) -> Self {
        let n = f64::from(VALIDATION_CIRCLE_POINTS);
        Self {
            step_um: VALIDATION_SIZE_UM * (std::f64::consts::PI / n).sin(),
            ..Self::new(
                Shape::Circle {
                    points: VALIDATION_CIRCLE_POINTS,
                },
                centre,
                z_um,
            )
        }
    }
}

/// Generated robot targets.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// Targets in walking order, µm, all at the spec's z.
    pub targets: Vec<Point3<Um>>,
    /// The step used, µm (the requested one, or smaller to fit the view).
    pub step_um: f64,
    /// Largest distance of a target from the centre, µm.
    pub radius_um: f64,
}

impl Trajectory {
    /// The targets' x, y (the 2-D calibration's robot side).
    pub fn targets_xy(&self) -> Vec<Point2<Um>> {
        self.targets.iter().map(|p| p.xy()).collect()
    }
}

/// Generates the targets of `spec`.
///
/// # Errors
/// [`CalibError::InvalidParameter`] for a degenerate shape (no steps, a circle of fewer than 3
/// points, a grid of one row or column), a non-positive or non-finite step, view or fill, or a
/// non-finite centre or z.
pub fn generate(spec: &TrajectorySpec) -> Result<Trajectory, CalibError> {
    spec.shape.validate()?;
    let positive = |name, value: f64| {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(CalibError::InvalidParameter {
                name,
                value,
                reason: "must be finite and positive",
            })
        }
    };
    positive("step_um", spec.step_um)?;
    for (name, value) in [
        ("centre.x", spec.centre.x),
        ("centre.y", spec.centre.y),
        ("z_um", spec.z_um),
    ] {
        if !value.is_finite() {
            return Err(CalibError::InvalidParameter {
                name,
                value,
                reason: "must be finite",
            });
        }
    }
    let unit = spec.shape.unit_points();
    let unit_radius = unit.iter().map(|(x, y)| x.hypot(*y)).fold(0.0, f64::max);
    let mut step_um = spec.step_um;
    if let Some(fov) = spec.fov {
        positive("fov.width_um", fov.width_um)?;
        positive("fov.height_um", fov.height_um)?;
        if !(spec.fov_fill > 0.0 && spec.fov_fill <= 1.0) {
            return Err(CalibError::InvalidParameter {
                name: "fov_fill",
                value: spec.fov_fill,
                reason: "must lie in (0, 1]",
            });
        }
        let allowed = spec.fov_fill * fov.inscribed_radius_um();
        if step_um * unit_radius > allowed {
            step_um = allowed / unit_radius;
        }
    }
    let targets = unit
        .iter()
        .map(|(x, y)| {
            Point3::new(
                spec.centre.x + step_um * x,
                spec.centre.y + step_um * y,
                spec.z_um,
            )
        })
        .collect();
    Ok(Trajectory {
        targets,
        step_um,
        radius_um: step_um * unit_radius,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const CENTRE: Point2<Um> = Point2::new(1000.0, 2000.0);

    fn consecutive_gaps(t: &Trajectory) -> Vec<f64> {
        t.targets.windows(2).map(|w| w[0].distance(&w[1])).collect()
    }

    #[test]
    fn rectangle_has_its_shape_and_step() {
        let t = generate(&TrajectorySpec::new(Shape::rectangle(), CENTRE, 50.0)).unwrap();
        assert_eq!(t.targets.len(), 16);
        assert_eq!(t.step_um, 50.0);
        // Every step along the perimeter, including the closing one, is 50 µm.
        assert!(consecutive_gaps(&t).iter().all(|&d| (d - 50.0).abs() < 1e-9));
        assert!((t.targets[15].distance(&t.targets[0]) - 50.0).abs() < 1e-9);
        let xs: Vec<f64> = t.targets.iter().map(|p| p.x - CENTRE.x).collect();
        let ys: Vec<f64> = t.targets.iter().map(|p| p.y - CENTRE.y).collect();
        assert_eq!(xs.iter().cloned().fold(f64::MIN, f64::max), 100.0);
        assert_eq!(ys.iter().cloned().fold(f64::MAX, f64::min), -100.0);
        // Every point is on the boundary of the 200 µm square.
        assert!(xs
            .iter()
            .zip(&ys)
            .all(|(x, y)| x.abs() == 100.0 || y.abs() == 100.0));
        assert!(t.targets.iter().all(|p| p.z == 50.0));
    }

    #[test]
    fn circle_chords_are_one_step() {
        let t = generate(&TrajectorySpec::new(Shape::circle(), CENTRE, 0.0)).unwrap();
        assert_eq!(t.targets.len(), 16);
        assert!(consecutive_gaps(&t).iter().all(|&d| (d - 50.0).abs() < 1e-9));
        let r = 25.0 / (std::f64::consts::PI / 16.0).sin();
        assert!(t
            .targets
            .iter()
            .all(|p| (p.xy().distance(&CENTRE) - r).abs() < 1e-9));
        assert!((t.radius_um - r).abs() < 1e-9);
    }

    #[test]
    fn cross_and_grid_have_their_shape() {
        let cross = generate(&TrajectorySpec::new(Shape::cross(), CENTRE, 0.0)).unwrap();
        assert_eq!(cross.targets.len(), 17);
        assert!(cross.targets.iter().all(|p| p.x == CENTRE.x || p.y == CENTRE.y));
        let grid = generate(&TrajectorySpec::new(Shape::grid(), CENTRE, 0.0)).unwrap();
        assert_eq!(grid.targets.len(), 25);
        // Boustrophedon: every move is one step.
        assert!(consecutive_gaps(&grid).iter().all(|&d| (d - 50.0).abs() < 1e-9));
        let mut unique: Vec<(i64, i64)> = grid
            .targets
            .iter()
            .map(|p| ((p.x * 1e6) as i64, (p.y * 1e6) as i64))
            .collect();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), 25);
    }

    #[test]
    fn shapes_are_scaled_down_to_fit_the_view_and_not_up() {
        // 256 × 192 µm view (1280 × 960 at 0.2 µm/px): the inscribed disc has radius 96 µm.
        let fov = FieldOfView {
            width_um: 256.0,
            height_um: 192.0,
        };
        for shape in [Shape::cross(), Shape::rectangle(), Shape::circle(), Shape::grid()] {
            let t = generate(&TrajectorySpec::new(shape, CENTRE, 0.0).fitted_to(fov)).unwrap();
            let allowed = DEFAULT_FOV_FILL * 96.0;
            assert!(t.step_um < 50.0, "{shape:?}");
            assert!((t.radius_um - allowed).abs() < 1e-9, "{shape:?}: {}", t.radius_um);
            // Any rotation of the robot axes keeps every target inside the view.
            for p in &t.targets {
                assert!(p.xy().distance(&CENTRE) <= allowed + 1e-9);
            }
        }
        let wide = FieldOfView {
            width_um: 2000.0,
            height_um: 2000.0,
        };
        let t = generate(&TrajectorySpec::new(Shape::rectangle(), CENTRE, 0.0).fitted_to(wide)).unwrap();
        assert_eq!(t.step_um, 50.0);
    }

    #[test]
    fn validation_shapes_are_the_papers() {
        let r = generate(&TrajectorySpec::validation_rectangle(CENTRE, 0.0)).unwrap();
        assert_eq!(r.targets.len(), 40);
        let xs = r.targets.iter().map(|p| p.x);
        let width = xs.clone().fold(f64::MIN, f64::max) - xs.fold(f64::MAX, f64::min);
        assert!((width - 50.0).abs() < 1e-9);
        let c = generate(&TrajectorySpec::validation_circle(CENTRE, 0.0)).unwrap();
        assert_eq!(c.targets.len(), 32);
        assert!(c
            .targets
            .iter()
            .all(|p| (p.xy().distance(&CENTRE) - 25.0).abs() < 1e-9));
    }

    #[test]
    fn degenerate_specs_are_errors() {
        let spec = |shape| TrajectorySpec::new(shape, CENTRE, 0.0);
        for shape in [
            Shape::Cross { arm_steps: 0 },
            Shape::Rectangle {
                width_steps: 0,
                height_steps: 3,
            },
            Shape::Circle { points: 2 },
            Shape::Grid { columns: 1, rows: 5 },
        ] {
            assert!(
                matches!(generate(&spec(shape)), Err(CalibError::InvalidParameter { .. })),
                "{shape:?}"
            );
        }
        let bad_step = TrajectorySpec {
            step_um: -1.0,
            ..spec(Shape::rectangle())
        };
        assert!(matches!(
            generate(&bad_step),
            Err(CalibError::InvalidParameter { name: "step_um", .. })
        ));
        let bad_view = spec(Shape::rectangle()).fitted_to(FieldOfView {
            width_um: f64::NAN,
            height_um: 10.0,
        });
        assert!(matches!(
            generate(&bad_view),
            Err(CalibError::InvalidParameter {
                name: "fov.width_um",
                ..
            })
        ));
        let bad_z = TrajectorySpec {
            z_um: f64::INFINITY,
            ..spec(Shape::rectangle())
        };
        assert!(generate(&bad_z).is_err());
    }
}
