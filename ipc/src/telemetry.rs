//! `learner/telemetry` publish-subscribe: what the learner did with each step.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::domain::names;
use crate::{Domain, IpcError, Role, Svc, Telemetry};

type TelemetryService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, Telemetry, ()>;

fn open(node: &Node<Svc>, domain: &Domain) -> Result<TelemetryService, IpcError> {
    node.service_builder(&domain.service_name(names::TELEMETRY)?)
        .publish_subscribe::<Telemetry>()
        .max_publishers(2)
        .max_subscribers(8)
        .subscriber_max_buffer_size(64)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::iox("open service learner/telemetry", e))
}

/// The learner's telemetry sender. Never blocks: a full subscriber loses its oldest record.
pub struct TelemetryPublisher {
    publisher: Publisher<Svc, Telemetry, ()>,
}

impl std::fmt::Debug for TelemetryPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TelemetryPublisher").finish_non_exhaustive()
    }
}

impl TelemetryPublisher {
    pub(crate) fn new(node: &Node<Svc>, domain: &Domain) -> Result<Self, IpcError> {
        let publisher = open(node, domain)?
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::iox("create telemetry publisher", e))?;
        Ok(TelemetryPublisher { publisher })
    }

    /// Sends one record; a failure is logged, never fatal (telemetry is for people).
    pub fn publish(&self, record: &Telemetry) {
        if let Err(e) = self.publisher.send_copy(*record) {
            tracing::debug!("telemetry not sent: {e:?}");
        }
    }
}

/// Reads the learner's telemetry (hpd's status, tests, tools).
pub struct TelemetrySubscriber {
    _node: Node<Svc>,
    subscriber: Subscriber<Svc, Telemetry, ()>,
}

impl std::fmt::Debug for TelemetrySubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TelemetrySubscriber")
            .finish_non_exhaustive()
    }
}

impl TelemetrySubscriber {
    /// Subscribes in `domain`, as a node of `role`.
    pub fn new(domain: &Domain, role: Role) -> Result<Self, IpcError> {
        let node = domain.create_node(role)?;
        let subscriber = open(&node, domain)?
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::iox("create telemetry subscriber", e))?;
        Ok(TelemetrySubscriber {
            _node: node,
            subscriber,
        })
    }

    /// Every record received since the last call, oldest first.
    pub fn drain(&self) -> Result<Vec<Telemetry>, IpcError> {
        let mut out = Vec::new();
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| IpcError::iox("receive telemetry", e))?
        {
            out.push(*sample.payload());
        }
        Ok(out)
    }
}
