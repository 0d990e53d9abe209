//! Liveness: does the peer process have a live iceoryx2 node?
//!
//! iceoryx2 monitors each node with a file lock that the kernel releases when the process
//! dies, so a dead peer is visible at once, with no heartbeat and no timeout. A dead node's
//! resources stay until someone cleans them up; [`PeerWatch::state`] does that too, so that
//! a restarted peer can take its ports again.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::{Domain, IpcError, Role, Svc};

/// What the peer's node looks like right now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerState {
    /// At least one live node with the peer's name.
    Alive,
    /// Only dead nodes with the peer's name (now cleaned up).
    Dead,
    /// No node with the peer's name.
    Missing,
}

/// Watches the peer of one role in one domain. Cheap to clone; usable from any thread.
#[derive(Debug, Clone)]
pub struct PeerWatch {
    domain: Domain,
    peer: Role,
    node_name: String,
}

impl PeerWatch {
    /// Watches `peer` in `domain`.
    pub fn new(domain: &Domain, peer: Role) -> Self {
        PeerWatch {
            domain: domain.clone(),
            peer,
            node_name: domain.node_name(peer),
        }
    }

    /// The iceoryx2 node name looked for.
    pub fn node_name(&self) -> String {
        self.node_name.clone()
    }

    /// The role watched.
    pub fn peer(&self) -> Role {
        self.peer
    }

    /// The peer's state. Dead nodes of the peer are cleaned up on the way.
    pub fn state(&self) -> Result<PeerState, IpcError> {
        let mut alive = false;
        let mut dead = false;
        Node::<Svc>::list(self.domain.config(), |state| {
            match state {
                NodeState::Alive(view) => {
                    if self.is_peer(view.details()) {
                        alive = true;
                    }
                }
                NodeState::Dead(view) => {
                    if self.is_peer(view.details()) {
                        dead = true;
                        if let Err(e) = view.try_remove_stale_resources() {
                            tracing::debug!(node = %self.node_name, "stale node cleanup failed: {e:?}");
                        }
                    }
                }
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        })
        .map_err(|e| IpcError::iox("list nodes", e))?;
        Ok(if alive {
            PeerState::Alive
        } else if dead {
            PeerState::Dead
        } else {
            PeerState::Missing
        })
    }

    /// `Ok` when the peer is alive, else [`IpcError::PeerMissing`].
    pub fn require_alive(&self) -> Result<(), IpcError> {
        match self.state()? {
            PeerState::Alive => Ok(()),
            PeerState::Dead | PeerState::Missing => Err(IpcError::PeerMissing {
                peer: self.peer.process(),
                node: self.node_name.clone(),
            }),
        }
    }

    fn is_peer(&self, details: &Option<iceoryx2::node::NodeDetails>) -> bool {
        details
            .as_ref()
            .is_some_and(|d| d.name().as_str() == self.node_name)
    }
}
