//! The calibration file: TOML with the transform both ways, its errors and where it came from.
//!
//! ```toml
//! format_version = 1
//! method = "QTK"
//! date = "2024-05-01"
//! points = 16                      # observations fitted
//! inliers = 16                     # of which used
//! magnification = 32.0             # objective × adapter, as given
//! um_per_px = 0.2                  # nominal pixel size (metric image for rigid fits)
//! measured_um_per_px = 0.2013      # √|det| of robot_from_image.matrix
//! robot_z_um = 12500.0             # the robot z of the calibration plane
//!
//! [robot_from_image]               # robot µm = matrix · image px + translation
//! matrix = [[0.2, 0.01], [-0.01, 0.2]]
//! translation = [12000.0, 12500.0]
//!
//! [image_from_robot]               # its inverse: image px = matrix · robot µm + translation
//! matrix = [[...], [...]]
//! translation = [..., ...]
//!
//! [residuals_um]                   # eq. 15 over the inliers
//! count = 16
//! mean = 0.21
//! median = 0.2
//! q1 = 0.12
//! q3 = 0.3
//! min = 0.02
//! max = 0.5
//! rms = 0.24
//!
//! [[validation]]                   # optional: eq. 15 on fresh trajectories
//! name = "rectangle-50um"
//! [validation.errors_um]
//! count = 40
//! # ...
//! ```
//!
//! [`CalibrationFile::load`] checks every field and names the first bad one with its dotted path:
//! `image_from_robot.matrix is singular (determinant 0e0): calib.toml`.

use std::path::{Path, PathBuf};

use mm_core::{Affine2, Px, Um, Vector2};
use serde::{Deserialize, Serialize};

use crate::calibrate::Calibration;
use crate::error::{CalibError, FieldProblem};
use crate::stats::ErrorStats;

/// The version this crate writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// Largest deviation from the identity allowed in `image_from_robot · robot_from_image` (matrix
/// entries, and translation relative to the image translation's size). Saved files round-trip
/// exactly; this leaves room for hand-edited decimals.
const INVERSE_TOLERANCE: f64 = 1e-6;

/// Relative agreement required between `measured_um_per_px` and the matrix it summarises.
const MEASURED_SCALE_TOLERANCE: f64 = 1e-6;

/// What the binary knows about the calibration beyond the fit.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationMeta {
    /// When it was made, as the caller formats it (this crate reads no clock).
    pub date: String,
    /// Total magnification (objective × camera adapter), informational.
    pub magnification: f64,
    /// Robot z of the calibration plane, µm: the 2-D map holds in this plane.
    pub robot_z_um: f64,
}

/// Eq. 15 statistics on one fresh trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct ValidationRecord {
    /// Name of the trajectory (e.g. `"rectangle-50um"`).
    pub name: String,
    /// Its error statistics, µm.
    pub errors_um: ErrorStats,
}

/// A validated calibration file.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationFile {
    method: String,
    date: String,
    points: usize,
    inliers: usize,
    magnification: f64,
    um_per_px: f64,
    robot_z_um: f64,
    robot_from_image: Affine2<Um, Px>,
    image_from_robot: Affine2<Px, Um>,
    residuals_um: ErrorStats,
    validation: Vec<ValidationRecord>,
}

