//! The simulator's configuration: TOML sections `[camera]`, `[optics]`, `[manipulator]`,
//! `[needle]`, `[specimen]` and `[cutting]`, with per-scene defaults.
//!
//! A user file is laid over the scene's defaults: every key is optional, an unknown key or a
//! value of the wrong type is rejected naming the key and what is allowed, and every number is
//! checked against its documented range ([`KEYS`]). `micromanip sim config` prints the defaults
//! with these docs as comments.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::specimen::clutter::ClutterParams;
use crate::specimen::tissue::TissueParams;

/// The built-in scenes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scene {
    /// 40× bright-field H&E paraffin section with a steel microneedle (dissection paper).
    Tissue,
    /// 5× view of a clean dish with a microneedle (DFTS paper's clean condition).
    Dfts,
    /// 5× view with heavy blur and debris (DFTS paper's adverse condition).
    Clutter,
    /// 40× bath with a transparent glass pipette, lowest contrast at focus (holypipette data).
    Pipette,
}

impl Scene {
    /// All scenes, for help texts.
    pub const ALL: [Scene; 4] = [Scene::Tissue, Scene::Dfts, Scene::Clutter, Scene::Pipette];

    /// The scene's name as written on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Scene::Tissue => "tissue",
            Scene::Dfts => "dfts",
            Scene::Clutter => "clutter",
            Scene::Pipette => "pipette",
        }
    }

    /// Parses a scene name.
    pub fn from_name(name: &str) -> Result<Scene, ConfigError> {
        Scene::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .ok_or_else(|| ConfigError::UnknownScene {
                name: name.to_string(),
                allowed: Scene::ALL.map(Scene::name).join(", "),
            })
    }
}

/// Camera sensor and read-out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Image width in pixels.
    pub width_px: u32,
    /// Image height in pixels.
    pub height_px: u32,
    /// Frames per second; each grab advances simulated time by 1/fps.
    pub fps: f64,
    /// Exposure time; signal grows with it.
    pub exposure_ms: f64,
    /// Sensor pixel pitch.
    pub pixel_pitch_um: f64,
    /// Bits per sample: 8 (Gray8/Rgb8) or 12 (Gray16 holding 0..=4095).
    pub bit_depth: u8,
    /// Colour (RGB) or monochrome sensor.
    pub color: bool,
    /// Photo-electrons per millisecond through clear glass at the image centre.
    pub illumination_electrons_per_ms: f64,
    /// Electrons a pixel holds before it saturates.
    pub full_well_electrons: f64,
    /// Read noise, electrons RMS.
    pub read_noise_electrons: f64,
    /// Black level as a fraction of full scale.
    pub black_level_fraction: f64,
    /// Illumination fall-off at the image corners (0 = none, 0.3 = corners 30 % darker).
    pub vignetting: f64,
}

/// Objective and relay optics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpticsConfig {
    /// Objective magnification.
    pub magnification: f64,
    /// Camera adapter (relay) magnification; µm per pixel = pitch / (magnification × adapter).
    pub camera_adapter: f64,
    /// Objective numerical aperture; sets the defocus blur and the depth of field.
    pub numerical_aperture: f64,
    /// Illumination wavelength.
    pub wavelength_um: f64,
    /// Effective defocus blur relative to a fully filled aperture (condenser aperture < 1).
    pub defocus_blur_factor: f64,
    /// Condenser numerical aperture: sets how fast the refraction halos of transparent
    /// objects (glass pipettes) spread with defocus; a narrow condenser keeps them sharp.
    pub condenser_na: f64,
    /// Height of the focal plane above the slide at the start.
    pub focal_plane_z_um: f64,
    /// Extra blur of the whole image (dirty optics, DFTS adverse case), Gaussian sigma.
    pub extra_blur_px: f64,
    /// Lowest and highest focus positions the focus drive can reach.
    pub focus_range_um: [f64; 2],
}

/// The micromanipulator and its unknown mounting against the camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManipulatorConfig {
    /// Smallest step (motor resolution).
    pub resolution_um: f64,
    /// Top path speed.
    pub max_speed_um_per_s: f64,
    /// Acceleration and deceleration limit.
    pub max_acceleration_um_per_s2: f64,
    /// Backlash (dead band) per axis on reversal.
    pub backlash_um: f64,
    /// Random jitter of the tool position (vibration), standard deviation per axis.
    pub position_noise_um: f64,
    /// Delay between a command and the start of its motion.
    pub latency_ms: f64,
    /// Travel of each axis, from 0 to this.
    pub travel_um: f64,
    /// Rotation of the robot's x-y axes against the camera is drawn from ± this.
    pub rotation_max_deg: f64,
    /// Tilt of the robot's axes out of the focal plane is drawn from 0 to this.
    pub tilt_max_deg: f64,
    /// Each axis's scale error (step calibration) is drawn from ± this fraction.
    pub scale_error_max: f64,
    /// Where the tip starts in the view, as fractions of width and height.
    pub start_in_view: [f64; 2],
    /// Start height of the tip above the focal plane (0 = in focus).
    pub start_focus_offset_um: f64,
}

