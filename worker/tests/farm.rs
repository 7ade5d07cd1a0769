//! Real worker processes over real iceoryx2 shared memory: results equal
//! the in-process ones bit for bit, a killed worker's unit is re-run, the
//! stop flag stops cleanly.

mod common;

use capfarm_worker::pool::{PoolError, PoolEvent, RunSummary, WorkerPool};
use common::*;
use crossbeam_channel::{bounded, unbounded};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

fn check_all_equal(events: &[PoolEvent], reference: &[capfarm_method::TrialOutput], n: usize) {
    let mut seen = HashMap::new();
    for e in events {
        if let PoolEvent::Done(u, out) = e {
            assert!(
                seen.insert(u.unit, ()).is_none(),
                "unit {} reported twice",
                u.unit
            );
            assert_eq!(
                bits(&out.output),
                bits(&reference[u.unit as usize]),
                "unit {} differs from the in-process run",
                u.unit
            );
        }
        if let PoolEvent::Failed(u, m) = e {
            panic!("unit {} failed: {m}", u.unit);
        }
    }
    assert_eq!(seen.len(), n, "every unit has a result");
}

/// Runs every unit of `case` on `pool`; every result must equal the
/// in-process one.
fn run_all(case: &Case, pool: &mut WorkerPool) -> RunSummary {
    let (tx, rx) = unbounded();
    let summary = pool
        .run(case.units.clone(), &tx, &AtomicBool::new(false))
        .unwrap();
    let events: Vec<PoolEvent> = rx.try_iter().collect();
    check_all_equal(&events, &case.reference, case.units.len());
    summary
}

#[test]
fn two_workers_match_the_in_process_results_bit_for_bit() {
    let case = Case::new(12, 7, 3);
    let mut pool = case.start(pool_options(2));
    let summary = run_all(&case, &mut pool);
    assert_eq!(
        (summary.done, summary.failed, summary.deaths),
        (case.units.len(), 0, 0)
    );
    // Both workers took part.
    let pids = pool.worker_pids();
    assert_eq!(pids.len(), 2);
    // A second run on the same pool works too.
    let (tx, _rx) = unbounded();
    let again = pool
        .run(case.units[..4].to_vec(), &tx, &AtomicBool::new(false))
        .unwrap();
    assert_eq!(again.done, 4);
    drop(pool);
    for (_, pid) in pids {
        assert!(!process_exists(pid), "worker {pid} was reaped");
    }
}

#[test]
fn a_killed_worker_has_its_unit_rerun_elsewhere() {
    // Many units, so worker 0 is surely busy when the first result is in.
    let case = Case::new(80, 11, 6);
    let (units, reference) = (&case.units, &case.reference);
    let mut opts = pool_options(2);
    opts.respawn = false;
    let mut pool = case.start(opts);
    pool.wait_ready(Duration::from_secs(30)).unwrap();
    let victim = pool.worker_pids()[0].1;
    let (tx, rx) = unbounded();
    // Kill worker 0 once the first result is in: it is mid-unit then.
    let watcher = std::thread::spawn(move || {
        let mut events = Vec::new();
        let mut killed = false;
        for e in rx.iter() {
            if !killed && matches!(e, PoolEvent::Done(..)) {
                std::process::Command::new("kill")
                    .args(["-9", &victim.to_string()])
                    .status()
                    .unwrap();
                killed = true;
            }
            events.push(e);
        }
        events
    });
    let summary = pool
        .run(units.clone(), &tx, &AtomicBool::new(false))
        .unwrap();
    drop(tx);
    let events = watcher.join().unwrap();
    let deaths: Vec<_> = events
        .iter()
        .filter(|e| matches!(e, PoolEvent::WorkerDied { .. }))
        .collect();
    assert_eq!(deaths.len(), 1, "the death is reported: {events:?}");
    match deaths[0] {
        PoolEvent::WorkerDied {
            index,
            pid,
            units,
            status,
        } => {
            assert_eq!((*index, *pid), (0, victim));
            assert!(status.contains("signal"), "{status}");
            assert!(!units.is_empty(), "it died mid-unit");
        }
        _ => unreachable!(),
    }
    check_all_equal(&events, reference, units.len());
    assert_eq!(summary.deaths, 1);
    assert!(summary.requeued >= 1);
    assert_eq!(pool.worker_pids().len(), 1, "went on with fewer workers");
}

