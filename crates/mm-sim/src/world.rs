//! The simulated rig's state and its frame pipeline: mechanics → cutting → image formation.

use mm_core::{
    Affine3, Clock, Frame, FrameInfo, PixelFormat, PixelSize, Pixels, Point2, Point3, Px, SimClock, Space,
    Timestamp, Um, Vector3,
};
use mm_rig::{Command, RigErrorKind};
use nalgebra::{Matrix3, Rotation3, Unit, Vector3 as NVector3};

use crate::bayer;
use crate::config::{SimConfig, SpecimenKind};
use crate::cutting::{GrooveLayer, Stroke};
use crate::motion::{Mechanics, SUBSTEP_NS};
use crate::needle::{NeedlePose, NeedleRenderer};
use crate::optics::{blur, reblur_region, BlurScratch, Optics, PixelRect, NEGLIGIBLE_SIGMA_PX};
use crate::rng::SimRng;
use crate::sensor::{digitise_row, NoiseLanes, Readout};
use crate::specimen::{self, SpecimenImage};
use crate::state::SimState;

/// The specimen (stage) frame, µm: x along image columns, y along image rows, origin at the
/// centre of the top-left pixel, z up from the slide surface (away from the camera of an
/// inverted microscope), so right-handed. Ground truth lives here.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Stage;
impl Space for Stage {
    const FRAME: &'static str = "stage";
    const UNIT: &'static str = "um";
}

/// RNG streams: one per independent use of the seed.
const STREAM_SPECIMEN: u64 = 1;
const STREAM_MOUNTING: u64 = 2;
const STREAM_MECHANICS: u64 = 3;
const STREAM_NOISE: u64 = 4;
/// Re-blur the specimen when the needed sigma changes by more than this (px).
const REBLUR_TOLERANCE_PX: f64 = 0.02;
/// Add a groove stroke once the tip has moved this far (px) since the last one.
const STROKE_STEP_PX: f64 = 0.5;
/// Groove floor is a little darker than clear paraffin (compressed, roughened wax).
const GROOVE_TRANSMITTANCE_FACTOR: f32 = 0.97;

/// Ground truth about the tip at one frame's mid-exposure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TipTruth {
    /// Frame index.
    pub frame_index: u64,
    /// Frame timestamp (exposure start).
    pub time: Timestamp,
    /// Apex of the tip in the image.
    pub tip_px: Point2<Px>,
    /// Apex in the stage frame.
    pub tip_stage_um: Point3<Stage>,
    /// Where the tool really is, in robot coordinates (backlash and vibration included).
    pub tip_robot_um: Point3<Um>,
    /// What the controller reports.
    pub reported_robot_um: Point3<Um>,
    /// Height of the apex above the focal plane, µm.
    pub focus_offset_um: f64,
    /// True when the apex lies inside the image.
    pub in_view: bool,
}

/// Everything the simulator holds.
#[derive(Debug)]
pub(crate) struct World {
    pub config: SimConfig,
    pub seed: u64,
    pub optics: Optics,
    readout: Readout,
    pub width: usize,
    pub height: usize,
    channels: usize,
    pub specimen: SpecimenImage,
    pristine: Vec<f32>,
    sharp: Vec<f32>,
    blurred: Vec<f32>,
    blurred_sigma: f64,
    illumination: Vec<f32>,
    /// Expected electrons per sensor pixel without the needle (for a colour camera, of the
    /// colour its Bayer filter passes).
    base: Vec<f32>,
    /// The colour camera's raw mosaic, before demosaicing.
    mosaic: Vec<u8>,
    factor: Vec<f32>,
    noise_row: Vec<f32>,
    pub noise: NoiseLanes,
    blur_scratch: BlurScratch,
    needle: NeedleRenderer,
    pub mech: Mechanics,
    pub stage_from_robot: Affine3<Stage, Um>,
    pub clock: SimClock,
    pub frame_index: u64,
    pub focal_z_um: f64,
    pub grooves: GrooveLayer,
    last_stroke_px: Option<(f64, f64)>,
    pub last_truth: Option<TipTruth>,
}

