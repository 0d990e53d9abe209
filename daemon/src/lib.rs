//! hpd, the daemon that owns the robot and the camera, and the pieces hpctl shares with it.
//!
//! The daemon itself is built by its own issue; today this crate carries hpctl's
//! offline commands (`hpctl kin`).
#![deny(missing_docs)]
