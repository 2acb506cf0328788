//! `micromanip bench vision`: times mm-vision's per-frame operations on a folder of frames and
//! a template, the way `bench/baselines/baseline_cv.py` times OpenCV's, and prints one JSON line
//! per operation (`op`, `size`, `median_us`, `min_us`, `reps`, `threads`), so the two sides join
//! on (op, size, threads). On Linux, timed loops of 100 ms or more also get `cpu_wall`, process
//! CPU time over wall time: below 1 the process was descheduled (another load on the machine).
//!
//! # Method (as `baseline_cv.py`)
//! Each operation is called 5 times (untimed), once more to estimate its cost, then
//! `reps = clamp(target_s / estimate, 25, 20000)` times, each call timed on its own.
//! Inputs cycle from call to call: call `r` works on frame `k = 1 + r mod (n − 1)` (and `k − 1`
//! for the difference ops). Every buffer is allocated before timing, so the figures are the
//! steady-state cost. Anything an operation needs that the OpenCV side does not do (starting
//! a tracker, converting colour frames to grey) happens outside the timed part.
//!
//! # Where the tracking window goes
//! As `baseline_cv.py`: the 128×128 window for frame `k` has its top-left corner at
//! `round(tip_{k−1}) − 64`, the previous frame's true tip rounded half to even (Python's
//! `round`), taken from a `gt_tips.csv` in the frames' folder or its parent (as
//! `make_inputs.py` writes it). Without one, the tip is replaced by the template's centre at the
//! full-frame best match in frame `k − 1` (found before timing), and a note says so on stderr.
//!
//! # Operations
//! Names equal `baseline_cv.py`'s where the work is the same; the others are ours alone.
//!
//! | op | what is timed |
//! |---|---|
//! | `harness/noop` | two clock readings |
//! | `match_template_full/{ccoeff,sqdiff}_normed+minMaxLoc` | [`Matcher::score_map_full`] + [`ScoreMap::peak`] |
//! | `match_template_full/ccoeff_normed+coarse_to_fine` | [`Matcher::find_best_full`] (ours) |
//! | `minMaxLoc/score_map` | [`ScoreMap::peak`] of a full-frame NCC map |
//! | `match_template_win128/{ccoeff,sqdiff}_normed+minMaxLoc` | [`Matcher::score_map_window`] + [`ScoreMap::peak`] |
//! | `match_template_win128/ccoeff_normed+coarse_to_fine` | [`Matcher::best_in_window`] (ours) |
//! | `track_step` | [`Tracker::step`]: Kalman predict, window search, sub-pixel alignment, update (ours) |
//! | `absdiff`, `cornerHarris/b2k3`, `argmax/f32` | [`abs_diff_into`], [`Harris::response_u8_into`], [`strongest_corner`] |
//! | `motion_cue/absdiff+cornerHarris+argmax` | the three above in a row, on frames `k`, `k − 1` |
//! | `motion_cue/detector_push` | [`MotionCueDetector::push`], default configuration (ours) |
//! | `gaussian_blur/5x5` | [`gaussian_blur_5x5_into`] |
//! | `imread/png_gray` | [`ReplayCamera`] decoding a frame file (8-bit grey PNG frames only) |
//! | `kalman_cv4/filterpy/predict+update` | [`KalmanFilter::predict`] + [`KalmanFilter::update`] |
//!
//! The Kalman filter gets filterpy's set-up (`dt` = 1, discrete white acceleration of
//! variance 0.5, `R` = 0.25 px²) and the measurements of `kalman_meas.csv` when it lies beside
//! `gt_tips.csv`, else the window centres above.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use mm_core::{Clock, Frame, ImageView, PixelFormat, Pixels, Point2, Px, RealClock, Timestamp};
use mm_rig::{Camera, ReplayCamera};
use mm_vision::filters::{abs_diff_into, gaussian_blur_5x5_into, BlurScratch, Plane};
use mm_vision::harris::{strongest_corner, Harris, HarrisParams, PeakSearch};
use mm_vision::kalman::{KalmanFilter, KalmanParams, ProcessNoise};
use mm_vision::matching::{Matcher, Method, ScoreMap, SearchWindow, Template};
use mm_vision::motion_cue::{MotionCueConfig, MotionCueDetector};
use mm_vision::tracker::{TrackState, Tracker, TrackerParams};

