//! The writer thread of `capfarm sweep`: the results file's single writer.
//! It journals each unit as it arrives (in batches, one fdatasync each)
//! and checkpoints the HDF5 file every `--checkpoint-secs`, once the
//! journal is large, and at the end (docs/results.md).

use super::progress::Progress;
use crate::farm::{self, PoolEvent};
use crate::farm_setup;
use anyhow::{anyhow, Result};
use capfarm_results::store::AttrValue;
use capfarm_results::{EncodedUnit, ResultsStore};
use std::time::{Duration, Instant};

/// A checkpoint also happens once the journal holds this much: the merge
/// (which compresses) then runs while workers compute, instead of all of it
/// after the last unit.
const CHECKPOINT_BYTES: u64 = 48 << 20;

pub(super) struct Written {
    /// Units written.
    pub units: usize,
    /// Their environment steps.
    pub env_steps: u64,
    /// One line per failed unit.
    pub failures: Vec<String>,
}

/// The writer thread: the results file's single writer. Once the events
/// end, the root attributes from `attrs` (if any are sent) go into the
/// final checkpoint.
pub(super) fn write_results(
    mut store: ResultsStore,
    rx: crossbeam_channel::Receiver<PoolEvent>,
    attrs: crossbeam_channel::Receiver<Vec<(&'static str, AttrValue)>>,
    mut progress: Progress,
    checkpoint_every: Duration,
) -> Result<Written> {
    let mut w = Written {
        units: 0,
        env_steps: 0,
        failures: Vec::new(),
    };
    let mut last_checkpoint = Instant::now();
    // Units are journaled in batches: whatever is already waiting in the
    // channel (up to `BATCH` events) goes in with one fdatasync, so the
    // writer keeps up with many small units.
    const BATCH: usize = 512;
    let mut batch = Vec::new();
    loop {
        let mut next = match rx.recv_timeout(Duration::from_millis(500)) {
            Ok(ev) => Some(ev),
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => None,
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
        };
        let mut taken = 0;
        while let Some(ev) = next {
            taken += 1;
            match ev {
                PoolEvent::Done(u, out) => batch.push((u, out)),
                PoolEvent::Failed(u, msg) => {
                    w.failures
                        .push(format!("config {} trial {}: {msg}", u.config, u.trial));
                    progress.unit_failed();
                }
                died @ PoolEvent::WorkerDied { .. } => {
                    progress.note(farm::describe_death(&died).unwrap_or_default());
                }
            }
            next = if taken < BATCH {
                rx.try_recv().ok()
            } else {
                None
            };
        }
        if !batch.is_empty() {
            let mut env_steps = Vec::with_capacity(batch.len());
            let units: Vec<EncodedUnit> = batch
                .drain(..)
                .map(|(u, r)| {
                    env_steps.push(r.output.env_steps);
                    farm_setup::encoded_unit(u.config, u.trial, *r).ok_or_else(|| {
                        anyhow!("a worker sent unit {} without its encoded series", u.unit)
                    })
                })
                .collect::<Result<_>>()?;
            store.write_encoded(&units).map_err(|e| anyhow!("{e}"))?;
            for steps in env_steps {
                w.units += 1;
                w.env_steps += steps;
                progress.unit_done(steps);
            }
        }
        progress.tick();
        if last_checkpoint.elapsed() >= checkpoint_every
            || store.journal_bytes() >= CHECKPOINT_BYTES
        {
            store.checkpoint().map_err(|e| anyhow!("{e}"))?;
            last_checkpoint = Instant::now();
        }
    }
    progress.finish();
    if let Ok(a) = attrs.recv() {
        store.set_root_attributes(&a).map_err(|e| anyhow!("{e}"))?;
    }
    store.finish().map_err(|e| anyhow!("{e}"))?;
    Ok(w)
}
