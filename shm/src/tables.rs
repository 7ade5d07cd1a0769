//! The table segment: a header (bytes) and the table block (`[f32]`),
//! published once and borrowed zero-copy by every reader.
//!
//! Two publish-subscribe services, `<base>/header` (`[u8]`) and
//! `<base>/tables` (`[f32]`), each with history 1: the coordinator sends one
//! sample to each and keeps it alive; a reader that joins later receives
//! that same sample (the same shared-memory chunk) once the publisher has
//! called `update_connections` ([`TablePublisher::update_connections`]).
//! Readers hold the samples for as long as they run, so the block exists
//! once in memory however many workers map it.

use crate::names::ServiceNames;
use crate::service::{self, Shape};
use crate::{node, Result, ShmError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::time::{Duration, Instant};

/// Magic at the start of the header sample.
const MAGIC: &[u8; 8] = b"CAPFARM1";
/// Bytes before the caller's header: magic, publisher pid (u32 LE), reserved.
const PREFIX: usize = 16;

/// The coordinator's side of the table segment. Dropping it releases the
/// shared memory (once every reader has let go as well).
#[derive(Debug)]
pub struct TablePublisher {
    header_pub: Publisher<ipc::Service, [u8], ()>,
    block_pub: Publisher<ipc::Service, [f32], ()>,
    _header_service: PortFactory<ipc::Service, [u8], ()>,
    _block_service: PortFactory<ipc::Service, [f32], ()>,
    _node: Node<ipc::Service>,
    names: ServiceNames,
}

impl TablePublisher {
    /// Publishes `header` and `block` under `base` (e.g.
    /// `capfarm/<sweep id>`) for at most `max_readers` readers at once.
    /// Fails if a live process already publishes under that name.
    pub fn publish(base: &str, header: &[u8], block: &[f32], max_readers: usize) -> Result<Self> {
        Self::publish_with::<ShmError>(base, header, block.len(), max_readers, |dst| {
            dst.copy_from_slice(block);
            Ok(())
        })
    }

    /// [`Self::publish`] of a block of `len` values written by `fill`
    /// straight into the shared memory (zeroed first), so that the
    /// publisher never holds a second copy. The error type is the
    /// caller's (`E`, which a shared-memory failure converts into): an
    /// error of `fill` is returned as is, and nothing is published.
    pub fn publish_with<E: From<ShmError>>(
        base: &str,
        header: &[u8],
        len: usize,
        max_readers: usize,
        fill: impl FnOnce(&mut [f32]) -> std::result::Result<(), E>,
    ) -> std::result::Result<Self, E> {
        let names = ServiceNames::new(base);
        let node = node("capfarm-coordinator")?;
        // History 1: a reader that joins later gets the one sample too.
        let shape = Shape {
            history: 1,
            buffer: 1,
            borrowed: Some(1),
            subscribers: max_readers.max(1),
        };
        let header_service = service::builder::<[u8]>(&node, &names.header(), &shape)?
            .create()
            .map_err(|e| ShmError::new(format!("creating service `{}`", names.header()), e))?;
        let block_service = service::builder::<[f32]>(&node, &names.block(), &shape)?
            .create()
            .map_err(|e| ShmError::new(format!("creating service `{}`", names.block()), e))?;

        let header_pub = header_service
            .publisher_builder()
            .initial_max_slice_len(PREFIX + header.len())
            .max_loaned_samples(1)
            .override_sample_preallocation(|_| 1)
            .create()
            .map_err(|e| ShmError::new("creating the header publisher", e))?;
        let block_pub = block_service
            .publisher_builder()
            .initial_max_slice_len(len.max(1))
            .max_loaned_samples(1)
            .override_sample_preallocation(|_| 1)
            .create()
            .map_err(|e| ShmError::new("creating the table publisher", e))?;

        let mut bytes = Vec::with_capacity(PREFIX + header.len());
        bytes.extend_from_slice(MAGIC);
        bytes.extend_from_slice(&std::process::id().to_le_bytes());
        bytes.extend_from_slice(&[0; 4]);
        bytes.extend_from_slice(header);
        let sample = header_pub
            .loan_slice_uninit(bytes.len())
            .map_err(|e| ShmError::new("loaning the header sample", e))?;
        sample
            .write_from_slice(&bytes)
            .send()
            .map_err(|e| ShmError::new("publishing the header", e))?;
        let sample = block_pub.loan_slice_uninit(len).map_err(|e| {
            ShmError::new(
                format!(
                    "loaning {} MiB of shared memory for the tables",
                    (len * 4) >> 20
                ),
                e,
            )
        })?;
        let mut sample = sample.write_from_fn(|_| 0.0);
        fill(sample.payload_mut())?;
        sample
            .send()
            .map_err(|e| ShmError::new("publishing the tables", e))?;
        Ok(TablePublisher {
            header_pub,
            block_pub,
            _header_service: header_service,
            _block_service: block_service,
            _node: node,
            names,
        })
    }

    /// Connects readers that attached since the last call, handing them
    /// the published samples. Call it regularly while readers may join.
    pub fn update_connections(&self) -> Result<()> {
        self.header_pub
            .update_connections()
            .map_err(|e| ShmError::new("connecting a late reader to the header", e))?;
        self.block_pub
            .update_connections()
            .map_err(|e| ShmError::new("connecting a late reader to the tables", e))
    }

    /// The base name readers attach to.
    pub fn base(&self) -> &str {
        &self.names.base
    }
}

/// Attaches to a published table segment.
#[derive(Debug)]
pub struct TableSubscriber;

impl TableSubscriber {
    /// Attaches to the segment published under `base`, waiting up to
    /// `timeout` for the publisher to hand over its samples.
    pub fn attach(base: &str, timeout: Duration) -> Result<AttachedTables> {
        let names = ServiceNames::new(base);
        let node = node("capfarm-worker")?;
        let deadline = Instant::now() + timeout;
        let header_service = open_retrying(&node, &names.header(), deadline, |b| {
            b.publish_subscribe::<[u8]>().open()
        })?;
        let block_service = open_retrying(&node, &names.block(), deadline, |b| {
            b.publish_subscribe::<[f32]>().open()
        })?;
        let header_sub = header_service
            .subscriber_builder()
            .create()
            .map_err(|e| ShmError::new("subscribing to the header", e))?;
        let block_sub = block_service
            .subscriber_builder()
            .create()
            .map_err(|e| ShmError::new("subscribing to the tables", e))?;
        let header = receive_one(&header_sub, &names.header(), deadline)?;
        let block = receive_one(&block_sub, &names.block(), deadline)?;
        let bytes = header.payload();
        if bytes.len() < PREFIX || &bytes[..8] != MAGIC {
            return Err(ShmError::msg(
                format!("`{}`", names.header()),
                "not a capfarm table header",
            ));
        }
        let publisher_pid = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        Ok(AttachedTables {
            header,
            block,
            publisher_pid,
            _header_sub: header_sub,
            _block_sub: block_sub,
            _header_service: header_service,
            _block_service: block_service,
            _node: node,
        })
    }
}

type Builder = iceoryx2::service::builder::Builder<ipc::Service>;

fn open_retrying<T, E: std::fmt::Debug>(
    node: &Node<ipc::Service>,
    name: &str,
    deadline: Instant,
    open: impl Fn(Builder) -> std::result::Result<T, E>,
) -> Result<T> {
    let service = service::name(name)?;
    loop {
        match open(node.service_builder(&service)) {
            Ok(s) => return Ok(s),
            Err(e) if Instant::now() >= deadline => {
                return Err(ShmError::new(
                    format!("opening service `{name}` (is the coordinator running?)"),
                    e,
                ))
            }
            Err(_) => std::thread::sleep(Duration::from_millis(2)),
        }
    }
}

fn receive_one<P: std::fmt::Debug + ZeroCopySend>(
    sub: &Subscriber<ipc::Service, [P], ()>,
    name: &str,
    deadline: Instant,
) -> Result<Sample<ipc::Service, [P], ()>> {
    loop {
        match sub.receive() {
            Ok(Some(sample)) => return Ok(sample),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_micros(200)),
            Ok(None) => {
                return Err(ShmError::msg(
                    format!("`{name}`"),
                    "nothing was published before the timeout",
                ))
            }
            Err(e) => return Err(ShmError::new(format!("receiving `{name}`"), e)),
        }
    }
}

/// A reader's view of the table segment: the header and the block,
/// borrowed read-only from shared memory for as long as this lives.
#[derive(Debug)]
pub struct AttachedTables {
    header: Sample<ipc::Service, [u8], ()>,
    block: Sample<ipc::Service, [f32], ()>,
    publisher_pid: u32,
    _header_sub: Subscriber<ipc::Service, [u8], ()>,
    _block_sub: Subscriber<ipc::Service, [f32], ()>,
    _header_service: PortFactory<ipc::Service, [u8], ()>,
    _block_service: PortFactory<ipc::Service, [f32], ()>,
    _node: Node<ipc::Service>,
}

impl AttachedTables {
    /// The header the publisher gave (the sweep plan).
    pub fn header(&self) -> &[u8] {
        &self.header.payload()[PREFIX..]
    }
    /// The table block, zero-copy.
    pub fn block(&self) -> &[f32] {
        self.block.payload()
    }
    /// The process id of the publisher (the coordinator).
    pub fn publisher_pid(&self) -> u32 {
        self.publisher_pid
    }
}