use crate::cli::BenchVisionArgs;
use crate::input::read_frame;

/// Untimed calls before the estimate (`baseline_cv.py --warmup`).
const WARM_UP_CALLS: usize = 5;
/// Fewest timed calls (`--min-reps`).
const MIN_REPS: usize = 25;
/// Most timed calls (`--max-reps`).
const MAX_REPS: usize = 20_000;
/// Floor of the cost estimate, seconds, so a free operation does not divide by zero.
const MIN_ESTIMATE_S: f64 = 1e-7;
/// Side of the tracking window, px (`win` in `baseline_cv.py`).
const WINDOW_SIDE: u32 = 128;
/// Frame rate assumed for the timestamps the tracker and the motion cue see.
const FRAMES_PER_S: f64 = 30.0;
/// Ground-truth tips, as `make_inputs.py` writes them.
const GROUND_TRUTH_FILE: &str = "gt_tips.csv";
/// Noisy tip measurements for the Kalman filter, beside [`GROUND_TRUTH_FILE`].
const KALMAN_FILE: &str = "kalman_meas.csv";
/// filterpy's set-up in `baseline_cv.py` (`kalman_matrices`): a step is one frame.
const KALMAN_DT_S: f64 = 1.0;
/// Variance of the acceleration per step, (px/frame²)².
const KALMAN_ACCELERATION_VARIANCE: f64 = 0.5;
/// Standard deviation of a measurement, px.
const KALMAN_MEASUREMENT_SIGMA_PX: f64 = 0.5;
/// Initial velocity variance, (px/frame)² (`P0`).
const KALMAN_INITIAL_VELOCITY_VARIANCE: f64 = 10.0;
/// The kernel's CPU time advances at scheduler ticks (1–4 ms): over a shorter timed loop the
/// `cpu_wall` ratio would be noise, so it is left out.
const MIN_CPU_WALL_SPAN: Duration = Duration::from_millis(100);
/// Nanoseconds per microsecond: figures are written in microseconds to the nanosecond.
const NANOS_PER_MICRO: f64 = 1e3;

/// Runs `bench vision`.
pub fn run(args: &BenchVisionArgs) -> Result<()> {
    let settings = Settings::from_args(args)?;
    let inputs = Inputs::load(&args.frames, &args.template)?;
    let bench = Bench {
        clock: RealClock::new(),
        settings,
    };
    bench.noop()?;
    bench.template_ops(&inputs)?;
    bench.image_ops(&inputs)?;
    bench.kalman(&inputs)?;
    Ok(())
}

/// Validated timing settings.
#[derive(Clone, Copy, Debug)]
struct Settings {
    target_s: f64,
    threads: u32,
}

impl Settings {
    fn from_args(args: &BenchVisionArgs) -> Result<Self> {
        if args.threads != 1 {
            bail!(
                "--threads {}: only 1 is supported (every vision operation runs on one thread)",
                args.threads
            );
        }
        if !(args.target_s.is_finite() && args.target_s > 0.0) {
            bail!(
                "--target-s {}: must be a positive number of seconds",
                args.target_s
            );
        }
        Ok(Self {
            target_s: args.target_s,
            threads: args.threads,
        })
    }
}

/// The frames (8-bit grey), the template and where the tracking window goes.
struct Inputs {
    frames: Vec<Frame>,
    /// The frames' folder when they are 8-bit grey PNG files, the only kind `imread/png_gray`
    /// measures.
    grey_png_folder: Option<PathBuf>,
    template: Template,
    width: u32,
    height: u32,
    /// Per frame, the point the next frame's window is centred on.
    window_centres: Vec<Point2<Px>>,
    /// Measurements for the Kalman filter.
    kalman_measurements: Vec<Point2<Px>>,
}