/// Kinds of tool.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NeedleKind {
    /// An opaque steel or tungsten microneedle: a dark silhouette.
    Steel,
    /// A transparent glass pipette: a phase object, faint at focus, haloed when defocused.
    Glass,
}

/// The tool held by the manipulator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeedleConfig {
    /// Steel (opaque) or glass (phase object).
    pub kind: NeedleKind,
    /// Radius of the tip.
    pub tip_radius_um: f64,
    /// Half-angle of the taper of the cone.
    pub taper_half_angle_deg: f64,
    /// Angle between the needle and the slide (30–45° on dissection rigs).
    pub elevation_deg: f64,
    /// Direction, in the image, from the tip towards the shank (0 = +x, 90 = +y, i.e. down).
    pub azimuth_deg: f64,
    /// Fraction of light a steel needle blocks.
    pub opacity: f64,
    /// Glass: inner radius as a fraction of the outer radius (wall thickness).
    pub glass_inner_fraction: f64,
    /// Glass: light absorbed through the thickest glass.
    pub glass_absorption: f64,
    /// Glass: refractive-index difference between glass and medium (phase contrast, TIE).
    pub glass_index_contrast: f64,
}

/// Kinds of specimen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SpecimenKind {
    /// An H&E paraffin tissue section with cells.
    Tissue,
    /// A dish with debris, fibres, bubbles and loose cells.
    Clutter,
    /// Clear medium.
    Blank,
}

/// What lies on the slide.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpecimenConfig {
    /// Which specimen.
    pub kind: SpecimenKind,
    /// Thickness of the section (its top surface is at this height above the slide).
    pub thickness_um: f64,
    /// Transmittance of clear regions (paraffin, medium).
    pub clear_transmittance: f64,
    /// Parameters of the tissue generator.
    pub tissue: TissueParams,
    /// Parameters of the clutter generator.
    pub clutter: ClutterParams,
}

/// The cutting model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CuttingConfig {
    /// Narrowest groove the tip leaves.
    pub min_groove_width_um: f64,
    /// A groove this far inside a cell's mask counts as damage (grazing the rim does not).
    pub damage_tolerance_um: f64,
}

/// The whole simulator configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Camera.
    pub camera: CameraConfig,
    /// Optics.
    pub optics: OpticsConfig,
    /// Manipulator.
    pub manipulator: ManipulatorConfig,
    /// Tool.
    pub needle: NeedleConfig,
    /// Specimen.
    pub specimen: SpecimenConfig,
    /// Cutting.
    pub cutting: CuttingConfig,
}

/// The thickness range of a tissue section, µm: what a rotary microtome cuts for H&E (3–10 µm).
/// The dish scenes have no section (thickness 0), hence the wider range of the key itself.
pub const TISSUE_THICKNESS_UM: (f64, f64) = (3.0, 10.0);

/// Documentation and allowed range of one numeric (or choice) key.
#[derive(Clone, Copy, Debug)]
pub struct KeyDoc {
    /// Dotted key, e.g. `camera.fps`.
    pub key: &'static str,
    /// Smallest allowed value (numbers; for arrays, each element).
    pub min: f64,
    /// Largest allowed value.
    pub max: f64,
    /// What it means.
    pub doc: &'static str,
}

const fn key(key: &'static str, min: f64, max: f64, doc: &'static str) -> KeyDoc {
    KeyDoc { key, min, max, doc }
}

