//! The Redis Streams work queue of pull mode (docs/cluster.md), for
//! machines without Slurm. One sweep at a time per Redis database:
//!
//! | key | what |
//! |---|---|
//! | `capfarm:queue:current` | the id of the sweep being served |
//! | `capfarm:q:<id>:header` | the workers' plan (JSON `WorkerHeader`) |
//! | `capfarm:q:<id>:params` | `[queue]` of configs/cluster.toml (JSON) |
//! | `capfarm:q:<id>:tables:<i>` | the table block, f32 LE, 32 MiB pieces |
//! | `capfarm:q:<id>:units` | stream of units; consumer group `workers` |
//! | `capfarm:q:<id>:results` | stream of results (read by the one writer) |
//! | `capfarm:q:<id>:dead` | dead-letter stream: units delivered too often |
//! | `capfarm:q:<id>:done` | set once the results file holds every unit |
//!
//! A worker reads with XREADGROUP, heartbeats the units it holds with
//! XCLAIM … JUSTID (resets their idle time, does not count a delivery),
//! reclaims units idle for `reclaim_heartbeats` heartbeats with XAUTOCLAIM
//! (a SIGKILLed or cut-off worker's units), sends each result to the
//! results stream and never XACKs: the coordinator XACKs a unit once its
//! result is durable in the results file. XACK does not check who owns an
//! entry, and a reclaimed unit may be finished twice: the writer
//! deduplicates by unit id.

use crate::error::{ClusterError, Result};
use crate::params::QueueParams;
use crate::spool::UnitId;
use redis::streams::StreamId;

mod coordinator;
mod worker;
use std::time::Duration;

/// The key naming the sweep being served.
pub const CURRENT: &str = "capfarm:queue:current";
/// The coordinator's lease on the database (`host pid sweep`), set with a
/// time to live and renewed while it serves: a second coordinator on the
/// same database is refused while the lease is held.
pub const LEASE: &str = "capfarm:queue:lease";
/// How long a lease lives without renewal (a SIGKILLed coordinator's lease
/// on another host lapses after this; on the same host its dead pid frees
/// it at once).
pub const LEASE_SECS: u64 = 30;
/// How long the coordinator's and the workers' connections wait for a
/// reply before the call fails as unreachable; an idle blocking read
/// (`queue.block_ms`, at most half of this) returns well before it.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(10);
/// The consumer group of workers.
pub const GROUP: &str = "workers";
const PIECE: usize = 32 << 20;

/// A lease (`host pid sweep`) of a process on this host that is gone.
fn lease_of_dead_process(lease: &str) -> bool {
    let mut f = lease.split(' ');
    let (host, pid) = (f.next(), f.next().and_then(|p| p.parse::<u32>().ok()));
    host == Some(crate::hostname().as_str()) && pid.is_some_and(|p| !crate::process_alive(p))
}

/// A unit handed to a worker.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Delivery {
    /// Its entry id in the units stream.
    pub entry: String,
    /// The unit.
    pub unit: UnitId,
    /// Times delivered so far (this delivery included).
    pub deliveries: usize,
}

/// A worker's message on the results stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ResultMsg {
    /// Its id in the results stream.
    pub id: String,
    /// The unit's entry id in the units stream (what is XACKed).
    pub entry: String,
    /// The unit.
    pub unit: UnitId,
    /// The worker's consumer name.
    pub consumer: String,
    /// `Ok(payload)`: the worker's encoded result; `Err(message)`: the unit
    /// failed in a way that would repeat anywhere.
    pub outcome: std::result::Result<Vec<u8>, String>,
}

/// Where the sweep a worker serves stands ([`Queue::state`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SweepState {
    /// Still served: units may come.
    Serving,
    /// Every unit is in the results file.
    Done,
    /// The database serves another sweep now (its id): this one's
    /// coordinator is gone and a new sweep was started.
    Replaced(String),
}

/// What a worker needs of the sweep.
#[derive(Debug, Clone)]
pub struct Attached {
    /// The sweep id.
    pub sweep: String,
    /// The plan (JSON).
    pub header: Vec<u8>,
    /// The table block.
    pub tables: Vec<f32>,
    /// The queue's parameters.
    pub params: QueueParams,
}

/// A connection to the queue of one Redis database.
pub struct Queue {
    con: redis::Connection,
    client: redis::Client,
    shown: String,
    prefix: String,
    /// Per reply, for [`Self::reconnect`] too.
    io_timeout: Duration,
}

/// The URL with any password replaced by `***`.
pub fn redact(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(s), Some(at)) if at > s => {
            let creds = &url[s + 3..at];
            match creds.find(':') {
                Some(c) => format!("{}{}:***{}", &url[..s + 3], &creds[..c], &url[at..]),
                None => url.to_string(),
            }
        }
        _ => url.to_string(),
    }
}

/// Appends a unit's fields to an `XADD` (read back by [`fields`]).
fn unit_fields<'a>(c: &'a mut redis::Cmd, u: &UnitId) -> &'a mut redis::Cmd {
    c.arg("unit")
        .arg(u.unit)
        .arg("config")
        .arg(u.config)
        .arg("trial")
        .arg(u.trial)
        .arg("seed")
        .arg(u.seed)
}

fn fields(id: &StreamId) -> Option<UnitId> {
    Some(UnitId {
        unit: id.get("unit")?,
        config: id.get("config")?,
        trial: id.get("trial")?,
        seed: id.get("seed")?,
    })
}