impl Inputs {
    fn load(folder: &Path, template_path: &Path) -> Result<Self> {
        let mut camera = ReplayCamera::open(folder)
            .with_context(|| format!("--frames: cannot open the frames in {}", folder.display()))?;
        if camera.len() < 2 {
            bail!(
                "--frames: the sequence ops need at least 2 frames, found {}: {}",
                camera.len(),
                folder.display()
            );
        }
        let format = camera.format();
        let (width, height) = (format.width, format.height);
        let mut frames = Vec::with_capacity(camera.len());
        let mut grabbed = Frame::new(width, height, format.pixel_format)?;
        for _ in 0..camera.len() {
            camera.grab(&mut grabbed)?;
            frames.push(grey_copy(&grabbed)?);
        }
        let paths = camera.paths().to_vec();
        let grey_png = format.pixel_format == PixelFormat::Gray8
            && paths.iter().all(|p| {
                p.extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| e.eq_ignore_ascii_case("png"))
            });
        let grey_png_folder = grey_png.then(|| folder.to_path_buf());

        let template_frame = grey_copy(&read_frame(template_path).context("--template")?)?;
        if template_frame.width() > width || template_frame.height() > height {
            bail!(
                "--template is {}x{}, larger than the {width}x{height} frames: {}",
                template_frame.width(),
                template_frame.height(),
                template_path.display()
            );
        }
        let template = Template::new(template_frame.gray8()?)
            .with_context(|| format!("--template: {}", template_path.display()))?;
        if template.variance() == 0.0 {
            bail!(
                "--template is constant: normalised cross-correlation needs texture: {}",
                template_path.display()
            );
        }

        let truth = GroundTruth::find(folder, &paths)?;
        let window_centres = match &truth {
            Some(t) => t.tips.clone(),
            None => {
                eprintln!(
                    "note: no {GROUND_TRUTH_FILE} for these frames in {} or its parent: tracking \
                     windows are centred on the previous frame's best full-frame match",
                    folder.display()
                );
                best_match_centres(&frames, &template)?
            }
        };
        let kalman_measurements = match truth.as_ref().map(|t| t.folder.join(KALMAN_FILE)) {
            Some(path) if path.is_file() => read_kalman_measurements(&path)?,
            _ => window_centres.clone(),
        };
        Ok(Self {
            frames,
            grey_png_folder,
            template,
            width,
            height,
            window_centres,
            kalman_measurements,
        })
    }

    fn size(&self) -> String {
        format!("{}x{}", self.width, self.height)
    }

    /// Frame `k` as a grey view.
    fn view(&self, k: usize) -> ImageView<'_, u8> {
        self.frames[k]
            .gray8()
            .expect("frames are stored as 8-bit grey (grey_copy)")
    }

    /// The frame call `rep` works on: `1 + rep mod (n − 1)`, as `baseline_cv.py`.
    fn cycled(&self, rep: usize) -> usize {
        1 + rep % (self.frames.len() - 1)
    }

    /// The 128×128 window for frame `k`: top-left at the previous frame's tip, rounded half to
    /// even as Python's `round`, minus 64.
    fn window_for(&self, k: usize) -> SearchWindow {
        let centre = self.window_centres[k - 1];
        let half = i64::from(WINDOW_SIDE / 2);
        // |coordinates| are far below 2^53 (they are inside a frame), so the casts are exact.
        SearchWindow::new(
            centre.x.round_ties_even() as i64 - half,
            centre.y.round_ties_even() as i64 - half,
            WINDOW_SIDE,
            WINDOW_SIDE,
        )
    }
}

/// An 8-bit grey copy of `frame` (luminance of RGB, 16-bit scaled by its bit depth).
fn grey_copy(frame: &Frame) -> Result<Frame> {
    let mut luma = Vec::new();
    frame.luma8_into(&mut luma);
    Ok(Frame::from_pixels(
        frame.width(),
        frame.height(),
        Pixels::Gray8(luma),
    )?)
}

/// The template's centre at the full-frame best match of every frame.
fn best_match_centres(frames: &[Frame], template: &Template) -> Result<Vec<Point2<Px>>> {
    let mut matcher = Matcher::new(Method::CcoeffNormed);
    let mut map = ScoreMap::new();
    let mut centres = Vec::with_capacity(frames.len());
    for frame in frames {
        matcher.score_map_full(frame.gray8()?, template, &mut map)?;
        let peak = map.peak().context("empty score map")?;
        centres.push(peak.position);
    }
    Ok(centres)
}