/// Every top-level key with its range and meaning; the single source for validation and for
/// the comments printed by `micromanip sim config`.
pub const KEYS: &[KeyDoc] = &[
    key("camera.width_px", 16.0, 8192.0, "image width in pixels"),
    key("camera.height_px", 16.0, 8192.0, "image height in pixels"),
    key(
        "camera.fps",
        1.0,
        10000.0,
        "frames per second; each grab advances simulated time by 1/fps",
    ),
    key(
        "camera.exposure_ms",
        0.01,
        1000.0,
        "exposure time, ms; signal grows with it (must fit in 1/fps)",
    ),
    key("camera.pixel_pitch_um", 0.5, 50.0, "sensor pixel pitch, µm"),
    key(
        "camera.bit_depth",
        8.0,
        12.0,
        "8 (Gray8/Rgb8) or 12 (Gray16 holding 0..=4095; monochrome only)",
    ),
    key(
        "camera.color",
        f64::NAN,
        f64::NAN,
        "true: RGB sensor; false: monochrome",
    ),
    key(
        "camera.illumination_electrons_per_ms",
        1.0,
        1e7,
        "photo-electrons per ms through clear glass at the centre",
    ),
    key(
        "camera.full_well_electrons",
        100.0,
        1e7,
        "electrons at saturation",
    ),
    key(
        "camera.read_noise_electrons",
        0.0,
        1000.0,
        "read noise, electrons RMS",
    ),
    key(
        "camera.black_level_fraction",
        0.0,
        0.5,
        "black level as a fraction of full scale",
    ),
    key(
        "camera.vignetting",
        0.0,
        0.9,
        "illumination fall-off at the corners (0.3 = 30 % darker)",
    ),
    key("optics.magnification", 1.0, 150.0, "objective magnification"),
    key(
        "optics.camera_adapter",
        0.1,
        5.0,
        "relay magnification; µm/px = pitch / (magnification × adapter)",
    ),
    key(
        "optics.numerical_aperture",
        0.02,
        1.45,
        "objective NA; sets defocus blur and depth of field",
    ),
    key("optics.wavelength_um", 0.3, 1.2, "illumination wavelength, µm"),
    key(
        "optics.defocus_blur_factor",
        0.05,
        2.0,
        "defocus blur relative to a filled aperture (condenser < 1)",
    ),
    key(
        "optics.condenser_na",
        0.01,
        1.4,
        "condenser NA; how fast halos of transparent objects spread with defocus",
    ),
    key(
        "optics.focal_plane_z_um",
        -5000.0,
        5000.0,
        "focal plane height above the slide at the start, µm",
    ),
    key(
        "optics.extra_blur_px",
        0.0,
        20.0,
        "extra Gaussian blur of the whole image (dirty optics), px",
    ),
    key(
        "optics.focus_range_um",
        -20000.0,
        20000.0,
        "[min, max] reachable focal plane heights, µm",
    ),
    key(
        "manipulator.resolution_um",
        0.001,
        10.0,
        "smallest motor step, µm",
    ),
    key("manipulator.max_speed_um_per_s", 0.1, 1e5, "top path speed, µm/s"),
    key(
        "manipulator.max_acceleration_um_per_s2",
        1.0,
        1e7,
        "acceleration limit, µm/s²",
    ),
    key(
        "manipulator.backlash_um",
        0.0,
        50.0,
        "dead band on reversal, per axis, µm",
    ),
    key(
        "manipulator.position_noise_um",
        0.0,
        10.0,
        "vibration of the tool, standard deviation per axis, µm",
    ),
    key(
        "manipulator.latency_ms",
        0.0,
        1000.0,
        "delay from command to motion, ms",
    ),
    key(
        "manipulator.travel_um",
        100.0,
        1e6,
        "travel of each axis (0 to this), µm",
    ),
    key(
        "manipulator.rotation_max_deg",
        0.0,
        180.0,
        "robot x-y rotation against the camera drawn from ± this, degrees",
    ),
    key(
        "manipulator.tilt_max_deg",
        0.0,
        15.0,
        "tilt of the robot axes out of the focal plane drawn from 0 to this, degrees",
    ),
    key(
        "manipulator.scale_error_max",
        0.0,
        0.2,
        "per-axis step-scale error drawn from ± this fraction",
    ),
    key(
        "manipulator.start_in_view",
        0.0,
        1.0,
        "[x, y] start of the tip as fractions of the view",
    ),
    key(
        "manipulator.start_focus_offset_um",
        -5000.0,
        5000.0,
        "start height of the tip above the focal plane, µm",
    ),
    key(
        "needle.kind",
        f64::NAN,
        f64::NAN,
        "\"steel\" (opaque silhouette) or \"glass\" (phase object)",
    ),
    key("needle.tip_radius_um", 0.01, 50.0, "tip radius, µm"),
    key(
        "needle.taper_half_angle_deg",
        0.1,
        30.0,
        "half-angle of the taper, degrees",
    ),
    key(
        "needle.elevation_deg",
        5.0,
        85.0,
        "angle between needle and slide, degrees (30–45 on dissection rigs)",
    ),
    key(
        "needle.azimuth_deg",
        -360.0,
        360.0,
        "image direction from tip to shank, degrees (0 = +x, 90 = down)",
    ),
    key(
        "needle.opacity",
        0.0,
        1.0,
        "fraction of light a steel needle blocks",
    ),
    key(
        "needle.glass_inner_fraction",
        0.0,
        0.95,
        "glass: inner radius / outer radius",
    ),
    key(
        "needle.glass_absorption",
        0.0,
        1.0,
        "glass: light absorbed through the thickest glass",
    ),
    key(
        "needle.glass_index_contrast",
        0.0,
        1.0,
        "glass: refractive-index step glass/medium; defocus contrast by transport of intensity",
    ),
    key(
        "specimen.kind",
        f64::NAN,
        f64::NAN,
        "\"tissue\", \"clutter\" or \"blank\"",
    ),
    key(
        "specimen.thickness_um",
        0.0,
        100.0,
        "section thickness, µm (a tissue section: 3 to 10); the tip cuts below its top; stain ODs scale with it",
    ),
    key(
        "specimen.clear_transmittance",
        0.05,
        1.0,
        "transmittance of clear paraffin or medium",
    ),
    key(
        "cutting.min_groove_width_um",
        0.05,
        100.0,
        "narrowest groove the tip leaves, µm",
    ),
    key(
        "cutting.damage_tolerance_um",
        0.0,
        20.0,
        "a groove deeper than this inside a cell's mask damages it, µm",
    ),
];

