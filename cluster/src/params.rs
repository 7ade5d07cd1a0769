//! `configs/cluster.toml`: the cluster paths' parameters, each checked
//! against its range at load.

use crate::error::{ClusterError, Result};
use serde::Deserialize;
use std::path::Path;

/// `[slurm]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmParams {
    /// Seconds between looks while `--wait` merges.
    pub poll_secs: f64,
    /// Looks in a row with none of the sweep's jobs listed before `--wait`
    /// gives up.
    pub gone_polls: u32,
}

/// `[queue]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QueueParams {
    /// Seconds between heartbeats of a unit in progress.
    pub heartbeat_secs: f64,
    /// Heartbeats of idle time before the reaper reclaims a unit.
    pub reclaim_heartbeats: u32,
    /// Deliveries before a unit goes to the dead-letter stream.
    pub max_deliveries: u32,
    /// Milliseconds an idle read blocks.
    pub block_ms: u64,
    /// Seconds a worker heartbeats a unit whose result it has sent while
    /// the coordinator has not acknowledged it; after that the unit is
    /// left to be reclaimed (its result may be lost: a Redis restored
    /// from an older snapshot).
    pub ack_wait_secs: f64,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClusterParams {
    /// Slurm.
    pub slurm: SlurmParams,
    /// Redis Streams.
    pub queue: QueueParams,
}

fn check(file: &Path, key: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ClusterError::Config(format!(
            "{}: {key} = {v} is out of range; valid: {lo} ..= {hi}",
            file.display()
        )))
    }
}

impl ClusterParams {
    /// Parses and checks `text` (read from `file`).
    pub fn parse(text: &str, file: &Path) -> Result<ClusterParams> {
        let p: ClusterParams = toml::from_str(text).map_err(|e| {
            ClusterError::Config(format!(
                "{}: {}",
                file.display(),
                e.message().replace('\n', " ")
            ))
        })?;
        check(file, "slurm.poll_secs", p.slurm.poll_secs, 0.1, 600.0)?;
        check(
            file,
            "slurm.gone_polls",
            p.slurm.gone_polls.into(),
            1.0,
            1000.0,
        )?;
        let q = &p.queue;
        check(file, "queue.heartbeat_secs", q.heartbeat_secs, 0.05, 600.0)?;
        check(
            file,
            "queue.reclaim_heartbeats",
            q.reclaim_heartbeats.into(),
            2.0,
            100.0,
        )?;
        check(
            file,
            "queue.max_deliveries",
            q.max_deliveries.into(),
            1.0,
            100.0,
        )?;
        // A blocking read must return before the connection's reply
        // timeout, or every idle read would count as Redis unreachable.
        let block_max = crate::queue::REPLY_TIMEOUT.as_millis() as f64 / 2.0;
        check(file, "queue.block_ms", q.block_ms as f64, 10.0, block_max)?;
        check(file, "queue.ack_wait_secs", q.ack_wait_secs, 1.0, 3600.0)?;
        Ok(p)
    }

    /// Reads `file`.
    pub fn load(file: &Path) -> Result<ClusterParams> {
        let text = std::fs::read_to_string(file).map_err(ClusterError::io("read", file))?;
        Self::parse(&text, file)
    }

    /// Milliseconds of idle time after which a unit is reclaimed.
    pub fn reclaim_idle_ms(&self) -> u64 {
        (self.queue.heartbeat_secs * 1000.0 * self.queue.reclaim_heartbeats as f64) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_file_loads_and_ranges_are_checked() {
        let f = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/cluster.toml");
        let text = std::fs::read_to_string(&f).unwrap();
        let p = ClusterParams::parse(&text, &f).unwrap();
        assert!(p.reclaim_idle_ms() >= 100);
        let bad = text.replace("max_deliveries = 5", "max_deliveries = 0");
        let e = ClusterParams::parse(&bad, &f).unwrap_err().to_string();
        assert!(
            e.contains("queue.max_deliveries = 0") && e.contains("1 ..= 100"),
            "{e}"
        );
        // An idle read as long as the reply timeout would time out.
        let long = text.replace("block_ms = 200", "block_ms = 10000");
        let e = ClusterParams::parse(&long, &f).unwrap_err().to_string();
        assert!(
            e.contains("queue.block_ms = 10000") && e.contains("10 ..= 5000"),
            "{e}"
        );
        let unknown = text.replace("block_ms", "blok_ms");
        assert!(ClusterParams::parse(&unknown, &f).is_err());
    }
}
