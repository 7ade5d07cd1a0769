//! The one place the protocol's publish-subscribe services are configured:
//! every service has one publisher, a fixed number of subscribers and one
//! node more than subscribers (the publisher's); what differs between them
//! is a [`Shape`].

use crate::{Result, ShmError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::Builder;
use std::fmt::Debug;

/// What differs between the protocol's services.
pub(crate) struct Shape {
    /// Samples a subscriber that joins late still receives.
    pub history: usize,
    /// Samples a subscriber's buffer holds.
    pub buffer: usize,
    /// Samples a subscriber may hold at once (`None`: iceoryx2's default).
    pub borrowed: Option<usize>,
    /// Subscribers at once.
    pub subscribers: usize,
}

/// `name` as an iceoryx2 service name.
pub(crate) fn name(name: &str) -> Result<ServiceName> {
    ServiceName::new(name).map_err(|e| ShmError::new(format!("service name `{name}`"), e))
}

/// The builder of publish-subscribe service `service` of payload `P`,
/// configured as `shape` says; the caller creates or opens it.
pub(crate) fn builder<P: Debug + IceoryxSend + ?Sized>(
    node: &Node<ipc::Service>,
    service: &str,
    shape: &Shape,
) -> Result<Builder<P, (), ipc::Service>> {
    let b = node
        .service_builder(&name(service)?)
        .publish_subscribe::<P>()
        .history_size(shape.history)
        .subscriber_max_buffer_size(shape.buffer);
    let b = match shape.borrowed {
        Some(n) => b.subscriber_max_borrowed_samples(n),
        None => b,
    };
    Ok(b.max_publishers(1)
        .max_subscribers(shape.subscribers)
        .max_nodes(shape.subscribers + 1))
}
