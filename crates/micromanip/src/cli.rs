//! Raw command-line arguments (parsing only; validation happens in each command).

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use mm_sim::Scene;
use mm_workflow::calibrate::TrajectoryShape;
use mm_workflow::deform::DimpleFit;
use mm_workflow::dfts::{DepthCompensation, FocusStrategy};
use mm_workflow::dissect::Trial;
use mm_workflow::focus::Measure;
use mm_workflow::follow::{DetectorKind, ToolKind};
use mm_workflow::servo::PathController;

/// Parses `args` (the first is the program name). Every option that takes a value accepts a
/// negative number as that value (`--seed -1` is then refused by the seed's own parser, naming
/// the flag, and `--fps -5` by the command's range check), where clap alone would take `-1` for
/// an unknown flag.
pub fn parse_from<I, T>(args: I) -> Result<Cli, clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let command = negative_numbers_as_values(<Cli as clap::CommandFactory>::command());
    let matches = command.try_get_matches_from(args)?;
    <Cli as clap::FromArgMatches>::from_arg_matches(&matches)
}

/// A finite number above zero (a rate, a size).
fn positive_finite(text: &str) -> Result<f64, String> {
    let v: f64 = text.parse().map_err(|e| format!("{e}"))?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{v} is not a finite number above zero"))
    }
}

fn negative_numbers_as_values(command: clap::Command) -> clap::Command {
    command
        .mut_args(|a| {
            if a.get_action().takes_values() {
                a.allow_negative_numbers(true)
            } else {
                a
            }
        })
        .mut_subcommands(negative_numbers_as_values)
}

/// Vision-guided robotic micromanipulation under a microscope. With no hardware attached, every
/// command runs on the built-in simulated rig.
#[derive(Debug, Parser)]
#[command(name = "micromanip", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Top-level commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The simulated microscope rig: print its configuration, render frames, record sequences.
    #[command(subcommand)]
    Sim(SimCommand),
    /// Time operations on fixed inputs and print one JSON line per operation.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Find the tool tip in an image and print {"x_px", "y_px", "confidence"} as JSON.
    DetectTip(DetectTipArgs),
    /// Segment an H&E image into cells or nuclei with the built-in segmenter; writes a 16-bit
    /// label PNG (0 = background), as Cellpose and StarDist do.
    Segment(SegmentArgs),
    /// Score a label image against true masks: JSON with ap50 (TP/(TP+FP+FN) at IoU 0.5),
    /// precision, recall, mean_iou and the counts, on stdout (writes no file). Two masks
    /// without any object are refused (exit 1, "no objects in either mask: AP undefined").
    ScoreMasks(ScoreMasksArgs),
    /// Plan closed cutting paths around selected cells of a label image (dissection paper
    /// Algorithm 1): plan.json, paths.csv (px, and µm with --calib), refused.csv (cell and
    /// reason), overlay.png. A label split into several blobs is refused, not bridged.
    Plan(PlanArgs),
    /// ROI-specific self-focusing: bring the tool tip to the focal plane on the simulator or a
    /// rig (--sim/--rig: a run folder with report.json (moves, travel, time, final distance from
    /// focus, stop_reason), start.png, final.png, trace.csv, commands.csv; FAILED on a failed
    /// run), or choose the in-focus plane of a real z-stack (--stack, JSON on stdout, no file).
    /// See docs/outputs.md.
    Focus(FocusArgs),
    /// Marker-free camera-robot calibration on the simulator: find the tip, move it through a
    /// calibration trajectory, fit every method (SVDT, QT, Umeyama, affine, with and without
    /// the Kalman filter, robust variants), validate on fresh 50 µm rectangle and circle
    /// trajectories; write calib.toml, report.json, table.md, boxplot.svg, trace.csv and
    /// commands.csv (FAILED on a failed run; see docs/outputs.md).
    Calibrate(CalibrateArgs),
    /// Detect the tip, then track it frame by frame (NCC template + Kalman filter); write
    /// trace.csv, commands.csv, report.json and, where ground truth exists, metrics.json and
    /// success.svg (FAILED on a failed run; see docs/outputs.md).
    Track(TrackArgs),
    /// The dissection workflow on the simulator: find and calibrate the tip, segment the
    /// section, plan cuts around well-separated cells and follow each under MPC with the tip
    /// in the section; write report.json (outcome per cell, path error, time), report.html,
    /// plan.json, labels.png, overlay.png, path_error.svg, trace.csv, commands.csv and on the
    /// simulator truth_labels.png, truth_grooves.png (FAILED on a failed run; see
    /// docs/outputs.md).
    Dissect(DissectArgs),
    /// The DFTS workflow (Detect-Focus-Track-Servo) on the simulator: motion-cue detection of
    /// the defocused tip, ROI self-focus, calibration, then template tracking with depth
    /// compensation while a visual servo drives the tip along the user's path (CSV or SVG);
    /// writes report.json (per-segment orthogonal errors, as the paper's Fig. 11), report.html,
    /// path.svg, error.svg, overlay.png, overlay_zoom.png, trace.csv and commands.csv; stops and
    /// lifts on a lost tip or a device fault (FAILED with the reason; see docs/outputs.md).
    Dfts(DftsArgs),
    /// Embryo injection: track the membrane and the dimple angle per frame (Snake), regress
    /// ln α on the displacement (and radius); writes frames.csv, report.json, regression.md,
    /// alpha_vs_d.svg, fit_vs_measured.svg, ln_alpha_vs_r.svg (several embryos), overlay/ and
    /// report.html. A run that measured no frame fails (FAILED; see docs/outputs.md).
    Deform(DeformArgs),
    /// Run a workflow over many seeds and summarise: `survey dissect --seeds 1-20`.
    #[command(subcommand)]
    Survey(SurveyCommand),
    /// Real rigs: list the devices this PC can reach, probe a rig file's devices read-only,
    /// jog and check the manipulator, or run a protocol fake to try everything without
    /// hardware.
    #[command(subcommand)]
    Devices(DevicesCommand),
    /// A live web page to watch, steer and stop the rig from a browser: the live view with
    /// overlays, calibrate / track / dissect / dfts with their settings, cells picked by
    /// clicking, paths drawn for DFTS, jogging, and a latched STOP ALL MOTION (software) button
    /// (Esc, Space, or POST /api/stop). Listens on 127.0.0.1 unless told otherwise; any other
    /// address needs the token printed at start.
    Serve(ServeArgs),
    /// Re-run detection, tracking and the Kalman filter on a run's recording (`--record`) and
    /// report where the estimates differ from the recorded ones; writes report.json and
    /// replay.csv.
    Replay(ReplayArgs),
}

