//! `micromanip serve`: a live web page to watch, steer and stop a rig from the browser.
//!
//! ## Overview
//! One thread owns the rig ([`worker`]): while idle it grabs the live view at the camera's
//! rate and carries out manual moves; a workflow started from the page runs on it through the
//! run API (`mm_workflow::Run`), with the page as one more observer and a run folder written as
//! the command line writes it. An encoder thread turns the newest frame into a JPEG only when a
//! client is ready for one ([`hub`], [`credit`]). The HTTP side ([`http`]) serves the page,
//! one WebSocket per client (binary frames with a header, JSON events and commands:
//! [`protocol`]), `POST /api/stop`, the run folders and `/stream.mjpg`.
//!
//! ## Entry points
//! - [`run`]: the command (`--sim SCENE`, `--listen`, `--runs`).
//! - [`Server::start`]: a server on any rig, in the background (the tests' way in); the rig's
//!   device types are generic, so a rig file's devices plug in as the simulator's do.
//!
//! ## Safety
//! See [`safety`]: the stop trips the rig's latch without waiting for the rig's thread, a run
//! ends within one frame through its safe exit, and nothing moves until a deliberate reset.
//! Losing the controlling page during a manual move stops and latches too. The page's stop
//! is a software stop, not a safety-rated e-stop.

pub mod assets;
pub mod credit;
pub mod encode;
pub mod http;
pub mod hub;
pub mod protocol;
pub mod safety;
pub mod worker;

use std::collections::BTreeMap;
use std::io::Read;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;

use anyhow::{Context, Result};
use mm_rig::{Camera, Focus, Manipulator};
use mm_sim::{GroundTruth, Scene, Simulator};
use mm_workflow::sim::sim_rig;
use mm_workflow::Rig;
use signal_hook::consts::SIGINT;
use signal_hook::iterator::Signals;

use self::http::{router, stop_all, AppState};
use self::hub::{Hub, Mode, Snapshot};
use self::safety::{Safety, StopState};
use self::worker::{Profile, Worker, WorkerCmd};
use crate::cli::{SceneArgs, ServeArgs};
use crate::sim_cmd::load_config;

/// Bytes of randomness in the token.
const TOKEN_BYTES: usize = 16;
/// The tool starts in focus this far above the specimen on the simulator, µm (as `calibrate`
/// and `dissect`).
const PLANE_ABOVE_SPECIMEN_UM: f64 = 1.0;
/// The floor starts this far below the tool's start on the simulator: at the section's top.
const FLOOR_BELOW_START_UM: f64 = PLANE_ABOVE_SPECIMEN_UM;

/// Microseconds since the Unix epoch: the frame header's wall time, compared with the
/// browser's `Date.now()` for a frame's age (another process, so the injected clock cannot
/// serve; never used for control).
#[allow(clippy::disallowed_methods)]
pub fn wall_clock_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX))
}

/// A new random token (hex), from the kernel's generator.
fn new_token() -> Result<String> {
    let mut bytes = [0u8; TOKEN_BYTES];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .context("cannot read /dev/urandom for the access token")?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// How a server is started.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// Where to listen (port 0: any free port).
    pub listen: SocketAddr,
    /// Where run folders go.
    pub runs_dir: PathBuf,
    /// The token; `None` makes one when `listen` is not a loopback address.
    pub token: Option<String>,
}

/// What a server knows about its rig besides the devices.
#[derive(Clone, Debug)]
pub struct RigSetup {
    /// The worker's profile.
    pub profile: Profile,
    /// The simulator's ground truth (evaluation overlays only).
    pub truth: Option<GroundTruth>,
    /// The tool's floor at start, robot z µm.
    pub floor_z_um: Option<f64>,
}

/// A running server.
#[derive(Debug)]
pub struct Server {
    /// The address it listens on.
    pub addr: SocketAddr,
    /// The token, when one is needed.
    pub token: Option<String>,
    /// The shared state (for tests and the command's own use).
    pub hub: Arc<Hub>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    threads: Vec<JoinHandle<()>>,
}

