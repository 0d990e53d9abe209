//! Calibration: stereo, hand-eye and needle-tip calibration.
//!
//! Filled by its own issue; nothing here yet.
#![deny(missing_docs)]