fn luminance(rgb: &[f32]) -> Vec<f32> {
    rgb.chunks_exact(3)
        .map(|c| 0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2])
        .collect()
}

fn draw_mounting(config: &SimConfig, rng: &mut SimRng) -> Matrix3<f64> {
    let m = &config.manipulator;
    let yaw = rng.range(-m.rotation_max_deg, m.rotation_max_deg).to_radians();
    let tilt = rng.range(0.0, m.tilt_max_deg).to_radians();
    let tilt_axis_angle = rng.range(0.0, std::f64::consts::TAU);
    let scales = [0, 1, 2].map(|_| 1.0 + rng.range(-m.scale_error_max, m.scale_error_max));
    let yaw_rot = Rotation3::from_axis_angle(&NVector3::z_axis(), yaw);
    let axis = Unit::new_normalize(NVector3::new(tilt_axis_angle.cos(), tilt_axis_angle.sin(), 0.0));
    let tilt_rot = Rotation3::from_axis_angle(&axis, tilt);
    (tilt_rot * yaw_rot).matrix() * Matrix3::from_diagonal(&NVector3::new(scales[0], scales[1], scales[2]))
}

impl World {
    pub fn new(config: SimConfig, seed: u64) -> Self {
        let optics = Optics::new(&config);
        let readout = Readout::new(&config.camera);
        let width = config.camera.width_px as usize;
        let height = config.camera.height_px as usize;
        let channels = if config.camera.color { 3 } else { 1 };
        let upp = optics.um_per_px;

        let mut rng = SimRng::new(seed, STREAM_SPECIMEN);
        let s = &config.specimen;
        let specimen = match s.kind {
            SpecimenKind::Tissue => {
                specimen::tissue::generate_tissue(&s.tissue, s.thickness_um, width, height, upp, &mut rng)
            }
            SpecimenKind::Clutter => {
                specimen::clutter::generate_clutter(&s.clutter, width, height, upp, &mut rng)
            }
            SpecimenKind::Blank => specimen::blank(width, height, s.clear_transmittance as f32),
        };
        let pristine = if channels == 3 {
            specimen.transmittance_rgb.clone()
        } else {
            luminance(&specimen.transmittance_rgb)
        };

        // Vignetting: quadratic fall-off of illumination towards the corners.
        let c = &config.camera;
        let centre_electrons = (c.illumination_electrons_per_ms * c.exposure_ms) as f32;
        let (cx, cy) = ((width as f32 - 1.0) / 2.0, (height as f32 - 1.0) / 2.0);
        let corner2 = cx * cx + cy * cy;
        let vignetting = c.vignetting as f32;
        let illumination = (0..width * height)
            .map(|i| {
                let (x, y) = ((i % width) as f32 - cx, (i / width) as f32 - cy);
                centre_electrons * (1.0 - vignetting * (x * x + y * y) / corner2)
            })
            .collect();

        let mut mount_rng = SimRng::new(seed, STREAM_MOUNTING);
        let linear = draw_mounting(&config, &mut mount_rng);
        let m = &config.manipulator;
        let home = Point3::<Um>::new(m.travel_um / 2.0, m.travel_um / 2.0, m.travel_um / 2.0);
        let start_stage = NVector3::new(
            m.start_in_view[0] * (width as f64 - 1.0) * upp,
            m.start_in_view[1] * (height as f64 - 1.0) * upp,
            config.optics.focal_plane_z_um + m.start_focus_offset_um,
        );
        let t = start_stage - linear * NVector3::new(home.x, home.y, home.z);
        let stage_from_robot = Affine3::new(linear, Vector3::new(t.x, t.y, t.z));

        let mech = Mechanics::new(m.clone(), home, SimRng::new(seed, STREAM_MECHANICS));
        let noise = NoiseLanes::new(&mut SimRng::new(seed, STREAM_NOISE));
        let needle = NeedleRenderer::new(config.needle.clone(), optics);
        Self {
            focal_z_um: config.optics.focal_plane_z_um,
            seed,
            optics,
            readout,
            width,
            height,
            channels,
            specimen,
            sharp: pristine.clone(),
            pristine,
            blurred: Vec::with_capacity(width * height * channels),
            blurred_sigma: f64::NAN,
            illumination,
            base: vec![0.0; width * height],
            mosaic: if channels == 3 {
                vec![0; width * height]
            } else {
                Vec::new()
            },
            factor: vec![1.0; width * height],
            noise_row: vec![0.0; width],
            noise,
            blur_scratch: BlurScratch::default(),
            needle,
            mech,
            stage_from_robot,
            clock: SimClock::new(),
            frame_index: 0,
            grooves: GrooveLayer::new(width, height),
            last_stroke_px: None,
            last_truth: None,
            config,
        }
    }

