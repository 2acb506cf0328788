//! The darkening background at the cutting focus, learnt before the tool goes into the section.
//!
//! At 40x the tracker follows the tip on the darkening image (`follow`), whose background is
//! the brightest value seen at each pixel. The focal plane moves many times before a cut
//! (calibration above the section, the focal sweep, the plane's height), and a nucleus seen
//! out of focus is lighter than in focus: after coming down to the cutting focus, the old
//! background makes every in-focus nucleus look like the tool. Next to the path that pulled
//! the tracked tip 1.5 µm off the apex for a whole lap (seed 3, the circle trial), and the
//! odometry's running offset learnt the error.
//!
//! So, with the tool still 1 µm above the section over the cut's start, the focal plane goes to
//! the cutting depth, the background is forgotten, and the tool moves sideways (across its
//! shank) both ways and back, so every pixel it covered is seen uncovered at the new focus. It
//! comes back along the direction it arrived from, so the backlash is taken up as before, and
//! the tracker restarts at the tip measured before the pass: the template's point stays the
//! one the calibration was fitted to (but also whatever error the tracker had just before:
//! 0.3–0.8 µm on the trial figures of seed 3; an absolute apex, such as the motion cue's
//! silhouette fit during the pass, would not inherit it). The background through every focal plane is kept up to
//! date meanwhile, and the tracker goes back to it when the cut ends, before the lift moves
//! the focal plane again (`TipFollower::restore_background`): a background learnt at the
//! cutting focus alone showed the blurred grooves and nuclei at the transit's focus as
//! darkening, and the tracker stayed behind on them (seed 5, the 20-seed run).

use anyhow::Result;
use mm_core::{Point2, Point3, Px, Um, Vector2};
use mm_rig::Focus;
use mm_vision::tracker::TrackState;

use crate::legacy_rig::Rig;
use crate::follow::FollowStep;

/// How far the tool moves across its shank each way, µm: past the shank's width within the
/// tracker's search window, defocused by 2.5 µm at 40x (chosen with margin, not tuned).
const SIDESTEP_UM: f64 = 8.0;
/// The return ends with a move this long along the direction of arrival, per axis, µm: more
/// than the backlash (0.3 µm).
const BACKLASH_TAKE_UP_UM: f64 = 2.0;
/// Frames at rest before measuring, and frames averaged for the tip.
const SETTLE_FRAMES: u32 = 10;
const AVERAGE_FRAMES: u32 = 5;

/// Where the pass goes and what it comes back to.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Pass {
    /// The tool's position over the cut's start (1 µm above the section).
    pub centre: Point3<Um>,
    /// Unit vector across the shank, robot frame.
    pub across: Vector2<Um>,
    /// The direction the tool last moved in xy to get to `centre`, robot frame.
    pub arrival: Vector2<Um>,
    /// The focal plane for the cut, stage µm.
    pub cutting_focal_z: f64,
}

/// The tip measured at rest, averaged over a few frames; `None` when lost.
fn tip_at_rest(rig: &mut Rig) -> Result<Option<Point2<Px>>> {
    for _ in 0..SETTLE_FRAMES {
        rig.step()?;
    }
    let (mut sum, mut n) = (Vector2::<Px>::zero(), 0.0);
    for _ in 0..AVERAGE_FRAMES {
        if let FollowStep::Tracked(u) = rig.step()? {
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
/// Returns the tip in the image the tracker restarted at, or a reason when the tip was lost
/// before the pass or the tracker could not restart. Without background suppression the
/// focal plane moves and nothing else happens.
pub(crate) fn learn_at_cutting_focus<F: Focus>(
    rig: &mut Rig,
    focus: &mut F,
    pass: &Pass,
) -> Result<Result<Point2<Px>, String>>
where
    F::Error: std::error::Error + Send + Sync + 'static,
{
    let Some(tip) = tip_at_rest(rig)? else {
        return Ok(Err("the tracker lost the tip above the cut's start".to_owned()));
    };
    focus.move_z_to(pass.cutting_focal_z)?;
    for _ in 0..SETTLE_FRAMES {
        rig.step()?;
    }
    if !rig.follower.relearn_background()? {
        return Ok(Ok(tip));
    }
    let c = pass.centre;
    let take_up = Vector2::<Um>::new(
        BACKLASH_TAKE_UP_UM * sign_or_zero(pass.arrival.x),
        BACKLASH_TAKE_UP_UM * sign_or_zero(pass.arrival.y),
    );
    let side = pass.across * SIDESTEP_UM;
    for xy in [c.xy() + side, c.xy() - side, c.xy() - take_up, c.xy()] {
        rig.move_to(Point3::new(xy.x, xy.y, c.z))?;
    }
    for _ in 0..SETTLE_FRAMES {
        rig.step()?;
    }
    let time = rig.frame.info.timestamp;

    if rig.follower.restart_at(tip, time) {
        Ok(Ok(tip))
    } else {
        Ok(Err(
            "the tracker could not restart after learning the background at the cutting focus".to_owned(),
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
