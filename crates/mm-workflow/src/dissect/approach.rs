//! Getting the tool to a cut's start and into the section: moves in z with the focal plane
//! following, the focal sweep that finds the section's height there, and the background pass
//! at the cutting focus.
//!
//! ## The plane's height at each cut
//! The manipulator's xy plane is tilted against the slide (its mounting, up to a few degrees),
//! so a tool height set at one place in the view is off by micrometres elsewhere: 3.5 µm over
//! 100 µm at 2°, more than a cut's depth. Before a cut the tool is held well above the section
//! and the focal plane swept down past it ([`tip_focal_height`]): the focal height where the
//! region just ahead of the apex is sharpest (Tenengrad) is the apex's height. The section
//! below sharpens too as the focal plane nears it, so the highest clear peak is taken.
//!
//! ## The background at the cutting focus
//! At 40x the tracker follows the tip on the darkening image, whose background is the brightest
//! value seen at each pixel. The focal plane moves many times before a cut, and a nucleus seen
//! out of focus is lighter than in focus: after coming down to the cutting focus, the old
//! background makes every in-focus nucleus look like the tool (next to a path it pulled the
//! tracked tip off the apex for a whole lap). So, with the tool still 1 µm above the section
//! over the cut's start, the focal plane goes to the cutting depth, the background is forgotten,
//! and the tool moves across its shank both ways and back ([`learn_at_cutting_focus`]), so every
//! pixel it covered is seen uncovered at the new focus. It comes back along the direction it
//! arrived from, so the backlash is taken up as before, and the tracker restarts at the tip
//! measured before the pass: the template's point stays the one the calibration was fitted to
//! (but also inherits whatever error the tracker had just before; an absolute apex, such as the
//! motion cue's silhouette fit during the pass, would not). The background through every focal
//! plane is kept up to date meanwhile, and the tracker goes back to it when the cut ends,
//! before the lift moves the focal plane again.

use mm_core::{ImageView, Point2, Point3, Px, Um, Vector2};
use mm_rig::{Camera, Focus, Manipulator};
use mm_vision::focus::{FocusMeasure, Tenengrad};
use mm_vision::tracker::TrackState;

use crate::follow::FollowStep;
use crate::run::{Abort, Run};

/// Lowering and lifting in steps of at most this, µm, the focus following each.
const Z_STEP_UM: f64 = 0.5;
/// Speed of lowering and lifting, µm/s.
pub const Z_SPEED_UM_PER_S: f64 = 5.0;

/// Moves the tip from `from_z` to `to_z` robot µm in small steps, the focal plane with it from
/// `focal_from` (its height at `from_z`), or staying where it is when `None`. A lost tip while
/// moving stops the run.
pub fn move_z<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    xy: Point2<Um>,
    from_z: f64,
    to_z: f64,
    focal_from: Option<f64>,
) -> Result<(), Abort> {
    let steps = ((to_z - from_z).abs() / Z_STEP_UM).ceil().max(1.0) as usize;
    let speed = std::mem::replace(&mut run.speed_um_per_s, Z_SPEED_UM_PER_S);
    let lost_before = run.frames_lost();
    let result = (|| -> Result<(), Abort> {
        for i in 1..=steps {
            let z = from_z + (to_z - from_z) * i as f64 / steps as f64;
            if let Some(focal) = focal_from {
                run.move_focus_to(focal + (z - from_z))?;
            }
            run.move_to(Point3::new(xy.x, xy.y, z))?;
        }
        Ok(())
    })();
    run.speed_um_per_s = speed;
    result?;
    if run.frames_lost() > lost_before {
        return Err(Abort::lost_tip(
            "the tracker lost the tip while the tool moved in z",
        ));
    }
    Ok(())
}

/// Focal step of the sweep, µm.
const SWEEP_STEP_UM: f64 = 0.25;
/// Frames grabbed at each focal height; the last is scored.
const SWEEP_FRAMES_PER_STEP: u32 = 2;
/// Side of the scored region, µm, centred a quarter side ahead of the apex (away from the
/// shank, which rises out of the focal plane).
const SWEEP_ROI_SIDE_UM: f64 = 4.0;
/// A peak counts once the score has fallen below this share of it.
const SWEEP_FALL_SHARE: f64 = 0.7;