/// The page's first state for a rig.
fn initial_snapshot<C: Camera, M: Manipulator, F: Focus>(rig: &Rig<C, M, F>, setup: &RigSetup) -> Snapshot {
    let format = rig.camera().format();
    Snapshot {
        source: rig.info().source.clone(),
        width: format.width,
        height: format.height,
        um_per_px: rig.info().um_per_px,
        fps: format.fps,
        workflows: setup.profile.workflows.clone(),
        has_truth: setup.truth.is_some(),
        mode: Mode::Idle,
        phase: None,
        progress: None,
        stop: StopState::Armed,
        controller: None,
        calibration: None,
        floor_z_um: setup.floor_z_um,
        cells: Vec::new(),
        selected: Vec::new(),
        preview_paths: Vec::new(),
        preview_refused: Vec::new(),
        drawn_path: None,
        drawn_path_error: None,
        run_paths: Vec::new(),
        cell_states: BTreeMap::new(),
        last_ending: None,
        runs: Vec::new(),
    }
}

#[cfg(test)]
pub(crate) fn initial_snapshot_for_tests() -> Snapshot {
    Snapshot {
        source: "test".into(),
        width: 64,
        height: 48,
        um_per_px: None,
        fps: 30.0,
        workflows: Vec::new(),
        has_truth: false,
        mode: Mode::Idle,
        phase: None,
        progress: None,
        stop: StopState::Armed,
        controller: None,
        calibration: None,
        floor_z_um: None,
        cells: Vec::new(),
        selected: Vec::new(),
        preview_paths: Vec::new(),
        preview_refused: Vec::new(),
        drawn_path: None,
        drawn_path_error: None,
        run_paths: Vec::new(),
        cell_states: BTreeMap::new(),
        last_ending: None,
        runs: Vec::new(),
    }
}

impl Server {
    /// Starts a server for `rig` in the background: the rig's thread, the encoder and the HTTP
    /// side on their own threads. Returns once it listens.
    pub fn start<C, M, F>(rig: Rig<C, M, F>, setup: RigSetup, options: ServeOptions) -> Result<Server>
    where
        C: Camera + Send + 'static,
        M: Manipulator + Send + 'static,
        F: Focus + Send + 'static,
    {
        let token = match (&options.token, options.listen.ip().is_loopback()) {
            (Some(t), _) => Some(t.clone()),
            (None, true) => None,
            (None, false) => Some(new_token()?),
        };
        std::fs::create_dir_all(&options.runs_dir)
            .with_context(|| format!("cannot create the runs folder {}", options.runs_dir.display()))?;
        let snapshot = initial_snapshot(&rig, &setup);
        let hub = Hub::new(snapshot, Safety::new(rig.stop_latch()), setup.truth.clone());
        let (tx, rx) = mpsc::channel();
        hub.set_worker(tx);
        let mut threads = Vec::new();
        let encoder_hub = hub.clone();
        threads.push(
            std::thread::Builder::new()
                .name("serve encoder".into())
                .spawn(move || encoder_hub.encode_loop())?,
        );
        let worker = Worker::new(rig, hub.clone(), setup.profile.clone(), rx).with_floor(setup.floor_z_um);
        threads.push(
            std::thread::Builder::new()
                .name("serve rig".into())
                .spawn(move || worker.run())?,
        );

        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .context("cannot start the server's runtime")?;
        // Bound here (not in the runtime) so the caller may itself run inside one.
        let listener = std::net::TcpListener::bind(options.listen)
            .with_context(|| format!("cannot listen on {}", options.listen))?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let state = AppState {
            hub: hub.clone(),
            token: token.as_deref().map(Arc::from),
            runs_dir: options.runs_dir.clone(),
        };
        let (shutdown, stopped) = tokio::sync::oneshot::channel::<()>();
        threads.push(
            std::thread::Builder::new()
                .name("serve http".into())
                .spawn(move || {
                    let served = runtime.block_on(async move {
                        let listener = tokio::net::TcpListener::from_std(listener)?;
                        axum::serve(listener, router(state))
                            .with_graceful_shutdown(async move {
                                let _ = stopped.await;
                            })
                            .await
                    });
                    if let Err(e) = served {
                        eprintln!("serve: the HTTP server ended: {e}");
                    }
                    // Open sockets are not waited for.
                    runtime.shutdown_background();
                })?,
        );
        Ok(Server {
            addr,
            token,
            hub,
            shutdown: Some(shutdown),
            threads,
        })
    }

