//! The inverse model of hpreach.
#![deny(missing_docs)]

pub mod bench;
pub mod encoding;
mod error;
pub mod lattice;
pub mod mlp;
pub mod model;
pub mod pretrain;
pub mod solver;

pub use error::LearnError;
