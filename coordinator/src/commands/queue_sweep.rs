//! `capfarm sweep GRID --queue redis://host:port/db`: a sweep whose units
//! are pulled by `capfarm worker --queue …` on any machines, over a Redis
//! Streams consumer group (docs/cluster.md). This process runs the stages,
//! publishes the plan, the tables and the units, and is the results file's
//! single writer: it reads the results stream, writes each unit once
//! (later copies are checked equal and dropped) and XACKs a unit only once
//! it is durable in the file. Units delivered too often arrive on the
//! dead-letter stream and are reported as failed.

use super::interrupt::{kept_or_removed, Interrupts};
use super::sweep::RunOptions;
use super::sweep_checks::{self as checks, store_error};
use crate::exit::{BadInput, Interrupted};
use crate::farm_setup::{self, WorkerSide};
use crate::grid::Grid;
use crate::out::errln;
use crate::stage_store::ZarrCache;
use anyhow::{anyhow, bail, Context, Result};
use capfarm_cluster::params::ClusterParams;
use capfarm_cluster::queue::{Queue, LEASE_SECS, REPLY_TIMEOUT};
use capfarm_worker::PlanCacheChoice;
use std::collections::{HashMap, HashSet};
use std::hash::{Hash, Hasher};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Gives the coordinator's lease back when dropped, on a connection of
/// its own (the sweep's may be the one that failed); a lease another
/// coordinator holds stays (`Queue::release_lease` compares).
struct LeaseGuard {
    url: String,
    owner: String,
}

impl Drop for LeaseGuard {
    fn drop(&mut self) {
        if let Ok(mut q) = Queue::connect(&self.url, Duration::from_secs(2)) {
            let _ = q.release_lease(&self.owner);
        }
    }
}

fn digest(b: &[u8]) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    b.hash(&mut h);
    h.finish()
}

