//! The one error type of the mock.

/// What can go wrong when building or starting the mock.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MockError {
    /// A kinematic setting the arm crate refused (resolution, limits, calibration error).
    #[error(transparent)]
    Arm(#[from] hp_arm::ArmError),
    /// A numeric setting out of range.
    #[error("setting {name} = {value} is out of range")]
    BadSetting {
        /// The setting.
        name: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A world file that cannot be read or does not describe a valid world.
    #[error("world {source_name}: {message}")]
    World {
        /// The file (or "default").
        source_name: String,
        /// What is wrong.
        message: String,
    },
    /// An accept policy that cannot serve (a cap of 0, a per-peer cap above the total).
    #[error("accept policy: {0}")]
    Accept(String),
    /// A port that cannot be bound.
    #[error("cannot listen on {addr} for {service}: {source}")]
    Bind {
        /// The service (rtde, primary, …).
        service: &'static str,
        /// The address.
        addr: std::net::SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// Another I/O failure (the ticker thread, the runtime).
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
}