    /// Continues from a saved state (the world must be freshly built from the same config and
    /// seed).
    pub fn restore(&mut self, state: &SimState) {
        self.clock.set(Timestamp::from_nanos(state.time_ns));
        self.frame_index = state.frame_index;
        self.focal_z_um = state.focal_z_um;
        self.mech.restore(state.motion.clone());
        self.noise = state.noise.clone();
        self.last_stroke_px = state.last_stroke_px;
        for stroke in &state.strokes {
            self.grooves.add(*stroke);
        }
    }

    pub fn save(&self) -> SimState {
        SimState {
            format: crate::state::STATE_FORMAT,
            seed: self.seed,
            time_ns: self.clock.now().nanos,
            frame_index: self.frame_index,
            focal_z_um: self.focal_z_um,
            motion: self.mech.state().clone(),
            noise: self.noise.clone(),
            strokes: self.grooves.strokes().to_vec(),
            last_stroke_px: self.last_stroke_px,
        }
    }

    pub fn pixel_format(&self) -> PixelFormat {
        match (self.channels, self.config.camera.bit_depth) {
            (3, _) => PixelFormat::Rgb8,
            (_, 8) => PixelFormat::Gray8,
            _ => PixelFormat::Gray16,
        }
    }

    pub fn frame_interval_ns(&self) -> u64 {
        (1e9 / self.config.camera.fps).round() as u64
    }

    pub fn command(&mut self, command: Command) {
        self.mech.clear_limit_fault();
        self.mech.command(self.clock.now(), command);
    }

    fn tip_stage(&self) -> Point3<Stage> {
        self.stage_from_robot * self.mech.true_position()
    }

    fn image_from_stage(&self, p: Point3<Stage>) -> Point2<Px> {
        Point2::new(p.x / self.optics.um_per_px, p.y / self.optics.um_per_px)
    }

    /// Half-width of the groove the needle ploughs when its apex is at height `z_um`, or None
    /// above the section.
    fn groove_half_width_um(&self, z_um: f64) -> Option<f64> {
        let top = self.config.specimen.thickness_um;
        if z_um >= top || self.config.specimen.kind != SpecimenKind::Tissue {
            return None;
        }
        let n = &self.config.needle;
        let length_in_section = (top - z_um) / n.elevation_deg.to_radians().sin();
        let radius = n.tip_radius_um + length_in_section * n.taper_half_angle_deg.to_radians().tan();
        Some(radius.max(0.5 * self.config.cutting.min_groove_width_um))
    }