#[derive(Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct Repr {
    format_version: Option<u32>,
    method: Option<String>,
    date: Option<String>,
    points: Option<usize>,
    inliers: Option<usize>,
    magnification: Option<f64>,
    um_per_px: Option<f64>,
    measured_um_per_px: Option<f64>,
    robot_z_um: Option<f64>,
    robot_from_image: Option<AffineRepr>,
    image_from_robot: Option<AffineRepr>,
    residuals_um: Option<StatsRepr>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    validation: Vec<ValidationRepr>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct AffineRepr {
    // Read as vectors, not arrays: serde's fixed-size arrays take the first entries of a longer
    // TOML array and drop the rest, so a 3x3 matrix would be silently truncated to 2x2.
    matrix: Option<Vec<Vec<f64>>>,
    translation: Option<Vec<f64>>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StatsRepr {
    count: Option<usize>,
    mean: Option<f64>,
    median: Option<f64>,
    q1: Option<f64>,
    q3: Option<f64>,
    min: Option<f64>,
    max: Option<f64>,
    rms: Option<f64>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ValidationRepr {
    name: Option<String>,
    errors_um: Option<StatsRepr>,
}

impl<To: mm_core::Space, Src: mm_core::Space> From<&Affine2<To, Src>> for AffineRepr {
    fn from(a: &Affine2<To, Src>) -> Self {
        Self {
            matrix: Some(a.matrix.iter().map(|row| row.to_vec()).collect()),
            translation: Some(vec![a.translation.x, a.translation.y]),
        }
    }
}

impl From<&ErrorStats> for StatsRepr {
    fn from(s: &ErrorStats) -> Self {
        Self {
            count: Some(s.count),
            mean: Some(s.mean),
            median: Some(s.median),
            q1: Some(s.q1),
            q3: Some(s.q3),
            min: Some(s.min),
            max: Some(s.max),
            rms: Some(s.rms),
        }
    }
}

/// Field checks, each naming its dotted path and the file.
struct Checker<'a> {
    path: &'a Path,
}

impl Checker<'_> {
    fn fail<T>(&self, field: impl Into<String>, problem: FieldProblem) -> Result<T, CalibError> {
        Err(CalibError::Field {
            path: self.path.to_path_buf(),
            field: field.into(),
            problem,
        })
    }

    fn present<T>(&self, field: &str, value: Option<T>) -> Result<T, CalibError> {
        match value {
            Some(v) => Ok(v),
            None => self.fail(field, FieldProblem::Missing),
        }
    }

    fn finite(&self, field: &str, value: Option<f64>) -> Result<f64, CalibError> {
        let v = self.present(field, value)?;
        if v.is_finite() {
            Ok(v)
        } else {
            self.fail(field, FieldProblem::NotFinite { value: v })
        }
    }

    fn positive(&self, field: &str, value: Option<f64>) -> Result<f64, CalibError> {
        let v = self.finite(field, value)?;
        if v > 0.0 {
            Ok(v)
        } else {
            self.fail(
                field,
                FieldProblem::OutOfRange {
                    value: v,
                    reason: "it must be positive",
                },
            )
        }
    }

    fn text(&self, field: &str, value: Option<String>) -> Result<String, CalibError> {
        let v = self.present(field, value)?;
        if v.trim().is_empty() {
            self.fail(
                field,
                FieldProblem::Inconsistent {
                    detail: "it is empty".to_owned(),
                },
            )
        } else {
            Ok(v)
        }
    }

    fn affine<To: mm_core::Space, Src: mm_core::Space>(
        &self,
        field: &str,
        value: Option<AffineRepr>,
    ) -> Result<Affine2<To, Src>, CalibError> {
        let repr = self.present(field, value)?;
        let matrix_field = format!("{field}.matrix");
        let rows = self.present(&matrix_field, repr.matrix)?;
        let matrix = match rows.as_slice() {
            [a, b] if a.len() == 2 && b.len() == 2 => [[a[0], a[1]], [b[0], b[1]]],
            _ => {
                let columns: Vec<String> = rows.iter().map(|r| r.len().to_string()).collect();
                let found = match columns.first() {
                    Some(first) if columns.iter().all(|c| c == first) => format!("{}x{first}", rows.len()),
                    Some(_) => format!("{} rows of {} entries", rows.len(), columns.join(", ")),
                    None => "empty".to_owned(),
                };
                return self.fail(
                    matrix_field,
                    FieldProblem::WrongShape {
                        found,
                        expected: "a 2x2 matrix [[a, b], [c, d]]",
                    },
                );
            }
        };
        if let Some(&bad) = matrix.iter().flatten().find(|v| !v.is_finite()) {
            return self.fail(matrix_field, FieldProblem::NotFinite { value: bad });
        }
        let translation_field = format!("{field}.translation");
        let t = self.present(&translation_field, repr.translation)?;
        if t.len() != 2 {
            return self.fail(
                translation_field,
                FieldProblem::WrongShape {
                    found: format!("{} entries", t.len()),
                    expected: "a vector of 2, [x, y]",
                },
            );
        }
        if let Some(&bad) = t.iter().find(|v| !v.is_finite()) {
            return self.fail(translation_field, FieldProblem::NotFinite { value: bad });
        }
        let affine = Affine2::new(matrix, Vector2::new(t[0], t[1]));
        if affine.try_inverse().is_err() {
            return self.fail(
                matrix_field,
                FieldProblem::Singular {
                    determinant: affine.determinant(),
                },
            );
        }
        Ok(affine)
    }

    fn stats(&self, field: &str, value: Option<StatsRepr>) -> Result<ErrorStats, CalibError> {
        let s = self.present(field, value)?;
        let sub = |name: &str| format!("{field}.{name}");
        let non_negative = |name: &str, v: Option<f64>| -> Result<f64, CalibError> {
            let v = self.finite(&sub(name), v)?;
            if v < 0.0 {
                return self.fail(
                    sub(name),
                    FieldProblem::OutOfRange {
                        value: v,
                        reason: "errors are distances and cannot be negative",
                    },
                );
            }
            Ok(v)
        };
        let count = self.present(&sub("count"), s.count)?;
        if count == 0 {
            return self.fail(
                sub("count"),
                FieldProblem::OutOfRange {
                    value: 0.0,
                    reason: "statistics need at least one error",
                },
            );
        }
        let stats = ErrorStats {
            count,
            mean: non_negative("mean", s.mean)?,
            median: non_negative("median", s.median)?,
            q1: non_negative("q1", s.q1)?,
            q3: non_negative("q3", s.q3)?,
            min: non_negative("min", s.min)?,
            max: non_negative("max", s.max)?,
            rms: non_negative("rms", s.rms)?,
        };
        let order = [
            ("min", stats.min),
            ("q1", stats.q1),
            ("median", stats.median),
            ("q3", stats.q3),
            ("max", stats.max),
        ];
        for pair in order.windows(2) {
            let ((low_name, low), (high_name, high)) = (pair[0], pair[1]);
            if low > high {
                return self.fail(
                    sub(high_name),
                    FieldProblem::Inconsistent {
                        detail: format!("{high_name} = {high} is below {low_name} = {low}"),
                    },
                );
            }
        }
        if stats.mean < stats.min || stats.mean > stats.max {
            return self.fail(
                sub("mean"),
                FieldProblem::Inconsistent {
                    detail: format!("mean = {} lies outside [min, max]", stats.mean),
                },
            );
        }
        Ok(stats)
    }
}

