//! The rig file (`rig.toml`): which device plays each role, where it is, and the limits
//! micromanip keeps to on this rig.
//!
//! Every section is a flat table with a `kind` chosen from a closed list; keys that do not
//! belong to the kind are refused, as are unknown keys and values out of range, each error
//! naming the key and the file. Paths are relative to the rig file's folder.
//!
//! ```toml
//! name = "patch rig 2"
//! pixel_size_um = 0.203          # on the specimen: camera pixel pitch / magnification
//! tool = "steel"                 # steel | glass
//! tool_elevation_deg = 30        # the needle holder's angle to the slide
//! calibration = "calib.toml"     # from `micromanip calibrate`
//!
//! [camera]
//! kind = "genicam"               # sim | replay | folder | genicam
//! address = "192.168.10.20"      # GigE Vision: the camera's address; USB3 Vision: its id
//! pixel_format = "Mono8"         # Mono8 | Mono12 | Mono16 | BayerRG8 | BayerGR8 | BayerGB8 | BayerBG8
//! exposure_us = 5000
//!
//! [manipulator]
//! kind = "sensapex"              # sim | sensapex | scientifica | sutter | none
//! address = "169.254.55.1"       # the unit's own address (never a broadcast); port 55555
//! dev_id = 1
//!
//! [focus]
//! kind = "none"                  # sim | none
//!
//! [limits]                       # stricter than the device's own travel and speed
//! min_um = [9000, 9000, 9000]
//! max_um = [11000, 11000, 10500]
//! max_speed_um_per_s = 500
//! ```

use std::fmt::Display;
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::Deserialize;

/// The Sensapex port (55555 + group 0).
pub const SENSAPEX_PORT: u16 = 55_555;

/// A parsed and checked rig file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigFile {
    /// A name for reports.
    pub name: Option<String>,
    /// Micrometres per pixel on the specimen (required unless the camera is the simulator's).
    pub pixel_size_um: Option<f64>,
    /// The tool the manipulator holds (default steel).
    pub tool: Option<ToolName>,
    /// The tool's angle to the slide, degrees.
    pub tool_elevation_deg: Option<f64>,
    /// The objective's depth of field, µm.
    pub depth_of_field_um: Option<f64>,
    /// Total magnification (objective × camera adapter), recorded in calibration files.
    pub magnification: Option<f64>,
    /// The camera↔robot calibration to use (`micromanip calibrate`'s `calib.toml`).
    pub calibration: Option<PathBuf>,
    /// The camera.
    pub camera: CameraSection,
    /// The manipulator holding the tool.
    pub manipulator: ManipulatorSection,
    /// The focus drive (none when absent).
    pub focus: Option<FocusSection>,
    /// The soft workspace box and speed limit (the device's own when absent).
    pub limits: Option<LimitsSection>,
}

/// `tool`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ToolName {
    /// An opaque needle.
    Steel,
    /// A glass pipette.
    Glass,
}

/// `[camera] kind`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraKind {
    /// The simulator's camera (and its world: specimen, optics, the tool where the manipulator
    /// says it is).
    Sim,
    /// A folder of recorded frames, played in name order.
    Replay,
    /// A folder another program is writing frames into, followed live.
    Folder,
    /// A GigE Vision or USB3 Vision camera through Aravis (a build with `--features genicam`).
    Genicam,
}

