//! `micromanip devices`: a lab's first steps with a real rig, from the terminal.
//!
//! - `list`: serial ports (from `/sys/class/tty`, no libudev), Sensapex units answering a
//!   unicast ping at the given addresses (never a broadcast), GenICam cameras (builds with the
//!   `genicam` feature).
//! - `probe --rig FILE`: opens each device of the rig file, moves nothing, and prints what it
//!   is, where the manipulator stands, the limits in force and one frame's format.
//! - `jog --rig FILE`: small explicit moves typed at the terminal, through the rig's guard
//!   (the rig file's limits) and its stop latch; any key during a move stops it.
//! - `check --rig FILE`: each axis out by a small step at low speed and back, with the
//!   measured steps (the device's own position readings) reported.
//! - `fake sensapex|scientifica|sutter`: a protocol fake until Ctrl-C, with the rig-file lines
//!   that reach it, so every workflow and the web UI can run over a real driver with no
//!   hardware.
//!
//! Nothing here reconnects on its own: a device that stops answering ends the command with its
//! error, and the next command opens it again.

use std::io::{IsTerminal, Read, Write};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use mm_core::{Frame, PixelFormat, Pixels, Point3, Um, Vector3};
use mm_drivers::fake::scientifica::{ScientificaFake, ScientificaFakeConfig};
use mm_drivers::fake::sensapex::{SensapexFake, SensapexFakeConfig};
use mm_drivers::fake::sutter::{SutterFake, SutterFakeConfig};
use mm_drivers::time::FakeTime;
use mm_rig::{Camera, Manipulator};

use crate::cli::{DevicesCommand, FakeDevice};
use crate::rigs::file::{sensapex_address, ManipulatorKind, RigFile};
use crate::rigs::{AnyRig, RigChoice, RigSetup};

/// Runs a `devices` subcommand.
pub fn run(command: DevicesCommand) -> Result<()> {
    match command {
        DevicesCommand::List {
            sensapex,
            rig,
            wait_ms,
            discover_cameras,
        } => list(&sensapex, rig.as_deref(), wait_ms, discover_cameras),
        DevicesCommand::Probe { rig } => probe(&rig),
        DevicesCommand::Jog {
            rig,
            max_step_um,
            speed_um_per_s,
        } => jog(&rig, max_step_um, speed_um_per_s),
        DevicesCommand::Check {
            rig,
            step_um,
            speed_um_per_s,
        } => check(&rig, step_um, speed_um_per_s),
        DevicesCommand::Fake { device, listen, pty } => fake(device, &listen, pty),
    }
}

fn list(sensapex: &[String], rig: Option<&Path>, wait_ms: u64, discover_cameras: bool) -> Result<()> {
    println!("serial ports:");
    // serialport scans /sys/class/tty without libudev (and would panic where it is missing).
    if Path::new("/sys/class/tty").is_dir() {
        match serialport::available_ports() {
            Ok(ports) if ports.is_empty() => println!("  none"),
            Ok(ports) => {
                for port in ports {
                    let what = match port.port_type {
                        serialport::SerialPortType::UsbPort(usb) => format!(
                            "USB {:04x}:{:04x} {} {}",
                            usb.vid,
                            usb.pid,
                            usb.manufacturer.unwrap_or_default(),
                            usb.product.unwrap_or_default()
                        ),
                        serialport::SerialPortType::PciPort => "PCI".into(),
                        serialport::SerialPortType::BluetoothPort => "Bluetooth".into(),
                        serialport::SerialPortType::Unknown => "unknown".into(),
                    };
                    println!("  {}  {}", port.port_name, what.trim());
                }
            }
            Err(e) => println!("  cannot list: {e}"),
        }
    } else {
        println!("  cannot list: no /sys/class/tty on this system");
    }
    let mut addresses: Vec<SocketAddr> = sensapex
        .iter()
        .map(|a| sensapex_address(a).with_context(|| format!("--sensapex {a}")))
        .collect::<Result<_>>()?;
    if let Some(path) = rig {
        let file = RigFile::load(path)?;
        if let Some(a) = &file.manipulator.address {
            addresses.push(sensapex_address(a)?);
        }
    }
    println!("Sensapex units (unicast ping to each address given; micromanip never broadcasts):");
    if addresses.is_empty() {
        println!("  no address given (--sensapex 169.254.x.y, or --rig with manipulator.address)");
    } else {
        let found = mm_drivers::sensapex::discover(&addresses, 0x02ff - 99, Duration::from_millis(wait_ms))
            .context("cannot ping the Sensapex addresses")?;
        for address in &addresses {
            let here: Vec<_> = found.iter().filter(|d| d.address.ip() == address.ip()).collect();
            if here.is_empty() {
                println!("  {address}: no answer in {wait_ms} ms");
            }
            for d in here {
                println!("  {}: device id {}", d.address, d.dev_id);
            }
        }
    }
    list_genicam(discover_cameras)?;
    Ok(())
}