impl CalibrationFile {
    /// The file for a fitted calibration.
    ///
    /// # Errors
    /// [`CalibError::Field`] (path `<new>`) when `meta` has an empty date, a non-positive or
    /// non-finite magnification, or a non-finite `robot_z_um`.
    pub fn new(calibration: &Calibration, meta: CalibrationMeta) -> Result<Self, CalibError> {
        let file = Self {
            method: calibration.method.clone(),
            date: meta.date,
            points: calibration.errors_um.len(),
            inliers: calibration.inlier_count(),
            magnification: meta.magnification,
            um_per_px: calibration.pixel_scale.um_per_px(),
            robot_z_um: meta.robot_z_um,
            robot_from_image: calibration.robot_from_image,
            image_from_robot: calibration.image_from_robot,
            residuals_um: calibration.stats,
            validation: Vec::new(),
        };
        file.check(Path::new("<new>"))?;
        Ok(file)
    }

    /// Adds the eq. 15 statistics of a validation trajectory.
    pub fn add_validation(&mut self, name: impl Into<String>, errors_um: ErrorStats) {
        self.validation.push(ValidationRecord {
            name: name.into(),
            errors_um,
        });
    }

    /// Method name ([`crate::Method::name`]).
    pub fn method(&self) -> &str {
        &self.method
    }
    /// Date as given.
    pub fn date(&self) -> &str {
        &self.date
    }
    /// Observations fitted.
    pub fn points(&self) -> usize {
        self.points
    }
    /// Observations used (inliers).
    pub fn inliers(&self) -> usize {
        self.inliers
    }
    /// Total magnification, as given.
    pub fn magnification(&self) -> f64 {
        self.magnification
    }
    /// Nominal µm per pixel.
    pub fn um_per_px(&self) -> f64 {
        self.um_per_px
    }
    /// µm per pixel measured by the fit, `√|det|` of `robot_from_image`.
    pub fn measured_um_per_px(&self) -> f64 {
        self.robot_from_image.determinant().abs().sqrt()
    }
    /// Robot z of the calibration plane, µm.
    pub fn robot_z_um(&self) -> f64 {
        self.robot_z_um
    }
    /// Image px → robot µm.
    pub fn robot_from_image(&self) -> Affine2<Um, Px> {
        self.robot_from_image
    }
    /// Robot µm → image px.
    pub fn image_from_robot(&self) -> Affine2<Px, Um> {
        self.image_from_robot
    }
    /// Eq. 15 statistics on the calibration points (inliers), µm.
    pub fn residuals_um(&self) -> &ErrorStats {
        &self.residuals_um
    }
    /// Validation trajectories' statistics.
    pub fn validation(&self) -> &[ValidationRecord] {
        &self.validation
    }

