//! The worker process loop.

use crate::plan::{PlanCacheChoice, UnitRunner, WorkerHeader};
use crate::{stats, wire, UnitError, WorkerError, WorkerSlot};
use capfarm_shm::{FromWorker, TableSubscriber, ToWorker, WorkerLink};
use std::io::Write;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long a worker waits for the coordinator's services to appear.
const ATTACH_TIMEOUT: Duration = Duration::from_secs(60);
/// How often an idle worker checks that the coordinator is alive.
const LIVENESS_EVERY: Duration = Duration::from_millis(100);

/// Runs worker slot `slot.index` of the sweep whose services live under
/// `slot.service`: attaches the shared tables (with `slot.prefault`, reads
/// every page once, so the first units pay no page faults and memory
/// figures show the whole mapping), then runs units until the coordinator
/// says shutdown or is gone. Errors are one line.
pub fn worker_main(slot: &WorkerSlot) -> Result<(), WorkerError> {
    let (service, index) = (slot.service.as_str(), slot.index);
    crate::init_warnings();
    let unit_error = |source| WorkerError::Unit { index, source };
    let tables = TableSubscriber::attach(service, ATTACH_TIMEOUT)?;
    let header = WorkerHeader::decode(tables.header())
        .map_err(|source| WorkerError::Plan { index, source })?;
    let plan = &header.plan;
    // Checks the block's length against the plan (tables, DQN weights).
    plan.split_block(tables.block()).map_err(unit_error)?;
    let cache = if plan.task.uses_plan_cache() {
        connect_cache(
            &header.plan_cache.with_password_from_env(),
            plan.task.name(),
            index,
        )
    } else {
        PlanCacheChoice::Off.connect(plan.task.name())?
    };
    let runner = UnitRunner::new(plan, Arc::new(cache)).map_err(unit_error)?;
    // Building the environment parsed the task (the map's TOML): give that
    // transient memory back, so a worker's private memory stays small.
    crate::release_freed_memory();
    let stats_file = header
        .stats_dir
        .as_deref()
        .filter(|_| plan.task.uses_plan_cache())
        .map(|d| stats::worker_file(d, std::process::id()));
    if slot.prefault {
        prefault(tables.block());
    }
    let coordinator = Liveness::new(tables.publisher_pid());
    let mut link = WorkerLink::open(service, index, ATTACH_TIMEOUT)?;
    link.send(&FromWorker::Ready {
        pid: std::process::id(),
    })?;

    let mut idle = 0u32;
    let mut last_check = Instant::now();
    loop {
        match link.try_recv()? {
            Some(ToWorker::Unit(u)) => {
                idle = 0;
                let result = catch_unwind(AssertUnwindSafe(|| {
                    runner.run_block(tables.block(), u.config as usize, u.seed)
                }))
                .unwrap_or_else(|p| Err(UnitError::Panicked(panic_message(&p))));
                if let Some(f) = &stats_file {
                    // Before the result is sent: once the coordinator has
                    // every result, every worker's file is up to date.
                    stats::write(f, &runner.cache_stats())
                        .map_err(|source| WorkerError::Stats { index, source })?;
                }
                // Compressing the series here, in parallel with the other
                // workers, spares the coordinator's single writer.
                let result = result.and_then(|out| match &header.chunks {
                    None => Ok((out, None)),
                    Some(l) => l
                        .encode(&out.returns, &out.steps, &out.beliefs)
                        .map(|series| (out, Some(series)))
                        .map_err(UnitError::from),
                });
                let msg = match result {
                    Ok((out, series)) => FromWorker::Done {
                        unit: u.unit,
                        payload: wire::encode_result(&out, series.as_ref()),
                    },
                    Err(e) => FromWorker::Failed {
                        unit: u.unit,
                        message: e.to_string(),
                    },
                };
                link.send(&msg)?;
            }
            Some(ToWorker::Shutdown) => return Ok(()),
            None => {
                idle = idle.saturating_add(1);
                if last_check.elapsed() >= LIVENESS_EVERY {
                    last_check = Instant::now();
                    if !coordinator.alive() {
                        return Ok(());
                    }
                }
                idle_wait(idle);
            }
        }
    }
}

/// Short polls first, then sleeps growing from 50 µs to 800 µs.
pub(crate) fn idle_wait(idle: u32) {
    if idle < 8 {
        std::thread::yield_now();
    } else {
        std::thread::sleep(Duration::from_micros(50 << ((idle - 8) / 64).min(4)));
    }
}

/// The worker's plan cache. The coordinator has connected to the same
/// Redis just before; if it is gone now the worker computes plans itself
/// (results do not change) rather than fail the sweep.
fn connect_cache(choice: &PlanCacheChoice, task: &str, index: usize) -> capfarm_planner::PlanCache {
    choice.connect(task).unwrap_or_else(|e| {
        let _ = writeln!(
            std::io::stderr(),
            "warning: worker {index}: {e}; using the in-process cache only (results unchanged)"
        );
        capfarm_planner::PlanCache::in_process(crate::plan::DEFAULT_LOCAL_CAPACITY)
    })
}

fn prefault(block: &[f32]) {
    let mut acc = 0u32;
    for v in block.iter().step_by(1024) {
        acc ^= v.to_bits();
    }
    std::hint::black_box(acc);
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    let what = p
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into());
    format!("the unit panicked: {what}")
}

/// Whether the coordinator still runs: our parent while it spawned us,
/// otherwise its `/proc` entry.
struct Liveness {
    pid: u32,
    is_parent: bool,
}

impl Liveness {
    fn new(pid: u32) -> Self {
        Liveness {
            pid,
            is_parent: std::os::unix::process::parent_id() == pid,
        }
    }
    fn alive(&self) -> bool {
        if self.is_parent {
            std::os::unix::process::parent_id() == self.pid
        } else {
            Path::new(&format!("/proc/{}", self.pid)).exists()
        }
    }
}
