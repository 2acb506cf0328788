//! # mm-sim (being written)
#![deny(missing_docs)]
pub mod rng;
pub mod specimen;