#[test]
fn a_killed_worker_is_respawned() {
    let case = Case::new(100, 5, 2);
    let mut pool = case.start(pool_options(2));
    pool.wait_ready(Duration::from_secs(30)).unwrap();
    let victim = pool.worker_pids()[1].1;
    std::process::Command::new("kill")
        .args(["-9", &victim.to_string()])
        .status()
        .unwrap();
    let summary = run_all(&case, &mut pool);
    assert_eq!(summary.deaths, 1);
    let pids = pool.worker_pids();
    assert_eq!(pids.len(), 2, "respawned");
    assert!(pids.iter().all(|&(_, p)| p != victim));
}

#[test]
fn the_stop_flag_stops_cleanly() {
    let case = Case::new(60, 3, 4);
    let (units, reference) = (&case.units, &case.reference);
    let mut pool = case.start(pool_options(2));
    let pids = pool.worker_pids();
    let stop = Arc::new(AtomicBool::new(false));
    // A rendezvous channel: the pool cannot get past its third event before
    // the watcher has set the flag, however late the watcher runs (with an
    // unbounded channel a starved watcher let the run finish every unit
    // first, and `stopped` was false: seen on a loaded machine). After the
    // flag, only the units in flight (≤ 2 per worker) can still finish.
    let (tx, rx) = bounded(0);
    assert!(units.len() > 3 + 2 * 2, "too few units to see a stop");
    let flag = stop.clone();
    let watcher = std::thread::spawn(move || {
        let mut events = Vec::new();
        for e in rx.iter() {
            if events.len() == 2 {
                flag.store(true, Ordering::Relaxed);
            }
            events.push(e);
        }
        events
    });
    let summary = pool.run(units.clone(), &tx, &stop).unwrap();
    drop(tx);
    let events = watcher.join().unwrap();
    assert!(summary.stopped);
    assert!(
        summary.done >= 2 && summary.done < units.len(),
        "{summary:?}"
    );
    assert_eq!(summary.done + summary.not_run, units.len(), "{summary:?}");
    // What finished is right.
    for e in &events {
        if let PoolEvent::Done(u, out) = e {
            assert_eq!(bits(&out.output), bits(&reference[u.unit as usize]));
        }
    }
    // Workers exited and were reaped (no zombies) before run returned.
    for (_, pid) in pids {
        assert!(!process_exists(pid), "worker {pid} is gone");
    }
    assert!(pool.worker_pids().is_empty());
}

#[test]
fn bad_arguments_give_one_line() {
    // A bad value, a missing argument, an unknown one: one line naming
    // it, exit 2 (bad input, as `capfarm`).
    for (args, names) in [
        (&["--service", "s", "--index", "x"][..], "--index"),
        (&["--service", "s"][..], "--index"),
        (&["--index", "0", "--bogus"][..], "--bogus"),
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_capfarm-worker"))
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(names), "{args:?}: {err}");
    }
}

#[test]
fn zero_workers_is_refused() {
    let plan = small_plan(1);
    let block = random_tables(plan.dims, 1);
    let err = WorkerPool::start(pool_options(0), b"{}", &block)
        .err()
        .unwrap();
    assert!(matches!(err, PoolError::NoWorkers), "{err}");
    assert_eq!(err.to_string(), "--workers must be at least 1");
}

/// The pids of the live worker processes serving `prefix` (their command
/// line names the service).
fn workers_of(prefix: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let cmd = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        let state = stat.rsplit(") ").next().unwrap_or("").chars().next();
        if String::from_utf8_lossy(&cmd).contains(prefix) && !matches!(state, Some('Z' | 'T')) {
            pids.push(pid);
        }
    }
    pids
}