/// True tips of the frames, from a `gt_tips.csv`.
struct GroundTruth {
    /// The folder holding the file (its `file` column is relative to it).
    folder: PathBuf,
    tips: Vec<Point2<Px>>,
}

impl GroundTruth {
    /// Reads `gt_tips.csv` from `folder` or its parent; `None` when neither has one or the one
    /// found does not list every frame (with a note on stderr).
    fn find(folder: &Path, frame_paths: &[PathBuf]) -> Result<Option<Self>> {
        let parent = folder.canonicalize()?.parent().map(Path::to_path_buf);
        let mut candidates = std::iter::once(folder.to_path_buf()).chain(parent);
        let Some(truth_folder) = candidates.find(|dir| dir.join(GROUND_TRUTH_FILE).is_file()) else {
            return Ok(None);
        };
        let path = truth_folder.join(GROUND_TRUTH_FILE);
        let rows = read_csv(&path, &["file", "tip_x", "tip_y"])?;
        let mut by_file = std::collections::HashMap::new();
        for row in &rows {
            let file = truth_folder.join(&row[0]);
            // Rows for other sizes name files that are not here; skip them.
            if let Ok(file) = file.canonicalize() {
                by_file.insert(file, Point2::new(parse(&row[1], &path)?, parse(&row[2], &path)?));
            }
        }
        let mut tips = Vec::with_capacity(frame_paths.len());
        for frame_path in frame_paths {
            match by_file.get(&frame_path.canonicalize()?) {
                Some(&tip) => tips.push(tip),
                None => {
                    eprintln!(
                        "note: {} has no row for {}; ignoring it",
                        path.display(),
                        frame_path.display()
                    );
                    return Ok(None);
                }
            }
        }
        Ok(Some(Self {
            folder: truth_folder,
            tips,
        }))
    }
}

/// The `zx`, `zy` columns of `kalman_meas.csv`.
fn read_kalman_measurements(path: &Path) -> Result<Vec<Point2<Px>>> {
    let rows = read_csv(path, &["zx", "zy"])?;
    if rows.is_empty() {
        bail!("no measurements in {}", path.display());
    }
    rows.iter()
        .map(|row| Ok(Point2::new(parse(&row[0], path)?, parse(&row[1], path)?)))
        .collect()
}

/// The named columns of every row of a small comma-separated file with a header line.
fn read_csv(path: &Path, columns: &[&str]) -> Result<Vec<Vec<String>>> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let header = reader
        .headers()
        .with_context(|| format!("cannot read the header of {}", path.display()))?;
    let mut indices = Vec::with_capacity(columns.len());
    for column in columns {
        let Some(index) = header.iter().position(|h| h == *column) else {
            bail!("no column {column:?} in the header of {}", path.display());
        };
        indices.push(index);
    }
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.with_context(|| format!("cannot read {}", path.display()))?;
        let line = record.position().map_or(0, csv::Position::line);
        let mut row = Vec::with_capacity(indices.len());
        for &index in &indices {
            let Some(field) = record.get(index) else {
                bail!("line {line} has too few fields: {}", path.display());
            };
            row.push(field.to_string());
        }
        rows.push(row);
    }
    Ok(rows)
}

fn parse(field: &str, path: &Path) -> Result<f64> {
    let value: f64 = field
        .parse()
        .with_context(|| format!("{field:?} is not a number: {}", path.display()))?;
    if !value.is_finite() {
        bail!("{field:?} is not a finite number: {}", path.display());
    }
    Ok(value)
}

/// When frame `k` of a pass was taken, at [`FRAMES_PER_S`].
fn time_of_frame(k: usize) -> Result<Timestamp> {
    Ok(Timestamp::try_from_secs(k as f64 / FRAMES_PER_S)?)
}

/// Runs `work` and measures it alone.
fn timed<R>(clock: &RealClock, work: impl FnOnce() -> R) -> (R, Duration) {
    let start = clock.now();
    let result = black_box(work());
    (result, clock.now().saturating_since(start))
}

