//! `capfarm worker --queue redis://host:port/db [--workers N]`: an elastic
//! worker machine of Redis Streams pull mode (docs/cluster.md). It fetches
//! the sweep's plan and tables from Redis once, publishes them into this
//! machine's shared memory and runs a small local farm (one worker process
//! per core, as a local sweep); it pulls as many units as it has workers,
//! heartbeats them while they run, reclaims units other workers left idle,
//! and sends every result to the results stream (the coordinator XACKs).

use super::cluster_farm;
use crate::exit::Interrupted;
use crate::farm::{self, PoolEvent, WorkerPool};
use crate::out::errln;
use anyhow::{anyhow, bail, Result};
use capfarm_cluster::queue::{Attached, Delivery, Queue, SweepState, REPLY_TIMEOUT};
use capfarm_worker::WorkerHeader;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// `--wait-secs`: from a second to a day.
pub fn wait_secs(s: &str) -> Result<u32, String> {
    super::submit_options::whole(s, 1, 86_400)
}

fn consumer_name() -> String {
    format!("{}-{}", capfarm_cluster::hostname(), std::process::id())
}

/// Runs `op` until it succeeds, reconnecting after each failure (a
/// partition, a restarted Redis); once `stop` is set (a signal, which may
/// itself cut a call short) it tries once more, then gives up: the
/// worker's units go back to the queue. A Redis that answers but fails the
/// call for `wait` (it holds the sweep no more: restarted without its data,
/// and no coordinator publishes it again) ends the worker; one that cannot
/// be reached is waited for.
fn retry<T>(
    q: &mut Queue,
    stop: &AtomicBool,
    wait: Duration,
    what: &str,
    mut op: impl FnMut(&mut Queue) -> capfarm_cluster::Result<T>,
) -> Result<T> {
    let mut said = false;
    let mut after_stop = 0;
    let mut answered_since: Option<Instant> = None;
    loop {
        match op(q) {
            Ok(v) => {
                if said {
                    errln!("capfarm worker: {} reachable again", q.shown());
                }
                return Ok(v);
            }
            Err(e) => {
                if stop.load(Ordering::Relaxed) {
                    after_stop += 1;
                    if after_stop > 1 {
                        return Err(Stopped.into());
                    }
                    let _ = q.reconnect();
                    continue;
                }
                if e.is_unreachable() {
                    answered_since = None;
                } else if answered_since.get_or_insert_with(Instant::now).elapsed() > wait {
                    bail!(
                        "capfarm worker: {what}: {e}, for {} s (no coordinator serves the sweep any more?); this worker ends",
                        wait.as_secs()
                    );
                }
                if !said {
                    errln!("capfarm worker: {what}: {e}; retrying");
                    said = true;
                }
                std::thread::sleep(Duration::from_millis(500));
                let _ = q.reconnect();
            }
        }
    }
}

/// A unit this machine holds in the units stream: running, or its
/// result sent (when) and not yet acknowledged.
struct Held {
    entry: String,
    unit: u64,
    sent: Option<Instant>,
}

/// Marks `entry`'s result sent (now).
fn sent(held: &Mutex<Vec<Held>>, entry: &str) {
    let mut held = held.lock().expect("heartbeat list");
    if let Some(h) = held.iter_mut().find(|h| h.entry == entry) {
        h.sent = Some(Instant::now());
    }
}

/// A Redis call given up after a signal (the units go back to the queue).
#[derive(Debug, thiserror::Error)]
#[error("stopped by a signal")]
struct Stopped;

/// How serving one sweep ended.
enum Ending {
    /// The sweep is done.
    Done,
    /// The database serves another sweep now (its id).
    Replaced(String),
}