/// `micromanip serve ...`
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Simulator scene to serve: tissue (40x section: calibrate, track, dissect), dfts or
    /// clutter (5x: calibrate, track, dfts), pipette (40x glass pipette: calibrate, track).
    #[arg(long, value_enum, default_value_t = SceneArg::Tissue)]
    pub sim: SceneArg,
    /// A rig file (rig.toml) naming the devices to serve, instead of --sim (see
    /// docs/hardware.md; `micromanip devices fake` serves a protocol fake to try it). The page
    /// and its run API are the same.
    #[arg(long, conflicts_with = "sim")]
    pub rig: Option<PathBuf>,
    /// Simulator seed.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Simulator config (TOML over the scene's defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Address and port to listen on; an address other than loopback needs the token printed
    /// at start.
    #[arg(long, default_value = "127.0.0.1:8787")]
    pub listen: String,
    /// Folder the runs started from the page write their run folders into (listed on the
    /// page, their report.html opened from it).
    #[arg(long, default_value = "out/serve")]
    pub runs: PathBuf,
}

/// `micromanip replay ...`
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The run folder (made with --record).
    pub run: PathBuf,
    /// Output folder (must not exist, or be empty, unless --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing output folder.
    #[arg(long)]
    pub overwrite: bool,
}

/// `micromanip deform ...`
#[derive(Debug, Args)]
pub struct DeformArgs {
    /// Simulator scene: embryo.
    #[arg(long, value_enum)]
    pub sim: Option<EmbryoSceneArg>,
    /// Folder of frames (PNG, TIFF or JPEG, in name order, all of one size) instead of the
    /// simulator.
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// CSV of pipette displacements, µm, one per frame (the last column; a header is
    /// skipped). Required with --frames; on the simulator the default is -100, -50, 0, 10,
    /// ..., 800.
    #[arg(long)]
    pub displacements: Option<PathBuf>,
    /// First simulator seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulated embryos (seeds seed, seed+1, ...); eq. 3 needs more than one.
    #[arg(long, default_value_t = 1)]
    pub embryos: u32,
    /// Embryo scene config (TOML over its defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Pixel size of --frames, µm/px (the paper's camera: 4).
    #[arg(long)]
    pub um_per_px: Option<f64>,
    /// Outer diameter of the injection pipette, µm.
    #[arg(long, default_value_t = 100.0)]
    pub pipette_outer_diameter_um: f64,
    /// The curve fitted to the membrane at each pipette edge for the dimple angle: circle
    /// (over 4–50 px) or the paper's quadratic (over 4–25 px, its best window here).
    #[arg(long, value_enum, default_value_t = DimpleFitArg::Circle)]
    pub dimple_fit: DimpleFitArg,
    /// Write an overlay image every this many frames (and the last).
    #[arg(long, default_value_t = 10)]
    pub overlay_every: u32,
    /// Record every frame and event into the run folder's `record/` (for `micromanip replay`;
    /// large: a lossless PNG per frame).
    #[arg(long)]
    pub record: bool,
    /// Output folder (must not exist, or be empty, unless --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Write into a non-empty folder.
    #[arg(long)]
    pub overwrite: bool,
}

/// `micromanip dfts ...`
#[derive(Debug, Args)]
pub struct DftsArgs {
    /// The path to follow: a CSV with a header x_px,y_px (image pixels) or x_um,y_um (µm along
    /// the image axes from the focused tip), or an SVG with one path, polyline, polygon, line
    /// or rect (user units = image pixels).
    #[arg(long)]
    pub path: PathBuf,
    /// Simulator scene: dfts (5x clean dish, the paper's rig) or clutter (5x, debris and blur).
    #[arg(long, value_enum, default_value_t = SceneArg::Dfts)]
    pub sim: SceneArg,
    /// A rig file (rig.toml) naming the devices to run on, instead of --sim (see
    /// docs/hardware.md; `micromanip devices fake` serves a protocol fake to try it).
    #[arg(long, conflicts_with = "sim")]
    pub rig: Option<PathBuf>,
    /// Simulator seed.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Simulator config (TOML over the scene's defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The servo: pservo (the paper's proportional visual servo on the tracked tip) or mpc
    /// (eq. 14 model-predictive following, as `dissect`).
    #[arg(long, value_enum, default_value_t = ControllerArg::Pservo)]
    pub controller: ControllerArg,
    /// Path speed along the segments, µm/s.
    #[arg(long, default_value_t = 25.0)]
    pub speed_um_per_s: f64,
    /// Gain of the proportional servo, 1/s.
    #[arg(long, default_value_t = 10.0)]
    pub gain_per_s: f64,
    /// MPC horizon, control periods (camera frames).
    #[arg(long, default_value_t = 20)]
    pub horizon: usize,
    /// The tip starts this far above (+) or below (−) the focal plane, µm (the paper's
    /// self-focus trial: 375).
    #[arg(long, default_value_t = 375.0)]
    pub start_offset_um: f64,
    /// Self-focus search: bracket (coarse bracket, then a fitted focus curve, tenengrad) or
    /// dfts (the paper's Table I on the histogram variance; it often stops far from focus, 23
    /// of 50 trials in mm-control's self_focus_sim.rs, and the template is then cut blurred).
    #[arg(long, value_enum, default_value_t = FocusSearchArg::Bracket)]
    pub focus: FocusSearchArg,
    /// Depth compensation from the template score while moving: step (the paper's rule),
    /// dither, or none.
    #[arg(long, value_enum, default_value_t = DepthArg::Step)]
    pub depth_compensation: DepthArg,
    /// On an early stop, lift the tool this far, µm.
    #[arg(long, default_value_t = 100.0)]
    pub lift_um: f64,
    /// Simulator fault injection, to exercise the safe exit: KIND@FRAME or KIND@PHASE:FRAME latches a
    /// manipulator fault (timeout, disconnected, limit-switch, other) at that frame of the
    /// phase (default phase: servo).
    #[arg(long)]
    pub sim_fault: Option<String>,
    /// Simulator disturbance, to exercise the lost-tip stop: DZ@FRAME or DZ@PHASE:FRAME moves the focal
    /// plane by DZ µm at that frame of the phase (a bumped focus knob; default phase: servo).
    #[arg(long)]
    pub sim_defocus_um: Option<String>,
    /// Record every frame and event into the run folder's `record/` (for `micromanip replay`;
    /// large: a lossless PNG per frame).
    #[arg(long)]
    pub record: bool,
    /// Output folder (must not exist, or be empty, unless --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Write into a non-empty folder.
    #[arg(long)]
    pub overwrite: bool,
}

