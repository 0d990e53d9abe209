//! The inverse model of hpreach: the paper's relative-position inverse model IM(q, Δp) → Δq,
//! its pretraining, and the online reach-step solver the daemon calls.
//!
//! # Roles
//! - [`mlp`]: the 9→1024→512→256→128→6 network with its own f32 kernels (batched on sgemm,
//!   batch 1 fused and allocation-free) and Adam.
//! - [`encoding`]: how q, Δp and Δq map to the network's numbers (SPEC.md).
//! - [`model`]: [`model::InverseModel`] = network + normalisation + provenance, stored as
//!   safetensors with metadata, written atomically, checked on load.
//! - [`pretrain`]: Algorithm 1 (EMSSL), the DRL baseline, and Table IV's precision measure.
//! - [`solver`]: [`solver::StepSolver`]: Algorithm 2 on a per-target replica, forward
//!   simulation, the strategies (basic, 1, 2, parallel), lattice refinement ([`lattice`]).
//! - [`bench`]: the strategy benchmark of Tables V–VII.
//!
//! # Example
//! ```no_run
//! use std::sync::{atomic::AtomicBool, Arc};
//! use std::time::Duration;
//! use hp_arm::{Arm, Resolution, Vector3, DEFAULT_LEVER_M};
//! use hp_learn::model::InverseModel;
//! use hp_learn::solver::{OnlineSettings, StepSolver, Strategy};
//!
//! let model = InverseModel::load("learn/models/ur3_needle.safetensors".as_ref())?;
//! let solver = StepSolver::new(Arc::new(model), Arm::default(), OnlineSettings::default())?;
//! let res = Resolution::from_deg(0.1)?;
//! let q = [-0.8, -2.3, -0.8, -1.6, 1.6, 2.4];
//! let dp = Vector3::new(0.01, -0.02, 0.005); // target − tip, base frame, m
//! let step = solver.solve(
//!     &q, &dp, res, res.min_displacement_m(DEFAULT_LEVER_M),
//!     Strategy::ParallelLattice, Duration::from_millis(250), &AtomicBool::new(false),
//! )?;
//! println!("command q + {:?}, predicted residual {} m", step.dq, step.predicted_residual_m);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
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