/// `[camera]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    /// Which camera.
    pub kind: CameraKind,
    /// sim: the scene (tissue, dfts, clutter, pipette; default tissue).
    pub scene: Option<String>,
    /// sim: the seed (default 7).
    pub seed: Option<u64>,
    /// sim: a simulator config over the scene's defaults.
    pub config: Option<PathBuf>,
    /// replay, folder: the folder.
    pub path: Option<PathBuf>,
    /// replay, folder, genicam: frames per second (replay: the timestamps' spacing; folder:
    /// the writer's rate; genicam: the acquisition frame rate to set).
    pub fps: Option<f64>,
    /// replay: start again after the last frame.
    pub looping: Option<bool>,
    /// folder: a file is complete once unchanged this long, ms (0 for rename-when-done writers).
    pub settle_ms: Option<u64>,
    /// folder, genicam: a grab fails after this long without a frame, s.
    pub timeout_s: Option<f64>,
    /// folder: play the files already there first (default true).
    pub include_existing: Option<bool>,
    /// genicam: the camera's address (GigE Vision) or its Aravis id (USB3 Vision, or a GigE
    /// camera by name); required (micromanip never runs discovery, which broadcasts).
    pub address: Option<String>,
    /// genicam: the pixel format to set (its GenICam name).
    pub pixel_format: Option<String>,
    /// genicam: exposure time, µs.
    pub exposure_us: Option<f64>,
    /// genicam: analogue gain, dB.
    pub gain_db: Option<f64>,
    /// genicam: region of interest `[x, y, width, height]`, px.
    pub roi: Option<[u32; 4]>,
}

/// `[manipulator] kind`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ManipulatorKind {
    /// The simulator's manipulator (needs the simulator's camera).
    Sim,
    /// A Sensapex uMp-3 / uMp-4 over UDP.
    Sensapex,
    /// A Scientifica LinLab v2/v3 card over serial.
    Scientifica,
    /// A Sutter MPC-200 / 325 / 385 over serial.
    Sutter,
    /// No manipulator (a camera alone).
    None,
}

impl ManipulatorKind {
    /// The name in rig files.
    pub fn name(self) -> &'static str {
        match self {
            ManipulatorKind::Sim => "sim",
            ManipulatorKind::Sensapex => "sensapex",
            ManipulatorKind::Scientifica => "scientifica",
            ManipulatorKind::Sutter => "sutter",
            ManipulatorKind::None => "none",
        }
    }
}

/// `[manipulator]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManipulatorSection {
    /// Which manipulator.
    pub kind: ManipulatorKind,
    /// sensapex, scientifica, sutter: run the device's protocol fake inside micromanip (on
    /// simulated time, its axes moving the simulator's tool) instead of talking to a device:
    /// every workflow over the real driver, without hardware. Needs `[camera] kind = "sim"`.
    pub fake: Option<bool>,
    /// sensapex: the unit's address, `ip` or `ip:port` (port 55555 by default).
    pub address: Option<String>,
    /// sensapex: the unit's device id (default 1).
    pub dev_id: Option<u16>,
    /// sensapex: 3 or 4 for units that do not answer the axis-count query.
    pub n_axes: Option<usize>,
    /// scientifica, sutter: the serial port (`/dev/ttyUSB0`).
    pub port: Option<String>,
    /// sutter: the drive, 1–4 (default 1).
    pub drive: Option<u8>,
    /// scientifica: the card generation the rig's settings were written for, 2 or 3.
    pub version: Option<u8>,
}

impl ManipulatorSection {
    /// Whether the protocol fake runs inside micromanip.
    pub fn is_fake(&self) -> bool {
        self.fake == Some(true)
    }
}

/// `[focus] kind`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FocusKind {
    /// The simulator's focus drive (needs the simulator's camera).
    Sim,
    /// No focus drive.
    None,
}

/// `[focus]`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FocusSection {
    /// Which focus drive.
    pub kind: FocusKind,
}

/// `[limits]`: the soft workspace box and speed limit, in the manipulator's own axes.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsSection {
    /// Lowest corner, µm.
    pub min_um: [f64; 3],
    /// Highest corner, µm.
    pub max_um: [f64; 3],
    /// Top path speed, µm/s.
    pub max_speed_um_per_s: f64,
}

/// A key that may only be given for some kinds.
fn only_for<T>(value: &Option<T>, key: &str, kinds: &str, path: &Path) -> Result<()> {
    if value.is_some() {
        bail!("{key} is only for {kinds}: {}", path.display());
    }
    Ok(())
}

