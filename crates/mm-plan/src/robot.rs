//! A plan mapped from the image into micrometres of the robot frame.

use mm_core::{Affine2, Point2, Px, Um, Vector2};
use serde::{Deserialize, Serialize};

use crate::order::Transit;
use crate::path::CellPath;
use crate::planner::Plan;
use crate::serde_px;

/// One cut in the robot frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotCut {
    /// The cell.
    pub cell: u32,
    /// The path's points, mapped (same order: start first, start repeated at the end).
    #[serde(with = "serde_px::points")]
    pub points: Vec<Point2<Um>>,
    /// Where to lower and lift.
    #[serde(with = "serde_px::point")]
    pub start: Point2<Um>,
    /// Unit direction of travel at the start.
    #[serde(with = "serde_px::vector")]
    pub start_direction: Vector2<Um>,
    /// Length of the mapped polyline.
    pub length_um: f64,
}

/// A transit in the robot frame: lift at `from`, move above the section, lower at `to`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotTransit {
    /// The cut just finished (`None` for the approach).
    pub from_cell: Option<u32>,
    /// The cut to begin.
    pub to_cell: u32,
    /// Where to lift.
    #[serde(with = "serde_px::point")]
    pub from: Point2<Um>,
    /// Where to lower.
    #[serde(with = "serde_px::point")]
    pub to: Point2<Um>,
    /// Straight distance above the section.
    pub distance_um: f64,
}

/// A [`Plan`] in micrometres: what the controller executes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotPlan {
    /// Cuts in order.
    pub cuts: Vec<RobotCut>,
    /// From the start position to the first cut.
    pub approach: Option<RobotTransit>,
    /// `transits[i]` from `cuts[i]` to `cuts[i + 1]`.
    pub transits: Vec<RobotTransit>,
    /// Length of all transits.
    pub travel_um: f64,
}

impl Plan {
    /// The plan in the robot frame through `robot_from_image` (e.g. from calibration). An
    /// affine map keeps the order of points; clockwise on screen stays clockwise in the robot
    /// frame only when the map's determinant is positive.
    pub fn to_robot(&self, robot_from_image: &Affine2<Um, Px>) -> RobotPlan {
        let transit = |t: &Transit| {
            let (from, to) = (robot_from_image * t.from, robot_from_image * t.to);
            RobotTransit {
                from_cell: t.from_cell,
                to_cell: t.to_cell,
                from,
                to,
                distance_um: from.distance(&to),
            }
        };
        let transits: Vec<RobotTransit> = self.transits.iter().map(transit).collect();
        let approach = self.approach.as_ref().map(transit);
        let travel_um =
            approach.map_or(0.0, |a| a.distance_um) + transits.iter().map(|t| t.distance_um).sum::<f64>();
        RobotPlan {
            cuts: self
                .cuts
                .iter()
                .map(|c| cut_to_robot(c, robot_from_image))
                .collect(),
            approach,
            transits,
            travel_um,
        }
    }
}

fn cut_to_robot(cut: &CellPath, robot_from_image: &Affine2<Um, Px>) -> RobotCut {
    let points: Vec<Point2<Um>> = cut.points.iter().map(|&p| robot_from_image * p).collect();
    let length_um = points.windows(2).map(|w| w[0].distance(&w[1])).sum();
    let direction = robot_from_image.transform_vector(cut.start_direction);
    RobotCut {
        cell: cut.cell,
        start: robot_from_image * cut.start,
        start_direction: direction.normalized().unwrap_or(direction),
        points,
        length_um,
    }
}
