//! mock-ur3: a simulated UR3 controller and ZED Mini that speaks the real UR protocols.
//!
//! Filled by its own issue; nothing here yet.
#![deny(missing_docs)]