/// A configuration error, naming the key, the value and what is allowed; file errors name the
/// path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A number outside its range.
    #[error("{key} = {value} is out of range: allowed {min} to {max} ({doc})")]
    OutOfRange {
        /// Dotted key.
        key: String,
        /// The value given.
        value: String,
        /// Smallest allowed.
        min: f64,
        /// Largest allowed.
        max: f64,
        /// What the key means.
        doc: &'static str,
    },
    /// A value that is in range on its own but not with the others (or not one of the choices).
    #[error("{key} = {value} is not allowed: {reason}")]
    Invalid {
        /// Dotted key.
        key: String,
        /// The value given.
        value: String,
        /// Why not.
        reason: String,
    },
    /// A key the simulator does not know.
    #[error("unknown key {key}; keys allowed in [{section}]: {allowed}")]
    UnknownKey {
        /// Dotted key.
        key: String,
        /// Its section.
        section: String,
        /// The keys that exist there.
        allowed: String,
    },
    /// A value of the wrong TOML type.
    #[error("{key} = {value} has the wrong type: expected {expected}")]
    WrongType {
        /// Dotted key.
        key: String,
        /// The value given.
        value: String,
        /// The expected type.
        expected: String,
    },
    /// Not a scene name.
    #[error("unknown scene {name:?}; scenes: {allowed}")]
    UnknownScene {
        /// The name given.
        name: String,
        /// Known names.
        allowed: String,
    },
    /// The file is not valid TOML.
    #[error("invalid TOML: {message}: {path}")]
    Syntax {
        /// Parser message (with line and column).
        message: String,
        /// The file.
        path: PathBuf,
    },
    /// The file cannot be read.
    #[error("cannot read config: {message}: {path}")]
    Io {
        /// What failed.
        message: String,
        /// The file.
        path: PathBuf,
    },
    /// An error inside a file, with the file named (the error is part of the message, not a
    /// separate cause, so a report chain prints it once).
    #[error("{error}: {path}")]
    InFile {
        /// The error.
        error: Box<ConfigError>,
        /// The file.
        path: PathBuf,
    },
}

impl SimConfig {
    /// The defaults of a scene.
    pub fn for_scene(scene: Scene) -> SimConfig {
        let tissue_like = SimConfig {
            camera: CameraConfig {
                width_px: 1280,
                height_px: 1024,
                fps: 60.0,
                exposure_ms: 4.0,
                pixel_pitch_um: 6.5,
                bit_depth: 8,
                color: true,
                illumination_electrons_per_ms: 1800.0,
                full_well_electrons: 10_000.0,
                read_noise_electrons: 6.0,
                black_level_fraction: 0.02,
                vignetting: 0.25,
            },
            optics: OpticsConfig {
                magnification: 40.0,
                camera_adapter: 0.8,
                numerical_aperture: 0.65,
                wavelength_um: 0.55,
                defocus_blur_factor: 0.6,
                condenser_na: 0.1,
                focal_plane_z_um: 2.5,
                extra_blur_px: 0.0,
                focus_range_um: [-2000.0, 2000.0],
            },
            manipulator: ManipulatorConfig {
                resolution_um: 0.05,
                max_speed_um_per_s: 2000.0,
                max_acceleration_um_per_s2: 20_000.0,
                backlash_um: 0.3,
                position_noise_um: 0.02,
                latency_ms: 8.0,
                travel_um: 25_000.0,
                rotation_max_deg: 180.0,
                tilt_max_deg: 2.0,
                scale_error_max: 0.03,
                start_in_view: [0.5, 0.5],
                // Above the 5 µm section (focus is mid-section): the tool enters out of focus.
                start_focus_offset_um: 10.0,
            },
            needle: NeedleConfig {
                kind: NeedleKind::Steel,
                tip_radius_um: 0.3,
                taper_half_angle_deg: 3.0,
                elevation_deg: 35.0,
                azimuth_deg: -30.0,
                opacity: 0.97,
                glass_inner_fraction: 0.65,
                glass_absorption: 0.04,
                glass_index_contrast: 0.06,
            },
            specimen: SpecimenConfig {
                kind: SpecimenKind::Tissue,
                thickness_um: 5.0,
                clear_transmittance: 0.93,
                tissue: TissueParams::default(),
                clutter: ClutterParams::default(),
            },
            cutting: CuttingConfig {
                min_groove_width_um: 1.0,
                damage_tolerance_um: 1.0,
            },
        };
        match scene {
            Scene::Tissue => tissue_like,
            Scene::Dfts | Scene::Clutter => {
                let mut c = tissue_like;
                // DFTS rig: 5x/0.12 objective, Dino-Eye camera at 30 fps, Standa stage with
                // 1.25 µm full steps; 5 µm / (5 × 0.286) ≈ 3.5 µm per pixel.
                c.camera.color = false;
                c.camera.fps = 30.0;
                c.camera.exposure_ms = 8.0;
                c.camera.pixel_pitch_um = 5.0;
                c.camera.illumination_electrons_per_ms = 900.0;
                c.optics.magnification = 5.0;
                c.optics.camera_adapter = 0.286;
                c.optics.numerical_aperture = 0.12;
                c.optics.focal_plane_z_um = 0.0;
                c.manipulator.resolution_um = 1.25;
                c.manipulator.max_speed_um_per_s = 1000.0;
                c.manipulator.backlash_um = 2.0;
                c.manipulator.position_noise_um = 0.3;
                c.manipulator.latency_ms = 20.0;
                c.needle.tip_radius_um = 2.0;
                c.needle.taper_half_angle_deg = 4.0;
                c.needle.elevation_deg = 40.0;
                c.specimen.kind = SpecimenKind::Clutter;
                c.specimen.thickness_um = 0.0;
                c.manipulator.start_focus_offset_um = 0.0;
                if scene == Scene::Dfts {
                    c.specimen.clutter = ClutterParams::clean();
                } else {
                    c.optics.extra_blur_px = 2.5;
                    c.camera.read_noise_electrons = 12.0;
                }
                c
            }
            Scene::Pipette => {
                let mut c = tissue_like;
                // holypipette-like: 40x, ~0.19 µm/px, monochrome 8-bit, glass pipette in a bath.
                c.camera.color = false;
                c.camera.pixel_pitch_um = 6.0;
                c.optics.focal_plane_z_um = 50.0;
                c.needle.kind = NeedleKind::Glass;
                c.needle.tip_radius_um = 0.8;
                c.needle.taper_half_angle_deg = 5.0;
                c.needle.elevation_deg = 15.0;
                c.needle.azimuth_deg = 0.0;
                // A bath with a faintly uneven background, as in the holypipette frames.
                c.specimen.kind = SpecimenKind::Clutter;
                c.specimen.clutter = ClutterParams::clean();
                c.specimen.thickness_um = 0.0;
                c.manipulator.start_focus_offset_um = 0.0;
                c
            }
        }
    }

