//! The per-worker channels: units down, results up.
//!
//! Worker slot `s` of a sweep has two publish-subscribe services, both
//! created by the coordinator before it spawns the worker:
//! * `<base>/w<s>/units`: fixed-size [`ToWorker`] messages (a unit, or
//!   shutdown), coordinator → worker;
//! * `<base>/w<s>/results`: variable-length bytes ([`FromWorker`]),
//!   worker → coordinator.
//!
//! A worker opens both, then sends [`FromWorker::Ready`]; the coordinator
//! sends units only to a worker that is ready, and never more than the
//! buffers hold (see `docs/farm.md`), so no message is ever dropped.

use crate::service::{self, Shape};
use crate::{node, Result, ShmError};
use capfarm_unit::UnitId;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// Messages a worker's unit buffer holds; the coordinator keeps fewer in
/// flight.
pub const UNIT_BUFFER: usize = 8;
/// Messages the coordinator's result buffer (per worker) holds.
pub const RESULT_BUFFER: usize = 16;

/// Coordinator → worker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToWorker {
    /// Run this unit and send its result.
    Unit(UnitId),
    /// Finish and exit.
    Shutdown,
}

/// The fixed-size wire form of [`ToWorker`].
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("capfarm::WireToWorker")]
struct WireToWorker {
    kind: u32,
    config: u32,
    trial: u32,
    reserved: u32,
    unit: u64,
    seed: u64,
}

const KIND_UNIT: u32 = 1;
const KIND_SHUTDOWN: u32 = 2;

impl From<ToWorker> for WireToWorker {
    fn from(m: ToWorker) -> Self {
        match m {
            ToWorker::Unit(u) => WireToWorker {
                kind: KIND_UNIT,
                config: u.config,
                trial: u.trial,
                reserved: 0,
                unit: u.unit,
                seed: u.seed,
            },
            ToWorker::Shutdown => WireToWorker {
                kind: KIND_SHUTDOWN,
                config: 0,
                trial: 0,
                reserved: 0,
                unit: 0,
                seed: 0,
            },
        }
    }
}

impl WireToWorker {
    fn decode(&self) -> Option<ToWorker> {
        match self.kind {
            KIND_UNIT => Some(ToWorker::Unit(UnitId {
                unit: self.unit,
                config: self.config,
                trial: self.trial,
                seed: self.seed,
            })),
            KIND_SHUTDOWN => Some(ToWorker::Shutdown),
            _ => None,
        }
    }
}

/// Worker → coordinator.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FromWorker {
    /// The worker attached the tables and its channels; it takes units now.
    Ready {
        /// The worker's process id.
        pid: u32,
    },
    /// A unit's result, encoded by the worker crate.
    Done {
        /// The unit's id.
        unit: u64,
        /// The encoded result.
        payload: Vec<u8>,
    },
    /// A unit failed (the same unit would fail anywhere).
    Failed {
        /// The unit's id.
        unit: u64,
        /// Why, one line.
        message: String,
    },
}

const TAG_READY: u8 = 1;
const TAG_DONE: u8 = 2;
const TAG_FAILED: u8 = 3;
/// Tag byte, 7 reserved bytes, u64 LE (pid or unit id), then the payload.
const HEAD: usize = 16;

impl FromWorker {
    fn encode_into(&self, out: &mut Vec<u8>) {
        let (tag, id, payload): (u8, u64, &[u8]) = match self {
            FromWorker::Ready { pid } => (TAG_READY, u64::from(*pid), &[]),
            FromWorker::Done { unit, payload } => (TAG_DONE, *unit, payload),
            FromWorker::Failed { unit, message } => (TAG_FAILED, *unit, message.as_bytes()),
        };
        out.clear();
        out.push(tag);
        out.extend_from_slice(&[0; 7]);
        out.extend_from_slice(&id.to_le_bytes());
        out.extend_from_slice(payload);
    }

