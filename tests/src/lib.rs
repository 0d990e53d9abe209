//! End-to-end tests: mock-ur3, hp-learner and hpd started as real processes.
//!
//! Filled by its own issue; nothing here yet.
#![deny(missing_docs)]
