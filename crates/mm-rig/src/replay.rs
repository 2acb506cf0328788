//! Placeholder: written by the replay-camera helper.
/// Plays recorded frames.
#[derive(Debug)]
pub struct ReplayCamera;
