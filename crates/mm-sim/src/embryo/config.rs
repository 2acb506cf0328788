//! The embryo scene's configuration: TOML sections `[camera]`, `[embryo]`, `[pipettes]`,
//! `[law]`, `[illumination]`, `[noise]` and `[optics]`.
//!
//! A user file is laid over [`EmbryoConfig::default`]: every key is optional, an unknown key or
//! a value of the wrong type is rejected naming the dotted key, and every number is checked
//! against its documented range ([`EMBRYO_KEYS`]) and the cross-key rules (`validate.rs`).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, KeyDoc};

/// Per-embryo draws (radius, stiffness) are clamped to this many standard deviations, so a
/// validated config cannot draw an undrawable embryo.
pub const DRAW_CLAMP_SD: f64 = 3.0;

/// The camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmbryoCameraConfig {
    /// Image width in pixels.
    pub width_px: u32,
    /// Image height in pixels.
    pub height_px: u32,
    /// Micrometres per pixel on the specimen.
    pub um_per_px: f64,
    /// Frames per second (the paper's USB camera: 30).
    pub fps: f64,
}

/// The embryo and how deep its dimple gets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmbryoBodyConfig {
    /// Undeformed centre `[x, y]` in the image, px.
    pub centre_px: [f64; 2],
    /// Mean undeformed radius.
    pub radius_um: f64,
    /// Per-embryo radius spread, standard deviation as a fraction of the mean.
    pub radius_sd_fraction: f64,
    /// Dimple depth `δ(d) = limit · r · d / (d + d_half)`: the limit as a fraction of the radius.
    pub dimple_depth_limit_fraction: f64,
    /// Displacement `d_half` at which the dimple reaches half its limiting depth.
    pub dimple_half_depth_displacement_um: f64,
}

/// The holding pipette (left) and the injection pipette (right).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipettesConfig {
    /// Holding pipette outer diameter.
    pub holding_outer_diameter_um: f64,
    /// Holding pipette inner (lumen) diameter.
    pub holding_inner_diameter_um: f64,
    /// Injection pipette outer diameter; its half is the `w` of the dimple angle.
    pub injection_outer_diameter_um: f64,
    /// Injection pipette inner (lumen) diameter.
    pub injection_inner_diameter_um: f64,
    /// Injection axis below the embryo's centre row (negative: above), px.
    pub axis_offset_px: f64,
}

/// The deformation law `ln α = c2·d² + c1·d + c0` (paper eq. 2; α in degrees, d in µm), for
/// the mean embryo. Each drawn embryo has its own: `c0` moves with its radius as the undeformed
/// circle's angle `180° + 2 asin(w/r)` does (at `d = 0` the membrane is the circle), and `c1`,
/// `c2` are scaled by its stiffness factor `1 + ε`, `ε ~ N(0, stiffness_sd_fraction)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlphaLawConfig {
    /// Constant term.
    pub c0: f64,
    /// Linear coefficient, per µm.
    pub c1: f64,
    /// Quadratic coefficient, per µm².
    pub c2: f64,
    /// Standard deviation of the per-embryo stiffness factor's deviation ε from 1.
    pub stiffness_sd_fraction: f64,
}

/// The bright-field illumination.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IlluminationConfig {
    /// Grey level of clear medium at the image centre.
    pub medium_grey: f64,
    /// Non-uniformity: the corners are this fraction darker than the centre, with a gradient
    /// and blotches of the same order (paper Fig. 2).
    pub non_uniformity: f64,
}

/// Sensor noise, in grey levels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// Read noise, grey levels RMS.
    pub read_sigma_grey: f64,
    /// Shot noise: variance in grey² per grey level of signal (the camera's grey per electron).
    pub shot_gain_grey_per_electron: f64,
}

/// Optical blur.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmbryoOpticsConfig {
    /// Gaussian blur of the whole image, px.
    pub blur_sigma_px: f64,
}

