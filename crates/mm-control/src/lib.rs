//! # mm-control: controllers (skeleton)
#![deny(missing_docs)]