/// Runs a queue sweep of `grid` into `out`; `configs` holds cluster.toml;
/// `prov`: the source files, stored in a new (or `--fresh`) file.
pub fn run(
    grid: &Grid,
    out: &Path,
    fresh: bool,
    o: &RunOptions,
    url: &str,
    configs: &Path,
    prov: &capfarm_results::Provenance,
) -> Result<()> {
    let started = Instant::now();
    let params = ClusterParams::load(&configs.join("cluster.toml")).map_err(|e| anyhow!("{e}"))?;
    let out = &checks::real_out(out).map_err(BadInput::wrap)?;
    checks::check_fresh(out, &grid.hash, fresh).map_err(BadInput::wrap)?;
    checks::check_code_versions(out, grid, fresh).map_err(BadInput::wrap)?;
    // The queue carries one plan and one table block; a grid whose extra
    // axes need several (a `pretrain.*`, `task.*` or `deploy.tau` axis)
    // would run every unit on the first one's tables.
    let blocks = crate::stages::block_groups(grid).len();
    if blocks > 1 {
        return Err(BadInput::wrap(anyhow!(
            "--queue: grid `{}` needs {blocks} table blocks (its extra axes change the pre-trained tables or deploy.tau), and a queue sweep serves one; run it with `capfarm sweep` or `capfarm submit --slurm`, or as one queue sweep per value (docs/cluster.md)",
            grid.name
        )));
    }
    // An unreachable Redis is one line before anything is written.
    let mut q = Queue::connect(url, REPLY_TIMEOUT).map_err(|e| anyhow!("{e}"))?;
    // One coordinator per database (docs/cluster.md): another one's live
    // lease is refused before anything is written.
    let sweep_id = format!("{}-{}", grid.name, &grid.hash[..grid.hash.len().min(12)]);
    let owner = format!(
        "{} {} {sweep_id}",
        capfarm_cluster::hostname(),
        std::process::id()
    );
    let busy = |q: &Queue, holder: &str| {
        BadInput::wrap(anyhow!(
            "{}: another coordinator serves this database ({holder}: host, pid, sweep); give this sweep another database (…/1, …/2) or wait for that one to finish (a killed one frees it within {LEASE_SECS} s)",
            q.shown()
        ))
    };
    if let Some(h) = q.lease_holder().map_err(|e| anyhow!("{e}"))? {
        return Err(busy(&q, &h));
    }
    super::ensure_parent(&o.store)?;
    let mut cache = ZarrCache::open(&o.store)?;
    super::ensure_parent(out)?;
    let checks::RunFile {
        mut new_file,
        mut store,
        existed,
    } = checks::open_run(out, grid, fresh, Some(prov))?;
    let pending = store.pending();
    let say = |m: String| {
        if !o.quiet {
            errln!("{m}");
        }
    };
    if pending.is_empty() {
        new_file.disarm();
        store.finish().map_err(|e| store_error(e, out))?;
        say("nothing to do: every unit is done".into());
        return Ok(());
    }
    // Ctrl-C or SIGTERM while the tables are staged and published: exit
    // 130 at once (a new file goes again); then a resumable stop.
    let stop = Arc::new(AtomicBool::new(false));
    let interrupts = Interrupts::install(
        Arc::clone(&stop),
        new_file.files(),
        format!(
            "interrupted before any unit was published; {}",
            kept_or_removed(out, existed)
        ),
    )?;
    let (plan_cache, plans) = farm_setup::plan_cache(grid, &PlanCacheChoice::Memory)?;
    let chunks = store.chunk_layout();
    let (json, block) = plan_and_tables(grid, &mut cache, &plans, &plan_cache, chunks)?;
    // Taken only now: the stages may take longer than a lease lives.
    if let Some(h) = q.take_lease(&owner).map_err(settle)? {
        return Err(busy(&q, &h));
    }
    // Given back however this function ends (done, interrupted, an error:
    // before, an error left it for its 30 s on other hosts).
    let _lease = LeaseGuard {
        url: url.to_string(),
        owner: owner.clone(),
    };
    // A signal before the units are published ends the process at once,
    // without the guard's drop: it gives the lease back too (before, it
    // stayed for its 30 s on other hosts).
    {
        let (url, owner) = (url.to_string(), owner.clone());
        interrupts.on_abort(move || drop(LeaseGuard { url, owner }));
    }
    q.create(&sweep_id, &json, &block, &params.queue)
        .map_err(settle)?;
    drop(block);
    capfarm_worker::release_freed_memory();
    let units: Vec<_> = pending.iter().map(|&(c, t)| grid.unit(c, t)).collect();
    q.publish(&units).map_err(settle)?;
    // Workers may now send results: the file stays, a signal stops the
    // sweep resumably.
    interrupts.units_may_run();
    new_file.disarm();
    let published = started.elapsed().as_secs_f64();
    say(format!(
        "capfarm sweep {} --queue {}: {} units published as sweep {sweep_id} ({published:.1} s); workers: `capfarm worker --queue {}` on any machine → {}",
        grid.name,
        q.shown(),
        units.len(),
        q.shown(),
        out.display()
    ));

    let mut remaining: HashSet<u64> = units.iter().map(|u| u.unit).collect();
    let mut digests: HashMap<u64, u64> = HashMap::new();
    let (mut last, mut dead_last) = ("0".to_string(), "0".to_string());
    let (mut written, mut dups, mut dead) = (0usize, 0usize, 0usize);
    // Units reported failed (a worker's failure, the dead-letter stream)
    // and then written from a valid result that came later.
    let mut recovered = 0usize;
    // The file as an earlier run left it, opened for the first late copy
    // of one of its units and closed at the next checkpoint (which replaces
    // the file: an open handle would keep the old version on disk).
    let mut earlier: Option<capfarm_results::ResultsFile> = None;
    // Failed units (by unit number): their messages.
    let mut failures: std::collections::BTreeMap<u64, String> = Default::default();
    let mut first: Option<f64> = None;
    let mut last_checkpoint = Instant::now();
    let mut last_dead = Instant::now();
    let mut renewed = Instant::now();
    // The lease and the sweep are checked at once (after an outage).
    let mut check_now = false;
    // Results durable in the file, their units not yet acknowledged.
    let mut to_ack = Vec::new();
    // Since when Redis cannot be reached, if it cannot.
    let mut outage: Option<Instant> = None;
    // Redis lost the sweep, and it is not published again yet (a publish
    // cut short by another outage is done again whole).
    let mut lost = false;
    // A signal cuts a Redis call short (its socket has a timeout, so it is
    // not restarted): then a resumable stop at the top of the loop. A
    // Redis that cannot be reached (restarted, a partition) is tried again
    // on a new connection every half second, said once, as the workers do;
    // once it answers, the lease check below finds whether it still holds
    // the sweep. Any other error ends the sweep.
    macro_rules! or_stop {
        ($call:expr) => {
            match $call.map_err(settled) {
                Ok(v) => v,
                Err(_) if stop.load(Ordering::Relaxed) => continue,
                Err(e) if e.is_unreachable() => {
                    if outage.is_none() {
                        errln!(
                            "capfarm sweep: {e}; retrying every 0.5 s on a new connection (the {} units written are kept in {}; Ctrl-C stops resumably)",
                            written,
                            out.display()
                        );
                        outage = Some(Instant::now());
                    }
                    std::thread::sleep(Duration::from_millis(500));
                    let _ = q.reconnect();
                    check_now = true;
                    continue;
                }
                Err(e) => return Err(anyhow!("{e}")),
            }
        };
    }
    while !remaining.is_empty() {
        if stop.load(Ordering::Relaxed) {
            store.finish().map_err(|e| store_error(e, out))?;
            return Err(Interrupted(format!(
                "interrupted; {} finished units are kept in {} (run the same sweep again to go on)",
                written,
                out.display()
            ))
            .into());
        }
        if check_now || renewed.elapsed() >= Duration::from_secs(LEASE_SECS / 6) {
            or_stop!(q.renew_lease(&owner));
            // Redis restarted without its data, or flushed: the sweep is
            // published again (the units not in the file yet).
            lost = lost || !or_stop!(q.serves(&sweep_id));
            if lost {
                let (json, block) = plan_and_tables(grid, &mut cache, &plans, &plan_cache, chunks)?;
                or_stop!(q.create(&sweep_id, &json, &block, &params.queue));
                drop(block);
                let again: Vec<_> = units
                    .iter()
                    .filter(|u| remaining.contains(&u.unit))
                    .copied()
                    .collect();
                or_stop!(q.publish(&again));
                lost = false;
                (last, dead_last) = ("0".to_string(), "0".to_string());
                to_ack.clear();
                errln!(
                    "capfarm sweep: {} holds no sweep {sweep_id} any more (restarted without its data, or flushed): published again, {} units not in {} yet",
                    q.shown(),
                    again.len(),
                    out.display()
                );
            }
            if let Some(since) = outage.take() {
                errln!(
                    "capfarm sweep: {} reachable again after {:.1} s",
                    q.shown(),
                    since.elapsed().as_secs_f64()
                );
            }
            renewed = Instant::now();
            check_now = false;
        }
        let msgs = or_stop!(q.read_results(&last, 512, params.queue.block_ms));
        let mut batch = Vec::new();
        for m in msgs {
            last = m.id.clone();
            let u = m.unit;
            match &m.outcome {
                Err(msg) => {
                    if remaining.remove(&u.unit) {
                        let m = format!("config {} trial {}: {msg}", u.config, u.trial);
                        failures.insert(u.unit, m);
                    }
                }
                Ok(payload) => {
                    let d = digest(payload);
                    let decoded = || {
                        let r = capfarm_worker::wire::decode_result(payload)
                            .map_err(|e| anyhow!("unit {} from {}: {e}", u.unit, m.consumer))?;
                        farm_setup::encoded_unit(u.config, u.trial, r).ok_or_else(|| {
                            anyhow!("unit {} from {} has no encoded series", u.unit, m.consumer)
                        })
                    };
                    if let Some(&prev) = digests.get(&u.unit) {
                        if prev != d {
                            bail!(
                                "unit {} (config {}, trial {}): two results differ ({} sent another); results must not depend on the worker, so this is a bug",
                                u.unit, u.config, u.trial, m.consumer
                            );
                        }
                        dups += 1;
                    } else if store.is_done(u.config as usize, u.trial as usize) {
                        // Written by an earlier run of this sweep (every
                        // copy this run wrote has a digest): a late copy
                        // of it, checked against the file.
                        let file = match &mut earlier {
                            Some(f) => f,
                            None => earlier.insert(
                                capfarm_results::ResultsFile::open(out)
                                    .map_err(|e| store_error(e, out))?,
                            ),
                        };
                        let differs = file
                            .differs_from(&decoded()?)
                            .map_err(|e| store_error(e, out))?;
                        if let Some(dataset) = differs {
                            bail!(
                                "unit {} (config {}, trial {}): the copy {} sent differs from the one an earlier run wrote in {} (`{dataset}`); results must not depend on the worker or the run, so this is a bug (the file is left as it is)",
                                u.unit, u.config, u.trial, m.consumer, out.display()
                            );
                        }
                        dups += 1;
                    } else {
                        // Not in the file yet: a unit to do, or one reported
                        // failed already (a failure or the dead-letter
                        // stream came first), whose failure this valid
                        // result withdraws (before, it was dropped).
                        if failures.remove(&u.unit).is_some() {
                            recovered += 1;
                        }
                        batch.push(decoded()?);
                        digests.insert(u.unit, d);
                        remaining.remove(&u.unit);
                    }
                }
            }
            to_ack.push(m);
        }
        if !batch.is_empty() {
            store
                .write_encoded(&batch)
                .map_err(|e| store_error(e, out))?;
            written += batch.len();
            first.get_or_insert(started.elapsed().as_secs_f64());
        }
        // Only now are the units durable: acknowledge them.
        or_stop!(q.ack(&to_ack));
        to_ack.clear();
        if last_dead.elapsed() >= Duration::from_secs(1) {
            last_dead = Instant::now();
            for (id, u) in or_stop!(q.dead(&dead_last)) {
                dead_last = id;
                dead += 1;
                if remaining.remove(&u.unit) {
                    failures.insert(u.unit, format!(
                        "config {} trial {}: delivered more than {} times (dead-letter stream); each delivery's worker died or was cut off",
                        u.config, u.trial, params.queue.max_deliveries
                    ));
                }
            }
        }
        if last_checkpoint.elapsed() >= Duration::from_secs(o.checkpoint_secs.max(1)) {
            store.checkpoint().map_err(|e| store_error(e, out))?;
            earlier = None;
            last_checkpoint = Instant::now();
        }
    }
    store.finish().map_err(|e| store_error(e, out))?;
    // The workers end once they see the sweep done: said through an
    // outage too (until a signal: the file is whole either way).
    loop {
        match q.finish() {
            Ok(()) => break,
            Err(e) if e.is_unreachable() && !stop.load(Ordering::Relaxed) => {
                std::thread::sleep(Duration::from_millis(500));
                let _ = q.reconnect();
            }
            Err(_) if stop.load(Ordering::Relaxed) => break,
            Err(e) => return Err(anyhow!("{e}")),
        }
    }
    let secs = started.elapsed().as_secs_f64();
    say(format!(
        "{written} units written in {secs:.1} s (first result {:.1} s after start, {:.1} s after publishing); {dups} duplicate results checked and dropped{}; dead-letter stream: {dead} units",
        first.unwrap_or(0.0),
        first.unwrap_or(0.0) - published,
        if recovered > 0 {
            format!(", {recovered} units reported failed written from a valid result that came later")
        } else {
            String::new()
        }
    ));
    for f in failures.values() {
        errln!("failed: {f}");
    }
    if !failures.is_empty() {
        bail!(
            "{} units failed (listed above); the others are in {}",
            failures.len(),
            out.display()
        );
    }
    Ok(())
}