/// The whole embryo-scene configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmbryoConfig {
    /// Camera.
    pub camera: EmbryoCameraConfig,
    /// Embryo.
    pub embryo: EmbryoBodyConfig,
    /// Pipettes.
    pub pipettes: PipettesConfig,
    /// Deformation law.
    pub law: AlphaLawConfig,
    /// Illumination.
    pub illumination: IlluminationConfig,
    /// Noise.
    pub noise: NoiseConfig,
    /// Optics.
    pub optics: EmbryoOpticsConfig,
}

const fn key(key: &'static str, min: f64, max: f64, doc: &'static str) -> KeyDoc {
    KeyDoc { key, min, max, doc }
}

/// Every key with its range and meaning; the single source for validation and for the
/// comments of [`EmbryoConfig::to_documented_toml`].
pub const EMBRYO_KEYS: &[KeyDoc] = &[
    key("camera.width_px", 64.0, 8192.0, "image width in pixels"),
    key("camera.height_px", 64.0, 8192.0, "image height in pixels"),
    key("camera.um_per_px", 0.1, 100.0, "µm per pixel on the specimen"),
    key("camera.fps", 1.0, 10000.0, "frames per second"),
    key(
        "embryo.centre_px",
        -1e5,
        1e5,
        "[x, y] undeformed centre in the image, px",
    ),
    key("embryo.radius_um", 20.0, 5000.0, "mean undeformed radius, µm"),
    key(
        "embryo.radius_sd_fraction",
        0.0,
        0.1,
        "per-embryo radius sd / mean",
    ),
    key(
        "embryo.dimple_depth_limit_fraction",
        0.0,
        0.95,
        "dimple depth limit / radius in δ(d) = limit·r·d/(d + d_half)",
    ),
    key(
        "embryo.dimple_half_depth_displacement_um",
        10.0,
        1e5,
        "d_half in δ(d) = limit·r·d/(d + d_half), µm",
    ),
    key(
        "pipettes.holding_outer_diameter_um",
        10.0,
        5000.0,
        "holding pipette outer diameter, µm",
    ),
    key(
        "pipettes.holding_inner_diameter_um",
        1.0,
        5000.0,
        "holding pipette lumen diameter, µm",
    ),
    key(
        "pipettes.injection_outer_diameter_um",
        4.0,
        1000.0,
        "injection pipette outer diameter (2w of the dimple angle), µm",
    ),
    key(
        "pipettes.injection_inner_diameter_um",
        0.5,
        1000.0,
        "injection pipette lumen diameter, µm",
    ),
    key(
        "pipettes.axis_offset_px",
        -1000.0,
        1000.0,
        "injection axis below the embryo centre row, px",
    ),
    key(
        "law.c0",
        0.0,
        10.0,
        "ln α = c2·d² + c1·d + c0: constant for the mean radius (eq. 2: 5.29055)",
    ),
    key(
        "law.c1",
        -0.1,
        0.1,
        "linear coefficient per µm (eq. 2: -0.00275147)",
    ),
    key(
        "law.c2",
        -1e-3,
        1e-3,
        "quadratic coefficient per µm² (eq. 2: 1.573e-6)",
    ),
    key(
        "law.stiffness_sd_fraction",
        0.0,
        0.2,
        "per-embryo sd of ε in c1, c2 × (1 + ε)",
    ),
    key(
        "illumination.medium_grey",
        20.0,
        250.0,
        "grey level of clear medium at the centre",
    ),
    key(
        "illumination.non_uniformity",
        0.0,
        0.4,
        "corners this fraction darker than the centre, plus gradient and blotches",
    ),
    key("noise.read_sigma_grey", 0.0, 50.0, "read noise, grey levels RMS"),
    key(
        "noise.shot_gain_grey_per_electron",
        0.0,
        10.0,
        "shot noise variance per grey level of signal",
    ),
    key("optics.blur_sigma_px", 0.0, 5.0, "Gaussian blur of the image, px"),
];