/// CPU time this process has run, from `/proc/self/schedstat` (Linux; the process is one
/// thread); `None` elsewhere.
fn process_cpu_time() -> Option<Duration> {
    let text = std::fs::read_to_string("/proc/self/schedstat").ok()?;
    let nanos = text.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(nanos))
}

/// The timing loop and the JSON lines.
struct Bench {
    clock: RealClock,
    settings: Settings,
}

impl Bench {
    /// Times `call(rep)`, which returns the duration of its timed part, and prints the line.
    fn time_op(&self, op: &str, size: &str, mut call: impl FnMut(usize) -> Result<Duration>) -> Result<()> {
        let context = || format!("{op} ({size})");
        for rep in 0..WARM_UP_CALLS {
            call(rep).with_context(context)?;
        }
        let estimate = call(WARM_UP_CALLS).with_context(context)?;
        let reps = (self.settings.target_s / estimate.as_secs_f64().max(MIN_ESTIMATE_S))
            .clamp(MIN_REPS as f64, MAX_REPS as f64) as usize;
        let mut times = Vec::with_capacity(reps);
        let cpu_start = process_cpu_time();
        let wall_start = self.clock.now();
        for rep in 0..reps {
            times.push(call(rep).with_context(context)?);
        }
        let wall = self.clock.now().saturating_since(wall_start);
        let cpu_wall = match (cpu_start, process_cpu_time()) {
            (Some(a), Some(b)) if wall >= MIN_CPU_WALL_SPAN => Some(round_to(
                b.saturating_sub(a).as_secs_f64() / wall.as_secs_f64(),
                100.0,
            )),
            _ => None,
        };
        times.sort_unstable();
        let micros = |d: Duration| d.as_nanos() as f64 / NANOS_PER_MICRO;
        let middle = times.len() / 2;
        // As numpy's median: the mean of the two middle values for an even count.
        let median = if times.len() % 2 == 0 {
            0.5 * (micros(times[middle - 1]) + micros(times[middle]))
        } else {
            micros(times[middle])
        };
        let mut line = serde_json::json!({
            "op": op,
            "size": size,
            "median_us": round_to(median, NANOS_PER_MICRO),
            "min_us": round_to(micros(times[0]), NANOS_PER_MICRO),
            "reps": reps,
            "threads": self.settings.threads,
        });
        if let Some(ratio) = cpu_wall {
            line["cpu_wall"] = ratio.into();
        }
        println!("{line}");
        Ok(())
    }

    /// `harness/noop`: the cost of the timing itself.
    fn noop(&self) -> Result<()> {
        self.time_op("harness/noop", "-", |_| Ok(timed(&self.clock, || ()).1))
    }

    fn template_ops(&self, inputs: &Inputs) -> Result<()> {
        let clock = &self.clock;
        let size = inputs.size();
        let template = &inputs.template;
        let methods = [
            ("ccoeff_normed", Method::CcoeffNormed),
            ("sqdiff_normed", Method::SqdiffNormed),
        ];
        for (name, method) in methods {
            let mut matcher = Matcher::new(method);
            let mut map = ScoreMap::new();
            self.time_op(&format!("match_template_full/{name}+minMaxLoc"), &size, |rep| {
                let frame = inputs.view(inputs.cycled(rep));
                let (peak, dt) = timed(clock, || {
                    matcher
                        .score_map_full(frame, template, &mut map)
                        .map(|()| map.peak())
                });
                peak?;
                Ok(dt)
            })?;
        }

        let mut matcher = Matcher::new(Method::CcoeffNormed);
        self.time_op("match_template_full/ccoeff_normed+coarse_to_fine", &size, |rep| {
            let frame = inputs.view(inputs.cycled(rep));
            let (best, dt) = timed(clock, || matcher.find_best_full(frame, template));
            best?;
            Ok(dt)
        })?;

        let mut map = ScoreMap::new();
        matcher.score_map_full(inputs.view(1), template, &mut map)?;
        let map_size = format!("{}x{}", map.width(), map.height());
        self.time_op("minMaxLoc/score_map", &map_size, |_| {
            Ok(timed(clock, || map.peak()).1)
        })?;

        if template.width() > WINDOW_SIDE || template.height() > WINDOW_SIDE {
            eprintln!(
                "note: the template is larger than the {WINDOW_SIDE}x{WINDOW_SIDE} tracking \
                 window: skipping the window ops and track_step"
            );
            return Ok(());
        }
        for (name, method) in methods {
            let mut matcher = Matcher::new(method);
            let mut map = ScoreMap::new();
            self.time_op(&format!("match_template_win128/{name}+minMaxLoc"), &size, |rep| {
                let k = inputs.cycled(rep);
                let (frame, window) = (inputs.view(k), inputs.window_for(k));
                let (peak, dt) = timed(clock, || {
                    matcher
                        .score_map_window(frame, template, window, &mut map)
                        .map(|()| map.peak())
                });
                peak?;
                Ok(dt)
            })?;
        }
        let mut matcher = Matcher::new(Method::CcoeffNormed);
        self.time_op(
            "match_template_win128/ccoeff_normed+coarse_to_fine",
            &size,
            |rep| {
                let k = inputs.cycled(rep);
                let (frame, window) = (inputs.view(k), inputs.window_for(k));
                let (best, dt) = timed(clock, || matcher.best_in_window(frame, template, window));
                best?;
                Ok(dt)
            },
        )?;
        self.track_step(inputs)
    }

