//! The coordinator's side of the queue: serving a sweep (its plan, tables
//! and units), reading and acknowledging results, the dead letters, the end.

use super::{fields, unit_fields, Queue, ResultMsg, CURRENT, GROUP, PIECE};
use crate::error::{ClusterError, Result};
use crate::params::QueueParams;
use crate::spool::UnitId;
use redis::streams::StreamReadReply;

impl Queue {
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
            "ack_wait_secs": p.ack_wait_secs,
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

    /// Coordinator: whether Redis still holds sweep `sweep` as the one
    /// served (its plan and its units' consumer group): not after a
    /// restart without persistence, or a FLUSHDB.
    pub fn serves(&mut self, sweep: &str) -> Result<bool> {
        let current: Option<String> = self.q(redis::cmd("GET").arg(CURRENT))?;
        if current.as_deref() != Some(sweep) {
            return Ok(false);
        }
        let header: bool = self.q(redis::cmd("EXISTS").arg(self.key("header")))?;
        let units: bool = self.q(redis::cmd("EXISTS").arg(self.key("units")))?;
        if !(header && units) {
            return Ok(false);
        }
        let groups: redis::streams::StreamInfoGroupsReply =
            self.q(redis::cmd("XINFO").arg("GROUPS").arg(self.key("units")))?;
        Ok(groups.groups.iter().any(|g| g.name == GROUP))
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
}
