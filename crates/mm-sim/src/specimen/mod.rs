//! Specimens: what lies on the slide, as a bright-field transmittance image plus ground truth.
//!
//! A specimen is generated once per scene (seeded) at the camera's resolution and pixel size.
//! The optics blur it for the current focus and the camera turns it into counts; see
//! [`crate::optics`] and [`crate::sensor`].

pub mod clutter;
mod labels;
mod noise;
mod outline;
#[cfg(test)]
mod preview;
pub mod tissue;
mod validate;

/// A generated specimen at camera resolution.
#[derive(Clone, Debug)]
pub struct SpecimenImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Bright-field transmittance per pixel and colour channel, interleaved R, G, B, in `[0, 1]`
    /// (1 = clear glass, lower = stained/absorbing), row-major, `width * height * 3` values.
    pub transmittance_rgb: Vec<f32>,
    /// True instance labels, row-major `width * height`: 0 = no cell, `k > 0` = cell `k`.
    /// Empty for specimens without cells.
    pub labels: Vec<u32>,
    /// One entry per cell id `1..=cells.len()`, in id order.
    pub cells: Vec<CellTruth>,
    /// What each pixel holds, row-major `width * height`, so that evaluation can tell cells
    /// from the matter around them (red blood cells, fibres, folds). Empty for specimens other
    /// than tissue sections.
    pub matter: Vec<Matter>,
}

/// What a pixel of a tissue section holds (ground truth for evaluation, beside the labels).
///
/// Only [`Matter::Cell`] pixels carry a cell label; everything else is label 0, so a mask that
/// a segmenter draws around a red blood cell or inside a fold matches no true cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum Matter {
    /// Nothing stained: paraffin and glass, a tear, a lumen, a cleft.
    #[default]
    Clear = 0,
    /// A target cell: its label is non-zero.
    Cell = 1,
    /// Stained tissue that is no cuttable cell: extracellular fibres, membranes between
    /// cells, fragments a tear cut off a cell, cells losing their label to a fold.
    Tissue = 2,
    /// A red blood cell: a small anucleate bright-eosin disc, not a target.
    RedCell = 3,
    /// A fold, where the section lies doubled: nothing in it is cuttable as a single cell.
    Fold = 4,
}

/// Ground truth about one cell.
#[derive(Clone, Debug, PartialEq)]
pub struct CellTruth {
    /// Label id in [`SpecimenImage::labels`].
    pub id: u32,
    /// Centroid of the cell mask, pixels (x right, y down, pixel centres at integers).
    pub centroid_px: (f64, f64),
    /// Mask area in pixels.
    pub area_px: usize,
    /// Equivalent diameter `2·sqrt(area/π)` in micrometres.
    pub diameter_um: f64,
    /// True when the mask touches the image border (the cell continues outside the view).
    pub touches_border: bool,
}

/// A parameter outside its allowed range, named relative to its section (e.g.
/// `cell_diameter_min_um`); the config layer prefixes the section.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamError {
    /// Key within the section.
    pub key: &'static str,
    /// The offending value, as text.
    pub value: String,
    /// What is allowed, e.g. `"5 to 200"`.
    pub allowed: String,
}

/// A clean specimen: an empty, evenly transmitting slide (petri dish medium) with a faint
/// large-scale unevenness, for the DFTS clean-background scenes.
pub fn blank(width: usize, height: usize, transmittance: f32) -> SpecimenImage {
    SpecimenImage {
        width,
        height,
        transmittance_rgb: vec![transmittance; width * height * 3],
        labels: Vec::new(),
        cells: Vec::new(),
        matter: Vec::new(),
    }
}
