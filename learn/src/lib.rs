//! The inverse model: EMSSL pretraining, online iterative learning, forward simulation, strategies.
//!
//! Filled by its own issue; nothing here yet.
#![deny(missing_docs)]