/// How long a failed Redis call waits before its error is looked at: a
/// signal that may have caused it (`EINTR`: the call was cut short) is
/// handled by then (its handler thread sets the stop flag, or while
/// preparing ends the process with 130, a moment after the call returns).
const SETTLE: Duration = Duration::from_millis(100);

/// A Redis error, once a signal that may have caused it is handled
/// ([`SETTLE`]).
fn settled(e: capfarm_cluster::ClusterError) -> capfarm_cluster::ClusterError {
    std::thread::sleep(SETTLE);
    e
}

/// [`settled`], for the calls before any unit is published (an error ends
/// the sweep).
fn settle(e: capfarm_cluster::ClusterError) -> anyhow::Error {
    anyhow!("{}", settled(e))
}

/// The workers' plan (JSON) and the table block of `grid`: its stages run,
/// or read from `cache` (the second time, after Redis lost the sweep,
/// always read).
fn plan_and_tables(
    grid: &Grid,
    cache: &mut ZarrCache,
    plans: &Arc<capfarm_tasks::manipulation::PlanCache>,
    plan_cache: &PlanCacheChoice,
    chunks: capfarm_results::ChunkLayout,
) -> Result<(Vec<u8>, Vec<f32>)> {
    let side = WorkerSide {
        plan_cache: plan_cache.clone(),
        stats_dir: None,
        chunks,
    };
    let specs = grid.configs.iter().map(|c| grid.spec(c)).collect();
    let (staged, wh) = farm_setup::stage(grid, specs, cache, plans, side)?;
    let mut block = vec![0f32; wh.plan.block_len()];
    staged.fill(cache, &mut block)?;
    let json = serde_json::to_vec(&wh).context("encoding the sweep plan")?;
    Ok((json, block))
}