/// `micromanip dissect ...`
#[derive(Debug, Args)]
pub struct DissectArgs {
    /// Simulator scene with a section to cut: tissue.
    #[arg(long, value_enum, required_unless_present = "rig")]
    pub sim: Option<SceneArg>,
    /// A rig file (rig.toml) naming the devices to run on, instead of --sim (see
    /// docs/hardware.md; `micromanip devices fake` serves a protocol fake to try it).
    #[arg(long, conflicts_with = "sim")]
    pub rig: Option<PathBuf>,
    /// Simulator seed.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Simulator config (TOML over the scene's defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Cells to cut: separated (every well-separated cell) or labels of the (sequentially
    /// relabelled) segmentation: 3,7.
    #[arg(long, default_value = "separated")]
    pub cells: String,
    /// Instance label image to use instead of the built-in segmentation (relabelled
    /// sequentially).
    #[arg(long)]
    pub masks: Option<PathBuf>,
    /// Cut at most this many of the selected cells.
    #[arg(long, default_value_t = 3)]
    pub max_cells: usize,
    /// Follow a figure instead of cells, centred where the tool was calibrated: rectangle or
    /// circle (the dissection paper's accuracy trial, its Fig. 8 g, h).
    #[arg(long, value_enum)]
    pub trial: Option<TrialArg>,
    /// Side of the trial rectangle or diameter of its circle, µm.
    #[arg(long, default_value_t = 50.0)]
    pub trial_size_um: f64,
    /// Path speed of the reference on straight stretches, µm/s.
    #[arg(long, default_value_t = 10.0)]
    pub speed_um_per_s: f64,
    /// MPC horizon, control periods (camera frames).
    #[arg(long, default_value_t = 20)]
    pub horizon: usize,
    /// The path follower: mpc (eq. 14) or pservo (the proportional visual servo, the
    /// baseline to compare with).
    #[arg(long, value_enum, default_value_t = ControllerArg::Mpc)]
    pub controller: ControllerArg,
    /// Gain of the proportional servo, 1/s.
    #[arg(long, default_value_t = 10.0)]
    pub gain_per_s: f64,
    /// Clearance kept between the groove and the cell, µm (as `plan`).
    #[arg(long, default_value_t = 1.0)]
    pub clearance_um: f64,
    /// Simulator fault injection, to exercise the safe exit: KIND@FRAME or KIND@PHASE:FRAME latches a
    /// manipulator fault (timeout, disconnected, limit-switch, other) at that frame of the
    /// phase (counted over all cuts, from 0; default phase: cutting).
    #[arg(long)]
    pub sim_fault: Option<String>,
    /// Simulator disturbance, to exercise the lost-tip stop: DZ@FRAME or DZ@PHASE:FRAME moves the focal
    /// plane by DZ µm at that frame of the phase (default phase: cutting).
    #[arg(long)]
    pub sim_defocus_um: Option<String>,
    /// Cutting depth: the tip this far below the section's top, µm (default 1.5: the slot
    /// the tilted needle ploughs behind its apex grows with depth and damages the cell).
    #[arg(long)]
    pub depth_um: Option<f64>,
    /// Record every frame and event into the run folder's `record/` (for `micromanip replay`;
    /// large: a lossless PNG per frame).
    #[arg(long)]
    pub record: bool,
    /// Output folder (must not exist, or be empty, unless --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Write into a non-empty folder.
    #[arg(long)]
    pub overwrite: bool,
}

/// `micromanip track ...`
#[derive(Debug, Args)]
pub struct TrackArgs {
    /// A recorded or real sequence (PNG, TIFF or JPEG frames of one size); its truth.csv, if present, is the
    /// ground truth (as `sim record` writes it).
    #[arg(long, conflicts_with = "sim")]
    pub frames: Option<PathBuf>,
    /// Track on the simulator instead: tissue, dfts, clutter or pipette.
    #[arg(long, value_enum)]
    pub sim: Option<SceneArg>,
    /// A rig file (rig.toml) naming the devices to run on, instead of --sim (see
    /// docs/hardware.md; `micromanip devices fake` serves a protocol fake to try it).
    #[arg(long, conflicts_with_all = ["sim", "frames"])]
    pub rig: Option<PathBuf>,
    /// Simulator seed.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Simulator config (TOML over the scene's defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Simulator tool motion: line, square, circle, still, steps.
    #[arg(long, value_enum, default_value_t = MotionArg::Square)]
    pub motion: MotionArg,
    /// Simulator frames to run.
    #[arg(long, default_value_t = 300)]
    pub count: u64,
    /// Simulator motion size, µm (default: 30 % of the view).
    #[arg(long)]
    pub size_um: Option<f64>,
    /// Simulator path speed, µm/s (default: the motion's size per 2 s).
    #[arg(long)]
    pub speed_um_per_s: Option<f64>,
    /// Simulator: start with the focal plane, and the tip in it, this far above the
    /// specimen's top, µm (default on a tissue section: 1, the start `calibrate` and `dissect`
    /// use; on other scenes their own start).
    #[arg(long, requires = "sim")]
    pub plane_above_specimen_um: Option<f64>,
    /// How the tip is found to start tracking: motion-cue (the tool must move; with a
    /// manipulator it first makes a small seeking square, as `calibrate` does), geometric
    /// (one frame), template (needs --template). Default: motion-cue for a steel needle,
    /// geometric for a glass pipette (the motion cue's silhouette needs a tool darker than
    /// what it covers).
    #[arg(long, value_enum)]
    pub detector: Option<DetectorArg>,
    /// Tip template for --detector template (its centre is the tip).
    #[arg(long)]
    pub template: Option<PathBuf>,
    /// The tool: steel (an opaque needle) or glass (a transparent pipette, whose apex is
    /// faint near focus). Default: the rig's (the `pipette` scene's is glass), steel for
    /// --frames.
    #[arg(long, value_enum)]
    pub tool: Option<ToolArg>,
    /// Frame rate of a recorded sequence without truth.json, for timestamps (default 30; a
    /// sequence's truth.json gives its own).
    #[arg(long, requires = "frames", conflicts_with_all = ["sim", "rig"], value_parser = positive_finite)]
    pub fps: Option<f64>,
    /// Record every frame and event into the run folder's `record/` (for `micromanip replay`;
    /// large: a lossless PNG per frame).
    #[arg(long)]
    pub record: bool,
    /// Output folder (must not exist, or be empty, unless --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Write into a non-empty folder.
    #[arg(long)]
    pub overwrite: bool,
}