    fn decode(bytes: &[u8]) -> Result<Self> {
        let bad = |why: &str| ShmError::msg("decoding a worker message", why.to_string());
        if bytes.len() < HEAD {
            return Err(bad("too short"));
        }
        let mut id = [0u8; 8];
        id.copy_from_slice(&bytes[8..16]);
        let id = u64::from_le_bytes(id);
        let payload = &bytes[HEAD..];
        match bytes[0] {
            TAG_READY => Ok(FromWorker::Ready { pid: id as u32 }),
            TAG_DONE => Ok(FromWorker::Done {
                unit: id,
                payload: payload.to_vec(),
            }),
            TAG_FAILED => Ok(FromWorker::Failed {
                unit: id,
                message: String::from_utf8_lossy(payload).into_owned(),
            }),
            _ => Err(bad("unknown tag")),
        }
    }
}

type UnitService = PortFactory<ipc::Service, WireToWorker, ()>;
type ResultService = PortFactory<ipc::Service, [u8], ()>;

/// A slot's channel: one worker subscribes, with a buffer of `buffer`.
fn channel_shape(buffer: usize) -> Shape {
    Shape {
        history: 0,
        buffer,
        borrowed: None,
        subscribers: 1,
    }
}

fn unit_service(node: &Node<ipc::Service>, name: &str, create: bool) -> Result<UnitService> {
    let b = service::builder::<WireToWorker>(node, name, &channel_shape(UNIT_BUFFER))?;
    created_or_opened(name, create, b, |b| b.create(), |b| b.open())
}

fn result_service(node: &Node<ipc::Service>, name: &str, create: bool) -> Result<ResultService> {
    let b = service::builder::<[u8]>(node, name, &channel_shape(RESULT_BUFFER))?;
    created_or_opened(name, create, b, |b| b.create(), |b| b.open())
}

/// `create(b)` (the coordinator) or `open(b)` (a worker), its error as
/// ours.
fn created_or_opened<B, T, C: Debug, O: Debug>(
    name: &str,
    create: bool,
    b: B,
    created: impl FnOnce(B) -> std::result::Result<T, C>,
    opened: impl FnOnce(B) -> std::result::Result<T, O>,
) -> Result<T> {
    let r = if create {
        created(b).map_err(|e| format!("{e:?}"))
    } else {
        opened(b).map_err(|e| format!("{e:?}"))
    };
    r.map_err(|e| ShmError::msg(format!("service `{name}`"), e))
}

/// The coordinator's end of one worker slot's channels.
#[derive(Debug)]
pub struct CoordinatorLink {
    units: Publisher<ipc::Service, WireToWorker, ()>,
    results: Subscriber<ipc::Service, [u8], ()>,
    _services: (UnitService, ResultService),
}

impl CoordinatorLink {
    /// Creates slot `slot`'s services under `base` (before the worker runs).
    pub fn create(node: &CoordinatorNode, base: &str, slot: usize) -> Result<Self> {
        let names = crate::ServiceNames::new(base);
        let us = unit_service(&node.0, &names.units(slot), true)?;
        let rs = result_service(&node.0, &names.results(slot), true)?;
        let units = us
            .publisher_builder()
            .create()
            .map_err(|e| ShmError::new("creating a unit publisher", e))?;
        let results = rs
            .subscriber_builder()
            .create()
            .map_err(|e| ShmError::new("creating a result subscriber", e))?;
        Ok(CoordinatorLink {
            units,
            results,
            _services: (us, rs),
        })
    }

    /// Sends a message to the worker.
    pub fn send(&self, msg: ToWorker) -> Result<()> {
        self.units
            .send_copy(WireToWorker::from(msg))
            .map(|_| ())
            .map_err(|e| ShmError::new("sending to a worker", e))
    }