#[cfg(feature = "genicam")]
fn list_genicam(discover: bool) -> Result<()> {
    if !discover {
        println!(
            "GenICam cameras: not searched (--discover-cameras runs Aravis's discovery, which broadcasts \
             on every network interface); a camera is opened by camera.address in the rig file, \
             `devices probe` checks it"
        );
        return Ok(());
    }
    println!("GenICam cameras (Aravis discovery: USB3 Vision on the USB bus, GigE Vision by broadcast):");
    let cameras = mm_drivers::genicam::discover_cameras()?;
    if cameras.is_empty() {
        println!("  none found");
    }
    for c in cameras {
        let address = if c.address.is_empty() {
            c.id.clone()
        } else {
            c.address.clone()
        };
        println!(
            "  {} {} ({}): camera.address = \"{address}\"",
            c.vendor, c.model, c.protocol
        );
    }
    Ok(())
}

#[cfg(not(feature = "genicam"))]
fn list_genicam(discover: bool) -> Result<()> {
    if discover {
        bail!("--discover-cameras needs a micromanip built with GenICam support (--features genicam)");
    }
    println!("GenICam cameras: this micromanip was built without GenICam support (--features genicam)");
    Ok(())
}

fn open_rig(path: &Path) -> Result<(AnyRig, String)> {
    let setup = RigSetup::load(&RigChoice::File(path.to_path_buf()))?;
    let opened = setup.open(Vec::new())?;
    Ok((opened.rig, opened.description))
}

fn fmt_point(p: Point3<Um>) -> String {
    format!("({:.3}, {:.3}, {:.3})", p.x, p.y, p.z)
}

fn probe(path: &Path) -> Result<()> {
    let file = RigFile::load(path)?;
    let (mut rig, description) = open_rig(path)?;
    println!("rig: {description}");
    let format = rig.camera().format();
    println!(
        "camera: {}x{} {} ({} bits), {:.1} fps nominal",
        format.width, format.height, format.pixel_format, format.bit_depth, format.fps
    );
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8)?;
    match rig.grab(&mut frame) {
        Ok(()) => {
            let (sum, n) = match frame.pixels() {
                Pixels::Gray8(v) | Pixels::Rgb8(v) => (v.iter().map(|&x| f64::from(x)).sum::<f64>(), v.len()),
                Pixels::Gray16(v) => (v.iter().map(|&x| f64::from(x)).sum::<f64>(), v.len()),
            };
            println!(
                "  one frame: {}x{}, mean level {:.1}, stamped {:.3} s",
                frame.width(),
                frame.height(),
                sum / n.max(1) as f64,
                frame.info.timestamp.as_secs_f64()
            );
        }
        Err(e) => println!("  no frame: {e}"),
    }
    match rig.info().um_per_px {
        Some(p) => println!("  pixel size {p} µm/px"),
        None => println!("  pixel size unknown"),
    }
    if rig.info().has_manipulator {
        let device = rig.manipulator().limits();
        let limits = rig.limits();
        match rig.status() {
            Ok(s) => println!(
                "manipulator: at {} µm, {}{}",
                fmt_point(s.position),
                if s.moving { "moving" } else { "still" },
                s.fault.map(|f| format!(", fault {f}")).unwrap_or_default()
            ),
            Err(e) => println!("manipulator: no status: {e}"),
        }
        println!(
            "  device travel {} .. {} µm, top speed {} µm/s",
            fmt_point(device.workspace.min),
            fmt_point(device.workspace.max),
            device.max_speed_um_per_s
        );
        println!(
            "  limits in force {} .. {} µm, {} µm/s{}",
            fmt_point(limits.workspace.min),
            fmt_point(limits.workspace.max),
            limits.max_speed_um_per_s,
            if file.limits.is_some() {
                " (rig file [limits] ∩ device)"
            } else {
                " (the device's own: no [limits] in the rig file)"
            }
        );
    } else {
        println!("manipulator: none");
    }
    match rig.focus_z() {
        Some(Ok(z)) => println!("focus: z {z:.3} µm"),
        Some(Err(e)) => println!("focus: no reading: {e}"),
        None => println!("focus: none"),
    }
    if let Some(c) = &file.calibration {
        match mm_calib::CalibrationFile::load(c) {
            Ok(calib) => println!(
                "calibration: {} (magnification {})",
                c.display(),
                calib.magnification()
            ),
            Err(e) => println!("calibration: {}: cannot be read: {e}", c.display()),
        }
    }
    Ok(())
}