/// `micromanip focus ...`
#[derive(Debug, Args)]
pub struct FocusArgs {
    /// Self-focus on the simulator: tissue, dfts, clutter or pipette.
    #[arg(long, value_enum)]
    pub sim: Option<SceneArg>,
    /// A rig file (rig.toml) naming the devices to run on, instead of --sim (see
    /// docs/hardware.md; `micromanip devices fake` serves a protocol fake to try it).
    #[arg(long, conflicts_with_all = ["sim", "stack"])]
    pub rig: Option<PathBuf>,
    /// A real z-stack instead: a folder of numbered planes (e.g. stack0.0.jpg … stack0.16.jpg),
    /// in order of height.
    #[arg(long)]
    pub stack: Option<PathBuf>,
    /// Simulator seed.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Simulator config (TOML over the scene's defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Simulator: the tip starts this far above (+) or below (−) the focal plane, µm
    /// (default: 375 at 5x, the DFTS paper's trial; 8 at 40x, five depths of field).
    #[arg(long)]
    pub start_offset_um: Option<f64>,
    /// Search: bracket (coarse bracket, then a fitted focus curve; fewer moves) or dfts (the
    /// DFTS paper's Table I).
    #[arg(long, value_enum, default_value_t = FocusSearchArg::Bracket)]
    pub strategy: FocusSearchArg,
    /// Focus measure: histogram_variance (DFTS), normalized_variance, tenengrad, brenner,
    /// laplacian_variance.
    #[arg(long, value_enum, default_value_t = MeasureArg::Tenengrad)]
    pub measure: MeasureArg,
    /// The tool: steel (sharpest at focus) or glass (a phase object: the dip between halos).
    #[arg(long, value_enum, default_value_t = ToolArg::Steel)]
    pub tool: ToolArg,
    /// Actuation speed the reported time is computed at, µm/s (the DFTS paper: 125).
    #[arg(long, default_value_t = 125.0)]
    pub speed_um_per_s: f64,
    /// Stack: only files whose names start with this (several stacks in one folder).
    #[arg(long, default_value = "")]
    pub prefix: String,
    /// Stack: side of the region of interest centred on the detected tip, px.
    #[arg(long, default_value_t = 32)]
    pub roi_px: u32,
    /// Record every frame and event into the run folder's `record/` (for `micromanip replay`;
    /// large: a lossless PNG per frame).
    #[arg(long)]
    pub record: bool,
    /// Output folder for --sim (must not exist, or be empty, unless --overwrite).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write into a non-empty folder.
    #[arg(long)]
    pub overwrite: bool,
}

/// `micromanip segment ...`
#[derive(Debug, Args)]
pub struct SegmentArgs {
    /// The image (PNG, TIFF or JPEG; RGB for cells).
    #[arg(long)]
    pub image: PathBuf,
    /// Label image to write (16-bit PNG).
    #[arg(long)]
    pub out: PathBuf,
    /// What to segment: cells (whole cells of a 40x H&E section) or nuclei.
    #[arg(long, value_enum, default_value_t = TargetArg::Cells)]
    pub target: TargetArg,
    /// Cells: the image's pixel size, µm (default: the simulator's 40x, 0.203).
    #[arg(long)]
    pub um_per_px: Option<f64>,
    /// Cells: typical cell diameter, µm (default 35).
    #[arg(long)]
    pub cell_diameter_um: Option<f64>,
    /// Nuclei: nucleus radius, px (default: estimated from the image).
    #[arg(long)]
    pub nucleus_radius_px: Option<f64>,
    /// Replace an existing output file.
    #[arg(long)]
    pub overwrite: bool,
}

/// `micromanip score-masks ...`
#[derive(Debug, Args)]
pub struct ScoreMasksArgs {
    /// Predicted label image (8/16-bit PNG or TIFF, 0 = background).
    #[arg(long)]
    pub pred: PathBuf,
    /// True label image of the same size.
    #[arg(long)]
    pub truth: PathBuf,
}

/// `micromanip plan ...`
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The image the masks segment (for the overlay and the size check).
    #[arg(long)]
    pub image: PathBuf,
    /// Instance label image (8/16-bit PNG or TIFF, 0 = background), e.g. from `segment` or
    /// Cellpose.
    #[arg(long)]
    pub masks: Option<PathBuf>,
    /// Manual mode: points clicked along cell outlines, a CSV with the header
    /// `outline,x_px,y_px` (one outline id per cell, not a label used in --masks); each becomes
    /// a smooth closed path enclosing its points.
    #[arg(long)]
    pub clicks: Option<PathBuf>,
    /// Cells of --masks to cut, by label: 3,7,12.
    #[arg(long)]
    pub cells: Option<String>,
    /// Cut every cell (packed neighbours are refused with the reason).
    #[arg(long)]
    pub all: bool,
    /// Cut every cell that is far enough from the others to be cut safely on its own.
    #[arg(long)]
    pub separated: bool,
    /// Calibration file (from `calibrate`): paths also in robot µm, and the pixel size.
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Pixel size, µm (needed without --calib; with it, a value more than 5 % from the
    /// calibration's measured_um_per_px is refused as a conflict).
    #[arg(long)]
    pub um_per_px: Option<f64>,
    /// Width of the needle's groove in the section, µm.
    #[arg(long, default_value_t = 1.12)]
    pub needle_width_um: f64,
    /// Clearance kept between the groove and the cell, µm.
    #[arg(long, default_value_t = 1.0)]
    pub clearance_um: f64,
    /// Tightest turn the needle can follow, radius in µm.
    #[arg(long, default_value_t = 2.0)]
    pub min_turn_radius_um: f64,
    /// Output folder (must not exist, or be empty, unless --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Write into a non-empty folder.
    #[arg(long)]
    pub overwrite: bool,
}