    /// Micrometres per pixel on the specimen.
    pub fn um_per_px(&self) -> f64 {
        self.camera.pixel_pitch_um / (self.optics.magnification * self.optics.camera_adapter)
    }

    /// Depth of field of the objective from the rig's specification, µm (Shillaber:
    /// λ/NA² + pixel pitch/(M·adapter·NA)); what a user computes from the microscope's data.
    pub fn depth_of_field_um(&self) -> f64 {
        let na = self.optics.numerical_aperture;
        self.optics.wavelength_um / (na * na)
            + self.camera.pixel_pitch_um / (self.optics.magnification * self.optics.camera_adapter * na)
    }

    /// Reads a TOML file laid over the scene's defaults.
    pub fn load(scene: Scene, path: &Path) -> Result<SimConfig, ConfigError> {
        read_config_file(path, |text| Self::from_toml_str(scene, text))
    }

    /// Parses TOML text laid over the scene's defaults, then validates.
    pub fn from_toml_str(scene: Scene, text: &str) -> Result<SimConfig, ConfigError> {
        let config: SimConfig = overlay_toml(Self::for_scene(scene).to_table(), text)?;
        config.validate()?;
        Ok(config)
    }

    fn to_table(&self) -> toml::Table {
        match toml::Value::try_from(self) {
            Ok(toml::Value::Table(t)) => t,
            // Serialising plain structs of numbers, bools and enums cannot fail.
            other => unreachable!("config serialises to a table, got {other:?}"),
        }
    }

    /// The configuration as TOML, each key followed by its meaning and range as a comment.
    pub fn to_documented_toml(&self) -> String {
        let table = self.to_table();
        let mut out = String::new();
        write_documented(&mut out, &table, "");
        out
    }

