//! The focus (objective z) trait.

use crate::error::DeviceError;

/// The microscope's focus drive: moves the objective (or the stage) so the focal plane is at z.
/// The tool's own z moves through the [`crate::Manipulator`], not here.
pub trait Focus {
    /// The driver's error.
    type Error: DeviceError;

    /// Height of the focal plane in micrometres, in the focus drive's own scale.
    fn z_um(&mut self) -> Result<f64, Self::Error>;

    /// Moves the focal plane to `z_um`.
    fn move_z_to(&mut self, z_um: f64) -> Result<(), Self::Error>;

    /// The travel range `(min, max)` in micrometres.
    fn z_range_um(&self) -> (f64, f64);
}