    fn cut(&mut self, force: bool) {
        let tip = self.tip_stage();
        let Some(half_width_um) = self.groove_half_width_um(tip.z) else {
            self.last_stroke_px = None;
            return;
        };
        let here = self.image_from_stage(tip);
        let here = (here.x, here.y);
        let from = self.last_stroke_px.unwrap_or(here);
        let moved = ((here.0 - from.0).powi(2) + (here.1 - from.1).powi(2)).sqrt();
        if self.last_stroke_px.is_some() && moved < STROKE_STEP_PX && !force {
            return;
        }
        if self.last_stroke_px.is_some() && moved == 0.0 {
            return;
        }
        let upp = self.optics.um_per_px;
        let half_width_px = half_width_um / upp;
        self.grooves.add(Stroke {
            from_px: from,
            to_px: here,
            half_width_px,
        });
        // The slot under the needle, from the apex to where the needle leaves the section.
        let n = &self.config.needle;
        let run_um =
            (self.config.specimen.thickness_um - tip.z).max(0.0) / n.elevation_deg.to_radians().tan();
        let (ax, ay) = self.needle.axis();
        let slot_end = (here.0 + ax * run_um / upp, here.1 + ay * run_um / upp);
        self.grooves.add(Stroke {
            from_px: here,
            to_px: slot_end,
            half_width_px,
        });
        self.last_stroke_px = Some(here);
    }

    /// Advances the mechanics (and cutting) by `duration_ns` without rendering.
    pub fn advance(&mut self, duration_ns: u64) {
        let start = self.clock.now().nanos;
        let end = start.saturating_add(duration_ns);
        let mut t = start;
        while t < end {
            let dt = SUBSTEP_NS.min(end - t);
            self.mech.step(t, dt);
            t += dt;
            self.cut(false);
        }
        self.cut(true);
        self.clock.set(Timestamp::from_nanos(end));
    }

    fn ensure_background(&mut self) {
        let ch = self.channels;
        let w = self.width;
        let clear = self.config.specimen.clear_transmittance as f32 * GROOVE_TRANSMITTANCE_FACTOR;
        let dz = self.focal_z_um - 0.5 * self.config.specimen.thickness_um;
        let sigma = self.optics.blur_sigma_px(dz);
        let mut full_reblur =
            self.blurred_sigma.is_nan() || (sigma - self.blurred_sigma).abs() > REBLUR_TOLERANCE_PX;
        let color = ch == 3;
        let sensor_sample = |i: usize| {
            if color {
                i * 3 + bayer::channel_at(i % w, i / w)
            } else {
                i
            }
        };
        if let Some((x0, y0, x1, y1)) = self.grooves.take_dirty() {
            let coverage = self.grooves.coverage();
            for y in y0..y1 {
                for x in x0..x1 {
                    let g = coverage[y * w + x];
                    for c in 0..ch {
                        let i = (y * w + x) * ch + c;
                        self.sharp[i] = self.pristine[i] * (1.0 - g) + clear * g;
                    }
                }
            }
            if !full_reblur && sigma < NEGLIGIBLE_SIGMA_PX {
                for y in y0..y1 {
                    let row = (y * w + x0) * ch..(y * w + x1) * ch;
                    self.blurred[row.clone()].copy_from_slice(&self.sharp[row.clone()]);
                    for p in y * w + x0..y * w + x1 {
                        self.base[p] = self.blurred[sensor_sample(p)] * self.illumination[p];
                    }
                }
            } else if !full_reblur {
                // Bit-identical to blurring the whole section again at the same sigma.
                match reblur_region(
                    &self.sharp,
                    &mut self.blurred,
                    (w, self.height, ch),
                    self.blurred_sigma,
                    PixelRect { x0, y0, x1, y1 },
                    &mut self.blur_scratch,
                ) {
                    Some(r) => {
                        for y in r.y0..r.y1 {
                            for p in y * w + r.x0..y * w + r.x1 {
                                self.base[p] = self.blurred[sensor_sample(p)] * self.illumination[p];
                            }
                        }
                    }
                    None => full_reblur = true,
                }
            }
        }
        if full_reblur {
            blur(
                &self.sharp,
                &mut self.blurred,
                w,
                self.height,
                ch,
                sigma,
                &mut self.blur_scratch,
            );
            for (p, b) in self.base.iter_mut().enumerate() {
                *b = self.blurred[sensor_sample(p)] * self.illumination[p];
            }
            self.blurred_sigma = sigma;
        }
    }

