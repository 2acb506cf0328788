//! Errors of the vision algorithms; each variant carries the offending values.

/// What can go wrong in `mm-vision`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VisionError {
    /// The template does not fit inside the image (or search window).
    #[error("template {template_width}x{template_height} does not fit in the {image_width}x{image_height} search area")]
    TemplateTooLarge {
        /// Template width.
        template_width: u32,
        /// Template height.
        template_height: u32,
        /// Search area width.
        image_width: u32,
        /// Search area height.
        image_height: u32,
    },
    /// The template has no pixels.
    #[error("template is empty")]
    EmptyTemplate,
    /// The template has (almost) no variance, so normalised scores are undefined.
    #[error("template is constant (variance {variance:e}): normalised matching needs texture")]
    ConstantTemplate {
        /// Its variance.
        variance: f64,
    },
    /// An image differs in size from the one the algorithm was set up for.
    #[error("image is {width}x{height} but {what} was set up for {expected_width}x{expected_height}")]
    SizeMismatch {
        /// What was set up (e.g. "the tracker").
        what: &'static str,
        /// Given width.
        width: u32,
        /// Given height.
        height: u32,
        /// Expected width.
        expected_width: u32,
        /// Expected height.
        expected_height: u32,
    },
    /// A parameter is NaN, infinite or outside its range.
    #[error("parameter {name} = {value} is invalid: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What is allowed.
        reason: &'static str,
    },
    /// A search window lies entirely outside the frame.
    #[error(
        "search window x={x}, y={y}, {width}x{height} lies outside the {frame_width}x{frame_height} frame"
    )]
    WindowOutsideFrame {
        /// Left column of the window as given.
        x: i64,
        /// Top row of the window as given.
        y: i64,
        /// Window width.
        width: u32,
        /// Window height.
        height: u32,
        /// Frame width.
        frame_width: u32,
        /// Frame height.
        frame_height: u32,
    },
    /// A region of interest is smaller than a measure's kernel.
    #[error("{measure} needs a region of interest of at least {min_side_px}x{min_side_px} px, got {width}x{height}")]
    RoiTooSmall {
        /// The measure.
        measure: &'static str,
        /// Given width.
        width: u32,
        /// Given height.
        height: u32,
        /// Smallest side the measure takes, px.
        min_side_px: u32,
    },
    /// A core type refused the input (e.g. a region outside the image).
    #[error(transparent)]
    Core(#[from] mm_core::CoreError),
}