    /// Checks every range and every cross-key rule.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_ranges(&self.to_table(), KEYS)?;
        let invalid = |key: &str, value: String, reason: &str| ConfigError::Invalid {
            key: key.to_string(),
            value,
            reason: reason.to_string(),
        };
        let c = &self.camera;
        if c.bit_depth != 8 && c.bit_depth != 12 {
            return Err(invalid(
                "camera.bit_depth",
                c.bit_depth.to_string(),
                "must be 8 or 12",
            ));
        }
        if c.color && c.bit_depth != 8 {
            return Err(invalid(
                "camera.bit_depth",
                c.bit_depth.to_string(),
                "a colour camera delivers 8-bit RGB only",
            ));
        }
        if c.exposure_ms > 1000.0 / c.fps {
            return Err(invalid(
                "camera.exposure_ms",
                c.exposure_ms.to_string(),
                &format!("longer than the frame interval 1/fps = {:.3} ms", 1000.0 / c.fps),
            ));
        }
        let [lo, hi] = self.optics.focus_range_um;
        if lo >= hi {
            return Err(invalid(
                "optics.focus_range_um",
                format!("[{lo}, {hi}]"),
                "min must be below max",
            ));
        }
        if !(lo..=hi).contains(&self.optics.focal_plane_z_um) {
            return Err(invalid(
                "optics.focal_plane_z_um",
                self.optics.focal_plane_z_um.to_string(),
                &format!("outside optics.focus_range_um [{lo}, {hi}]"),
            ));
        }
        let thickness = self.specimen.thickness_um;
        if self.specimen.kind == SpecimenKind::Tissue
            && !(TISSUE_THICKNESS_UM.0..=TISSUE_THICKNESS_UM.1).contains(&thickness)
        {
            return Err(ConfigError::OutOfRange {
                key: "specimen.thickness_um".into(),
                value: thickness.to_string(),
                min: TISSUE_THICKNESS_UM.0,
                max: TISSUE_THICKNESS_UM.1,
                doc: "thickness of a paraffin tissue section, µm (specimen.kind = \"tissue\")",
            });
        }
        let sections: [(&str, Result<(), crate::specimen::ParamError>); 2] = [
            ("specimen.tissue", self.specimen.tissue.validate()),
            ("specimen.clutter", self.specimen.clutter.validate()),
        ];
        for (section, result) in sections {
            if let Err(e) = result {
                return Err(ConfigError::Invalid {
                    key: format!("{section}.{}", e.key),
                    value: e.value,
                    reason: format!("allowed {}", e.allowed),
                });
            }
        }
        Ok(())
    }
}

/// A TOML number (integer or float) as f64.
pub(crate) fn as_f64(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// The value at a dotted key (`camera.width_px`).
pub(crate) fn lookup<'a>(table: &'a toml::Table, dotted: &str) -> Option<&'a toml::Value> {
    let mut parts = dotted.split('.');
    let mut value = table.get(parts.next()?)?;
    for part in parts {
        value = value.as_table()?.get(part)?;
    }
    Some(value)
}

fn type_name(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "true or false",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table",
    }
}

/// Lays `user` over `base`, refusing keys `base` lacks and values of another type.
/// Lays `user` over `base`, refusing keys `base` lacks and values of another type, so errors
/// carry the dotted key (serde's own messages name only the last part).
/// Every numeric key of `keys` in `table` (each element of an array) within its range; keys
/// whose `min` is NaN are not numbers and are skipped. The error names the first key out.
pub(crate) fn check_ranges(table: &toml::Table, keys: &[KeyDoc]) -> Result<(), ConfigError> {
    for doc in keys {
        if doc.min.is_nan() {
            continue;
        }
        let Some(value) = lookup(table, doc.key) else {
            continue;
        };
        let numbers: Vec<f64> = match value {
            toml::Value::Array(items) => items.iter().filter_map(as_f64).collect(),
            other => as_f64(other).into_iter().collect(),
        };
        if numbers
            .iter()
            .any(|x| !(x.is_finite() && *x >= doc.min && *x <= doc.max))
        {
            return Err(ConfigError::OutOfRange {
                key: doc.key.to_string(),
                value: value.to_string(),
                min: doc.min,
                max: doc.max,
                doc: doc.doc,
            });
        }
    }
    Ok(())
}

/// Reads the TOML file at `path` and parses it with `parse`; errors name the file.
pub(crate) fn read_config_file<T>(
    path: &Path,
    parse: impl FnOnce(&str) -> Result<T, ConfigError>,
) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
        message: e.to_string(),
        path: path.to_path_buf(),
    })?;
    parse(&text).map_err(|e| match e {
        ConfigError::Syntax { message, .. } => ConfigError::Syntax {
            message,
            path: path.to_path_buf(),
        },
        other => ConfigError::InFile {
            error: Box::new(other),
            path: path.to_path_buf(),
        },
    })
}

/// `text` (TOML) laid over `defaults` with every key and type checked ([`merge_checked`]),
/// deserialised; not yet validated.
pub(crate) fn overlay_toml<T: serde::de::DeserializeOwned>(
    mut defaults: toml::Table,
    text: &str,
) -> Result<T, ConfigError> {
    let user: toml::Table = text.parse().map_err(|e: toml::de::Error| ConfigError::Syntax {
        message: e.to_string(),
        path: PathBuf::new(),
    })?;
    merge_checked(&mut defaults, &user, "")?;
    toml::Value::Table(defaults)
        .try_into()
        .map_err(|e: toml::de::Error| ConfigError::Invalid {
            key: "(file)".into(),
            value: String::new(),
            reason: e.to_string(),
        })
}