    /// `track_step`: one [`Tracker::step`] per call. Each pass through the sequence starts a
    /// tracker on frame 0 at the template's best match (untimed, with one untimed step on frame
    /// 0 so its buffers exist), then steps frames 1, 2, … in order.
    fn track_step(&self, inputs: &Inputs) -> Result<()> {
        let clock = &self.clock;
        let first = inputs.view(0);
        let mut matcher = Matcher::new(Method::CcoeffNormed);
        let mut map = ScoreMap::new();
        matcher.score_map_full(first, &inputs.template, &mut map)?;
        let start = map.peak().context("empty score map")?.position;
        let side = inputs.template.width().min(inputs.template.height());
        let params = TrackerParams {
            template_size_px: side,
            window_size_px: WINDOW_SIDE,
            ..TrackerParams::default()
        };
        let restart = || -> Result<Tracker> {
            let mut tracker = Tracker::start(first, Timestamp::ZERO, start, params)?;
            tracker.step(first, Timestamp::ZERO)?;
            Ok(tracker)
        };
        let mut tracker = restart()?;
        let mut previous_k = 0;
        let (mut steps, mut lost) = (0usize, 0usize);
        self.time_op("track_step", &inputs.size(), |rep| {
            let k = inputs.cycled(rep);
            if k != previous_k + 1 {
                tracker = restart()?;
            }
            previous_k = k;
            let (frame, time) = (inputs.view(k), time_of_frame(k)?);
            let (update, dt) = timed(clock, || tracker.step(frame, time));
            steps += 1;
            if update?.state == TrackState::Lost {
                lost += 1;
            }
            Ok(dt)
        })?;
        if lost > 0 {
            eprintln!("note: track_step lost the template on {lost} of {steps} steps");
        }
        Ok(())
    }

