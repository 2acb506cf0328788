//! # mm-calib: camera-robot calibration (skeleton)
#![deny(missing_docs)]
