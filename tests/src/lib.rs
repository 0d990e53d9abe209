//! End-to-end tests: mock-ur3, hp-learner and hpd started as real processes.
//!
//! The tests live in `tests/e2e.rs` (one binary, a `util` module for temp dirs, iceoryx2
//! prefixes and `--ports auto`). They run the workspace's binaries, which must be built
//! first: `cargo build -p hp-daemon -p hp-learn -p hp-mock-robot --bins`.
#![deny(missing_docs)]
