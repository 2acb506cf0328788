//! Tissue (helper writes this).
