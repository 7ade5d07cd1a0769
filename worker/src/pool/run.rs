//! The pool's run loop: hand out, collect, recover, stop.

use super::{PoolError, PoolEvent, RunSummary, WorkerPool};
use crate::run::idle_wait;
use crate::wire;
use capfarm_shm::{FromWorker, ToWorker, UnitId};
use crossbeam_channel::Sender;
use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// A unit that was running on this many workers that died is failed.
const MAX_DEATHS_PER_UNIT: u32 = 2;
/// A unit whose worker was killed as hung this many times is failed; each
/// retry doubles its limit (a unit may be much longer than those seen).
const MAX_HANGS_PER_UNIT: u32 = 3;

struct RunState<'a> {
    queue: VecDeque<UnitId>,
    /// Deaths (crashes) of workers while each unit was running.
    deaths: HashMap<u64, u32>,
    /// Hang kills of workers while each unit was running.
    hangs: HashMap<u64, u32>,
    events: &'a Sender<PoolEvent>,
    summary: RunSummary,
    last_death: String,
}

impl RunState<'_> {
    fn emit(&self, e: PoolEvent) -> Result<(), PoolError> {
        self.events.send(e).map_err(|_| PoolError::EventsGone)
    }
}

impl WorkerPool {
    /// Runs `units` to completion (or until `stop` is set), sending every
    /// outcome to `events`. Workers stay up afterwards unless stopped.
    /// Errors: every worker died and none may be respawned, an IPC failure,
    /// or the event receiver was dropped.
    pub fn run(
        &mut self,
        units: Vec<UnitId>,
        events: &Sender<PoolEvent>,
        stop: &AtomicBool,
    ) -> Result<RunSummary, PoolError> {
        let mut st = RunState {
            queue: units.into(),
            deaths: HashMap::new(),
            hangs: HashMap::new(),
            events,
            summary: RunSummary::default(),
            last_death: String::new(),
        };
        let mut idle = 0u32;
        loop {
            if stop.load(Ordering::Relaxed) {
                return self.stop(st);
            }
            let mut busy = self.collect(&mut st)?;
            busy |= self.hand_out(&mut st)?;
            self.check_deaths(&mut st)?;
            let in_flight: usize = self.slots.iter().map(|s| s.in_flight.len()).sum();
            if st.queue.is_empty() && in_flight == 0 {
                return Ok(st.summary);
            }
            if self.slots.is_empty() {
                return Err(PoolError::AllDead {
                    last: st.last_death,
                });
            }
            idle = if busy { 0 } else { idle.saturating_add(1) };
            idle_wait(idle);
        }
    }

    /// Reads every waiting message; true if there was any.
    fn collect(&mut self, st: &mut RunState<'_>) -> Result<bool, PoolError> {
        if self.slots.iter().any(|s| !s.ready) {
            self.tables.update_connections()?;
        }
        let mut any = false;
        for s in &mut self.slots {
            any |= drain(s, st, &mut self.slowest)?;
        }
        Ok(any)
    }

    /// Tops every ready worker up to `max_in_flight`, one unit per worker
    /// per round (so that fewer units than `workers × max_in_flight` still
    /// keep every worker busy); true if it sent any.
    fn hand_out(&mut self, st: &mut RunState<'_>) -> Result<bool, PoolError> {
        let mut any = false;
        let cap = self
            .opts
            .max_in_flight
            .clamp(1, capfarm_shm::UNIT_BUFFER - 1);
        for level in 1..=cap {
            for s in self
                .slots
                .iter_mut()
                .filter(|s| s.ready && !s.shutting_down && s.in_flight.len() < level)
            {
                let Some(u) = st.queue.pop_front() else {
                    return Ok(any);
                };
                if s.in_flight.is_empty() {
                    s.last_progress = Instant::now();
                }
                s.link.send(ToWorker::Unit(u))?;
                s.in_flight.push(u);
                any = true;
            }
        }
        Ok(any)
    }