    fn to_repr(&self) -> Repr {
        Repr {
            format_version: Some(FORMAT_VERSION),
            method: Some(self.method.clone()),
            date: Some(self.date.clone()),
            points: Some(self.points),
            inliers: Some(self.inliers),
            magnification: Some(self.magnification),
            um_per_px: Some(self.um_per_px),
            measured_um_per_px: Some(self.measured_um_per_px()),
            robot_z_um: Some(self.robot_z_um),
            robot_from_image: Some((&self.robot_from_image).into()),
            image_from_robot: Some((&self.image_from_robot).into()),
            residuals_um: Some((&self.residuals_um).into()),
            validation: self
                .validation
                .iter()
                .map(|v| ValidationRepr {
                    name: Some(v.name.clone()),
                    errors_um: Some((&v.errors_um).into()),
                })
                .collect(),
        }
    }

    fn from_repr(repr: Repr, path: &Path) -> Result<Self, CalibError> {
        let c = Checker { path };
        let version = c.present("format_version", repr.format_version)?;
        if version != FORMAT_VERSION {
            return c.fail(
                "format_version",
                FieldProblem::OutOfRange {
                    value: f64::from(version),
                    reason: "this version of mm-calib reads format 1",
                },
            );
        }
        let file = Self {
            method: c.text("method", repr.method)?,
            date: c.text("date", repr.date)?,
            points: c.present("points", repr.points)?,
            inliers: c.present("inliers", repr.inliers)?,
            magnification: c.positive("magnification", repr.magnification)?,
            um_per_px: c.positive("um_per_px", repr.um_per_px)?,
            robot_z_um: c.finite("robot_z_um", repr.robot_z_um)?,
            robot_from_image: c.affine("robot_from_image", repr.robot_from_image)?,
            image_from_robot: c.affine("image_from_robot", repr.image_from_robot)?,
            residuals_um: c.stats("residuals_um", repr.residuals_um)?,
            validation: repr
                .validation
                .into_iter()
                .enumerate()
                .map(|(k, v)| {
                    Ok(ValidationRecord {
                        name: c.text(&format!("validation[{k}].name"), v.name)?,
                        errors_um: c.stats(&format!("validation[{k}].errors_um"), v.errors_um)?,
                    })
                })
                .collect::<Result<_, CalibError>>()?,
        };
        let measured = c.positive("measured_um_per_px", repr.measured_um_per_px)?;
        if (measured - file.measured_um_per_px()).abs() > MEASURED_SCALE_TOLERANCE * measured {
            return c.fail(
                "measured_um_per_px",
                FieldProblem::Inconsistent {
                    detail: format!(
                        "{measured} but robot_from_image.matrix gives {}",
                        file.measured_um_per_px()
                    ),
                },
            );
        }
        file.check(path)?;
        Ok(file)
    }