    /// The next message from the worker, if any.
    pub fn try_recv(&self) -> Result<Option<FromWorker>> {
        match self.results.receive() {
            Ok(Some(sample)) => FromWorker::decode(sample.payload()).map(Some),
            Ok(None) => Ok(None),
            Err(e) => Err(ShmError::new("receiving from a worker", e)),
        }
    }
}

/// The coordinator's iceoryx2 node, shared by its links.
#[derive(Debug)]
pub struct CoordinatorNode(Node<ipc::Service>);

impl CoordinatorNode {
    /// A new node for the coordinator's channels.
    pub fn new() -> Result<Self> {
        node("capfarm-pool").map(CoordinatorNode)
    }
}

/// A worker's end of its slot's channels.
#[derive(Debug)]
pub struct WorkerLink {
    units: Subscriber<ipc::Service, WireToWorker, ()>,
    results: Publisher<ipc::Service, [u8], ()>,
    scratch: Vec<u8>,
    _services: (UnitService, ResultService),
    _node: Node<ipc::Service>,
}

impl WorkerLink {
    /// Opens slot `slot`'s services under `base` (waits up to `timeout` for
    /// them to appear).
    pub fn open(base: &str, slot: usize, timeout: Duration) -> Result<Self> {
        let names = crate::ServiceNames::new(base);
        let node = node(&format!("capfarm-worker-{slot}"))?;
        let deadline = Instant::now() + timeout;
        let (us, rs) = loop {
            match (
                unit_service(&node, &names.units(slot), false),
                result_service(&node, &names.results(slot), false),
            ) {
                (Ok(u), Ok(r)) => break (u, r),
                (Err(e), _) | (_, Err(e)) if Instant::now() >= deadline => return Err(e),
                _ => std::thread::sleep(Duration::from_millis(2)),
            }
        };
        let units = us
            .subscriber_builder()
            .create()
            .map_err(|e| ShmError::new("creating the unit subscriber", e))?;
        let results = rs
            .publisher_builder()
            .initial_max_slice_len(4096)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| ShmError::new("creating the result publisher", e))?;
        Ok(WorkerLink {
            units,
            results,
            scratch: Vec::new(),
            _services: (us, rs),
            _node: node,
        })
    }

    /// The next message from the coordinator, if any.
    pub fn try_recv(&self) -> Result<Option<ToWorker>> {
        match self.units.receive() {
            Ok(Some(sample)) => sample
                .payload()
                .decode()
                .map(Some)
                .ok_or_else(|| ShmError::msg("receiving a unit", "unknown message kind")),
            Ok(None) => Ok(None),
            Err(e) => Err(ShmError::new("receiving a unit", e)),
        }
    }

    /// Sends a message to the coordinator.
    pub fn send(&mut self, msg: &FromWorker) -> Result<()> {
        msg.encode_into(&mut self.scratch);
        let sample = self
            .results
            .loan_slice_uninit(self.scratch.len())
            .map_err(|e| ShmError::new("loaning a result sample", e))?;
        sample
            .write_from_slice(&self.scratch)
            .send()
            .map(|_| ())
            .map_err(|e| ShmError::new("sending a result", e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_round_trip() {
        let u = UnitId {
            unit: 7,
            config: 3,
            trial: 29,
            seed: u64::MAX - 1,
        };
        for m in [ToWorker::Unit(u), ToWorker::Shutdown] {
            assert_eq!(WireToWorker::from(m).decode(), Some(m));
        }
        let mut buf = Vec::new();
        for m in [
            FromWorker::Ready { pid: 42 },
            FromWorker::Done {
                unit: 9,
                payload: vec![1, 2, 3],
            },
            FromWorker::Failed {
                unit: 1,
                message: "no".into(),
            },
        ] {
            m.encode_into(&mut buf);
            assert_eq!(FromWorker::decode(&buf).unwrap(), m);
        }
        assert!(FromWorker::decode(&[9; 16]).is_err());
        assert!(FromWorker::decode(&[1; 3]).is_err());
    }
}