pub(crate) fn merge_checked(
    base: &mut toml::Table,
    user: &toml::Table,
    prefix: &str,
) -> Result<(), ConfigError> {
    for (name, value) in user {
        let dotted = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}.{name}")
        };
        let Some(expected) = base.get(name).map(|v| type_name(v).to_string()) else {
            let mut allowed: Vec<&str> = base.keys().map(String::as_str).collect();
            allowed.sort_unstable();
            return Err(ConfigError::UnknownKey {
                key: dotted,
                section: if prefix.is_empty() {
                    "top level".into()
                } else {
                    prefix.to_string()
                },
                allowed: allowed.join(", "),
            });
        };
        let wrong_type = || ConfigError::WrongType {
            key: dotted.clone(),
            value: value.to_string(),
            expected: expected.clone(),
        };
        let Some(slot) = base.get_mut(name) else { continue };
        match (&mut *slot, value) {
            (toml::Value::Table(inner), toml::Value::Table(user_inner)) => {
                merge_checked(inner, user_inner, &dotted)?
            }
            (toml::Value::Float(f), toml::Value::Integer(i)) => *f = *i as f64,
            (toml::Value::Array(items), toml::Value::Array(user_items)) => {
                if items.len() != user_items.len() || user_items.iter().any(|v| as_f64(v).is_none()) {
                    return Err(ConfigError::WrongType {
                        key: dotted.clone(),
                        value: value.to_string(),
                        expected: format!("an array of {} numbers", items.len()),
                    });
                }
                *items = user_items
                    .iter()
                    .filter_map(as_f64)
                    .map(toml::Value::Float)
                    .collect();
            }
            (slot_value, user_value)
                if std::mem::discriminant(slot_value) == std::mem::discriminant(user_value) =>
            {
                *slot_value = user_value.clone();
            }
            _ => return Err(wrong_type()),
        }
    }
    Ok(())
}