    fn image_ops(&self, inputs: &Inputs) -> Result<()> {
        let clock = &self.clock;
        let size = inputs.size();
        let mut difference = Plane::<u8>::new(inputs.width, inputs.height)?;
        self.time_op("absdiff", &size, |rep| {
            let k = inputs.cycled(rep);
            let (a, b) = (inputs.view(k), inputs.view(k - 1));
            let (done, dt) = timed(clock, || abs_diff_into(&a, &b, &mut difference));
            done?;
            Ok(dt)
        })?;

        // As `baseline_cv.py`: Harris and argmax on the difference of frames 1 and 0.
        let mut harris = Harris::new(HarrisParams::OPENCV_BASELINE)?;
        let mut response = Plane::<f32>::new(inputs.width, inputs.height)?;
        abs_diff_into(&inputs.view(1), &inputs.view(0), &mut difference)?;
        self.time_op("cornerHarris/b2k3", &size, |_| {
            let (done, dt) = timed(clock, || {
                harris.response_u8_into(&difference.view(), &mut response)
            });
            done?;
            Ok(dt)
        })?;
        // numpy's argmax: every pixel, whatever its value.
        let everywhere = PeakSearch {
            border_margin_px: 0,
            min_response: f32::NEG_INFINITY,
            centre_offset_px: 0.0,
        };
        self.time_op("argmax/f32", &size, |_| {
            Ok(timed(clock, || strongest_corner(&response, &everywhere)).1)
        })?;
        self.time_op("motion_cue/absdiff+cornerHarris+argmax", &size, |rep| {
            let k = inputs.cycled(rep);
            let (a, b) = (inputs.view(k), inputs.view(k - 1));
            let (done, dt) = timed(clock, || -> Result<_> {
                abs_diff_into(&a, &b, &mut difference)?;
                harris.response_u8_into(&difference.view(), &mut response)?;
                Ok(strongest_corner(&response, &everywhere))
            });
            done?;
            Ok(dt)
        })?;

        // The detector compares each frame with the one pushed before: each pass through the
        // sequence starts afresh (untimed) with frame 0.
        let mut detector = MotionCueDetector::new(MotionCueConfig::default())?;
        let mut previous_k = usize::MAX;
        self.time_op("motion_cue/detector_push", &size, |rep| {
            let k = inputs.cycled(rep);
            if previous_k.checked_add(1) != Some(k) {
                detector.reset();
                detector.push(&inputs.view(0), time_of_frame(0)?)?;
            }
            previous_k = k;
            let (frame, time) = (inputs.view(k), time_of_frame(k)?);
            let (report, dt) = timed(clock, || detector.push(&frame, time));
            report?;
            Ok(dt)
        })?;

        let mut blurred = Plane::<u8>::new(inputs.width, inputs.height)?;
        let mut scratch = BlurScratch::default();
        self.time_op("gaussian_blur/5x5", &size, |rep| {
            let frame = inputs.view(inputs.cycled(rep));
            let (done, dt) = timed(clock, || {
                gaussian_blur_5x5_into(&frame, &mut blurred, &mut scratch)
            });
            done?;
            Ok(dt)
        })?;

        if let Some(folder) = &inputs.grey_png_folder {
            // Decodes into the same frame every call: only the PNG decoder's own buffers are
            // allocated, where `cv2.imread` allocates its output too.
            let mut camera = ReplayCamera::open(folder)?;
            let mut frame = Frame::new(inputs.width, inputs.height, PixelFormat::Gray8)?;
            let n = inputs.frames.len();
            self.time_op("imread/png_gray", &size, |rep| {
                camera.seek(rep % n)?;
                let (done, dt) = timed(clock, || camera.grab(&mut frame));
                done?;
                Ok(dt)
            })?;
        }
        Ok(())
    }

    /// `kalman_cv4/filterpy/predict+update`: filterpy's filter of `baseline_cv.py`, one frame's
    /// predict and update per call, measurements cycled.
    fn kalman(&self, inputs: &Inputs) -> Result<()> {
        let clock = &self.clock;
        let measurements = &inputs.kalman_measurements;
        let mut filter = KalmanFilter::new(KalmanParams {
            process_noise: ProcessNoise::DiscreteWhiteAcceleration {
                acceleration_std_px_per_s2: KALMAN_ACCELERATION_VARIANCE.sqrt(),
            },
            measurement_noise_px2: KALMAN_MEASUREMENT_SIGMA_PX * KALMAN_MEASUREMENT_SIGMA_PX,
            initial_velocity_variance_px2_per_s2: KALMAN_INITIAL_VELOCITY_VARIANCE,
        })?;
        filter.initialise(measurements[0], mm_core::Vector2::zero())?;
        self.time_op("kalman_cv4/filterpy/predict+update", "4x2", |rep| {
            let z = measurements[rep % measurements.len()];
            let (done, dt) = timed(clock, || {
                filter.predict(KALMAN_DT_S).and_then(|()| filter.update(z))
            });
            done?;
            Ok(dt)
        })
    }
}

/// `value` rounded to `1 / per_unit`.
fn round_to(value: f64, per_unit: f64) -> f64 {
    (value * per_unit).round() / per_unit
}
