//! Where the services live: an iceoryx2 [`Config`] and a service-name prefix.
//!
//! Every service and node name is `<prefix>/<...>`, so that two cells (or two parallel tests)
//! on one machine never meet. An isolated domain also moves iceoryx2's files (root directory
//! and shared-memory file prefix), which keeps dead-node scans of parallel tests apart.

use std::path::Path as StdPath;

use iceoryx2::prelude::*;

use crate::IpcError;

/// The iceoryx2 service variant used everywhere: ports are `Send`, so they can live in any
/// thread or behind a tokio task.
pub type Svc = ipc_threadsafe::Service;

/// Which process a node belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// hpd, the daemon: client of `reach/step`, publisher of `robot/state`.
    Daemon,
    /// hp-learner serve: server of `reach/step`, publisher of telemetry.
    Learner,
}

impl Role {
    /// The process name, for messages.
    pub fn process(self) -> &'static str {
        match self {
            Role::Daemon => "hpd",
            Role::Learner => "hp-learner",
        }
    }

    /// The other side.
    pub fn peer(self) -> Role {
        match self {
            Role::Daemon => Role::Learner,
            Role::Learner => Role::Daemon,
        }
    }
}

/// A service-name prefix plus the iceoryx2 configuration both processes must share.
#[derive(Debug, Clone)]
pub struct Domain {
    prefix: String,
    config: Config,
}

impl Domain {
    /// The prefix of a production cell.
    pub const DEFAULT_PREFIX: &'static str = "hpreach";

    /// A domain on iceoryx2's default files (root `/tmp/iceoryx2`, shm prefix `iox2_`).
    ///
    /// `Config::default()` rather than the global config: a stray `config/iceoryx2.toml` in
    /// the working directory must not change where hpd looks for the learner.
    pub fn new(prefix: &str) -> Result<Self, IpcError> {
        Self::with_config(prefix, Config::default())
    }

    /// A domain with its own iceoryx2 root directory and shm file prefix: nothing it creates
    /// is seen by (or scanned with) any other domain. Both processes must pass the same values.
    pub fn isolated(prefix: &str, root_dir: &StdPath) -> Result<Self, IpcError> {
        let mut config = Config::default();
        let root = root_dir.to_str().ok_or_else(|| IpcError::InvalidPrefix {
            prefix: prefix.to_string(),
            reason: format!("root directory {} is not UTF-8", root_dir.display()),
        })?;
        let mut root = root.to_string();
        if !root.ends_with('/') {
            root.push('/');
        }
        let path = Path::new(root.as_bytes()).map_err(|e| IpcError::InvalidPrefix {
            prefix: prefix.to_string(),
            reason: format!("root directory {root:?} is not a valid iceoryx2 path ({e:?})"),
        })?;
        config.global.set_root_path(&path);
        let file_prefix = format!("hp_{}_", sanitize(prefix));
        config.global.prefix =
            FileName::new(file_prefix.as_bytes()).map_err(|e| IpcError::InvalidPrefix {
                prefix: prefix.to_string(),
                reason: format!("file prefix {file_prefix:?} is invalid ({e:?})"),
            })?;
        Self::with_config(prefix, config)
    }

    fn with_config(prefix: &str, config: Config) -> Result<Self, IpcError> {
        let invalid = |reason: &str| IpcError::InvalidPrefix {
            prefix: prefix.to_string(),
            reason: reason.to_string(),
        };
        if prefix.is_empty() || prefix.len() > 64 {
            return Err(invalid("it must hold 1 to 64 characters"));
        }
        if !prefix
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.' | '/'))
        {
            return Err(invalid(
                "only ASCII letters, digits, '-', '_', '.' and '/' are allowed",
            ));
        }
        if prefix.starts_with('/') || prefix.ends_with('/') {
            return Err(invalid("it must not start or end with '/'"));
        }
        Ok(Domain {
            prefix: prefix.to_string(),
            config,
        })
    }

    /// The service-name prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The iceoryx2 configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// `<prefix>/<suffix>` as an iceoryx2 service name.
    pub fn service_name(&self, suffix: &str) -> Result<ServiceName, IpcError> {
        let name = format!("{}/{}", self.prefix, suffix);
        ServiceName::new(&name).map_err(|e| IpcError::iox(format!("service name {name:?}"), e))
    }

    /// The node name of `role` in this domain: how each side finds the other.
    pub fn node_name(&self, role: Role) -> String {
        format!("{}/{}", self.prefix, role.process())
    }

    /// A node of `role`. iceoryx2's signal handlers are disabled: each process owns its
    /// signals (tokio in hpd, an explicit handler in the learner).
    pub fn create_node(&self, role: Role) -> Result<Node<Svc>, IpcError> {
        let name = self.node_name(role);
        let node_name =
            NodeName::new(&name).map_err(|e| IpcError::iox(format!("node name {name:?}"), e))?;
        NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| IpcError::iox(format!("create node {name:?}"), e))
    }
}

/// The service names of the design, relative to the prefix.
pub mod names {
    /// Robot state, publish-subscribe.
    pub const ROBOT_STATE: &str = "robot/state";
    /// Wakes subscribers of [`ROBOT_STATE`] (event service of the same name).
    pub const ROBOT_STATE_EVENT: &str = "robot/state";
    /// Step request-response.
    pub const REACH_STEP: &str = "reach/step";
    /// Wakes the server when a request was sent.
    pub const REACH_STEP_REQUEST_EVENT: &str = "reach/step/request";
    /// Wakes the client when a response was sent.
    pub const REACH_STEP_RESPONSE_EVENT: &str = "reach/step/response";
    /// Learner telemetry, publish-subscribe.
    pub const TELEMETRY: &str = "learner/telemetry";
}

fn sanitize(prefix: &str) -> String {
    prefix
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_carry_the_prefix() {
        let d = Domain::new("cell-1").unwrap();
        assert_eq!(
            d.service_name(names::REACH_STEP).unwrap().as_str(),
            "cell-1/reach/step"
        );
        assert_eq!(d.node_name(Role::Learner), "cell-1/hp-learner");
    }

    #[test]
    fn bad_prefixes_are_refused_with_the_reason() {
        for bad in ["", "/x", "x/", "a b", "ü"] {
            let err = Domain::new(bad).unwrap_err();
            assert!(
                matches!(err, IpcError::InvalidPrefix { .. }),
                "{bad:?}: {err}"
            );
        }
        assert!(Domain::new(&"x".repeat(65)).is_err());
    }
}