    /// Cross-field checks shared by [`Self::new`] and loading.
    fn check(&self, path: &Path) -> Result<(), CalibError> {
        let c = Checker { path };
        c.text("method", Some(self.method.clone()))?;
        c.text("date", Some(self.date.clone()))?;
        c.positive("magnification", Some(self.magnification))?;
        c.positive("um_per_px", Some(self.um_per_px))?;
        c.finite("robot_z_um", Some(self.robot_z_um))?;
        if self.points < 2 {
            return c.fail(
                "points",
                FieldProblem::OutOfRange {
                    value: self.points as f64,
                    reason: "a calibration needs at least 2 points",
                },
            );
        }
        if self.inliers > self.points || self.inliers == 0 {
            return c.fail(
                "inliers",
                FieldProblem::Inconsistent {
                    detail: format!("{} of {} points", self.inliers, self.points),
                },
            );
        }
        if self.residuals_um.count != self.inliers {
            return c.fail(
                "residuals_um.count",
                FieldProblem::Inconsistent {
                    detail: format!(
                        "{} errors summarised but {} inliers",
                        self.residuals_um.count, self.inliers
                    ),
                },
            );
        }
        let identity = self.image_from_robot * self.robot_from_image;
        let m = identity.matrix;
        let matrix_deviation = [m[0][0] - 1.0, m[0][1], m[1][0], m[1][1] - 1.0]
            .iter()
            .fold(0.0f64, |acc, v| acc.max(v.abs()));
        let t_scale = 1.0 + self.image_from_robot.translation.norm();
        let translation_deviation = identity.translation.norm() / t_scale;
        if !(matrix_deviation <= INVERSE_TOLERANCE && translation_deviation <= INVERSE_TOLERANCE) {
            return c.fail(
                "image_from_robot",
                FieldProblem::Inconsistent {
                    detail: format!(
                        "it is not the inverse of robot_from_image (their product deviates from the \
                         identity by {matrix_deviation:e} in the matrix, {translation_deviation:e} in \
                         the translation)"
                    ),
                },
            );
        }
        Ok(())
    }

    /// The file's TOML text.
    pub fn to_toml_string(&self) -> Result<String, CalibError> {
        let body = toml::to_string(&self.to_repr()).map_err(|e| CalibError::Parse {
            path: PathBuf::from("<serialise>"),
            message: e.to_string(),
        })?;
        Ok(format!(
            "# micromanip camera-robot calibration (mm-calib, format {FORMAT_VERSION}).\n\
             # robot_from_image: robot um = matrix . image px + translation, in the plane robot z = \
             robot_z_um; image_from_robot is its inverse.\n\
             # residuals_um: the paper's eq. 15 error on the calibration points used.\n\n{body}"
        ))
    }

