//! `robot/state` publish-subscribe plus an event of the same name that wakes readers.
//! Readers are latest-wins: they take the newest sample and skip any backlog.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::domain::names;
use crate::{Domain, IpcError, RobotState, Role, Svc};

type StateService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, RobotState, ()>;
type EventService = iceoryx2::service::port_factory::event::PortFactory<Svc>;

fn open(node: &Node<Svc>, domain: &Domain) -> Result<(StateService, EventService), IpcError> {
    let state = node
        .service_builder(&domain.service_name(names::ROBOT_STATE)?)
        .publish_subscribe::<RobotState>()
        .max_publishers(2)
        .max_subscribers(8)
        .history_size(1)
        .subscriber_max_buffer_size(4)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::iox("open service robot/state", e))?;
    let event = node
        .service_builder(&domain.service_name(names::ROBOT_STATE_EVENT)?)
        .event()
        .open_or_create()
        .map_err(|e| IpcError::iox("open event service robot/state", e))?;
    Ok((state, event))
}

/// hpd's publisher of robot state. `Send`: it can be used from a tokio task directly.
pub struct StatePublisher {
    _node: Node<Svc>,
    publisher: Publisher<Svc, RobotState, ()>,
    notifier: Notifier<Svc>,
}

impl std::fmt::Debug for StatePublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StatePublisher").finish_non_exhaustive()
    }
}

impl StatePublisher {
    /// Opens `robot/state` in `domain` as hpd.
    pub fn new(domain: &Domain) -> Result<Self, IpcError> {
        let node = domain.create_node(Role::Daemon)?;
        let (state, event) = open(&node, domain)?;
        let publisher = state
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::iox("create robot/state publisher", e))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::iox("create robot/state notifier", e))?;
        Ok(StatePublisher {
            _node: node,
            publisher,
            notifier,
        })
    }

    /// Publishes one sample and wakes the readers.
    pub fn publish(&self, state: &RobotState) -> Result<(), IpcError> {
        self.publisher
            .send_copy(*state)
            .map_err(|e| IpcError::iox("publish robot/state", e))?;
        self.notifier
            .notify()
            .map_err(|e| IpcError::iox("notify robot/state", e))?;
        Ok(())
    }
}

/// A latest-wins reader of robot state.
pub struct StateSubscriber {
    _node: Node<Svc>,
    subscriber: Subscriber<Svc, RobotState, ()>,
    listener: Listener<Svc>,
}

impl std::fmt::Debug for StateSubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StateSubscriber").finish_non_exhaustive()
    }
}

impl StateSubscriber {
    /// Subscribes to `robot/state` in `domain` as a node of `role`.
    pub fn new(domain: &Domain, role: Role) -> Result<Self, IpcError> {
        let node = domain.create_node(role)?;
        let (state, event) = open(&node, domain)?;
        let subscriber = state
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::iox("create robot/state subscriber", e))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| IpcError::iox("create robot/state listener", e))?;
        Ok(StateSubscriber {
            _node: node,
            subscriber,
            listener,
        })
    }

    /// The newest sample received since the last call, if any (older ones are skipped).
    pub fn latest(&self) -> Result<Option<RobotState>, IpcError> {
        let mut newest = None;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| IpcError::iox("receive robot/state", e))?
        {
            newest = Some(*sample.payload());
        }
        Ok(newest)
    }

    /// Waits up to `timeout` for a new sample and returns the newest.
    pub fn wait_latest(&self, timeout: Duration) -> Result<Option<RobotState>, IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.latest()? {
                return Ok(Some(s));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            self.listener
                .timed_wait(|_| {}, deadline - now)
                .map_err(|e| IpcError::iox("wait for robot/state", e))?;
        }
    }
}