    /// The page's address (with the token when one is needed).
    pub fn url(&self) -> String {
        match &self.token {
            Some(t) => format!("http://{}/?token={t}", self.addr),
            None => format!("http://{}/", self.addr),
        }
    }

    /// Stops motion (latched), ends a running workflow through its safe exit, and stops every
    /// thread.
    pub fn shutdown(mut self) {
        self.stop_threads();
    }

    fn stop_threads(&mut self) {
        if !self.hub.safety().latch().is_tripped() {
            self.hub.safety().stop("the server is shutting down");
        }
        self.hub.to_worker(WorkerCmd::Shutdown);
        if let Some(s) = self.shutdown.take() {
            let _ = s.send(());
        }
        // The worker ends after its run's safe exit; then the encoder.
        let mut threads = std::mem::take(&mut self.threads);
        if let Some(worker) = threads.get(1).is_some().then(|| threads.remove(1)) {
            let _ = worker.join();
        }
        self.hub.close();
        for t in threads {
            let _ = t.join();
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if !self.threads.is_empty() {
            self.stop_threads();
        }
    }
}

/// The simulator as the server's rig: the tip in focus just above the specimen (as `calibrate`
/// and `dissect` start), the floor at the specimen's top.
pub fn sim_setup(
    scene_args: &SceneArgs,
    runs_dir: PathBuf,
) -> Result<(mm_workflow::sim::SimRig, Simulator, RigSetup)> {
    let (scene, mut config) = load_config(scene_args)?;
    let thickness = config.specimen.thickness_um;
    config.optics.focal_plane_z_um = thickness + PLANE_ABOVE_SPECIMEN_UM;
    config.manipulator.start_focus_offset_um = 0.0;
    let magnification = config.optics.magnification;
    let workflows = match scene {
        Scene::Tissue => vec!["calibrate", "track", "dissect"],
        Scene::Dfts | Scene::Clutter => vec!["calibrate", "track", "dfts"],
        _ => vec!["calibrate", "track"],
    };
    let (mut rig, sim) = sim_rig(config, scene_args.seed, scene.name(), Vec::new())?;
    let start_z = rig.status().map(|s| s.position.z).ok();
    let setup = RigSetup {
        profile: Profile {
            section_thickness_um: (thickness > 0.0).then_some(thickness),
            plane_above_section_um: PLANE_ABOVE_SPECIMEN_UM,
            segment_focus_offset_um: Some(-(PLANE_ABOVE_SPECIMEN_UM + 0.5 * thickness)),
            magnification,
            runs_dir,
            workflows,
        },
        truth: Some(sim.ground_truth()),
        floor_z_um: start_z.map(|z| z - FLOOR_BELOW_START_UM),
    };
    Ok((rig, sim, setup))
}

/// Runs `serve`.
pub fn run(args: &ServeArgs) -> Result<()> {
    let listen: SocketAddr = args.listen.parse().with_context(|| {
        format!(
            "--listen {:?} is not an address and port such as 127.0.0.1:8787",
            args.listen
        )
    })?;
    let scene = SceneArgs {
        scene: args.sim,
        seed: args.seed,
        config: args.config.clone(),
    };
    let (rig, _sim, setup) = sim_setup(&scene, args.runs.clone())?;
    let server = Server::start(
        rig,
        setup,
        ServeOptions {
            listen,
            runs_dir: args.runs.clone(),
            token: None,
        },
    )?;
    println!(
        "micromanip serve: {} on the simulator (scene {}, seed {})",
        server.url(),
        Scene::from(args.sim).name(),
        args.seed
    );
    if server.token.is_some() {
        println!("listening beyond this machine: every request needs the token in that URL");
    }
    println!(
        "run folders go to {}; Ctrl-C stops motion and the server",
        args.runs.display()
    );
    let mut signals = Signals::new([SIGINT]).context("cannot watch for Ctrl-C")?;
    if signals.forever().next().is_some() {
        stop_all(&server.hub, "Ctrl-C at the server's terminal");
    }
    server.shutdown();
    Ok(())
}