/// Runs a queue worker machine. Ctrl-C or SIGTERM: while it waits for a
/// sweep, exit 130 at once; while it serves, it finishes the units it
/// runs, sends their results and exits 130 (the units it held and had not
/// started are reclaimed by other workers, docs/cluster.md). It ends with
/// the sweep it serves; a sweep another coordinator started on the
/// database meanwhile (this one's coordinator gone) is served next.
pub fn run(url: &str, workers: Option<usize>, wait_secs: u32) -> Result<()> {
    let wait = Duration::from_secs(wait_secs.into());
    let n = super::sweep_checks::workers(workers)?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .map_err(|e| anyhow!("installing the signal handlers: {e}"))?;
    }
    let mut q = Queue::connect(url, REPLY_TIMEOUT).map_err(|e| anyhow!("{e}"))?;
    errln!(
        "capfarm worker: waiting up to {} s for a sweep on {} (`capfarm sweep GRID --queue {}` starts one)",
        wait.as_secs(),
        q.shown(),
        q.shown()
    );
    loop {
        let Some(att) = q.attach(wait, &stop).map_err(|e| anyhow!("{e}"))? else {
            return Err(Interrupted(format!(
                "capfarm worker: stopped by a signal while waiting for a sweep on {}; nothing was run",
                q.shown()
            ))
            .into());
        };
        let sweep = att.sweep.clone();
        match serve(&mut q, att, n, url, wait, &stop)? {
            Ending::Done => return Ok(()),
            Ending::Replaced(next) => errln!(
                "capfarm worker: {} serves sweep {next} now (the coordinator of sweep {sweep} is gone): serving it",
                q.shown()
            ),
        }
    }
}