/// `micromanip calibrate ...`
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Simulator scene: tissue, dfts, clutter or pipette.
    #[arg(long, value_enum, required_unless_present = "rig")]
    pub sim: Option<SceneArg>,
    /// A rig file (rig.toml) naming the devices to run on, instead of --sim (see
    /// docs/hardware.md; `micromanip devices fake` serves a protocol fake to try it).
    #[arg(long, conflicts_with = "sim")]
    pub rig: Option<PathBuf>,
    /// The calibration plane (focal plane, and the tip in it) this far above the specimen's
    /// top, µm, so the tip does not cut while calibrating; overrides the config's focal plane
    /// and tip start.
    #[arg(long, default_value_t = 1.0)]
    pub plane_above_specimen_um: f64,
    /// Simulator seed.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Simulator config (TOML over the scene's defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Calibration trajectory: rectangle (4x4 steps), circle (16 points), grid (5x5), cross.
    #[arg(long, value_enum, default_value_t = TrajectoryArg::Rectangle)]
    pub trajectory: TrajectoryArg,
    /// Step between calibration points, µm; shrunk so the trajectory fits the view.
    #[arg(long, default_value_t = 50.0)]
    pub step_um: f64,
    /// Path speed of the moves, µm/s (default: half the view per second).
    #[arg(long)]
    pub speed_um_per_s: Option<f64>,
    /// Frames to wait after a move has ended before measuring.
    #[arg(long, default_value_t = 15)]
    pub settle_frames: u32,
    /// Every point is approached from this far below it in x and y, µm, so the backlash is
    /// taken up the same way each time (0: move straight there).
    #[arg(long, default_value_t = 5.0)]
    pub approach_um: f64,
    /// Still frames whose tip measurements are averaged per point.
    #[arg(long, default_value_t = 5)]
    pub average_frames: u32,
    /// How the tip is found first: motion-cue (the tool makes a small seeking square) or
    /// geometric.
    #[arg(long, value_enum, default_value_t = SeekDetectorArg::MotionCue)]
    pub detector: SeekDetectorArg,
    /// Record every frame and event into the run folder's `record/` (for `micromanip replay`;
    /// large: a lossless PNG per frame).
    #[arg(long)]
    pub record: bool,
    /// Output folder (must not exist, or be empty, unless --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing output folder (only once the new run is complete).
    #[arg(long)]
    pub overwrite: bool,
}

/// `micromanip detect-tip ...`
#[derive(Debug, Args)]
pub struct DetectTipArgs {
    /// The image (PNG, TIFF or JPEG; 8/16-bit grey or RGB).
    #[arg(long)]
    pub image: PathBuf,
    /// geometric: segment the whole tool and take its far end (works on one image, also on
    /// transparent glass pipettes); template: best NCC match of --template (its centre is the
    /// tip); motion-cue: DFTS frame difference + Harris between --previous and --image.
    #[arg(long, value_enum, default_value_t = DetectorArg::Geometric)]
    pub method: DetectorArg,
    /// Tip template for --method template.
    #[arg(long)]
    pub template: Option<PathBuf>,
    /// The earlier frame for --method motion-cue.
    #[arg(long)]
    pub previous: Option<PathBuf>,
    /// The tool, for the geometric detector: steel (an opaque needle) or glass (a transparent
    /// pipette, whose apex is faint near focus).
    #[arg(long, value_enum, default_value_t = ToolArg::Steel)]
    pub tool: ToolArg,
    /// The least confidence (0 to 1) that counts as a tip found. Below it the command fails
    /// (exit 1) and names the best candidate. The detectors' confidences: geometric, the tool's
    /// contrast to noise and elongation (a visible tool scores 0.8 to 1, an empty or textured
    /// frame under 0.1); template, the NCC peak; motion-cue, the silhouette fit's quality.
    #[arg(long, default_value_t = 0.3, value_parser = unit_interval)]
    pub min_confidence: f64,
}

/// A number from 0 to 1.
fn unit_interval(text: &str) -> Result<f64, String> {
    let v: f64 = text.parse().map_err(|e| format!("{e}"))?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} is not between 0 and 1"))
    }
}