fn in_range<T: PartialOrd + Display + Copy>(
    value: Option<T>,
    key: &str,
    min: T,
    max: T,
    path: &Path,
) -> Result<()> {
    if let Some(v) = value {
        if !(v >= min && v <= max) {
            bail!(
                "{key} = {v} is out of range: allowed {min} to {max}: {}",
                path.display()
            );
        }
    }
    Ok(())
}

fn positive(value: Option<f64>, key: &str, path: &Path) -> Result<()> {
    if let Some(v) = value {
        if !(v.is_finite() && v > 0.0) {
            bail!("{key} = {v} must be a positive number: {}", path.display());
        }
    }
    Ok(())
}

impl RigFile {
    /// Reads and checks the rig file at `path`; errors name the key and the file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the rig file {}", path.display()))?;
        Self::parse(&text, path)
    }

    /// Parses and checks rig-file text (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let mut file: RigFile = toml::from_str(text).map_err(|e| {
            anyhow::anyhow!("{}: {}", e.message(), path.display()).context(format!(
                "bad rig file{}",
                e.span()
                    .map(|s| format!(
                        " at line {}",
                        1 + text[..s.start.min(text.len())].matches('\n').count()
                    ))
                    .unwrap_or_default()
            ))
        })?;
        file.check(path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        let resolve = |p: &mut Option<PathBuf>| {
            if let Some(inner) = p {
                if inner.is_relative() {
                    *inner = base.join(&*inner);
                }
            }
        };
        resolve(&mut file.calibration);
        resolve(&mut file.camera.config);
        resolve(&mut file.camera.path);
        Ok(file)
    }

    fn check(&self, path: &Path) -> Result<()> {
        let c = &self.camera;
        let sim_camera = c.kind == CameraKind::Sim;
        positive(self.pixel_size_um, "pixel_size_um", path)?;
        in_range(self.tool_elevation_deg, "tool_elevation_deg", 0.0, 90.0, path)?;
        positive(self.depth_of_field_um, "depth_of_field_um", path)?;
        positive(self.magnification, "magnification", path)?;
        if sim_camera {
            only_for(
                &self.pixel_size_um,
                "pixel_size_um",
                "real cameras (the simulator knows its own)",
                path,
            )?;
            only_for(
                &self.tool,
                "tool",
                "real cameras (the simulator's config names its tool)",
                path,
            )?;
            only_for(
                &self.magnification,
                "magnification",
                "real cameras (the simulator knows its own)",
                path,
            )?;
        } else if self.pixel_size_um.is_none() {
            bail!(
                "pixel_size_um is required with camera.kind = {:?}: the camera pixel pitch over the total magnification, µm: {}",
                c.kind,
                path.display()
            );
        }
        if let Some(calibration) = &self.calibration {
            let full = path.parent().unwrap_or(Path::new(".")).join(calibration);
            if !full.is_file() {
                bail!(
                    "calibration = {:?}: no such file: {}",
                    calibration.display(),
                    path.display()
                );
            }
        }
        // Camera keys by kind.
        let not_sim = "camera.kind = \"sim\"";
        if !sim_camera {
            only_for(&c.scene, "camera.scene", not_sim, path)?;
            only_for(&c.seed, "camera.seed", not_sim, path)?;
            only_for(&c.config, "camera.config", not_sim, path)?;
        }
        let folders = matches!(c.kind, CameraKind::Replay | CameraKind::Folder);
        if folders {
            if c.path.is_none() {
                bail!(
                    "camera.path (the frames' folder) is required with camera.kind = {:?}: {}",
                    c.kind,
                    path.display()
                );
            }
        } else {
            only_for(
                &c.path,
                "camera.path",
                "camera.kind = \"replay\" or \"folder\"",
                path,
            )?;
        }
        if sim_camera {
            only_for(
                &c.fps,
                "camera.fps",
                "replay, folder and genicam cameras (the simulator's config sets its own)",
                path,
            )?;
        }
        in_range(c.fps, "camera.fps", 0.01, 10_000.0, path)?;
        if c.kind != CameraKind::Replay {
            only_for(&c.looping, "camera.looping", "camera.kind = \"replay\"", path)?;
        }
        if c.kind != CameraKind::Folder {
            only_for(&c.settle_ms, "camera.settle_ms", "camera.kind = \"folder\"", path)?;
            only_for(
                &c.include_existing,
                "camera.include_existing",
                "camera.kind = \"folder\"",
                path,
            )?;
        }
        in_range(c.settle_ms, "camera.settle_ms", 0, 60_000, path)?;
        if !matches!(c.kind, CameraKind::Folder | CameraKind::Genicam) {
            only_for(
                &c.timeout_s,
                "camera.timeout_s",
                "folder and genicam cameras",
                path,
            )?;
        }
        in_range(c.timeout_s, "camera.timeout_s", 0.001, 3600.0, path)?;
        if c.kind != CameraKind::Genicam {
            let genicam = "camera.kind = \"genicam\"";
            only_for(&c.address, "camera.address", genicam, path)?;
            only_for(&c.pixel_format, "camera.pixel_format", genicam, path)?;
            only_for(&c.exposure_us, "camera.exposure_us", genicam, path)?;
            only_for(&c.gain_db, "camera.gain_db", genicam, path)?;
            only_for(&c.roi, "camera.roi", genicam, path)?;
        }
        if c.kind == CameraKind::Genicam && c.address.is_none() {
            bail!(
                "camera.address is required with camera.kind = \"genicam\" (its IP address, or its Aravis id): \
                 micromanip does not run discovery, which broadcasts: {}",
                path.display()
            );
        }
        positive(c.exposure_us, "camera.exposure_us", path)?;
        in_range(c.gain_db, "camera.gain_db", 0.0, 100.0, path)?;
        if let Some([_, _, w, h]) = c.roi {
            if w == 0 || h == 0 {
                bail!(
                    "camera.roi = {:?}: width and height must be at least 1 px: {}",
                    c.roi,
                    path.display()
                );
            }
        }
        if let Some(format) = &c.pixel_format {
            if !crate::rigs::devices::GENICAM_PIXEL_FORMATS.contains(&format.as_str()) {
                bail!(
                    "camera.pixel_format = {format:?} is not one micromanip reads; choose one of {}: {}",
                    crate::rigs::devices::GENICAM_PIXEL_FORMATS.join(", "),
                    path.display()
                );
            }
        }
        // Manipulator keys by kind.
        let m = &self.manipulator;
        let kind = m.kind;
        let driver = matches!(
            kind,
            ManipulatorKind::Sensapex | ManipulatorKind::Scientifica | ManipulatorKind::Sutter
        );
        if kind == ManipulatorKind::Sim && !sim_camera {
            bail!("manipulator.kind = \"sim\" needs camera.kind = \"sim\" (the simulator's tool is seen only by its camera): {}", path.display());
        }
        if !driver {
            only_for(
                &m.fake,
                "manipulator.fake",
                "sensapex, scientifica and sutter",
                path,
            )?;
        }
        if m.is_fake() && !sim_camera {
            bail!(
                "manipulator.fake = true needs camera.kind = \"sim\": the fake runs on the simulator's time and its axes move the simulated tool: {}",
                path.display()
            );
        }
        if kind != ManipulatorKind::Sensapex {
            let sensapex = "manipulator.kind = \"sensapex\"";
            only_for(&m.address, "manipulator.address", sensapex, path)?;
            only_for(&m.dev_id, "manipulator.dev_id", sensapex, path)?;
            only_for(&m.n_axes, "manipulator.n_axes", sensapex, path)?;
        }
        in_range(m.dev_id, "manipulator.dev_id", 1, u16::MAX, path)?;
        if let Some(n) = m.n_axes {
            if !(n == 3 || n == 4) {
                bail!("manipulator.n_axes = {n} must be 3 or 4: {}", path.display());
            }
        }
        if !matches!(kind, ManipulatorKind::Scientifica | ManipulatorKind::Sutter) {
            only_for(&m.port, "manipulator.port", "scientifica and sutter", path)?;
        }
        if kind != ManipulatorKind::Sutter {
            only_for(
                &m.drive,
                "manipulator.drive",
                "manipulator.kind = \"sutter\"",
                path,
            )?;
        }
        in_range(m.drive, "manipulator.drive", 1, 4, path)?;
        if kind != ManipulatorKind::Scientifica {
            only_for(
                &m.version,
                "manipulator.version",
                "manipulator.kind = \"scientifica\"",
                path,
            )?;
        }
        if let Some(v) = m.version {
            if !(v == 2 || v == 3) {
                bail!(
                    "manipulator.version = {v} must be 2 or 3 (the LinLab card generation): {}",
                    path.display()
                );
            }
        }
        if driver && !m.is_fake() {
            match kind {
                ManipulatorKind::Sensapex if m.address.is_none() => bail!(
                    "manipulator.address is required with kind = \"sensapex\" (the unit's own address, e.g. 169.254.55.1), or set fake = true: {}",
                    path.display()
                ),
                ManipulatorKind::Scientifica | ManipulatorKind::Sutter if m.port.is_none() => bail!(
                    "manipulator.port is required with kind = {:?} (e.g. /dev/ttyUSB0), or set fake = true: {}",
                    kind.name(),
                    path.display()
                ),
                _ => {}
            }
        }
        if m.is_fake() {
            only_for(
                &m.address,
                "manipulator.address",
                "a device (not with fake = true)",
                path,
            )?;
            only_for(
                &m.port,
                "manipulator.port",
                "a device (not with fake = true)",
                path,
            )?;
        }
        if let Some(address) = &m.address {
            sensapex_address(address).with_context(|| format!("manipulator.address: {}", path.display()))?;
        }
        if let Some(f) = &self.focus {
            if f.kind == FocusKind::Sim && !sim_camera {
                bail!(
                    "focus.kind = \"sim\" needs camera.kind = \"sim\": {}",
                    path.display()
                );
            }
        }
        if let Some(l) = &self.limits {
            for axis in 0..3 {
                let (lo, hi) = (l.min_um[axis], l.max_um[axis]);
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    bail!(
                        "limits.min_um[{axis}] = {lo} must be finite and below limits.max_um[{axis}] = {hi}: {}",
                        path.display()
                    );
                }
            }
            if !(l.max_speed_um_per_s.is_finite()
                && l.max_speed_um_per_s > 0.0
                && l.max_speed_um_per_s <= 1e5)
            {
                bail!(
                    "limits.max_speed_um_per_s = {} is out of range: allowed above 0 to 100000: {}",
                    l.max_speed_um_per_s,
                    path.display()
                );
            }
        }
        Ok(())
    }
}

/// `ip` or `ip:port` of a Sensapex unit (port 55555 when absent); refuses broadcast,
/// multicast and unspecified addresses (micromanip sends unicast only).
pub fn sensapex_address(text: &str) -> Result<SocketAddr> {
    let address = match text.parse::<SocketAddr>() {
        Ok(a) => a,
        Err(_) => SocketAddr::new(
            text.parse::<IpAddr>()
                .with_context(|| format!("{text:?} is not an IP address (169.254.x.y) or address:port"))?,
            SENSAPEX_PORT,
        ),
    };
    let forbidden = match address.ip() {
        IpAddr::V4(v4) => {
            v4.is_broadcast() || v4.is_multicast() || v4.is_unspecified() || v4.octets()[3] == 255
        }
        IpAddr::V6(v6) => v6.is_multicast() || v6.is_unspecified(),
    };
    if forbidden {
        bail!("{address} is a broadcast, multicast or unspecified address: give the unit's own address (micromanip never broadcasts)");
    }
    Ok(address)
}
