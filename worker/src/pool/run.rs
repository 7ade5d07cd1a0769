//! The pool's run loop: hand out, collect, recover, stop.

use super::{PoolError, PoolEvent, RunSummary, WorkerPool};
use crate::run::idle_wait;
use crate::wire;
use capfarm_shm::{FromWorker, ToWorker, UnitMsg};
use crossbeam_channel::Sender;
use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// A unit that was in flight on this many dying workers is failed.
const MAX_DEATHS_PER_UNIT: u32 = 2;

struct RunState<'a> {
    queue: VecDeque<UnitMsg>,
    deaths: HashMap<u64, u32>,
    events: &'a Sender<PoolEvent>,
    summary: RunSummary,
    last_death: String,
    /// The longest a busy worker took to deliver a result so far.
    slowest: Option<std::time::Duration>,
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
        units: Vec<UnitMsg>,
        events: &Sender<PoolEvent>,
        stop: &AtomicBool,
    ) -> Result<RunSummary, PoolError> {
        let mut st = RunState {
            queue: units.into(),
            deaths: HashMap::new(),
            events,
            summary: RunSummary::default(),
            last_death: String::new(),
            slowest: None,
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
                st.slowest = Some(st.slowest.map_or(took, |t| t.max(took)));
                s.last_progress = Instant::now();
                match outcome {
                    Ok(out) => {
                        st.summary.done += 1;
                        st.emit(PoolEvent::Done(u, Box::new(out)))?;
                    }
                    Err(m) => {
                        st.summary.failed += 1;
                        st.emit(PoolEvent::Failed(u, format!("worker {}: {m}", s.index)))?;
                    }
                }
            }
        }
        Ok(any)
    }

    /// Tops every ready worker up to `max_in_flight`; true if it sent any.
    fn hand_out(&mut self, st: &mut RunState<'_>) -> Result<bool, PoolError> {
        let mut any = false;
        let cap = self
            .opts
            .max_in_flight
            .clamp(1, capfarm_shm::UNIT_BUFFER - 1);
        for s in self
            .slots
            .iter_mut()
            .filter(|s| s.ready && !s.shutting_down)
        {
            while s.in_flight.len() < cap {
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
    /// the death and respawns.
    fn check_deaths(&mut self, st: &mut RunState<'_>) -> Result<(), PoolError> {
        let hang_limit = st.slowest.map(|t| {
            t.saturating_mul(self.opts.hang_factor)
                .max(self.opts.hang_min)
        });
        let mut i = 0;
        while i < self.slots.len() {
            let s = &mut self.slots[i];
            let silent = s.last_progress.elapsed();
            let status = match s.exited() {
                Some(status) => status.to_string(),
                None if !s.in_flight.is_empty() && hang_limit.is_some_and(|l| silent > l) => {
                    let _ = s.child.kill();
                    let _ = s.child.wait();
                    format!(
                        "hung: no result for {:.1} s, the limit is {:.1} s ({} × the slowest unit so far), killed",
                        silent.as_secs_f64(),
                        hang_limit.unwrap_or_default().as_secs_f64(),
                        self.opts.hang_factor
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
            for u in s.in_flight.drain(..).rev() {
                let n = {
                    let n = st.deaths.entry(u.unit).or_insert(0);
                    *n += 1;
                    *n
                };
                if n >= MAX_DEATHS_PER_UNIT {
                    st.summary.failed += 1;
                    st.emit(PoolEvent::Failed(
                        u,
                        format!("unit {} was running on {n} workers that died", u.unit),
                    ))?;
                } else {
                    st.summary.requeued += 1;
                    st.queue.push_front(u);
                }
            }
            let _ = capfarm_shm::cleanup_dead_nodes();
            if self.respawns_left > 0 {
                self.respawns_left -= 1;
                self.spawn(s.index)?;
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
            let busy = self.collect(&mut st)?;
            self.slots.retain_mut(|s| {
                if s.exited().is_some() {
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