    /// Finds dead (or never-ready) workers, re-queues their units, reports
    /// the death and respawns. A worker runs its units in the order sent,
    /// so the first in flight is the one that was running: only it is
    /// charged with the death; the ones waiting behind it re-run free.
    fn check_deaths(&mut self, st: &mut RunState<'_>) -> Result<(), PoolError> {
        let base = self.slowest.map(|t| {
            t.saturating_mul(self.opts.hang_factor)
                .max(self.opts.hang_min)
        });
        let mut i = 0;
        while i < self.slots.len() {
            let s = &mut self.slots[i];
            let silent = s.last_progress.elapsed();
            // The running unit's limit, doubled for each time it was
            // already killed as hung.
            let running = s.in_flight.first().map(|u| u.unit);
            let hangs = running.map_or(0, |u| st.hangs.get(&u).copied().unwrap_or(0));
            let retry_factor = 1u32 << hangs.min(16);
            let limit = base.map(|b| b.saturating_mul(retry_factor));
            let mut hung = false;
            let status = match s.exited() {
                Some(status) => {
                    // What it sent before it ended still counts (best
                    // effort: the channel of a dead process may be gone).
                    if let Err(e) = drain(s, st, &mut self.slowest) {
                        if matches!(e, PoolError::EventsGone) {
                            return Err(e);
                        }
                    }
                    status.to_string()
                }
                None if !s.in_flight.is_empty() && limit.is_some_and(|l| silent > l) => {
                    let _ = s.child.kill();
                    let _ = s.child.wait();
                    hung = true;
                    format!(
                        "hung: no result for {:.1} s, the limit is {:.1} s ({} × the slowest unit so far{}), killed",
                        silent.as_secs_f64(),
                        limit.unwrap_or_default().as_secs_f64(),
                        self.opts.hang_factor,
                        if hangs > 0 {
                            format!(", × {retry_factor} for this unit's retry")
                        } else {
                            String::new()
                        }
                    )
                }
                None if !s.ready && s.spawned.elapsed() > self.opts.start_timeout => {
                    let _ = s.child.kill();
                    let _ = s.child.wait();
                    "not ready in time, killed".into()
                }
                None => {
                    i += 1;
                    continue;
                }
            };
            let mut s = self.slots.swap_remove(i);
            st.summary.deaths += 1;
            st.last_death = format!("worker {} {status}", s.index);
            let units: Vec<u64> = s.in_flight.iter().map(|u| u.unit).collect();
            st.emit(PoolEvent::WorkerDied {
                index: s.index,
                pid: s.pid(),
                status,
                units,
            })?;
            let mut in_flight = s.in_flight.drain(..);
            let running = in_flight.next();
            // The units queued behind it go back to the front, in order,
            // uncharged; then the running one, charged.
            for u in in_flight.rev() {
                st.summary.requeued += 1;
                st.queue.push_front(u);
            }
            if let Some(u) = running {
                let (map, most, what) = if hung {
                    (&mut st.hangs, MAX_HANGS_PER_UNIT, "killed as hung")
                } else {
                    (
                        &mut st.deaths,
                        MAX_DEATHS_PER_UNIT,
                        "running on workers that died",
                    )
                };
                let n = map.entry(u.unit).or_insert(0);
                *n += 1;
                if *n >= most {
                    st.summary.failed += 1;
                    let message = format!("unit {} was {what} {n} times", u.unit);
                    st.emit(PoolEvent::Failed(u, message))?;
                } else {
                    st.summary.requeued += 1;
                    st.queue.push_front(u);
                }
            }
            let _ = capfarm_shm::cleanup_dead_nodes();
            if self.respawns_left > 0 {
                self.respawns_left -= 1;
                // A replacement that cannot start (its executable gone, a
                // fork refused under the memory pressure that may have
                // killed the worker) leaves the run going on with fewer
                // workers, as without respawns (before, it ended the run).
                if let Err(e) = self.spawn(s.index) {
                    st.last_death =
                        format!("{}; its replacement did not start: {e}", st.last_death);
                }
            }
        }
        Ok(())
    }

    /// Stop: no new units; in-flight units may finish within the grace,
    /// then every worker is shut down and reaped.
    fn stop(&mut self, mut st: RunState<'_>) -> Result<RunSummary, PoolError> {
        st.summary.stopped = true;
        st.summary.not_run += st.queue.len();
        st.queue.clear();
        for s in &mut self.slots {
            s.shutdown();
        }
        let deadline = Instant::now() + self.opts.stop_grace;
        let mut idle = 0;
        while Instant::now() < deadline {
            let mut busy = self.collect(&mut st)?;
            // A worker that ended since: read what it sent before it did.
            let ended: Vec<bool> = self
                .slots
                .iter_mut()
                .map(|s| s.exited().is_some())
                .collect();
            if ended.contains(&true) {
                busy |= self.collect(&mut st)?;
            }
            let mut ended = ended.into_iter();
            self.slots.retain_mut(|s| {
                if ended.next().unwrap_or(false) {
                    st.summary.not_run += s.in_flight.len();
                    false
                } else {
                    true
                }
            });
            if self.slots.is_empty() {
                break;
            }
            idle = if busy { 0 } else { idle + 1 };
            idle_wait(idle);
        }
        for s in &mut self.slots {
            st.summary.not_run += s.in_flight.len();
            s.reap(std::time::Duration::ZERO);
        }
        self.slots.clear();
        Ok(st.summary)
    }
}

/// Reads every waiting message of worker `s`; true if there was any. A
/// unit's time (since the worker's previous result, or since it got work)
/// counts towards `slowest` only when it succeeded: a unit that fails at
/// once says nothing about how long the others take.
fn drain(
    s: &mut super::slot::Slot,
    st: &mut RunState<'_>,
    slowest: &mut Option<Duration>,
) -> Result<bool, PoolError> {
    let mut any = false;
    while let Some(msg) = s.link.try_recv()? {
        any = true;
        let (unit, outcome) = match msg {
            FromWorker::Ready { .. } => {
                s.ready = true;
                continue;
            }
            FromWorker::Done { unit, payload } => (
                unit,
                wire::decode_result(&payload).map_err(|e| e.to_string()),
            ),
            FromWorker::Failed { unit, message } => (unit, Err(message)),
        };
        let Some(pos) = s.in_flight.iter().position(|u| u.unit == unit) else {
            continue;
        };
        let u = s.in_flight.remove(pos);
        let took = s.last_progress.elapsed();
        s.last_progress = Instant::now();
        match outcome {
            Ok(out) => {
                *slowest = Some(slowest.map_or(took, |t| t.max(took)));
                st.summary.done += 1;
                st.emit(PoolEvent::Done(u, Box::new(out)))?;
            }
            Err(m) => {
                st.summary.failed += 1;
                st.emit(PoolEvent::Failed(u, format!("worker {}: {m}", s.index)))?;
            }
        }
    }
    Ok(any)
}