impl Default for EmbryoConfig {
    /// The paper's rig: 1280×1024 at 4 µm/px and 30 fps, a 311.85 µm embryo (its circle's
    /// α = 198.45° at contact is eq. 2's at d = 0), 400/100 µm holding and 100/20 µm
    /// injection pipettes.
    fn default() -> Self {
        Self {
            camera: EmbryoCameraConfig {
                width_px: 1280,
                height_px: 1024,
                um_per_px: 4.0,
                fps: 30.0,
            },
            embryo: EmbryoBodyConfig {
                centre_px: [560.0, 512.0],
                radius_um: 311.85,
                radius_sd_fraction: 0.03,
                dimple_depth_limit_fraction: 0.85,
                dimple_half_depth_displacement_um: 450.0,
            },
            pipettes: PipettesConfig {
                holding_outer_diameter_um: 400.0,
                holding_inner_diameter_um: 100.0,
                injection_outer_diameter_um: 100.0,
                injection_inner_diameter_um: 20.0,
                axis_offset_px: 0.0,
            },
            law: AlphaLawConfig {
                c0: 5.29055,
                c1: -0.00275147,
                c2: 1.573e-6,
                stiffness_sd_fraction: 0.03,
            },
            illumination: IlluminationConfig {
                medium_grey: 190.0,
                non_uniformity: 0.15,
            },
            noise: NoiseConfig {
                read_sigma_grey: 2.0,
                shot_gain_grey_per_electron: 0.025,
            },
            optics: EmbryoOpticsConfig { blur_sigma_px: 0.8 },
        }
    }
}

impl AlphaLawConfig {
    /// The mean embryo's law.
    pub fn mean_law(&self) -> crate::embryo::AlphaLaw {
        crate::embryo::AlphaLaw {
            c0: self.c0,
            c1: self.c1,
            c2: self.c2,
        }
    }
}

impl EmbryoConfig {
    /// Micrometres per pixel.
    pub fn um_per_px(&self) -> f64 {
        self.camera.um_per_px
    }

    /// Reads a TOML file laid over the defaults; errors name the file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        crate::config::read_config_file(path, Self::from_toml_str)
    }

    /// Parses TOML text laid over the defaults, then validates.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let config: Self = crate::config::overlay_toml(Self::default().to_table(), text)?;
        config.validate()?;
        Ok(config)
    }

    pub(super) fn to_table(&self) -> toml::Table {
        match toml::Value::try_from(self) {
            Ok(toml::Value::Table(t)) => t,
            // Plain structs of numbers serialise to a table.
            other => unreachable!("config serialises to a table, got {other:?}"),
        }
    }

    /// The configuration as TOML, each key followed by its meaning and range as a comment.
    pub fn to_documented_toml(&self) -> String {
        use std::fmt::Write;
        let mut out = String::new();
        for (section, value) in &self.to_table() {
            let _ = writeln!(out, "[{section}]");
            if let toml::Value::Table(inner) = value {
                for (name, v) in inner {
                    let dotted = format!("{section}.{name}");
                    match EMBRYO_KEYS.iter().find(|k| k.key == dotted) {
                        Some(k) => {
                            let _ = writeln!(out, "{name} = {v}  # {} [{} to {}]", k.doc, k.min, k.max);
                        }
                        None => {
                            let _ = writeln!(out, "{name} = {v}");
                        }
                    }
                }
            }
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::lookup;

    #[test]
    fn default_is_valid_and_round_trips() {
        let c = EmbryoConfig::default();
        c.validate().unwrap();
        let back = EmbryoConfig::from_toml_str(&c.to_documented_toml()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn every_documented_key_exists() {
        let table = EmbryoConfig::default().to_table();
        for k in EMBRYO_KEYS {
            assert!(
                lookup(&table, k.key).is_some(),
                "{} documented but missing",
                k.key
            );
        }
    }
}
