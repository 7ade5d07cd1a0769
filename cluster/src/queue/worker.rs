//! A worker's side of the queue: attaching to the sweep served, reading and
//! reclaiming units, heartbeats, results and dead letters.

use super::{fields, unit_fields, Attached, Delivery, Queue, SweepState, CURRENT, GROUP};
use crate::error::{ClusterError, Result};
use crate::params::QueueParams;
use redis::streams::{StreamAutoClaimReply, StreamPendingCountReply, StreamReadReply};
use redis::Value;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

impl Queue {
    /// Worker: the sweep being served, once there is one (waits up to
    /// `timeout`); `None` once `stop` is set while it waits (a signal,
    /// which may also cut a Redis call short). While it waits, a Redis that
    /// cannot be reached (restarting, loading its data) is tried again on a
    /// new connection, and a sweep whose keys are still being written (a
    /// coordinator creating it) is looked at again.
    pub fn attach(&mut self, timeout: Duration, stop: &AtomicBool) -> Result<Option<Attached>> {
        let start = std::time::Instant::now();
        // Why the last look found no sweep to serve (`None`: none served).
        let mut why: Option<String>;
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(None);
            }
            match self.try_attach() {
                Ok(Ok(a)) => return Ok(Some(a)),
                Ok(Err(not_yet)) => why = not_yet,
                Err(_) if stop.load(Ordering::Relaxed) => return Ok(None),
                Err(e) if e.is_unreachable() => {
                    why = Some(e.to_string());
                    let _ = self.reconnect();
                }
                Err(e) => return Err(e),
            }
            if start.elapsed() > timeout {
                return Err(ClusterError::Queue {
                    url: self.shown.clone(),
                    what: match why {
                        None => format!(
                            "no sweep to serve after {} s (start one with `capfarm sweep GRID --queue {}`)",
                            timeout.as_secs(),
                            self.shown
                        ),
                        Some(w) => format!("no sweep to serve after {} s: {w}", timeout.as_secs()),
                    },
                });
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// One look for the sweep served: it, or why not yet (`None`: no sweep
    /// is served, or it is done).
    fn try_attach(&mut self) -> Result<std::result::Result<Attached, Option<String>>> {
        let Some(sweep) = self.q::<Option<String>>(redis::cmd("GET").arg(CURRENT))? else {
            return Ok(Err(None));
        };
        self.prefix = format!("capfarm:q:{sweep}");
        if self.is_done()? {
            return Ok(Err(None));
        }
        let incomplete = |what: &str| Ok(Err(Some(format!("sweep {sweep}: {what}"))));
        let header: Option<Vec<u8>> = self.q(redis::cmd("GET").arg(self.key("header")))?;
        let params: Option<String> = self.q(redis::cmd("GET").arg(self.key("params")))?;
        let (Some(header), Some(params)) = (header, params) else {
            return incomplete("its plan is not published (yet)");
        };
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
            ack_wait_secs: num("ack_wait_secs"),
        };
        let mut bytes = Vec::new();
        for i in 0..num("pieces") as usize {
            let piece: Option<Vec<u8>> =
                self.q(redis::cmd("GET").arg(self.key(&format!("tables:{i}"))))?;
            bytes.extend_from_slice(&piece.unwrap_or_default());
        }
        if bytes.len() != 4 * num("values") as usize {
            return incomplete("its shared tables are incomplete");
        }
        let tables = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect();
        Ok(Ok(Attached {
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

    /// Worker: where sweep `sweep` (the one attached) stands.
    pub fn state(&mut self, sweep: &str) -> Result<SweepState> {
        if self.is_done()? {
            return Ok(SweepState::Done);
        }
        let current: Option<String> = self.q(redis::cmd("GET").arg(CURRENT))?;
        Ok(match current {
            Some(c) if c != sweep => SweepState::Replaced(c),
            // None: a Redis restarted without its data, until the
            // coordinator publishes the sweep again.
            _ => SweepState::Serving,
        })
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
    /// (their worker died or was cut off), from the whole pending list: one
    /// XAUTOCLAIM looks at no more than 10 × `count` pending entries, so it
    /// is repeated from the cursor it returns until it has `count` or has
    /// been through the list.
    pub fn reclaim(
        &mut self,
        consumer: &str,
        min_idle_ms: u64,
        count: usize,
    ) -> Result<Vec<Delivery>> {
        let mut out = Vec::new();
        if count == 0 {
            return Ok(out);
        }
        let mut cursor = "0-0".to_string();
        loop {
            let r: StreamAutoClaimReply = self.q(redis::cmd("XAUTOCLAIM")
                .arg(self.key("units"))
                .arg(GROUP)
                .arg(consumer)
                .arg(min_idle_ms)
                .arg(&cursor)
                .arg("COUNT")
                .arg(count - out.len()))?;
            for id in &r.claimed {
                let Some(unit) = fields(id) else { continue };
                let deliveries = self.deliveries(&id.id)?.map(|d| d.1).unwrap_or(1);
                out.push(Delivery {
                    entry: id.id.clone(),
                    unit,
                    deliveries,
                });
            }
            cursor = r.next_stream_id;
            if out.len() >= count || cursor == "0-0" {
                return Ok(out);
            }
        }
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
