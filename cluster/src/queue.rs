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
use redis::streams::{StreamAutoClaimReply, StreamId, StreamPendingCountReply, StreamReadReply};
use redis::Value;
use std::sync::atomic::{AtomicBool, Ordering};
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
/// The consumer group of workers.
pub const GROUP: &str = "workers";
const PIECE: usize = 32 << 20;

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
        })
    }

    /// Connects again after an error (same URL and timeouts).
    pub fn reconnect(&mut self, io_timeout: Duration) -> Result<()> {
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
        ClusterError::Queue {
            url: self.shown.clone(),
            what: e.to_string(),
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
        Ok(holder.filter(|h| {
            let mut f = h.split(' ');
            let (host, pid) = (f.next(), f.next().and_then(|p| p.parse::<u32>().ok()));
            !(host == Some(crate::hostname().as_str())
                && pid.is_some_and(|p| !crate::process_alive(p)))
        }))
    }

    /// Coordinator: takes the lease as `owner` (`host pid sweep`) unless
    /// another live coordinator holds it ([`Self::lease_holder`]); returns
    /// that holder then.
    pub fn take_lease(&mut self, owner: &str) -> Result<Option<String>> {
        if let Some(h) = self.lease_holder()? {
            if h != owner {
                return Ok(Some(h));
            }
        }
        self.q::<()>(
            redis::cmd("SET")
                .arg(LEASE)
                .arg(owner)
                .arg("EX")
                .arg(LEASE_SECS),
        )?;
        Ok(None)
    }

    /// Coordinator: renews the lease `owner` holds; an error if another
    /// coordinator took it (it lapsed: this one was stopped too long).
    pub fn renew_lease(&mut self, owner: &str) -> Result<()> {
        let holder: Option<String> = self.q(redis::cmd("GET").arg(LEASE))?;
        match holder {
            Some(h) if h != owner => Err(ClusterError::Queue {
                url: self.shown.clone(),
                what: format!("another coordinator ({h}) took this database's lease; this sweep stops (run it again on another database to go on)"),
            }),
            _ => self.q(redis::cmd("SET").arg(LEASE).arg(owner).arg("EX").arg(LEASE_SECS)),
        }
    }

    /// Coordinator: gives the lease back (if `owner` still holds it).
    pub fn release_lease(&mut self, owner: &str) -> Result<()> {
        let holder: Option<String> = self.q(redis::cmd("GET").arg(LEASE))?;
        if holder.as_deref() == Some(owner) {
            self.q::<()>(redis::cmd("DEL").arg(LEASE))?;
        }
        Ok(())
    }

    /// Coordinator: makes sweep `sweep` the one served, with its plan,
    /// tables and parameters; any earlier state of the same id is removed.
    pub fn create(
        &mut self,
        sweep: &str,
        header: &[u8],
        tables: &[f32],
        p: &QueueParams,
    ) -> Result<()> {
        self.prefix = format!("capfarm:q:{sweep}");
        let mut keys: Vec<String> = ["header", "params", "units", "results", "dead", "done"]
            .iter()
            .map(|k| self.key(k))
            .collect();
        let old: Vec<String> = self.q(redis::cmd("KEYS").arg(self.key("tables:*")))?;
        keys.extend(old);
        self.q::<()>(redis::cmd("DEL").arg(&keys))?;
        let bytes: Vec<u8> = tables.iter().flat_map(|v| v.to_le_bytes()).collect();
        for (i, piece) in bytes.chunks(PIECE).enumerate() {
            self.q::<()>(
                redis::cmd("SET")
                    .arg(self.key(&format!("tables:{i}")))
                    .arg(piece),
            )?;
        }
        let params = serde_json::json!({
            "heartbeat_secs": p.heartbeat_secs,
            "reclaim_heartbeats": p.reclaim_heartbeats,
            "max_deliveries": p.max_deliveries,
            "block_ms": p.block_ms,
            "pieces": bytes.len().div_ceil(PIECE),
            "values": tables.len(),
        });
        self.q::<()>(
            redis::cmd("SET")
                .arg(self.key("params"))
                .arg(params.to_string()),
        )?;
        self.q::<()>(redis::cmd("SET").arg(self.key("header")).arg(header))?;
        self.q::<()>(
            redis::cmd("XGROUP")
                .arg("CREATE")
                .arg(self.key("units"))
                .arg(GROUP)
                .arg("0")
                .arg("MKSTREAM"),
        )?;
        self.q::<()>(redis::cmd("SET").arg(CURRENT).arg(sweep))
    }

    /// Coordinator: adds units to the stream.
    pub fn publish(&mut self, units: &[UnitId]) -> Result<()> {
        let key = self.key("units");
        for chunk in units.chunks(1000) {
            let mut p = redis::pipe();
            for u in chunk {
                let mut c = redis::cmd("XADD");
                unit_fields(c.arg(&key).arg("*"), u);
                p.add_command(c).ignore();
            }
            p.query::<()>(&mut self.con).map_err(|e| self.err(e))?;
        }
        Ok(())
    }

    /// Coordinator: results after stream id `after` (`0` first), waiting up
    /// to `block_ms` when there are none.
    pub fn read_results(
        &mut self,
        after: &str,
        count: usize,
        block_ms: u64,
    ) -> Result<Vec<ResultMsg>> {
        let key = self.key("results");
        let reply: Option<StreamReadReply> = self.q(redis::cmd("XREAD")
            .arg("COUNT")
            .arg(count)
            .arg("BLOCK")
            .arg(block_ms)
            .arg("STREAMS")
            .arg(&key)
            .arg(after))?;
        let mut out = Vec::new();
        for k in reply.map(|r| r.keys).unwrap_or_default() {
            for id in k.ids {
                let bad = || ClusterError::Queue {
                    url: self.shown.clone(),
                    what: format!("result {} on {key} is malformed", id.id),
                };
                let unit = fields(&id).ok_or_else(bad)?;
                let entry: String = id.get("entry").ok_or_else(bad)?;
                let consumer: String = id.get("consumer").unwrap_or_default();
                let outcome = match id.get::<Vec<u8>>("payload") {
                    Some(p) => Ok(p),
                    None => Err(id.get::<String>("failed").ok_or_else(bad)?),
                };
                out.push(ResultMsg {
                    id: id.id.clone(),
                    entry,
                    unit,
                    consumer,
                    outcome,
                });
            }
        }
        Ok(out)
    }

    /// Coordinator: the units' results are durable: XACK their entries and
    /// drop the result messages.
    pub fn ack(&mut self, done: &[ResultMsg]) -> Result<()> {
        if done.is_empty() {
            return Ok(());
        }
        let entries: Vec<&str> = done.iter().map(|r| r.entry.as_str()).collect();
        let ids: Vec<&str> = done.iter().map(|r| r.id.as_str()).collect();
        let (units, results) = (self.key("units"), self.key("results"));
        self.q::<()>(redis::cmd("XACK").arg(&units).arg(GROUP).arg(&entries))?;
        self.q::<()>(redis::cmd("XDEL").arg(&results).arg(&ids))
    }

    /// Units on the dead-letter stream after id `after`, with their ids.
    pub fn dead(&mut self, after: &str) -> Result<Vec<(String, UnitId)>> {
        let key = self.key("dead");
        let start = format!("({after}");
        let reply: redis::streams::StreamRangeReply = self.q(redis::cmd("XRANGE")
            .arg(&key)
            .arg(if after == "0" { "-" } else { &start })
            .arg("+"))?;
        Ok(reply
            .ids
            .iter()
            .filter_map(|id| fields(id).map(|u| (id.id.clone(), u)))
            .collect())
    }

    /// Coordinator: every unit is in the results file.
    pub fn finish(&mut self) -> Result<()> {
        let key = self.key("done");
        self.q(redis::cmd("SET").arg(key).arg(1))
    }

    /// Worker: the sweep being served, once there is one (waits up to
    /// `timeout`); `None` once `stop` is set while it waits (a signal,
    /// which may also cut a Redis call short).
    pub fn attach(&mut self, timeout: Duration, stop: &AtomicBool) -> Result<Option<Attached>> {
        let start = std::time::Instant::now();
        let sweep = loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(None);
            }
            let served = self
                .q(redis::cmd("GET").arg(CURRENT))
                .and_then(|s| match s {
                    Some(s) => {
                        self.prefix = format!("capfarm:q:{s}");
                        Ok((!self.is_done()?).then_some(s))
                    }
                    None => Ok(None),
                });
            match served {
                Ok(Some(s)) => break s,
                Ok(None) => {}
                Err(_) if stop.load(Ordering::Relaxed) => return Ok(None),
                Err(e) => return Err(e),
            }
            if start.elapsed() > timeout {
                return Err(ClusterError::Queue {
                    url: self.shown.clone(),
                    what: format!(
                        "no sweep to serve after {} s (start one with `capfarm sweep GRID --queue {}`)",
                        timeout.as_secs(),
                        self.shown
                    ),
                });
            }
            std::thread::sleep(Duration::from_millis(200));
        };
        let header: Vec<u8> = self.q(redis::cmd("GET").arg(self.key("header")))?;
        let params: String = self.q(redis::cmd("GET").arg(self.key("params")))?;
        let pj: serde_json::Value =
            serde_json::from_str(&params).map_err(|e| ClusterError::Queue {
                url: self.shown.clone(),
                what: format!("the sweep's parameters do not decode: {e}"),
            })?;
        let num = |k: &str| pj.get(k).and_then(|v| v.as_f64()).unwrap_or(0.0);
        let p = QueueParams {
            heartbeat_secs: num("heartbeat_secs"),
            reclaim_heartbeats: num("reclaim_heartbeats") as u32,
            max_deliveries: num("max_deliveries") as u32,
            block_ms: num("block_ms") as u64,
        };
        let mut bytes = Vec::new();
        for i in 0..num("pieces") as usize {
            let piece: Vec<u8> = self.q(redis::cmd("GET").arg(self.key(&format!("tables:{i}"))))?;
            bytes.extend_from_slice(&piece);
        }
        if bytes.len() != 4 * num("values") as usize {
            return Err(ClusterError::Queue {
                url: self.shown.clone(),
                what: "the shared tables are incomplete".into(),
            });
        }
        let tables = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect();
        Ok(Some(Attached {
            sweep,
            header,
            tables,
            params: p,
        }))
    }

    /// Whether the sweep is finished.
    pub fn is_done(&mut self) -> Result<bool> {
        let v: Option<String> = self.q(redis::cmd("GET").arg(self.key("done")))?;
        Ok(v.is_some())
    }

    fn deliveries(&mut self, entry: &str) -> Result<Option<(String, usize)>> {
        let r: StreamPendingCountReply = self.q(redis::cmd("XPENDING")
            .arg(self.key("units"))
            .arg(GROUP)
            .arg(entry)
            .arg(entry)
            .arg(1))?;
        Ok(r.ids
            .first()
            .map(|p| (p.consumer.clone(), p.times_delivered)))
    }

    /// Worker: takes over up to `count` units idle longer than `min_idle_ms`
    /// (their worker died or was cut off).
    pub fn reclaim(
        &mut self,
        consumer: &str,
        min_idle_ms: u64,
        count: usize,
    ) -> Result<Vec<Delivery>> {
        let r: StreamAutoClaimReply = self.q(redis::cmd("XAUTOCLAIM")
            .arg(self.key("units"))
            .arg(GROUP)
            .arg(consumer)
            .arg(min_idle_ms)
            .arg("0-0")
            .arg("COUNT")
            .arg(count))?;
        let mut out = Vec::new();
        for id in &r.claimed {
            let Some(unit) = fields(id) else { continue };
            let deliveries = self.deliveries(&id.id)?.map(|d| d.1).unwrap_or(1);
            out.push(Delivery {
                entry: id.id.clone(),
                unit,
                deliveries,
            });
        }
        Ok(out)
    }

    /// Worker: up to `count` new units, waiting up to `block_ms`.
    pub fn read_new(
        &mut self,
        consumer: &str,
        count: usize,
        block_ms: u64,
    ) -> Result<Vec<Delivery>> {
        let reply: Option<StreamReadReply> = self.q(redis::cmd("XREADGROUP")
            .arg("GROUP")
            .arg(GROUP)
            .arg(consumer)
            .arg("COUNT")
            .arg(count)
            .arg("BLOCK")
            .arg(block_ms)
            .arg("STREAMS")
            .arg(self.key("units"))
            .arg(">"))?;
        Ok(reply
            .map(|r| r.keys)
            .unwrap_or_default()
            .iter()
            .flat_map(|k| k.ids.iter())
            .filter_map(|id| {
                fields(id).map(|unit| Delivery {
                    entry: id.id.clone(),
                    unit,
                    deliveries: 1,
                })
            })
            .collect())
    }

    /// Worker: resets the idle time of the units it still holds (XCLAIM …
    /// JUSTID: no delivery counted); returns those still pending with it
    /// (the others were acknowledged, or reclaimed by another worker).
    pub fn heartbeat(&mut self, consumer: &str, entries: &[String]) -> Result<Vec<String>> {
        let mut mine = Vec::new();
        for e in entries {
            if let Some((owner, _)) = self.deliveries(e)? {
                if owner == consumer {
                    mine.push(e.clone());
                }
            }
        }
        if !mine.is_empty() {
            let _: Value = self.q(redis::cmd("XCLAIM")
                .arg(self.key("units"))
                .arg(GROUP)
                .arg(consumer)
                .arg(0)
                .arg(&mine)
                .arg("JUSTID"))?;
        }
        Ok(mine)
    }

    /// Worker: sends a unit's outcome to the results stream.
    pub fn send_result(
        &mut self,
        consumer: &str,
        d: &Delivery,
        outcome: std::result::Result<&[u8], &str>,
    ) -> Result<()> {
        let u = &d.unit;
        let mut c = redis::cmd("XADD");
        unit_fields(c.arg(self.key("results")).arg("*"), u)
            .arg("entry")
            .arg(&d.entry)
            .arg("consumer")
            .arg(consumer);
        match outcome {
            Ok(p) => c.arg("payload").arg(p),
            Err(m) => c.arg("failed").arg(m),
        };
        self.q::<Value>(&c).map(|_| ())
    }

    /// Worker: a unit delivered too often goes to the dead-letter stream
    /// (and is acknowledged, so it is not handed out again).
    pub fn dead_letter(&mut self, d: &Delivery) -> Result<()> {
        let u = &d.unit;
        self.q::<Value>(
            unit_fields(redis::cmd("XADD").arg(self.key("dead")).arg("*"), u)
                .arg("deliveries")
                .arg(d.deliveries),
        )?;
        self.q::<()>(
            redis::cmd("XACK")
                .arg(self.key("units"))
                .arg(GROUP)
                .arg(&d.entry),
        )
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
