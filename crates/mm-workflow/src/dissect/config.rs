//! What `dissect` does: every key with its default and range.

use serde::{Deserialize, Serialize};

use super::plan::Trial;
use crate::config::{non_negative, positive, within, ConfigError};
use crate::servo::PathController;

/// Which cells to cut.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CellChoice {
    /// Every well-separated cell, largest first; a refused one gives way to the next.
    Separated,
    /// These labels of the (sequentially relabelled) segmentation; refusals stand.
    Labels(Vec<u32>),
}

/// The cutting depth's default below the section's top, µm: the slot the tilted needle
/// ploughs behind its apex grows with depth and damages the cell (`docs/dissect.md`).
pub const DEFAULT_DEPTH_UM: f64 = 1.5;
/// At most this share of the section's thickness by default (thin sections).
pub const DEFAULT_DEPTH_SHARE: f64 = 0.6;

/// `dissect`'s configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DissectConfig {
    /// Which cells (default: every well-separated one).
    pub cells: CellChoice,
    /// Cut at most this many of the selected cells (3).
    pub max_cells: usize,
    /// Follow a figure instead of cells, centred where the tool was calibrated (the paper's
    /// accuracy trial, its Fig. 8 g, h).
    pub trial: Option<Trial>,
    /// Side of the trial rectangle or diameter of its circle, µm (50).
    pub trial_size_um: f64,
    /// Path speed of the reference on straight stretches, µm/s (10).
    pub speed_um_per_s: f64,
    /// MPC horizon, control periods (20).
    pub horizon: usize,
    /// The path follower (mpc).
    pub controller: PathController,
    /// Gain of the proportional servo, 1/s (10).
    pub gain_per_s: f64,
    /// Clearance kept between the groove and the cell, µm (1).
    pub clearance_um: f64,
    /// The tip this far below the section's top while cutting, µm (default 1.5, at most 60 %
    /// of the section).
    pub depth_um: Option<f64>,
    /// The section's thickness, µm (a property of the specimen: the simulator's, or the lab's
    /// microtome setting).
    pub section_thickness_um: f64,
    /// The tool starts in focus this far above the section's top, µm (1).
    pub plane_above_section_um: f64,
}

impl Default for DissectConfig {
    fn default() -> Self {
        Self {
            cells: CellChoice::Separated,
            max_cells: 3,
            trial: None,
            trial_size_um: 50.0,
            speed_um_per_s: 10.0,
            horizon: 20,
            controller: PathController::Mpc,
            gain_per_s: 10.0,
            clearance_um: 1.0,
            depth_um: None,
            section_thickness_um: 5.0,
            plane_above_section_um: 1.0,
        }
    }
}

impl DissectConfig {
    /// The cutting depth below the section's top, µm.
    pub fn depth(&self) -> f64 {
        self.depth_um
            .unwrap_or(DEFAULT_DEPTH_UM.min(DEFAULT_DEPTH_SHARE * self.section_thickness_um))
    }

    /// Checks every key (`masks_given`: a label image comes with the run).
    pub fn validate(&self, masks_given: bool) -> Result<(), ConfigError> {
        if self.max_cells == 0 {
            return Err(ConfigError::new("max_cells", "must be at least 1"));
        }
        positive("speed_um_per_s", self.speed_um_per_s)?;
        within("horizon", self.horizon, 1, mm_control::mpc::MAX_HORIZON)?;
        positive("gain_per_s", self.gain_per_s)?;
        non_negative("clearance_um", self.clearance_um)?;
        let thickness = self.section_thickness_um;
        if !(thickness.is_finite() && thickness > 0.0) {
            return Err(ConfigError::new(
                "section_thickness_um",
                format!("no section to cut (thickness {thickness} µm)"),
            ));
        }
        non_negative("plane_above_section_um", self.plane_above_section_um)?;
        if let Some(d) = self.depth_um {
            positive("depth_um", d)?;
        }
        let depth = self.depth();
        if depth >= thickness {
            return Err(ConfigError::new(
                "depth_um",
                format!("{depth} would put the tip through the {thickness} µm section onto the slide"),
            ));
        }
        if let CellChoice::Labels(ids) = &self.cells {
            if ids.is_empty() {
                return Err(ConfigError::new("cells", "name at least one label"));
            }
        }
        if self.trial.is_some() {
            positive("trial_size_um", self.trial_size_um)?;
            if matches!(self.cells, CellChoice::Labels(_)) || masks_given {
                return Err(ConfigError::new(
                    "trial",
                    "a trial follows a figure instead of cells: leave out the cells and the masks",
                ));
            }
        }
        Ok(())
    }
}
