//! Stereo vision: frame sources, ZED calibration files, rectification, sub-pixel detection, triangulation.
//!
//! Filled by its own issue; nothing here yet.
#![deny(missing_docs)]
