//! The UR protocols in Rust: RTDE codec and client, URScript, primary-interface messages, dashboard client.
//!
//! Filled by its own issue; nothing here yet.
#![deny(missing_docs)]
