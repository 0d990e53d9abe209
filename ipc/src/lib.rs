//! The iceoryx2 message types shared by hpd and hp-learner.
//!
//! Filled by its own issue; nothing here yet.
#![deny(missing_docs)]