#[test]
fn a_hung_worker_charges_only_its_running_unit_and_the_retry_gets_longer() {
    // One worker, two units in flight; each of its first two processes is
    // stopped (SIGSTOP) right after a result, while it runs the next unit
    // with one more queued behind it. The unit waiting behind the first
    // stopped unit is the one running when the second is stopped: were it
    // charged with both hangs it would fail; it is charged with one, its
    // retry gets twice the limit, and every unit ends with its result.
    // Units of tens of milliseconds: the stop lands mid-unit.
    let case = Case::new(10_000, 13, 2);
    let prefix = format!("capfarm-test-hang-{}", std::process::id());
    let mut opts = pool_options(1);
    opts.service_prefix = prefix.clone();
    opts.hang_min = Duration::from_millis(300);
    let mut pool = case.start(opts);
    pool.wait_ready(Duration::from_secs(30)).unwrap();
    let (tx, rx) = unbounded();
    let watcher = std::thread::spawn(move || {
        let mut events = Vec::new();
        let (mut stops, mut armed) = (0, true);
        for e in rx.iter() {
            match &e {
                PoolEvent::Done(..) if armed && stops < 2 => {
                    for pid in workers_of(&prefix) {
                        std::process::Command::new("kill")
                            .args(["-STOP", &pid.to_string()])
                            .status()
                            .unwrap();
                    }
                    stops += 1;
                    armed = false;
                }
                PoolEvent::WorkerDied { .. } => armed = true,
                _ => {}
            }
            events.push(e);
        }
        events
    });
    let summary = pool
        .run(case.units.clone(), &tx, &AtomicBool::new(false))
        .unwrap();
    drop(tx);
    let events = watcher.join().unwrap();
    let hung: Vec<&String> = events
        .iter()
        .filter_map(|e| match e {
            PoolEvent::WorkerDied { status, .. } => Some(status),
            _ => None,
        })
        .collect();
    assert_eq!(hung.len(), 2, "{hung:?}");
    assert!(hung.iter().all(|s| s.contains("hung")), "{hung:?}");
    check_all_equal(&events, &case.reference, case.units.len());
    assert_eq!((summary.failed, summary.deaths), (0, 2), "{summary:?}");
}

#[test]
fn a_replacement_that_cannot_start_leaves_the_run_going_with_fewer() {
    // The workers' executable is a copy, removed once they run: the
    // respawn of a killed worker fails. Before, that ended the run with an
    // error; now it goes on with the other worker.
    let case = Case::new(80, 23, 6);
    let exe = std::env::temp_dir().join(format!("capfarm-worker-copy-{}", std::process::id()));
    std::fs::copy(env!("CARGO_BIN_EXE_capfarm-worker"), &exe).unwrap();
    let mut opts = pool_options(2);
    opts.exe = exe.clone();
    let mut pool = case.start(opts);
    pool.wait_ready(Duration::from_secs(30)).unwrap();
    std::fs::remove_file(&exe).unwrap();
    let victim = pool.worker_pids()[0].1;
    let (tx, rx) = unbounded();
    let watcher = std::thread::spawn(move || {
        let mut events = Vec::new();
        for e in rx.iter() {
            if events.is_empty() {
                std::process::Command::new("kill")
                    .args(["-9", &victim.to_string()])
                    .status()
                    .unwrap();
            }
            events.push(e);
        }
        events
    });
    let summary = pool.run(case.units.clone(), &tx, &AtomicBool::new(false));
    drop(tx);
    let events = watcher.join().unwrap();
    let summary = summary.expect("the run goes on with fewer workers");
    assert_eq!(summary.deaths, 1, "{summary:?}");
    check_all_equal(&events, &case.reference, case.units.len());
    assert_eq!(pool.worker_pids().len(), 1, "no replacement");
}