/// Options shared by every simulator command.
#[derive(Debug, Args, Clone)]
pub struct SceneArgs {
    /// Scene preset: tissue (40x H&E section, steel needle), dfts (5x clean dish),
    /// clutter (5x, heavy blur and debris), pipette (40x, transparent glass pipette).
    #[arg(long, value_enum, default_value_t = SceneArg::Tissue)]
    pub scene: SceneArg,
    /// Random seed: the same seed and config give byte-identical frames.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// TOML file laid over the scene's defaults (see `micromanip sim config`).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// `micromanip sim ...`
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Print the scene's configuration as TOML, every key documented with its range.
    Config {
        /// Scene preset: tissue, dfts, clutter, pipette, or embryo (`deform`'s scene).
        #[arg(long, value_enum, default_value_t = ConfigSceneArg::Tissue)]
        scene: ConfigSceneArg,
        /// TOML file laid over the scene's defaults, checked and printed in full.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Render one frame to a PNG.
    Render {
        /// Scene and overrides.
        #[command(flatten)]
        scene: SceneArgs,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
        /// Raise the tip this far above the focal plane before rendering, µm.
        #[arg(long, default_value_t = 0.0)]
        focus_offset_um: f64,
        /// Replace an existing file.
        #[arg(long)]
        overwrite: bool,
    },
    /// Record a sequence: PNG frames `frame_NNNNN.png`, `truth.csv` (per-frame true tip),
    /// `config.toml` (replays the same scene with `--config`), `truth.json` (scale, true
    /// camera-robot transform, cells) and, for tissue, `truth/labels.png` (true cell masks).
    Record {
        /// Scene and overrides.
        #[command(flatten)]
        scene: SceneArgs,
        /// Tool motion: line, square, circle, still, steps.
        #[arg(long, value_enum, default_value_t = MotionArg::Square)]
        motion: MotionArg,
        /// Number of frames (at most 108000, an hour at 30 frames/s).
        #[arg(long, default_value_t = 300)]
        frames: u64,
        /// Size of the motion (line length, square side, circle diameter, grid side), µm;
        /// default: 40 % of the smaller side of the field of view.
        #[arg(long)]
        size_um: Option<f64>,
        /// Path speed, µm/s; default: the motion's size per second.
        #[arg(long)]
        speed_um_per_s: Option<f64>,
        /// Points per side of the `steps` grid.
        #[arg(long, default_value_t = 4)]
        grid_points: u32,
        /// Frames to hold at each `steps` point after it settles.
        #[arg(long, default_value_t = 10)]
        settle_frames: u32,
        /// Start the tip this far above (+) or below (−) its start height, µm (tissue: in
        /// focus, 1 µm above the section; see --plane-above-specimen-um).
        #[arg(long, default_value_t = 0.0)]
        focus_offset_um: f64,
        /// Start with the focal plane, and the tip in it, this far above the specimen's top,
        /// µm (default on a tissue section: 1, the start `calibrate`, `dissect` and `track`
        /// use; on other scenes their own start).
        #[arg(long)]
        plane_above_specimen_um: Option<f64>,
        /// Output folder (must not exist, or be empty, unless --overwrite).
        #[arg(long)]
        out: PathBuf,
        /// Replace an existing output folder whole (only once the new recording is complete).
        #[arg(long)]
        overwrite: bool,
    },
}

/// `micromanip bench ...`
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Time the deformation pipeline per step on simulated 1280x1024 embryo frames, and the
    /// Snake alone on the baseline's embryo frame (scikit-image's active_contour).
    Deform(BenchDeformArgs),
    /// Time the simulator's frame rendering (the budget: 5 ms at 1280x1024 on one core).
    Sim {
        /// Scene and overrides.
        #[command(flatten)]
        scene: SceneArgs,
        /// Timed repetitions.
        #[arg(long, default_value_t = 60)]
        reps: u32,
    },
    /// Time the vision operations on a recorded sequence and a template, with op names as in
    /// `bench/baselines/` so the lines join with the OpenCV baselines on (op, size, threads).
    Vision(BenchVisionArgs),
    /// Time the MPC step (eq. 14) on the MPC problem of `bench/baselines/` (manifest.json and
    /// mpc_ref.csv), beside the proportional servo; JSON lines like `bench vision`.
    Control(BenchControlArgs),
}

/// `micromanip bench control ...`
#[derive(Debug, Args)]
pub struct BenchControlArgs {
    /// Folder with `manifest.json` (its `mpc` entry) and the reference CSV, as
    /// `bench/baselines/make_inputs.py` writes it.
    #[arg(long)]
    pub inputs: PathBuf,
    /// Timed passes of the closed loop (at least 3), after one warm-up pass.
    #[arg(long, default_value_t = 20)]
    pub passes: usize,
    /// Threads (the controller is single-threaded; other values are refused).
    #[arg(long, default_value_t = 1)]
    pub threads: u32,
}

/// `micromanip bench vision ...`
#[derive(Debug, Args)]
pub struct BenchVisionArgs {
    /// Folder of frames (PNG/TIFF, as `sim record` or `bench/baselines/make_inputs.py` write).
    #[arg(long)]
    pub frames: PathBuf,
    /// Template image (e.g. a 64x64 crop at the tip).
    #[arg(long)]
    pub template: PathBuf,
    /// Threads (the operations are single-threaded; other values are refused for now).
    #[arg(long, default_value_t = 1)]
    pub threads: u32,
    /// Approximate seconds of timing per operation.
    #[arg(long, default_value_t = 1.0)]
    pub target_s: f64,
}

/// `micromanip bench deform ...`
#[derive(Debug, Args)]
pub struct BenchDeformArgs {
    /// The baseline inputs (bench/baselines/make_inputs.py): embryo_400x400.png and
    /// manifest.json for the Snake line; without it only the pipeline lines are printed.
    #[arg(long)]
    pub inputs: Option<PathBuf>,
    /// Simulator seed of the embryo.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Timed passes over the indentation run (81 frames each).
    #[arg(long, default_value_t = 3)]
    pub passes: u32,
}

/// A simulator scene (`--sim`, `--scene`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SceneArg {
    /// 40x bright-field H&E section with a steel microneedle (the dissection paper).
    Tissue,
    /// 5x clean dish with a microneedle (the DFTS paper's clean condition).
    Dfts,
    /// 5x with heavy blur and debris (the DFTS paper's adverse condition).
    Clutter,
    /// 40x bath with a transparent glass pipette.
    Pipette,
}

impl From<SceneArg> for Scene {
    fn from(a: SceneArg) -> Self {
        match a {
            SceneArg::Tissue => Scene::Tissue,
            SceneArg::Dfts => Scene::Dfts,
            SceneArg::Clutter => Scene::Clutter,
            SceneArg::Pipette => Scene::Pipette,
        }
    }
}

impl From<Scene> for SceneArg {
    fn from(s: Scene) -> Self {
        match s {
            Scene::Tissue => SceneArg::Tissue,
            Scene::Dfts => SceneArg::Dfts,
            Scene::Clutter => SceneArg::Clutter,
            Scene::Pipette => SceneArg::Pipette,
        }
    }
}

/// Every scene with a configuration (`sim config --scene`): the rig scenes and `embryo`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ConfigSceneArg {
    /// 40x bright-field H&E section with a steel microneedle.
    Tissue,
    /// 5x clean dish with a microneedle.
    Dfts,
    /// 5x with heavy blur and debris.
    Clutter,
    /// 40x bath with a transparent glass pipette.
    Pipette,
    /// Embryo microinjection (`deform --sim embryo`).
    Embryo,
}

