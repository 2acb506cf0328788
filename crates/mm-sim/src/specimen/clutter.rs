//! Clutter (helper writes this).