    /// Parses and validates TOML text; `origin` names it in errors (a path, or e.g. `<stdin>`).
    ///
    /// # Errors
    /// [`CalibError::Parse`] for invalid TOML, unknown keys or wrong types;
    /// [`CalibError::Field`] naming the first missing, non-finite, out-of-range, singular or
    /// inconsistent field.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self, CalibError> {
        let repr: Repr = toml::from_str(text).map_err(|e| CalibError::Parse {
            path: origin.to_path_buf(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        Self::from_repr(repr, origin)
    }

    /// Writes the file.
    ///
    /// # Errors
    /// [`CalibError::Io`].
    pub fn save(&self, path: &Path) -> Result<(), CalibError> {
        let text = self.to_toml_string()?;
        std::fs::write(path, text).map_err(|source| CalibError::Io {
            action: "write",
            path: path.to_path_buf(),
            source,
        })
    }

    /// Reads and validates a file.
    ///
    /// # Errors
    /// [`CalibError::Io`], and as [`Self::from_toml_str`].
    pub fn load(path: &Path) -> Result<Self, CalibError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibError::Io {
            action: "read",
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::calibrate::{calibrate, Method, Solver, TipObservation};
    use crate::space::PixelScale;
    use mm_core::Point2;

    fn calibration() -> Calibration {
        let image_from_robot =
            Affine2::<Px, Um>::new([[4.9, 0.3], [-0.25, 5.1]], Vector2::new(-61_000.0, -62_000.0));
        let observations: Vec<TipObservation> = (0..12)
            .map(|k| {
                let robot = Point2::<Um>::new(
                    12_400.0 + 20.0 * f64::from(k % 4),
                    12_450.0 + 30.0 * f64::from(k / 4),
                );
                let wobble = 0.05 * f64::from(k % 3) - 0.05;
                let tip = image_from_robot * robot;
                TipObservation {
                    robot,
                    tip: Point2::new(tip.x + wobble, tip.y - wobble),
                }
            })
            .collect();
        calibrate(
            &observations,
            &Method::new(Solver::Affine),
            PixelScale::new(0.2).unwrap(),
        )
        .unwrap()
    }

    fn meta() -> CalibrationMeta {
        CalibrationMeta {
            date: "2024-05-01T10:00:00Z".to_owned(),
            magnification: 32.0,
            robot_z_um: 12_500.0,
        }
    }

    fn good_file() -> CalibrationFile {
        let mut file = CalibrationFile::new(&calibration(), meta()).unwrap();
        let stats = ErrorStats::from_errors(&[0.1, 0.2, 0.15]).unwrap();
        file.add_validation("rectangle-50um", stats);
        file
    }

    /// The good file's TOML as a table, changed by `edit`, checked.
    fn load_edited(edit: impl FnOnce(&mut toml::Table)) -> Result<CalibrationFile, CalibError> {
        let mut table: toml::Table = good_file().to_toml_string().unwrap().parse().unwrap();
        edit(&mut table);
        CalibrationFile::from_toml_str(&toml::to_string(&table).unwrap(), Path::new("calib.toml"))
    }

    type Edit = Box<dyn FnOnce(&mut toml::Table)>;

    fn sub<'a>(table: &'a mut toml::Table, key: &str) -> &'a mut toml::Table {
        table.get_mut(key).unwrap().as_table_mut().unwrap()
    }

    fn field_error(result: Result<CalibrationFile, CalibError>) -> (String, FieldProblem, String) {
        match result {
            Err(e @ CalibError::Field { .. }) => {
                let message = e.to_string();
                let CalibError::Field { field, problem, .. } = e else {
                    unreachable!()
                };
                (field, problem, message)
            }
            other => panic!("expected a field error, got {other:?}"),
        }
    }

    #[test]
    fn save_then_load_round_trips_exactly() {
        let file = good_file();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("calib.toml");
        file.save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("# micromanip camera-robot calibration"));
        assert!(
            text.contains("[robot_from_image]") && text.contains("[[validation]]"),
            "{text}"
        );
        let loaded = CalibrationFile::load(&path).unwrap();
        assert_eq!(loaded, file);
        assert_eq!(loaded.method(), "AFFINE");
        assert_eq!((loaded.points(), loaded.inliers()), (12, 12));
        assert_eq!(loaded.validation()[0].name, "rectangle-50um");
        // The typed accessors invert each other.
        let p = Point2::<Px>::new(640.0, 512.0);
        let back = loaded.image_from_robot() * (loaded.robot_from_image() * p);
        assert!(back.distance(&p) < 1e-9);
        assert!((loaded.measured_um_per_px() - 0.2).abs() < 0.01);
        assert_eq!(loaded.um_per_px(), 0.2);
        assert_eq!(loaded.robot_z_um(), 12_500.0);
        assert_eq!(loaded.magnification(), 32.0);
        assert_eq!(loaded.date(), "2024-05-01T10:00:00Z");
        assert_eq!(loaded.residuals_um().count, 12);
    }