/// Grabs frames (which is how time passes on a simulated or in-process-fake rig, and paces a
/// real one) until the manipulator is still, at most `max_frames`.
fn wait_still(rig: &mut AnyRig, frame: &mut Frame, max_frames: u32) -> Result<Point3<Um>> {
    for _ in 0..max_frames {
        rig.grab(frame).context("camera")?;
        let s = rig.status().context("manipulator")?;
        if let Some(fault) = s.fault {
            bail!(
                "the manipulator reported a fault ({fault}) at {}",
                fmt_point(s.position)
            );
        }
        if !s.moving {
            return Ok(s.position);
        }
    }
    let _ = rig.stop_now();
    bail!("the move did not finish in {max_frames} frames; stopped")
}

fn frames_for(rig: &AnyRig, distance_um: f64, speed_um_per_s: f64) -> u32 {
    let fps = rig.camera().format().fps.max(1.0);
    let speed = speed_um_per_s.min(rig.limits().max_speed_um_per_s).max(1e-3);
    // The move's time twice over, plus 5 s for the driver's completion rules.
    ((2.0 * distance_um / speed + 5.0) * fps).ceil().min(1e6) as u32
}

fn check(path: &Path, step_um: f64, speed_um_per_s: f64) -> Result<()> {
    if !(step_um.is_finite() && step_um > 0.0 && step_um <= 100.0) {
        bail!("--step-um must be above 0 and at most 100 µm, not {step_um}");
    }
    let (mut rig, description) = open_rig(path)?;
    if !rig.info().has_manipulator {
        bail!("the rig has no manipulator to check: {}", path.display());
    }
    println!("rig: {description}");
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8)?;
    let frames = frames_for(&rig, step_um, speed_um_per_s);
    let start = wait_still(&mut rig, &mut frame, frames)?;
    println!(
        "start {} µm; each axis +{step_um} µm and back at {speed_um_per_s} µm/s",
        fmt_point(start)
    );
    let mut worst = 0.0f64;
    for (axis, name) in ["x", "y", "z"].into_iter().enumerate() {
        let mut delta = [0.0; 3];
        delta[axis] = step_um;
        let out = Vector3::new(delta[0], delta[1], delta[2]);
        let before = wait_still(&mut rig, &mut frame, frames)?;
        rig.jog(out, speed_um_per_s)
            .with_context(|| format!("{name} +{step_um} µm"))?;
        let there = wait_still(&mut rig, &mut frame, frames)?;
        rig.jog(out * -1.0, speed_um_per_s)
            .with_context(|| format!("{name} -{step_um} µm"))?;
        let back = wait_still(&mut rig, &mut frame, frames)?;
        let measured = [there.x - before.x, there.y - before.y, there.z - before.z];
        let cross = (0..3)
            .filter(|&a| a != axis)
            .map(|a| measured[a].abs())
            .fold(0.0, f64::max);
        let returned = back.distance(&before);
        worst = worst.max((measured[axis] - step_um).abs());
        println!(
            "  {name}: measured step {:+.3} µm (error {:+.3}), other axes moved at most {cross:.3} µm, back within {returned:.3} µm",
            measured[axis],
            measured[axis] - step_um
        );
    }
    println!("worst step error {worst:.3} µm");
    Ok(())
}