/// The embryo microinjection scene (`deform --sim`), not one of the rig scenes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum EmbryoSceneArg {
    /// Zebrafish embryos held by suction, an injection pipette pressing in (Karimirad et al.).
    Embryo,
}

/// A calibration trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TrajectoryArg {
    /// 4x4 steps around a rectangle.
    Rectangle,
    /// 16 points on a circle.
    Circle,
    /// A 5x5 grid.
    Grid,
    /// A cross.
    Cross,
}

impl From<TrajectoryArg> for TrajectoryShape {
    fn from(a: TrajectoryArg) -> Self {
        match a {
            TrajectoryArg::Rectangle => TrajectoryShape::Rectangle,
            TrajectoryArg::Circle => TrajectoryShape::Circle,
            TrajectoryArg::Grid => TrajectoryShape::Grid,
            TrajectoryArg::Cross => TrajectoryShape::Cross,
        }
    }
}

/// A detector that finds the tip while the tool moves or in one frame (no template).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SeekDetectorArg {
    /// The DFTS motion cue (the tool makes a small seeking square).
    MotionCue,
    /// The whole tool segmented in one frame.
    Geometric,
}

impl From<SeekDetectorArg> for DetectorKind {
    fn from(a: SeekDetectorArg) -> Self {
        match a {
            SeekDetectorArg::MotionCue => DetectorKind::MotionCue,
            SeekDetectorArg::Geometric => DetectorKind::Geometric,
        }
    }
}

/// Any tip detector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DetectorArg {
    /// The DFTS motion cue (the tool must move).
    MotionCue,
    /// The whole tool segmented in one frame.
    Geometric,
    /// The best NCC match of --template.
    Template,
}

impl From<DetectorArg> for DetectorKind {
    fn from(a: DetectorArg) -> Self {
        match a {
            DetectorArg::MotionCue => DetectorKind::MotionCue,
            DetectorArg::Geometric => DetectorKind::Geometric,
            DetectorArg::Template => DetectorKind::Template,
        }
    }
}

/// The tool.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ToolArg {
    /// An opaque steel needle.
    Steel,
    /// A transparent glass pipette.
    Glass,
}

impl From<ToolArg> for ToolKind {
    fn from(a: ToolArg) -> Self {
        match a {
            ToolArg::Steel => ToolKind::Steel,
            ToolArg::Glass => ToolKind::Glass,
        }
    }
}

/// A trial figure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TrialArg {
    /// A square.
    Rectangle,
    /// A circle.
    Circle,
}

impl From<TrialArg> for Trial {
    fn from(a: TrialArg) -> Self {
        match a {
            TrialArg::Rectangle => Trial::Rectangle,
            TrialArg::Circle => Trial::Circle,
        }
    }
}

/// A path follower.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ControllerArg {
    /// Eq. 14 model-predictive following.
    Mpc,
    /// The proportional visual servo.
    Pservo,
}

impl From<ControllerArg> for PathController {
    fn from(a: ControllerArg) -> Self {
        match a {
            ControllerArg::Mpc => PathController::Mpc,
            ControllerArg::Pservo => PathController::Pservo,
        }
    }
}

/// A self-focus search.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FocusSearchArg {
    /// Coarse bracket, then a fitted focus curve.
    Bracket,
    /// The DFTS paper's Table I.
    Dfts,
}

impl From<FocusSearchArg> for FocusStrategy {
    fn from(a: FocusSearchArg) -> Self {
        match a {
            FocusSearchArg::Bracket => FocusStrategy::Bracket,
            FocusSearchArg::Dfts => FocusStrategy::Dfts,
        }
    }
}

/// Depth compensation while moving.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DepthArg {
    /// The paper's rule.
    Step,
    /// Dither.
    Dither,
    /// None.
    None,
}

impl From<DepthArg> for DepthCompensation {
    fn from(a: DepthArg) -> Self {
        match a {
            DepthArg::Step => DepthCompensation::Step,
            DepthArg::Dither => DepthCompensation::Dither,
            DepthArg::None => DepthCompensation::None,
        }
    }
}

/// A focus measure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
#[value(rename_all = "snake_case")]
pub enum MeasureArg {
    /// DFTS σ_hist.
    HistogramVariance,
    /// Normalised variance.
    NormalizedVariance,
    /// Tenengrad.
    Tenengrad,
    /// Brenner's gradient.
    Brenner,
    /// Variance of the Laplacian.
    LaplacianVariance,
}

impl From<MeasureArg> for Measure {
    fn from(a: MeasureArg) -> Self {
        match a {
            MeasureArg::HistogramVariance => Measure::HistogramVariance,
            MeasureArg::NormalizedVariance => Measure::NormalizedVariance,
            MeasureArg::Tenengrad => Measure::Tenengrad,
            MeasureArg::Brenner => Measure::Brenner,
            MeasureArg::LaplacianVariance => Measure::LaplacianVariance,
        }
    }
}

/// The curve fitted at each pipette edge for the dimple angle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DimpleFitArg {
    /// A circle over 4–50 px.
    Circle,
    /// The paper's quadratic over 4–25 px.
    Quadratic,
}

impl From<DimpleFitArg> for DimpleFit {
    fn from(a: DimpleFitArg) -> Self {
        match a {
            DimpleFitArg::Circle => DimpleFit::Circle,
            DimpleFitArg::Quadratic => DimpleFit::Quadratic,
        }
    }
}

/// `micromanip survey ...`
#[derive(Debug, Subcommand)]
pub enum SurveyCommand {
    /// The dissection workflow per seed (each seed a run folder `seed_NNNN/`), summarised in
    /// summary.json, summary.md (per seed: cells, outcomes, path error mean and max, lost-tip
    /// recoveries, frames lost, time) and summary.svg.
    Dissect(SurveyDissectArgs),
}

