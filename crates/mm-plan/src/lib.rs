//! # mm-plan: cutting paths from cell masks (skeleton)
#![deny(missing_docs)]