/// Puts the terminal in character mode while it lives (keys arrive without Enter), through
/// `stty` on the controlling terminal; restores line mode when dropped.
struct CharMode {
    on: bool,
}

impl CharMode {
    fn new() -> Self {
        let on = std::io::stdin().is_terminal() && stty(&["-icanon", "min", "1"]);
        Self { on }
    }
}

impl Drop for CharMode {
    fn drop(&mut self) {
        if self.on {
            stty(&["icanon"]);
        }
    }
}

fn stty(args: &[&str]) -> bool {
    std::fs::File::open("/dev/tty")
        .ok()
        .and_then(|tty| {
            std::process::Command::new("stty")
                .args(args)
                .stdin(tty)
                .status()
                .ok()
        })
        .is_some_and(|s| s.success())
}

fn jog(path: &Path, max_step_um: f64, speed_um_per_s: f64) -> Result<()> {
    if !(max_step_um.is_finite() && max_step_um > 0.0) {
        bail!("--max-step-um must be a positive number, not {max_step_um}");
    }
    let (mut rig, description) = open_rig(path)?;
    if !rig.info().has_manipulator {
        bail!("the rig has no manipulator to jog: {}", path.display());
    }
    println!("rig: {description}");
    println!(
        "jog: type an axis and a step in µm (x 5, z -2.5), then Enter; any key during a move stops it; \
         p prints the position; q quits. Steps at most {max_step_um} µm, at {speed_um_per_s} µm/s, inside {} .. {} µm.",
        fmt_point(rig.limits().workspace.min),
        fmt_point(rig.limits().workspace.max)
    );
    let _mode = CharMode::new();
    let (keys, key_rx) = mpsc::channel::<u8>();
    std::thread::Builder::new()
        .name("jog-keys".into())
        .spawn(move || {
            let mut stdin = std::io::stdin().lock();
            let mut byte = [0u8; 1];
            while let Ok(1) = stdin.read(&mut byte) {
                if keys.send(byte[0]).is_err() {
                    break;
                }
            }
        })?;
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8)?;
    let mut line = String::new();
    print!("> ");
    std::io::stdout().flush()?;
    loop {
        let Ok(byte) = key_rx.recv() else {
            // End of input: stop and leave.
            let _ = rig.stop_now();
            return Ok(());
        };
        if byte != b'\n' && byte != b'\r' {
            line.push(byte as char);
            continue;
        }
        let command = std::mem::take(&mut line);
        let words: Vec<&str> = command.split_whitespace().collect();
        match words.as_slice() {
            [] => {}
            ["q"] | ["quit"] => {
                let _ = rig.stop_now();
                return Ok(());
            }
            ["p"] | ["pos"] => match rig.status() {
                Ok(s) => println!("at {} µm", fmt_point(s.position)),
                Err(e) => println!("no status: {e}"),
            },
            [axis, step] => {
                let Ok(step) = step.parse::<f64>() else {
                    println!("{step:?} is not a number of µm");
                    continue;
                };
                if !(step.is_finite() && step.abs() <= max_step_um) {
                    println!("a step is at most {max_step_um} µm (--max-step-um)");
                    continue;
                }
                let delta = match *axis {
                    "x" => Vector3::new(step, 0.0, 0.0),
                    "y" => Vector3::new(0.0, step, 0.0),
                    "z" => Vector3::new(0.0, 0.0, step),
                    other => {
                        println!("{other:?} is not an axis: x, y or z");
                        continue;
                    }
                };
                if let Err(e) = rig.jog(delta, speed_um_per_s) {
                    println!("refused: {e}");
                } else {
                    let frames = frames_for(&rig, step.abs(), speed_um_per_s);
                    let mut stopped = false;
                    for _ in 0..frames {
                        if key_rx.try_recv().is_ok() {
                            let _ = rig.stop_now();
                            stopped = true;
                            println!("stopped by a key");
                            break;
                        }
                        if rig.grab(&mut frame).is_err() {
                            std::thread::sleep(Duration::from_millis(20));
                        }
                        match rig.status() {
                            Ok(s) if !s.moving => break,
                            Ok(_) => {}
                            Err(e) => {
                                println!("manipulator: {e}");
                                break;
                            }
                        }
                    }
                    if !stopped {
                        match rig.status() {
                            Ok(s) => println!("at {} µm", fmt_point(s.position)),
                            Err(e) => println!("no status: {e}"),
                        }
                    }
                }
            }
            _ => println!("type an axis and a step (x 5), p or q"),
        }
        print!("> ");
        std::io::stdout().flush()?;
    }
}