    #[test]
    fn singular_matrix_is_named() {
        let (field, problem, message) = field_error(load_edited(|t| {
            let m = toml::Value::try_from([[1.0, 2.0], [2.0, 4.0]]).unwrap();
            sub(t, "image_from_robot").insert("matrix".into(), m);
        }));
        assert_eq!(field, "image_from_robot.matrix");
        assert!(matches!(problem, FieldProblem::Singular { determinant } if determinant == 0.0));
        assert_eq!(
            message,
            "image_from_robot.matrix is singular (determinant 0e0): calib.toml"
        );
    }

    #[test]
    fn a_matrix_of_the_wrong_shape_is_named_not_truncated() {
        let (field, _, message) = field_error(load_edited(|t| {
            let m = toml::Value::try_from([[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 1.0]]).unwrap();
            sub(t, "robot_from_image").insert("matrix".into(), m);
        }));
        assert_eq!(field, "robot_from_image.matrix");
        assert_eq!(
            message,
            "robot_from_image.matrix is 3x3, but a 2x2 matrix [[a, b], [c, d]] is expected: calib.toml"
        );
        let (field, _, _) = field_error(load_edited(|t| {
            let v = toml::Value::try_from([1.0, 2.0, 3.0]).unwrap();
            sub(t, "image_from_robot").insert("translation".into(), v);
        }));
        assert_eq!(field, "image_from_robot.translation");
    }

    #[test]
    fn every_missing_field_is_named() {
        for key in [
            "format_version",
            "method",
            "date",
            "points",
            "inliers",
            "magnification",
            "um_per_px",
            "measured_um_per_px",
            "robot_z_um",
            "robot_from_image",
            "image_from_robot",
            "residuals_um",
        ] {
            let (field, problem, _) = field_error(load_edited(|t| {
                t.remove(key);
            }));
            assert_eq!((field.as_str(), problem), (key, FieldProblem::Missing));
        }
        for (table, key) in [
            ("robot_from_image", "matrix"),
            ("image_from_robot", "translation"),
            ("residuals_um", "median"),
            ("residuals_um", "count"),
        ] {
            let (field, problem, _) = field_error(load_edited(|t| {
                sub(t, table).remove(key);
            }));
            assert_eq!(field, format!("{table}.{key}"));
            assert_eq!(problem, FieldProblem::Missing);
        }
        let (field, problem, _) = field_error(load_edited(|t| {
            let v = t.get_mut("validation").unwrap().as_array_mut().unwrap();
            v[0].as_table_mut().unwrap().remove("name");
        }));
        assert_eq!(
            (field.as_str(), problem),
            ("validation[0].name", FieldProblem::Missing)
        );
    }

    #[test]
    fn non_finite_and_out_of_range_values_are_named() {
        let nan = toml::Value::Float(f64::NAN);
        let cases: Vec<(Edit, &str)> = vec![
            (
                Box::new(|t| {
                    let v = toml::Value::try_from([1.0, f64::NAN]).unwrap();
                    sub(t, "robot_from_image").insert("translation".into(), v);
                }),
                "robot_from_image.translation",
            ),
            (
                Box::new(|t| {
                    let v = toml::Value::try_from([[f64::INFINITY, 0.0], [0.0, 1.0]]).unwrap();
                    sub(t, "robot_from_image").insert("matrix".into(), v);
                }),
                "robot_from_image.matrix",
            ),
            (
                Box::new({
                    let nan = nan.clone();
                    move |t| {
                        sub(t, "residuals_um").insert("mean".into(), nan);
                    }
                }),
                "residuals_um.mean",
            ),
            (
                Box::new(move |t| {
                    t.insert("robot_z_um".into(), nan);
                }),
                "robot_z_um",
            ),
        ];
        for (edit, expected) in cases {
            let (field, problem, _) = field_error(load_edited(edit));
            assert_eq!(field, expected);
            assert!(
                matches!(problem, FieldProblem::NotFinite { .. }),
                "{field}: {problem:?}"
            );
        }
        for (key, value) in [("magnification", -1.0), ("um_per_px", 0.0)] {
            let (field, problem, _) = field_error(load_edited(|t| {
                t.insert(key.into(), toml::Value::Float(value));
            }));
            assert_eq!(field, key);
            assert!(matches!(problem, FieldProblem::OutOfRange { .. }), "{problem:?}");
        }
        let (field, problem, _) = field_error(load_edited(|t| {
            t.insert("format_version".into(), toml::Value::Integer(2));
        }));
        assert_eq!(field, "format_version");
        assert!(matches!(problem, FieldProblem::OutOfRange { value, .. } if value == 2.0));
        let (field, _, _) = field_error(load_edited(|t| {
            sub(t, "residuals_um").insert("min".into(), toml::Value::Float(-0.1));
        }));
        assert_eq!(field, "residuals_um.min");
    }