/// `micromanip survey dissect ...`
#[derive(Debug, Args)]
pub struct SurveyDissectArgs {
    /// Seeds: A-B, or A,B,C, or a mix (1-5,9).
    #[arg(long)]
    pub seeds: String,
    /// Seeds run at once (each on one core).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Simulator scene with a section to cut.
    #[arg(long, value_enum, default_value_t = SceneArg::Tissue)]
    pub sim: SceneArg,
    /// Simulator config laid over the scene's defaults (e.g. a specimen variety).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The quick preset: 640x512 frames (the CI's size).
    #[arg(long)]
    pub quick: bool,
    /// Follow a trial figure instead of cells: rectangle or circle.
    #[arg(long, value_enum)]
    pub trial: Option<TrialArg>,
    /// Cut at most this many cells per seed.
    #[arg(long, default_value_t = 3)]
    pub max_cells: usize,
    /// Path speed, µm/s.
    #[arg(long, default_value_t = 10.0)]
    pub speed_um_per_s: f64,
    /// The path follower.
    #[arg(long, value_enum, default_value_t = ControllerArg::Mpc)]
    pub controller: ControllerArg,
    /// Output folder (must not exist, or be empty, unless --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing output folder (only once the new survey is complete).
    #[arg(long)]
    pub overwrite: bool,
}

/// What `segment` finds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TargetArg {
    /// Whole cells of a 40x H&E section.
    Cells,
    /// Nuclei.
    Nuclei,
}

/// A scripted tool motion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MotionArg {
    /// Back and forth along the robot's x axis.
    Line,
    /// Around a square.
    Square,
    /// Around a circle.
    Circle,
    /// No motion.
    Still,
    /// Settled moves to the points of a grid.
    Steps,
}

impl From<MotionArg> for mm_rig::script::MotionKind {
    fn from(a: MotionArg) -> Self {
        use mm_rig::script::MotionKind;
        match a {
            MotionArg::Line => MotionKind::Line,
            MotionArg::Square => MotionKind::Square,
            MotionArg::Circle => MotionKind::Circle,
            MotionArg::Still => MotionKind::Still,
            MotionArg::Steps => MotionKind::Steps,
        }
    }
}

/// `micromanip devices ...`
#[derive(Debug, Subcommand)]
pub enum DevicesCommand {
    /// List serial ports, the Sensapex units answering at the given addresses (unicast, never
    /// a broadcast) and, in a build with GenICam support, the GenICam cameras.
    List {
        /// Sensapex addresses to ping (ip or ip:port; repeatable). A rig file's address is
        /// pinged too.
        #[arg(long = "sensapex")]
        sensapex: Vec<String>,
        /// A rig file whose manipulator address to ping.
        #[arg(long)]
        rig: Option<PathBuf>,
        /// How long to wait for answers, ms.
        #[arg(long, default_value_t = 300)]
        wait_ms: u64,
        /// Also run Aravis's GenICam discovery: USB3 Vision cameras on the USB bus and GigE
        /// Vision cameras by a broadcast on every network interface (builds with the `genicam`
        /// feature). Off by default: micromanip sends no broadcast unless asked.
        #[arg(long)]
        discover_cameras: bool,
    },
    /// Connect to each device of a rig file without moving anything and print its model,
    /// firmware, position and image format.
    Probe {
        /// The rig file.
        #[arg(long)]
        rig: PathBuf,
    },
    /// Small explicit moves from the terminal, through the rig file's limits: each line is
    /// an axis and a step (`x 5`, `z -2.5`); an empty line or any key while a move runs
    /// stops it; `q` ends.
    Jog {
        /// The rig file.
        #[arg(long)]
        rig: PathBuf,
        /// Largest step accepted, µm.
        #[arg(long, default_value_t = 50.0)]
        max_step_um: f64,
        /// Jog speed, µm/s (clamped by the rig file's limits).
        #[arg(long, default_value_t = 20.0)]
        speed_um_per_s: f64,
    },
    /// Move each axis out and back by a small step at low speed and report the measured steps.
    Check {
        /// The rig file.
        #[arg(long)]
        rig: PathBuf,
        /// Step, µm.
        #[arg(long, default_value_t = 5.0)]
        step_um: f64,
        /// Speed, µm/s (clamped by the rig file's limits; a Sutter needs at least 81.25).
        #[arg(long, default_value_t = 10.0)]
        speed_um_per_s: f64,
    },
    /// Run a protocol fake until Ctrl-C and print the rig-file lines that reach it.
    Fake {
        /// Which device: sensapex, scientifica or sutter.
        #[arg(value_enum)]
        device: FakeDevice,
        /// Sensapex: the loopback address and port to listen on.
        #[arg(long, default_value = "127.0.0.1:55555")]
        listen: String,
        /// Scientifica, Sutter: serve on a pty (the only choice; printed as the port).
        #[arg(long)]
        pty: bool,
    },
}

/// A protocol fake of `micromanip devices fake`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FakeDevice {
    /// Sensapex uMp over UDP.
    Sensapex,
    /// Scientifica LinLab over a pty.
    Scientifica,
    /// Sutter MPC-200 over a pty.
    Sutter,
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use clap::error::ErrorKind;
    use clap::Parser;

    use super::*;

    fn serve(args: &[&str]) -> Result<ServeArgs, clap::Error> {
        let mut all = vec!["micromanip", "serve"];
        all.extend_from_slice(args);
        Cli::try_parse_from(all).map(|cli| match cli.command {
            Command::Serve(a) => a,
            other => panic!("{other:?}"),
        })
    }

    #[test]
    fn serve_takes_a_known_scene_or_a_rig_file_but_not_both() {
        let a = serve(&[]).unwrap();
        assert_eq!((a.sim, a.rig), (SceneArg::Tissue, None));
        let a = serve(&["--sim", "clutter"]).unwrap();
        assert_eq!(Scene::from(a.sim), Scene::Clutter);
        let a = serve(&["--rig", "rig.toml"]).unwrap();
        assert_eq!(a.rig.as_deref(), Some(std::path::Path::new("rig.toml")));
        let e = serve(&["--sim", "embryo"]).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::InvalidValue);
        assert!(e.to_string().contains("pipette"), "{e}");
        let e = serve(&["--sim", "dfts", "--rig", "rig.toml"]).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::ArgumentConflict);
        for scene in Scene::ALL {
            assert_eq!(Scene::from(SceneArg::from(scene)), scene);
        }
    }
}