    /// One frame: advance a frame interval, sample the pose at mid-exposure, render.
    pub fn grab(&mut self, frame: &mut Frame) {
        let t0 = self.clock.now();
        let interval = self.frame_interval_ns();
        let mid = ((self.config.camera.exposure_ms * 0.5e6).round() as u64).min(interval);
        self.mech.resample_jitter();
        self.advance(mid);
        let tip_stage = self.tip_stage();
        let truth = TipTruth {
            frame_index: self.frame_index,
            time: t0,
            tip_px: self.image_from_stage(tip_stage),
            tip_stage_um: tip_stage,
            tip_robot_um: self.mech.true_position(),
            reported_robot_um: self.mech.reported_position(),
            focus_offset_um: tip_stage.z - self.focal_z_um,
            in_view: {
                let p = self.image_from_stage(tip_stage);
                p.x >= -0.5
                    && p.y >= -0.5
                    && p.x <= self.width as f64 - 0.5
                    && p.y <= self.height as f64 - 0.5
            },
        };
        self.render(truth, frame);
        self.advance(interval - mid);
        self.last_truth = Some(truth);
        self.frame_index += 1;
    }

    fn render(&mut self, truth: TipTruth, frame: &mut Frame) {
        self.ensure_background();
        let (w, h) = (self.width, self.height);
        self.needle.clear(&mut self.factor, w, 1);
        let pose = NeedlePose {
            apex_px: (truth.tip_px.x, truth.tip_px.y),
            apex_focus_offset_um: truth.focus_offset_um,
        };
        self.needle.draw(pose, &mut self.factor, w, h, 1);

        let format = self.pixel_format();
        // Sizes come from a validated config, so reshaping cannot fail.
        if frame.reshape(w as u32, h as u32, format).is_err() {
            unreachable!("validated camera size {w}x{h}");
        }
        // Spans come in increasing row order, at most one per row.
        let spans = self.needle.spans();
        let mut next_span = 0;
        let mut scaled_part = |y: usize| {
            while next_span < spans.len() && (spans[next_span].y as usize) < y {
                next_span += 1;
            }
            spans
                .get(next_span)
                .filter(|s| s.y as usize == y)
                .map(|s| s.x0 as usize..s.x1 as usize)
        };
        let (readout, base, factor, noise_row, noise) = (
            &self.readout,
            &self.base,
            &self.factor,
            &mut self.noise_row,
            &mut self.noise,
        );
        let mut read_out = |out: &mut [u8]| {
            for y in 0..h {
                noise.fill_normal(noise_row);
                let r = y * w..(y + 1) * w;
                digitise_row(
                    readout,
                    &base[r.clone()],
                    &factor[r.clone()],
                    scaled_part(y),
                    noise_row,
                    &mut out[r],
                );
            }
        };
        match frame.pixels_mut() {
            Pixels::Gray8(out) => read_out(out),
            Pixels::Rgb8(out) => {
                // One sample per sensor pixel through the Bayer filter, then interpolation.
                read_out(&mut self.mosaic);
                bayer::demosaic_bilinear(&self.mosaic, w, h, out);
            }
            Pixels::Gray16(out) => {
                for y in 0..h {
                    self.noise.fill_normal(&mut self.noise_row);
                    let r = y * w..(y + 1) * w;
                    let part = scaled_part(y);
                    digitise_row(
                        &self.readout,
                        &self.base[r.clone()],
                        &self.factor[r.clone()],
                        part,
                        &self.noise_row,
                        &mut out[r],
                    );
                }
            }
        }
        frame.info = FrameInfo {
            index: self.frame_index,
            timestamp: truth.time,
            pixel_size: Some(PixelSize {
                um_per_px: self.optics.um_per_px,
            }),
            bit_depth: self.config.camera.bit_depth,
        };
    }

    pub fn fault(&self) -> Option<RigErrorKind> {
        self.mech.fault()
    }

    /// Tool position for a robot-frame point, in the image (for evaluation).
    pub fn image_from_robot(&self, p: Point3<Um>) -> Point2<Px> {
        self.image_from_stage(self.stage_from_robot * p)
    }
}