    #[test]
    fn inconsistent_fields_are_named() {
        // The inverse no longer matches.
        let (field, problem, message) = field_error(load_edited(|t| {
            let v = toml::Value::try_from([1.0, 2.0]).unwrap();
            sub(t, "image_from_robot").insert("translation".into(), v);
        }));
        assert_eq!(field, "image_from_robot");
        assert!(matches!(problem, FieldProblem::Inconsistent { .. }));
        assert!(
            message.contains("not the inverse of robot_from_image"),
            "{message}"
        );
        // More inliers than points.
        let (field, _, _) = field_error(load_edited(|t| {
            t.insert("inliers".into(), toml::Value::Integer(13));
        }));
        assert_eq!(field, "inliers");
        // Statistics over a different number of errors.
        let (field, _, _) = field_error(load_edited(|t| {
            sub(t, "residuals_um").insert("count".into(), toml::Value::Integer(3));
        }));
        assert_eq!(field, "residuals_um.count");
        // Quartiles out of order.
        let (field, _, _) = field_error(load_edited(|t| {
            sub(t, "residuals_um").insert("q1".into(), toml::Value::Float(1e3));
        }));
        assert_eq!(field, "residuals_um.median");
        // The summary scale disagrees with the matrix.
        let (field, _, _) = field_error(load_edited(|t| {
            t.insert("measured_um_per_px".into(), toml::Value::Float(0.3));
        }));
        assert_eq!(field, "measured_um_per_px");
        // Empty method name.
        let (field, _, _) = field_error(load_edited(|t| {
            t.insert("method".into(), toml::Value::String(" ".into()));
        }));
        assert_eq!(field, "method");
    }

    #[test]
    fn syntax_types_unknown_keys_and_io_are_errors() {
        let origin = Path::new("calib.toml");
        for text in [
            "this is = = not toml",
            "points = \"twelve\"",
            "format_version = 1\nwobble = 3\n",
        ] {
            let err = CalibrationFile::from_toml_str(text, origin).unwrap_err();
            assert!(matches!(err, CalibError::Parse { .. }), "{text}: {err}");
            assert!(err.to_string().ends_with("calib.toml"), "{err}");
        }
        let err = CalibrationFile::from_toml_str("", origin).unwrap_err();
        assert!(
            matches!(err, CalibError::Field { ref field, .. } if field == "format_version"),
            "{err}"
        );
        let err = CalibrationFile::load(Path::new("/nonexistent/calib.toml")).unwrap_err();
        assert!(matches!(err, CalibError::Io { action: "read", .. }), "{err}");
    }

    #[test]
    fn new_refuses_bad_meta() {
        let c = calibration();
        for meta in [
            CalibrationMeta {
                date: String::new(),
                ..meta()
            },
            CalibrationMeta {
                magnification: f64::NAN,
                ..meta()
            },
            CalibrationMeta {
                robot_z_um: f64::INFINITY,
                ..meta()
            },
        ] {
            assert!(
                matches!(
                    CalibrationFile::new(&c, meta.clone()),
                    Err(CalibError::Field { .. })
                ),
                "{meta:?}"
            );
        }
    }
}