fn write_documented(out: &mut String, table: &toml::Table, prefix: &str) {
    use std::fmt::Write;
    let (scalars, tables): (Vec<_>, Vec<_>) = table.iter().partition(|(_, v)| !v.is_table());
    for (name, value) in scalars {
        let dotted = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}.{name}")
        };
        let tissue_key = |k: &&KeyDoc| dotted.strip_prefix("specimen.tissue.") == Some(k.key);
        let doc = KEYS
            .iter()
            .find(|k| k.key == dotted)
            .or_else(|| TissueParams::KEYS.iter().find(tissue_key));
        let comment = doc.map(|k| {
            if k.min.is_nan() {
                k.doc.to_string()
            } else {
                format!("{} [{} to {}]", k.doc, k.min, k.max)
            }
        });
        match comment {
            Some(c) => {
                let _ = writeln!(out, "{name} = {value}  # {c}");
            }
            None => {
                let _ = writeln!(out, "{name} = {value}");
            }
        }
    }
    for (name, value) in tables {
        let dotted = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}.{name}")
        };
        if let toml::Value::Table(inner) = value {
            let _ = writeln!(out, "\n[{dotted}]");
            write_documented(out, inner, &dotted);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scene_default_is_valid_and_round_trips() {
        for scene in Scene::ALL {
            let c = SimConfig::for_scene(scene);
            c.validate().unwrap_or_else(|e| panic!("{}: {e}", scene.name()));
            let text = c.to_documented_toml();
            let back = SimConfig::from_toml_str(scene, &text).unwrap();
            assert_eq!(back, c, "{}", scene.name());
        }
    }

    #[test]
    fn default_scales_match_the_papers() {
        let tissue = SimConfig::for_scene(Scene::Tissue).um_per_px();
        let dfts = SimConfig::for_scene(Scene::Dfts).um_per_px();
        assert!((tissue - 0.2).abs() < 0.01, "{tissue}");
        assert!((dfts - 3.5).abs() < 0.05, "{dfts}");
    }

    #[test]
    fn negative_fps_names_key_value_and_range() {
        let e = SimConfig::from_toml_str(Scene::Tissue, "[camera]\nfps = -5").unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, ConfigError::OutOfRange { .. }), "{msg}");
        assert!(
            msg.contains("camera.fps") && msg.contains("-5") && msg.contains("1 to 10000"),
            "{msg}"
        );
    }

    #[test]
    fn unknown_key_is_named_with_the_allowed_ones() {
        let e = SimConfig::from_toml_str(Scene::Tissue, "[camera]\nfsp = 30").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("unknown key camera.fsp") && msg.contains("fps"),
            "{msg}"
        );
        let e = SimConfig::from_toml_str(Scene::Tissue, "[lens]\nzoom = 2").unwrap_err();
        assert!(e.to_string().contains("unknown key lens"), "{e}");
    }

    #[test]
    fn wrong_types_and_bad_choices_are_named() {
        let e = SimConfig::from_toml_str(Scene::Tissue, "[camera]\nfps = \"fast\"").unwrap_err();
        assert!(
            e.to_string().contains("camera.fps = \"fast\" has the wrong type"),
            "{e}"
        );
        let e = SimConfig::from_toml_str(Scene::Tissue, "[needle]\nkind = \"wood\"").unwrap_err();
        assert!(e.to_string().contains("wood"), "{e}");
        let e = SimConfig::from_toml_str(Scene::Tissue, "[manipulator]\nstart_in_view = [0.5]").unwrap_err();
        assert!(e.to_string().contains("an array of 2 numbers"), "{e}");
    }

    #[test]
    fn cross_key_rules() {
        let e = SimConfig::from_toml_str(Scene::Tissue, "[camera]\nbit_depth = 12").unwrap_err();
        assert!(e.to_string().contains("colour camera"), "{e}");
        let ok = SimConfig::from_toml_str(Scene::Dfts, "[camera]\nbit_depth = 12").unwrap();
        assert_eq!(ok.camera.bit_depth, 12);
        let e = SimConfig::from_toml_str(Scene::Tissue, "[camera]\nexposure_ms = 40").unwrap_err();
        assert!(e.to_string().contains("frame interval"), "{e}");
        let e = SimConfig::from_toml_str(Scene::Tissue, "[camera]\nfps = 30\n").map(|c| c.camera.fps);
        assert_eq!(e, Ok(30.0));
    }

    #[test]
    fn integers_are_accepted_for_floats_and_syntax_errors_reported() {
        let c = SimConfig::from_toml_str(Scene::Tissue, "[optics]\nmagnification = 20").unwrap();
        assert_eq!(c.optics.magnification, 20.0);
        let e = SimConfig::from_toml_str(Scene::Tissue, "[optics\nmagnification = 20").unwrap_err();
        assert!(matches!(e, ConfigError::Syntax { .. }));
    }

    #[test]
    fn every_documented_key_exists() {
        let table = SimConfig::for_scene(Scene::Tissue).to_table();
        for k in KEYS {
            assert!(
                lookup(&table, k.key).is_some(),
                "{} documented but missing",
                k.key
            );
        }
    }

    #[test]
    fn a_tissue_section_is_3_to_10_um_thick_and_the_dish_scenes_have_none() {
        for thickness in ["2.5", "10.5", "0"] {
            let text = format!("[specimen]\nthickness_um = {thickness}");
            let e = SimConfig::from_toml_str(Scene::Tissue, &text).unwrap_err();
            assert!(
                matches!(&e, ConfigError::OutOfRange { key, min, max, .. }
                    if key == "specimen.thickness_um" && *min == 3.0 && *max == 10.0),
                "{e}"
            );
        }
        for thickness in ["3", "10"] {
            let text = format!("[specimen]\nthickness_um = {thickness}");
            assert!(SimConfig::from_toml_str(Scene::Tissue, &text).is_ok());
        }
        assert_eq!(SimConfig::for_scene(Scene::Dfts).specimen.thickness_um, 0.0);
        let e = SimConfig::from_toml_str(Scene::Dfts, "[specimen]\nkind = \"tissue\"").unwrap_err();
        assert!(e.to_string().contains("specimen.thickness_um"), "{e}");
    }

    #[test]
    fn variety_keys_are_named_when_out_of_range_and_documented() {
        for (text, key) in [
            ("stain_strength = 2.0", "specimen.tissue.stain_strength"),
            ("stain_hue = 1.2", "specimen.tissue.stain_hue"),
            ("fold_count = 7", "specimen.tissue.fold_count"),
            ("spindle_aspect_min = 8.0", "specimen.tissue.spindle_aspect_min"),
        ] {
            let e =
                SimConfig::from_toml_str(Scene::Tissue, &format!("[specimen.tissue]\n{text}")).unwrap_err();
            assert!(e.to_string().starts_with(key), "{text}: {e}");
        }
        let e = SimConfig::from_toml_str(Scene::Tissue, "[specimen.tissue]\narchitecture = \"bone\"")
            .unwrap_err();
        assert!(
            e.to_string().contains("bone") && e.to_string().contains("stroma"),
            "{e}"
        );
        let c =
            SimConfig::from_toml_str(Scene::Tissue, "[specimen.tissue]\narchitecture = \"loose\"").unwrap();
        assert_eq!(
            c.specimen.tissue.architecture,
            crate::specimen::tissue::Architecture::Loose
        );
        let listing = SimConfig::for_scene(Scene::Tissue).to_documented_toml();
        for line in [
            "architecture = \"epithelium\"  # \"epithelium\"",
            "stain_strength = 1.0  # factor on both stains' ODs (under/over-staining) [0.5 to 1.5]",
            "fold_count = 0  # folds",
            "cell_diameter_min_um = 20.0  # smallest equivalent cell diameter, µm [5 to 200]",
        ] {
            assert!(listing.contains(line), "missing {line:?} in\n{listing}");
        }
    }

    #[test]
    fn file_errors_name_the_path() {
        let e = SimConfig::load(Scene::Tissue, Path::new("/nonexistent/sim.toml")).unwrap_err();
        assert!(e.to_string().ends_with("/nonexistent/sim.toml"), "{e}");
    }
}