fn wait_for_ctrl_c() -> Result<()> {
    let mut signals =
        signal_hook::iterator::Signals::new([signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM])
            .context("cannot wait for Ctrl-C")?;
    let _ = signals.forever().next();
    Ok(())
}

fn print_rig_lines(intro: &str, manipulator_lines: &str) {
    println!(
        "{intro} (Ctrl-C to stop). Rig-file lines that reach it (the simulator's camera shows its tool):"
    );
    println!();
    println!("[camera]\nkind = \"sim\"\nscene = \"tissue\"\n\n[manipulator]\n{manipulator_lines}");
    println!();
    let _ = std::io::stdout().flush();
}

fn fake(device: FakeDevice, listen: &str, _pty: bool) -> Result<()> {
    match device {
        FakeDevice::Sensapex => {
            let address: SocketAddr = listen
                .parse()
                .with_context(|| format!("--listen {listen:?} is not an address:port"))?;
            if !address.ip().is_loopback() {
                bail!("--listen {address}: the fake listens on loopback only (127.0.0.1)");
            }
            let config = SensapexFakeConfig {
                listen: address,
                ..SensapexFakeConfig::default()
            };
            let fake = SensapexFake::start(config, FakeTime::real())
                .with_context(|| format!("cannot listen on {address}"))?;
            print_rig_lines(
                &format!(
                    "a Sensapex uMp-4 fake (device id 1) is listening on {}",
                    fake.local_addr()
                ),
                &format!(
                    "kind = \"sensapex\"\naddress = \"{}\"\ndev_id = 1",
                    fake.local_addr()
                ),
            );
            wait_for_ctrl_c()?;
            println!("{} requests served", fake.received().len());
        }
        FakeDevice::Scientifica | FakeDevice::Sutter => {
            let (name, kind, port, keep) = match device {
                FakeDevice::Scientifica => {
                    let (fake, link) =
                        ScientificaFake::start_pty(ScientificaFakeConfig::default(), FakeTime::real())
                            .context("cannot open a pty")?;
                    let port = link.port().name().unwrap_or_default();
                    (
                        "a Scientifica LinLab v2 fake",
                        ManipulatorKind::Scientifica,
                        port,
                        Held::Scientifica(fake, link),
                    )
                }
                _ => {
                    let (fake, link) = SutterFake::start_pty(SutterFakeConfig::default(), FakeTime::real())
                        .context("cannot open a pty")?;
                    let port = link.port().name().unwrap_or_default();
                    (
                        "a Sutter MPC-200 fake (drives 1 and 2)",
                        ManipulatorKind::Sutter,
                        port,
                        Held::Sutter(fake, link),
                    )
                }
            };
            if port.is_empty() {
                bail!("the pty has no name to give a driver");
            }
            print_rig_lines(
                &format!("{name} is serving the pty {port}"),
                &format!("kind = \"{}\"\nport = \"{port}\"", kind.name()),
            );
            wait_for_ctrl_c()?;
            drop(keep);
        }
    }
    Ok(())
}

/// A fake and the pty end micromanip keeps open, so the pty does not hang up between the
/// driver's sessions (held, never read).
#[allow(dead_code)]
enum Held {
    Scientifica(ScientificaFake, mm_drivers::transport::SerialTransport),
    Sutter(SutterFake, mm_drivers::transport::SerialTransport),
}