/// Serves the sweep `att` until it is done or another sweep replaces it.
fn serve(
    q: &mut Queue,
    att: Attached,
    n: usize,
    url: &str,
    wait: Duration,
    stop: &Arc<AtomicBool>,
) -> Result<Ending> {
    let p = att.params.clone();
    let header = WorkerHeader::decode(&att.header).map_err(|e| anyhow!("{}: {e}", q.shown()))?;
    let me = consumer_name();
    errln!(
        "capfarm worker {me}: serving sweep {} from {} with {n} workers",
        att.sweep,
        q.shown()
    );
    capfarm_worker::init_warnings();
    let opts = farm::options(n).map_err(|e| anyhow!(e))?;
    let tables = att.tables;
    let mut pool = WorkerPool::start_with(opts, &att.header, header.plan.block_len(), |block| {
        block.copy_from_slice(&tables);
        Ok(())
    })
    .map_err(|e| anyhow!(e))?;
    drop(tables);

    // The heartbeat thread: its own connection, the entries this machine
    // holds (running, or sent and not yet acknowledged: those for at most
    // `ack_wait_secs`, then they are left to be reclaimed, as a result
    // Redis lost — restored from an older snapshot — would never be).
    // It beats until the worker ends: after a signal the units in flight
    // are still finished and sent.
    let held: Arc<Mutex<Vec<Held>>> = Arc::default();
    let ended = Arc::new(AtomicBool::new(false));
    let hb = {
        let (held, stop, me, url, sweep) = (
            Arc::clone(&held),
            Arc::clone(&ended),
            me.clone(),
            url.to_string(),
            att.sweep.clone(),
        );
        let every = Duration::from_secs_f64(p.heartbeat_secs);
        let ack_wait = Duration::from_secs_f64(p.ack_wait_secs);
        std::thread::spawn(move || {
            let mut q: Option<Queue> = None;
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(every);
                let entries: Vec<String> = {
                    let mut held = held.lock().expect("heartbeat list");
                    held.retain(|h| {
                        let waited = h.sent.is_some_and(|t| t.elapsed() > ack_wait);
                        if waited {
                            errln!(
                                "capfarm worker {me}: the result of unit {} was sent {:.0} s ago and is not acknowledged (lost by Redis?): left to be reclaimed and run again",
                                h.unit,
                                ack_wait.as_secs_f64()
                            );
                        }
                        !waited
                    });
                    held.iter().map(|h| h.entry.clone()).collect()
                };
                if entries.is_empty() {
                    continue;
                }
                if q.is_none() {
                    q = Queue::connect(&url, REPLY_TIMEOUT).ok().map(|mut c| {
                        c.set_prefix(&sweep);
                        c
                    });
                }
                let Some(c) = q.as_mut() else { continue };
                match c.heartbeat(&me, &entries) {
                    Ok(mine) => held
                        .lock()
                        .expect("heartbeat list")
                        .retain(|h| mine.contains(&h.entry) || !entries.contains(&h.entry)),
                    Err(_) => q = None,
                }
            }
        })
    };
    let _ = &hb;
    q.set_prefix(&att.sweep);
    let reclaim_ms = (p.heartbeat_secs * 1000.0 * p.reclaim_heartbeats as f64) as u64;
    let (tx, rx) = crossbeam_channel::unbounded::<PoolEvent>();
    let mut done = 0usize;
    let mut last_done_check = Instant::now();
    let mut run_units = || -> Result<Ending> {
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(Ending::Done);
            }
            // Workers started since the last batch attach while we wait here.
            pool.serve_connections().map_err(|e| anyhow!(e))?;
            if last_done_check.elapsed() > Duration::from_millis(500) {
                last_done_check = Instant::now();
                match retry(q, stop, wait, "checking the sweep", |q| q.state(&att.sweep))? {
                    SweepState::Serving => {}
                    SweepState::Done => return Ok(Ending::Done),
                    SweepState::Replaced(next) => return Ok(Ending::Replaced(next)),
                }
            }
            let mut batch: Vec<Delivery> = Vec::new();
            for d in retry(q, stop, wait, "reclaiming idle units", |q| {
                q.reclaim(&me, reclaim_ms, n)
            })? {
                if d.deliveries > p.max_deliveries as usize {
                    errln!(
                    "capfarm worker {me}: unit {} (config {}, trial {}) was delivered {} times: dead-lettered",
                    d.unit.unit, d.unit.config, d.unit.trial, d.deliveries
                );
                    retry(q, stop, wait, "dead-lettering", |q| q.dead_letter(&d))?;
                } else {
                    errln!(
                        "capfarm worker {me}: reclaimed unit {} (config {}, trial {}), delivery {}",
                        d.unit.unit,
                        d.unit.config,
                        d.unit.trial,
                        d.deliveries
                    );
                    batch.push(d);
                }
            }
            if batch.len() < n {
                let want = n - batch.len();
                batch.extend(retry(q, stop, wait, "reading units", |q| {
                    q.read_new(&me, want, p.block_ms)
                })?);
            }
            if batch.is_empty() {
                continue;
            }
            held.lock()
                .expect("heartbeat list")
                .extend(batch.iter().map(|d| Held {
                    entry: d.entry.clone(),
                    unit: d.unit.unit,
                    sent: None,
                }));
            let by_unit: HashMap<u64, Delivery> =
                batch.iter().map(|d| (d.unit.unit, d.clone())).collect();
            let units = batch.iter().map(|d| d.unit).collect();
            let summary = pool.run(units, &tx, stop).map_err(|e| anyhow!(e))?;
            for ev in rx.try_iter() {
                match &ev {
                    PoolEvent::Done(u, r) => {
                        let d = &by_unit[&u.unit];
                        let payload = cluster_farm::payload(r);
                        retry(q, stop, wait, "sending a result", |q| {
                            q.send_result(&me, d, Ok(&payload))
                        })?;
                        sent(&held, &d.entry);
                        done += 1;
                    }
                    PoolEvent::Failed(u, msg) => {
                        let d = &by_unit[&u.unit];
                        retry(q, stop, wait, "sending a failure", |q| {
                            q.send_result(&me, d, Err(msg))
                        })?;
                        sent(&held, &d.entry);
                    }
                    PoolEvent::WorkerDied { .. } => {
                        errln!("{}", farm::describe_death(&ev).unwrap_or_default());
                    }
                }
            }
            if summary.stopped {
                return Ok(Ending::Done);
            }
        }
    };
    let served = run_units();
    ended.store(true, Ordering::Relaxed);
    drop(pool);
    let signalled = stop.load(Ordering::Relaxed);
    let ending = match served {
        Err(e) if !e.is::<Stopped>() => return Err(e),
        _ if signalled => {
            return Err(Interrupted(format!(
                "capfarm worker {me}: stopped by a signal after {done} units done and sent; the units it held and had not finished go back to the queue (another worker reclaims them)"
            ))
            .into())
        }
        Err(e) => return Err(e),
        Ok(ending) => ending,
    };
    errln!(
        "capfarm worker {me}: {done} units done of sweep {}",
        att.sweep
    );
    Ok(ending)
}