/// Sweeps the focal plane from `from_focal_z` down to `to_focal_z` with the tool still,
/// scoring the region ahead of the apex at `tip` (image; `shank` points from the tip to the
/// shank), and returns the focal height of the first clear peak, refined by a parabola, or
/// `None`. Leaves the focal plane where the sweep ended.
pub fn tip_focal_height<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    tip: Point2<Px>,
    shank: Vector2<Px>,
    um_per_px: f64,
    from_focal_z: f64,
    to_focal_z: f64,
) -> Result<Option<f64>, Abort> {
    let side = (SWEEP_ROI_SIDE_UM / um_per_px).round().max(8.0) as u32;
    let centre = tip - shank * (0.25 * f64::from(side));
    let (x0, y0) = (
        (centre.x - 0.5 * f64::from(side)).round(),
        (centre.y - 0.5 * f64::from(side)).round(),
    );
    let (w, h) = (run.frame.width(), run.frame.height());
    if x0 < 0.0 || y0 < 0.0 || x0 as u32 + side > w || y0 as u32 + side > h {
        return Ok(None);
    }
    let mut measure = Tenengrad::default();
    let mut luma = Vec::new();
    let mut samples: Vec<(f64, f64)> = Vec::new();
    let steps = ((from_focal_z - to_focal_z) / SWEEP_STEP_UM).floor().max(0.0) as usize;
    for k in 0..=steps {
        let z = from_focal_z - k as f64 * SWEEP_STEP_UM;
        run.move_focus_to(z)?;
        for _ in 0..SWEEP_FRAMES_PER_STEP {
            run.grab()?;
        }
        run.frame.luma8_into(&mut luma);
        let view = ImageView::from_slice(&luma, w, h, 1)?;
        let score = measure.score(view.sub(x0 as u32, y0 as u32, side, side)?)?;
        samples.push((z, score));
        // The first peak the score has clearly fallen from.
        let (i, best) =
            samples.iter().enumerate().fold(
                (0, f64::NEG_INFINITY),
                |acc, (i, &(_, s))| if s > acc.1 { (i, s) } else { acc },
            );
        if i > 0 && i + 1 < samples.len() && score < SWEEP_FALL_SHARE * best {
            let ((_, s0), (z1, s1), (_, s2)) = (samples[i - 1], samples[i], samples[i + 1]);
            let curvature = s0 - 2.0 * s1 + s2;
            let shift = if curvature < 0.0 {
                (0.5 * (s0 - s2) / curvature).clamp(-1.0, 1.0)
            } else {
                0.0
            };
            return Ok(Some(z1 - shift * SWEEP_STEP_UM));
        }
    }
    Ok(None)
}

/// How far the tool moves across its shank each way, µm: past the shank's width within the
/// tracker's search window, defocused by 2.5 µm at 40x (chosen with margin, not tuned).
const SIDESTEP_UM: f64 = 8.0;
/// The return ends with a move this long along the direction of arrival, per axis, µm: more
/// than the backlash (0.3 µm).
const BACKLASH_TAKE_UP_UM: f64 = 2.0;
/// Frames at rest before measuring, and frames averaged for the tip.
const PASS_SETTLE_FRAMES: u32 = 10;
const PASS_AVERAGE_FRAMES: u32 = 5;

/// Where the background pass goes and what it comes back to.
#[derive(Clone, Copy, Debug)]
pub struct Pass {
    /// The tool's position over the cut's start (1 µm above the section).
    pub centre: Point3<Um>,
    /// Unit vector across the shank, robot frame.
    pub across: Vector2<Um>,
    /// The direction the tool last moved in xy to get to `centre`, robot frame.
    pub arrival: Vector2<Um>,
    /// The focal plane for the cut.
    pub cutting_focal_z: f64,
}

/// The tip measured at rest, averaged over a few frames; `None` when lost.
pub fn tip_at_rest<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    settle_frames: u32,
    average_frames: u32,
) -> Result<Option<Point2<Px>>, Abort> {
    for _ in 0..settle_frames {
        run.step()?;
    }
    let (mut sum, mut n) = (Vector2::<Px>::zero(), 0.0);
    for _ in 0..average_frames {
        if let FollowStep::Tracked(u) = run.step()? {
            if u.state == TrackState::Lost {
                return Ok(None);
            }
            sum += u.measured.unwrap_or(u.filtered).to_vector();
            n += 1.0;
        }
    }
    Ok((n > 0.0).then(|| (sum / n).to_point()))
}

/// Moves the focal plane to the cutting depth and learns the background there (module docs).
/// Returns the tip in the image the tracker restarted at. A tip lost before the pass or a
/// tracker that cannot restart stops the run. Without background suppression the focal plane
/// moves and nothing else happens.
pub fn learn_at_cutting_focus<C: Camera, M: Manipulator, F: Focus>(
    run: &mut Run<'_, C, M, F>,
    pass: &Pass,
) -> Result<Point2<Px>, Abort> {
    let Some(tip) = tip_at_rest(run, PASS_SETTLE_FRAMES, PASS_AVERAGE_FRAMES)? else {
        return Err(Abort::lost_tip("the tracker lost the tip above the cut's start"));
    };
    run.move_focus_to(pass.cutting_focal_z)?;
    for _ in 0..PASS_SETTLE_FRAMES {
        run.step()?;
    }
    if !run.relearn_background()? {
        return Ok(tip);
    }
    let c = pass.centre;
    let take_up = Vector2::<Um>::new(
        BACKLASH_TAKE_UP_UM * sign_or_zero(pass.arrival.x),
        BACKLASH_TAKE_UP_UM * sign_or_zero(pass.arrival.y),
    );
    let side = pass.across * SIDESTEP_UM;
    for xy in [c.xy() + side, c.xy() - side, c.xy() - take_up, c.xy()] {
        run.move_to(Point3::new(xy.x, xy.y, c.z))?;
    }
    for _ in 0..PASS_SETTLE_FRAMES {
        run.step()?;
    }
    let time = run.frame.info.timestamp;
    if run.restart_tracker_at(tip, time) {
        Ok(tip)
    } else {
        Err(Abort::lost_tip(
            "the tracker could not restart after learning the background at the cutting focus",
        ))
    }
}

fn sign_or_zero(v: f64) -> f64 {
    if v.abs() < 1e-9 {
        0.0
    } else {
        v.signum()
    }
}