impl Queue {
    /// Connects (5 s to connect, `io_timeout` per reply).
    pub fn connect(url: &str, io_timeout: Duration) -> Result<Queue> {
        let shown = redact(url);
        let err = |e: redis::RedisError| ClusterError::Queue {
            url: shown.clone(),
            what: if e.is_connection_refusal() || e.is_timeout() {
                format!("{e} (is redis-server running there? `redis-server --port N`)")
            } else {
                e.to_string()
            },
        };
        let client = redis::Client::open(url).map_err(err)?;
        let con = client
            .get_connection_with_timeout(Duration::from_secs(5))
            .map_err(err)?;
        con.set_read_timeout(Some(io_timeout)).map_err(err)?;
        con.set_write_timeout(Some(io_timeout)).map_err(err)?;
        Ok(Queue {
            con,
            client,
            shown,
            prefix: String::new(),
            io_timeout,
        })
    }

    /// Connects again after an error (same URL and timeouts).
    pub fn reconnect(&mut self) -> Result<()> {
        let io_timeout = self.io_timeout;
        let con = self
            .client
            .get_connection_with_timeout(Duration::from_secs(5))
            .map_err(|e| self.err(e))?;
        con.set_read_timeout(Some(io_timeout))
            .map_err(|e| self.err(e))?;
        con.set_write_timeout(Some(io_timeout))
            .map_err(|e| self.err(e))?;
        self.con = con;
        Ok(())
    }

    /// Serves sweep `sweep` (the keys under `capfarm:q:<sweep>`).
    pub fn set_prefix(&mut self, sweep: &str) {
        self.prefix = format!("capfarm:q:{sweep}");
    }

    /// The sweep prefix in use.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    fn err(&self, e: redis::RedisError) -> ClusterError {
        let (url, what) = (self.shown.clone(), e.to_string());
        // A Redis loading its data after a restart answers `LOADING` until
        // it is done: not there yet, as one that refuses connections.
        let loading = e.kind() == redis::ErrorKind::Server(redis::ServerErrorKind::BusyLoading);
        if e.is_io_error()
            || e.is_connection_dropped()
            || e.is_connection_refusal()
            || e.is_timeout()
            || loading
        {
            ClusterError::Unreachable { url, what }
        } else {
            ClusterError::Queue { url, what }
        }
    }

    fn key(&self, k: &str) -> String {
        format!("{}:{k}", self.prefix)
    }

    /// The URL as shown (password redacted).
    pub fn shown(&self) -> &str {
        &self.shown
    }

    fn q<T: redis::FromRedisValue>(&mut self, c: &redis::Cmd) -> Result<T> {
        c.query(&mut self.con).map_err(|e| self.err(e))
    }

    /// Coordinator: who holds the database's lease (`host pid sweep`), if
    /// a live coordinator does: a lease of a dead process on this host is
    /// free.
    pub fn lease_holder(&mut self) -> Result<Option<String>> {
        let holder: Option<String> = self.q(redis::cmd("GET").arg(LEASE))?;
        Ok(holder.filter(|h| !lease_of_dead_process(h)))
    }

    /// Coordinator: takes the lease as `owner` (`host pid sweep`) unless
    /// another live coordinator holds it ([`Self::lease_holder`]); returns
    /// that holder then. Of two coordinators taking it at once, one gets
    /// it: the change is a compare-and-set in Redis (one Lua script).
    pub fn take_lease(&mut self, owner: &str) -> Result<Option<String>> {
        loop {
            let holder: Option<String> = self.q(redis::cmd("GET").arg(LEASE))?;
            let expected = match holder {
                Some(h) if h != owner && !lease_of_dead_process(&h) => return Ok(Some(h)),
                Some(h) => h,
                None => owner.to_string(),
            };
            // Another coordinator changed it since the GET: look again.
            if self.lease_swap(&expected, owner)?.is_none() {
                return Ok(None);
            }
        }
    }

    /// Coordinator: renews the lease `owner` holds (or takes it again if it
    /// lapsed and nobody took it); an error if another coordinator took it
    /// (it lapsed: this one was stopped too long).
    pub fn renew_lease(&mut self, owner: &str) -> Result<()> {
        match self.lease_swap(owner, owner)? {
            None => Ok(()),
            Some(h) => Err(ClusterError::Queue {
                url: self.shown.clone(),
                what: format!("another coordinator ({h}) took this database's lease; this sweep stops (run it again on another database to go on)"),
            }),
        }
    }

    /// Sets the lease to `owner` for [`LEASE_SECS`] if it is free or held
    /// by `expected`, in one step (a Lua script: Redis runs it atomically);
    /// else leaves it and returns its holder. A GET then a SET let two
    /// coordinators both take it.
    fn lease_swap(&mut self, expected: &str, owner: &str) -> Result<Option<String>> {
        const SWAP: &str = "local h = redis.call('GET', KEYS[1]) \
            if h == false or h == ARGV[1] then \
              redis.call('SET', KEYS[1], ARGV[2], 'EX', ARGV[3]) return false end \
            return h";
        self.q(redis::cmd("EVAL")
            .arg(SWAP)
            .arg(1)
            .arg(LEASE)
            .arg(expected)
            .arg(owner)
            .arg(LEASE_SECS))
    }

    /// Coordinator: gives the lease back (if `owner` still holds it; in one
    /// step, so that a lease another coordinator has just taken stays).
    pub fn release_lease(&mut self, owner: &str) -> Result<()> {
        const RELEASE: &str = "if redis.call('GET', KEYS[1]) == ARGV[1] then \
              redis.call('DEL', KEYS[1]) end return 1";
        self.q::<()>(redis::cmd("EVAL").arg(RELEASE).arg(1).arg(LEASE).arg(owner))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passwords_are_redacted() {
        assert_eq!(redact("redis://u:secret@h:1/0"), "redis://u:***@h:1/0");
        assert_eq!(redact("redis://h:1/0"), "redis://h:1/0");
    }
}
