//! Issue 14, Redis Streams pull mode, with real processes: a real
//! redis-server (started and stopped by pid here), the real `capfarm sweep
//! --queue` coordinator, and `capfarm worker --queue` machines, two of them
//! in network namespaces of their own (`ip netns`, a veth pair each, 127.x
//! addresses with route_localnet), which reach Redis only over their link.
//! One is SIGKILLed mid-unit, the other cut off (`ip link set … down`)
//! mid-unit; a third worker reclaims their units. The file must equal a
//! local sweep bit for bit, and the dead-letter stream stay empty.

mod common;

use common::*;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{CLUSTER_GRID as GRID, CLUSTER_SETS};

fn sh(script: &str) -> std::process::Output {
    Command::new("bash")
        .args(["-c", script])
        .output()
        .expect("bash runs")
}

fn sh_ok(script: &str) {
    let o = sh(script);
    assert!(
        o.status.success(),
        "`{script}` failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A network namespace `cfq<i>-<pid>` joined to this one by a veth pair:
/// host side `127.0.<10+i>.1`, namespace side `127.0.<10+i>.2`. Removed (by
/// name) when dropped.
struct Netns {
    name: String,
    host_if: String,
    host_ip: String,
}

impl Netns {
    fn new(i: u32) -> Netns {
        let pid = std::process::id() % 100_000;
        let name = format!("cfq{i}-{pid}");
        let (host_if, ns_if) = (format!("cfq{i}h{pid}"), format!("cfq{i}n{pid}"));
        let net = format!("127.0.{}", 10 + i);
        let n = Netns {
            name: name.clone(),
            host_if: host_if.clone(),
            host_ip: format!("{net}.1"),
        };
        n.remove();
        sh_ok(&format!(
            "set -e; ip netns add {name}; ip link add {host_if} type veth peer name {ns_if}; \
             ip link set {ns_if} netns {name}; \
             sysctl -qw net.ipv4.conf.{host_if}.route_localnet=1; \
             ip addr add {net}.1/30 dev {host_if}; ip link set {host_if} up; \
             ip netns exec {name} sysctl -qw net.ipv4.conf.all.route_localnet=1; \
             ip netns exec {name} sysctl -qw net.ipv4.conf.{ns_if}.route_localnet=1; \
             ip netns exec {name} ip addr add {net}.2/30 dev {ns_if}; \
             ip netns exec {name} ip link set {ns_if} up; ip netns exec {name} ip link set lo up"
        ));
        n
    }

    fn link(&self, up: bool) {
        sh_ok(&format!(
            "ip link set {} {}",
            self.host_if,
            if up { "up" } else { "down" }
        ));
    }

    fn remove(&self) {
        let _ = sh(&format!(
            "ip link del {} 2>/dev/null; ip netns del {} 2>/dev/null",
            self.host_if, self.name
        ));
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        self.remove();
    }
}

/// A child process killed (SIGKILL, by pid) and reaped when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Proc {
    fn stderr(&mut self) -> String {
        let mut s = String::new();
        if let Some(e) = self.0.stderr.as_mut() {
            let _ = e.read_to_string(&mut s);
        }
        s
    }
}

/// The test's redis-server on `port` of 127.0.0.1 (bound there in every
/// test), for [`redis_cli`] and [`redis_cli_try`].
fn at(port: u16) -> String {
    format!("redis://127.0.0.1:{port}")
}

/// `capfarm:q:<the sweep served>:<k>`.
fn sweep_key(port: u16, k: &str) -> String {
    let sweep = redis_cli(&at(port), &["GET", "capfarm:queue:current"]);
    format!("capfarm:q:{}:{k}", sweep.trim())
}

/// Consumers holding units (XPENDING's summary), as `name count` lines.
fn holders(port: u16) -> String {
    redis_cli(
        &at(port),
        &["XPENDING", &sweep_key(port, "units"), "workers"],
    )
}

/// A throw-away redis-server on `port` bound to `binds` (only loopback
/// addresses of this machine and our namespaces), up and answering.
fn redis_server(port: u16, dir: &Path, binds: &[&str]) -> Proc {
    let p = Proc(
        Command::new("redis-server")
            .args([
                "--port",
                &port.to_string(),
                "--save",
                "",
                "--appendonly",
                "no",
            ])
            .args(["--protected-mode", "no", "--bind"])
            .args(binds)
            .arg("--dir")
            .arg(dir)
            .stdout(Stdio::null())
            .spawn()
            .expect("redis-server runs"),
    );
    wait_for("redis", 10, || {
        redis_cli_try(&at(port), &["PING"]).is_ok_and(|r| r == "PONG")
    });
    p
}

/// A throw-away redis-server on a free port of 127.0.0.1: its port, the
/// server and its URL (database 0).
fn loopback_redis(dir: &Path) -> (u16, Proc, String) {
    let port = free_port();
    let server = redis_server(port, dir, &["127.0.0.1"]);
    (port, server, format!("redis://127.0.0.1:{port}/0"))
}

fn worker(ns: Option<&Netns>, url: &str) -> Proc {
    let mut c = match ns {
        Some(n) => {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", &n.name, env!("CARGO_BIN_EXE_capfarm")]);
            c
        }
        None => Command::new(env!("CARGO_BIN_EXE_capfarm")),
    };
    c.args(["worker", "--queue", url, "--workers", "1"])
        .current_dir(repo())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    Proc(c.spawn().unwrap())
}

fn wait_for(what: &str, secs: u64, mut cond: impl FnMut() -> bool) {
    let t = Instant::now();
    while !cond() {
        assert!(
            t.elapsed() < Duration::from_secs(secs),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The cluster grid with `sets` swept locally into `<scratch>/ref.h5`: the
/// scratch directory, the store (whose stages the queue sweep reuses) and
/// the reference file.
fn local_reference(name: &str, sets: &[&str]) -> (PathBuf, PathBuf, PathBuf) {
    let dir = scratch(name);
    let store = dir.join("policies.zarr");
    let reference = dir.join("ref.h5");
    let o = run(&mut sweep_command(GRID, 2, sets, &reference, &store));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (dir, store, reference)
}

/// [`local_reference`] of the cluster grid with units of a few hundred
/// milliseconds (60,000 episodes), with its sets.
fn long_units_reference(name: &str) -> (Vec<&'static str>, PathBuf, PathBuf, PathBuf) {
    let sets = [CLUSTER_SETS, &["--set", "deploy.episodes=60000"]].concat();
    let (dir, store, reference) = local_reference(name, &sets);
    (sets, dir, store, reference)
}

/// `capfarm sweep GRID --queue URL` of the cluster grid with `sets`,
/// running (standard error piped, for [`Proc::stderr`]).
fn queue_sweep(sets: &[&str], url: &str, out: &Path, store: &Path) -> Proc {
    queue_sweep_of(Path::new(GRID), sets, url, out, store)
}

/// [`queue_sweep`] of the grid file `grid` (its directory's cluster.toml).
fn queue_sweep_of(grid: &Path, sets: &[&str], url: &str, out: &Path, store: &Path) -> Proc {
    Proc(
        capfarm()
            .arg("sweep")
            .arg(grid)
            .args(sets)
            .args(["--queue", url, "--out"])
            .arg(out)
            .arg("--store")
            .arg(store)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    )
}

#[test]
fn queue_workers_killed_and_cut_off_mid_unit_lose_nothing() {
    // Units of a few hundred milliseconds: long enough that both workers
    // are seen holding one (the cluster grid's 6,000 episodes take ~25 ms,
    // and a pool that keeps its workers busy ends the sweep in 0.3 s).
    let (sets, dir, store, reference) = long_units_reference("queue");

    let (a, b) = (Netns::new(1), Netns::new(2));
    let port = free_port();
    let _redis = redis_server(port, &dir, &["127.0.0.1", &a.host_ip, &b.host_ip]);

    let out = dir.join("queue.h5");
    let mut coord = queue_sweep(&sets, &format!("redis://127.0.0.1:{port}/0"), &out, &store);
    let mut wa = worker(Some(&a), &format!("redis://{}:{port}/0", a.host_ip));
    let mut wb = worker(Some(&b), &format!("redis://{}:{port}/0", b.host_ip));
    let (pa, pb) = (wa.0.id(), wb.0.id());
    // Both hold a unit: mid-unit, A is killed and B cut off.
    wait_for("both workers holding units", 60, || {
        let h = holders(port);
        h.contains(&format!("-{pa}\n")) && h.contains(&format!("-{pb}\n"))
    });
    Command::new("kill")
        .args(["-9", &pa.to_string()])
        .status()
        .unwrap();
    b.link(false);
    let mut wc = worker(None, &format!("redis://127.0.0.1:{port}/0"));
    let status = {
        let t = Instant::now();
        loop {
            if let Some(s) = coord.0.try_wait().unwrap() {
                break s;
            }
            assert!(
                t.elapsed() < Duration::from_secs(120),
                "the sweep did not finish"
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    };
    let err = coord.stderr();
    assert!(status.success(), "the queue sweep failed: {err}");
    assert!(err.contains("dead-letter stream: 0 units"), "{err}");
    assert_same_bits(&out, &bits(&reference), "from the local sweep");
    let dead = redis_cli(&at(port), &["XLEN", &sweep_key(port, "dead")]);
    assert_eq!(dead.trim(), "0", "dead-letter stream not empty");
    // C reclaimed the units A and B held.
    wait_for("worker C to exit", 30, || {
        wc.0.try_wait().unwrap().is_some()
    });
    let c_err = wc.stderr();
    assert!(c_err.contains("reclaimed unit"), "{c_err}");
    // B, cut off, is still trying to send; it is killed with its namespace.
    b.link(true);
    let _ = (&mut wa, &mut wb);
}

#[test]
fn a_redis_restarted_without_its_data_mid_sweep_loses_nothing() {
    let (sets, dir, store, reference) = long_units_reference("queue-restart");
    let (port, redis, url) = loopback_redis(&dir);
    let out = dir.join("queue.h5");
    let mut coord = queue_sweep(&sets, &url, &out, &store);
    let mut w = worker(None, &url);
    wait_for_units(&mut coord.0, &out);
    // Killed mid-sweep; a new, empty server on the same port a second
    // later (no persistence: the streams, the plan and the tables are gone).
    drop(redis);
    std::thread::sleep(Duration::from_secs(1));
    let _redis = redis_server(port, &dir, &["127.0.0.1"]);
    let status = exit_of(&mut coord, 120);
    let err = coord.stderr();
    assert!(status.success(), "the queue sweep failed: {err}");
    assert!(err.contains("retrying every 0.5 s"), "{err}");
    assert!(err.contains("published again"), "{err}");
    assert!(err.contains("reachable again"), "{err}");
    assert_same_bits(&out, &bits(&reference), "from the local sweep");
    // The worker went on with the sweep published again and ended with it.
    let ws = exit_of(&mut w, 30);
    let w_err = w.stderr();
    assert!(ws.success(), "{w_err}");
    assert!(w_err.contains("reachable again"), "{w_err}");
}

#[test]
fn a_redis_restored_from_an_older_snapshot_and_still_loading_it_loses_nothing() {
    // Before: the coordinator ended (exit 1) on Redis's `LOADING` reply,
    // and a result sent after the snapshot was lost for good, its unit
    // heartbeated for ever by the worker that sent it: the sweep hung.
    let (sets, dir, store, reference) = long_units_reference("queue-snapshot");
    // The repository's configs, with the worker keeping a sent unit for
    // 2 s instead of 30 without an acknowledgement.
    let configs = dir.join("configs");
    sh_ok(&format!(
        "cp -r {}/configs {}",
        repo().display(),
        configs.display()
    ));
    let toml = configs.join("cluster.toml");
    let text = std::fs::read_to_string(&toml).unwrap();
    assert!(text.contains("ack_wait_secs = 30.0"), "{text}");
    std::fs::write(
        &toml,
        text.replace("ack_wait_secs = 30.0", "ack_wait_secs = 2.0"),
    )
    .unwrap();
    let grid = configs.join("navigation_q.toml");

    let (port, redis, url) = loopback_redis(&dir);
    let out = dir.join("queue.h5");
    let mut coord = queue_sweep_of(&grid, &sets, &url, &out, &store);
    wait_for("the units published", 60, || {
        xlen(port, &sweep_key(port, "units")) == 24
    });
    // The coordinator stopped: it reads (and acknowledges) nothing while
    // the worker runs and sends.
    signal("-STOP", coord.0.id());
    let mut w = worker(None, &url);
    let results = sweep_key(port, "results");
    wait_for("two results sent", 60, || xlen(port, &results) >= 2);
    // A snapshot in which the worker holds a unit whose result it has not
    // sent (delivered: pending; the coordinator acknowledges nothing).
    let pending = || -> usize {
        let summary = redis_cli(
            &at(port),
            &["XPENDING", &sweep_key(port, "units"), "workers"],
        );
        summary
            .lines()
            .next()
            .unwrap_or("0")
            .trim()
            .parse()
            .unwrap_or(0)
    };
    let saved = loop {
        let before = xlen(port, &results);
        redis_cli(&at(port), &["SAVE"]);
        let held = pending();
        let after = xlen(port, &results);
        if before == after && held > after {
            break after;
        }
    };
    wait_for("a result sent after the snapshot", 60, || {
        xlen(port, &results) > saved
    });
    // Killed, and back from the snapshot, loading it slowly (0.5 s a key).
    drop(redis);
    let _redis = Proc(
        Command::new("redis-server")
            .args(["--port", &port.to_string(), "--bind", "127.0.0.1"])
            .args(["--save", "", "--appendonly", "no", "--dir"])
            .arg(&dir)
            .args(["--key-load-delay", "500000"])
            .args(["--loading-process-events-interval-bytes", "1024"])
            .stdout(Stdio::null())
            .spawn()
            .expect("redis-server runs"),
    );
    wait_for("redis loading the snapshot", 10, || {
        redis_cli_try(&at(port), &["PING"]).is_ok_and(|r| r.starts_with("LOADING"))
    });
    signal("-CONT", coord.0.id());
    let status = exit_of(&mut coord, 120);
    let err = coord.stderr();
    assert!(status.success(), "the queue sweep failed: {err}");
    assert!(err.contains("retrying every 0.5 s"), "{err}");
    assert!(err.contains("reachable again"), "{err}");
    assert_same_bits(&out, &bits(&reference), "from the local sweep");
    let ws = exit_of(&mut w, 30);
    let w_err = w.stderr();
    assert!(ws.success(), "{w_err}");
    assert!(
        w_err.contains("is not acknowledged (lost by Redis?): left to be reclaimed"),
        "{w_err}"
    );
    assert!(w_err.contains("reclaimed unit"), "{w_err}");
}

#[test]
fn a_dead_lettered_unit_whose_valid_result_comes_later_is_written() {
    // Before, the result was dropped and the unit reported failed (exit 1).
    let (dir, store, reference) = local_reference("queue-dead-then-valid", CLUSTER_SETS);
    let units = 24;
    let (port, _redis, url) = loopback_redis(&dir);
    let out = dir.join("queue.h5");
    let mut coord = queue_sweep(CLUSTER_SETS, &url, &out, &store);
    wait_for("the units published", 60, || {
        xlen(port, &sweep_key(port, "units")) == units
    });
    // Every result sent while the coordinator is stopped, then kept aside.
    signal("-STOP", coord.0.id());
    let mut w = worker(None, &url);
    let results = sweep_key(port, "results");
    wait_for("every result sent", 60, || xlen(port, &results) == units);
    let saved = "capfarm:test:saved";
    redis_cli(&at(port), &["RENAME", &results, saved]);
    // The first unit on the dead-letter stream, as a worker puts it there
    // after too many deliveries, read by the coordinator (it looks every
    // second) before any result; then the results.
    copy_entries(port, &sweep_key(port, "units"), &sweep_key(port, "dead"), 1);
    signal("-CONT", coord.0.id());
    std::thread::sleep(Duration::from_secs(3));
    copy_entries(port, saved, &results, units);
    let status = exit_of(&mut coord, 60);
    let err = coord.stderr();
    assert!(status.success(), "the queue sweep failed: {err}");
    assert!(err.contains("dead-letter stream: 1 units"), "{err}");
    assert!(
        err.contains("1 units reported failed written from a valid result that came later"),
        "{err}"
    );
    assert_same_bits(&out, &bits(&reference), "from the local sweep");
    assert!(exit_of(&mut w, 30).success(), "{}", w.stderr());
}

#[test]
fn a_worker_whose_coordinator_is_gone_serves_the_next_sweep() {
    let (sets, dir, store, reference) = long_units_reference("queue-next");
    let (_, _redis, url) = loopback_redis(&dir);
    // Sweep A (another grid: one more episode, the same stages) is
    // SIGKILLed once the worker has sent a result.
    let a_sets = [&sets[..], &["--set", "deploy.episodes=60001"]].concat();
    let a_out = dir.join("a.h5");
    let mut a = queue_sweep(&a_sets, &url, &a_out, &store);
    let mut w = worker(None, &url);
    wait_for_units(&mut a.0, &a_out);
    Command::new("kill")
        .args(["-9", &a.0.id().to_string()])
        .status()
        .unwrap();
    let _ = exit_of(&mut a, 10);
    // Sweep B on the same database: the worker serves it (before, it
    // waited for sweep A for ever) and ends with it.
    let b_out = dir.join("b.h5");
    let mut b = queue_sweep(&sets, &url, &b_out, &store);
    let status = exit_of(&mut b, 120);
    let err = b.stderr();
    assert!(status.success(), "sweep B failed: {err}");
    assert_same_bits(&b_out, &bits(&reference), "from the local sweep");
    let ws = exit_of(&mut w, 30);
    let w_err = w.stderr();
    assert!(ws.success(), "{w_err}");
    assert!(
        w_err.contains("(the coordinator of sweep navigation_q-"),
        "{w_err}"
    );
    assert_eq!(w_err.matches("serving sweep").count(), 2, "{w_err}");
}

#[test]
fn a_worker_ends_once_the_database_holds_its_sweep_no_more_for_wait_secs() {
    let (sets, dir, store, _) = long_units_reference("queue-gone");
    let (port, _redis, url) = loopback_redis(&dir);
    let out = dir.join("gone.h5");
    let mut coord = queue_sweep(&sets, &url, &out, &store);
    let mut w = Proc(
        capfarm()
            .args([
                "worker",
                "--queue",
                &url,
                "--workers",
                "1",
                "--wait-secs",
                "2",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    wait_for_units(&mut coord.0, &out);
    // The coordinator is gone and Redis lost the sweep (as a restart
    // without persistence would): nothing will publish it again. Before,
    // the worker retried for ever.
    Command::new("kill")
        .args(["-9", &coord.0.id().to_string()])
        .status()
        .unwrap();
    redis_cli(&at(port), &["FLUSHALL"]);
    let status = exit_of(&mut w, 60);
    let err = w.stderr();
    assert_eq!(status.code(), Some(1), "{err}");
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.contains("for 2 s (no coordinator serves the sweep any more?); this worker ends"),
        "{err}"
    );
    // Out of range: one line.
    let o = run(capfarm().args(["worker", "--queue", &url, "--wait-secs", "0"]));
    assert_one_line_error(&o, "expected a whole number from 1 to 86400");
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_second_coordinator_on_one_database_is_refused_and_a_signal_stops_the_first_resumably() {
    let dir = scratch("queue-lease");
    let store = dir.join("policies.zarr");
    let (port, _redis, url) = loopback_redis(&dir);
    let coordinator = |out: &Path, extra: &[&str]| {
        let mut c = capfarm();
        c.args(["sweep", GRID])
            .args(CLUSTER_SETS)
            .args(extra)
            .args(["--queue", &url, "--out"])
            .arg(out)
            .arg("--store")
            .arg(&store);
        c
    };
    // The first serves the database (no worker: its units wait).
    let first = dir.join("first.h5");
    let a = coordinator(&first, &[])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let a_pid = a.id().to_string();
    wait_for("the first sweep's lease", 60, || {
        redis_cli(&at(port), &["GET", "capfarm:queue:lease"]).contains(&a.id().to_string())
    });
    // A second one (another grid) is refused: before, it took the queue
    // over and the first waited for ever.
    let second = dir.join("second.h5");
    let mut b = coordinator(&second, &["--set", "seed=7"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while b.try_wait().unwrap().is_none() {
        if t.elapsed() > Duration::from_secs(120) {
            let _ = b.kill();
            panic!("the second coordinator was not refused: it serves the database");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let o = b.wait_with_output().unwrap();
    assert_one_line_error(&o, "another coordinator serves this database");
    assert_eq!(o.status.code(), Some(2));
    assert!(!second.exists(), "the refused sweep wrote a results file");
    // Ctrl-C stops the first resumably (exit 130, its lease given back);
    // before: "Interrupted system call", exit 1.
    Command::new("kill")
        .args(["-INT", &a.id().to_string()])
        .status()
        .unwrap();
    let o = a.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    // Given back, also by a signal while it was still publishing (which
    // ends the process at once).
    let lease = redis_cli(&at(port), &["GET", "capfarm:queue:lease"]);
    assert!(
        lease.trim().is_empty(),
        "the lease of {a_pid} is held: {lease}"
    );
    assert!(first.exists(), "the interrupted sweep's file is kept");
}

/// Connections the redis-server holds (the asking redis-cli's included).
fn clients(port: u16) -> usize {
    redis_cli(&at(port), &["CLIENT", "LIST"]).lines().count()
}

fn signal(sig: &str, pid: u32) {
    let ok = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
    assert!(ok.success(), "kill {sig} {pid}");
}

fn exit_of(p: &mut Proc, secs: u64) -> std::process::ExitStatus {
    let t = Instant::now();
    loop {
        if let Some(s) = p.0.try_wait().unwrap() {
            return s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(secs),
            "pid {} did not exit",
            p.0.id()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_signal_stops_a_queue_worker_waiting_or_serving_with_exit_130() {
    let (sets, dir, store, reference) = long_units_reference("queue-worker-signal");
    let (port, _redis, url) = loopback_redis(&dir);

    // Waiting for a sweep: SIGTERM ends it at once, exit 130 and one line
    // (before, it died by the signal, saying nothing).
    let mut idle = worker(None, &url);
    wait_for("the idle worker's connection", 30, || clients(port) >= 2);
    signal("-TERM", idle.0.id());
    let status = exit_of(&mut idle, 30);
    let err = idle.stderr();
    assert_eq!(status.code(), Some(130), "{err}");
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: ")
            && last.contains("stopped by a signal while waiting for a sweep"),
        "{err}"
    );

    // Serving: Ctrl-C, and it finishes and sends the units it runs, then
    // exit 130 (before, exit 0 as if the sweep were done); another worker
    // finishes the sweep, equal to the local one.
    let out = dir.join("queue.h5");
    let mut coord = queue_sweep(&sets, &url, &out, &store);
    let mut a = worker(None, &url);
    let pa = a.0.id();
    wait_for("worker A holding a unit", 60, || {
        holders(port).contains(&format!("-{pa}\n"))
    });
    signal("-INT", pa);
    let status = exit_of(&mut a, 60);
    let err = a.stderr();
    assert_eq!(status.code(), Some(130), "{err}");
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: ") && last.contains("stopped by a signal after"),
        "{err}"
    );
    let mut b = worker(None, &url);
    let status = exit_of(&mut coord, 120);
    let err = coord.stderr();
    assert!(status.success(), "the queue sweep failed: {err}");
    assert_same_bits(&out, &bits(&reference), "from the local sweep");
    assert!(exit_of(&mut b, 30).success(), "{}", b.stderr());
}

fn xlen(port: u16, key: &str) -> usize {
    redis_cli(&at(port), &["XLEN", key])
        .trim()
        .parse()
        .unwrap_or(0)
}

/// Adds the first `count` entries of stream `from` to stream `to`, fields
/// as they are (binary payloads included: copied inside Redis).
fn copy_entries(port: u16, from: &str, to: &str, count: usize) {
    let lua = "local e = redis.call('XRANGE', KEYS[1], '-', '+', 'COUNT', ARGV[1]) \
               for _, x in ipairs(e) do redis.call('XADD', KEYS[2], '*', unpack(x[2])) end \
               return #e";
    let n = redis_cli(&at(port), &["EVAL", lua, "2", from, to, &count.to_string()]);
    assert_eq!(n.trim(), count.to_string(), "copied {n}");
}

/// Adds to stream `to` the first entry of `from` carrying the second
/// entry's payload: a copy of one unit whose values are another's.
fn add_swapped_payload(port: u16, from: &str, to: &str) {
    let lua = "local e = redis.call('XRANGE', KEYS[1], '-', '+', 'COUNT', 2) \
               local f, g = e[1][2], e[2][2] \
               local p for j = 1, #g, 2 do if g[j] == 'payload' then p = g[j + 1] end end \
               for i = 1, #f, 2 do if f[i] == 'payload' then f[i + 1] = p end end \
               redis.call('XADD', KEYS[2], '*', unpack(f)) return 1";
    let n = redis_cli(&at(port), &["EVAL", lua, "2", from, to]);
    assert_eq!(n.trim(), "1", "{n}");
}

#[test]
fn a_late_copy_of_a_unit_an_earlier_run_wrote_is_checked_against_the_file() {
    // Before, a result for a unit an earlier run of the sweep had written
    // was dropped unchecked (only this run's copies were compared).
    let (dir, store, reference) = local_reference("queue-late-copy", CLUSTER_SETS);
    let (units, half) = (24, 12);
    let (port, _redis, url) = loopback_redis(&dir);
    let saved = "capfarm:test:saved";
    // The units stream's first entry: a new one once a run has published
    // (an earlier run's stream may have as many entries).
    let head = || {
        redis_cli(
            &at(port),
            &["XRANGE", &sweep_key(port, "units"), "-", "+", "COUNT", "1"],
        )
    };
    let published = |n: usize, before: &str| {
        wait_for("the units published", 60, || {
            xlen(port, &sweep_key(port, "units")) == n && head() != before
        })
    };

    // Run 1: every unit's result is kept aside (the coordinator stopped
    // while a worker runs them all), then the first half is handed to the
    // coordinator, which writes them and is interrupted.
    let out = dir.join("queue.h5");
    let mut first = queue_sweep(CLUSTER_SETS, &url, &out, &store);
    published(units, "");
    signal("-STOP", first.0.id());
    let mut w = worker(None, &url);
    let results = sweep_key(port, "results");
    wait_for("every result sent", 60, || xlen(port, &results) == units);
    let _ = w.0.kill();
    let _ = w.0.wait();
    redis_cli(&at(port), &["RENAME", &results, saved]);
    copy_entries(port, saved, &results, half);
    signal("-CONT", first.0.id());
    wait_for("the first half written", 60, || xlen(port, &results) == 0);
    signal("-INT", first.0.id());
    let status = exit_of(&mut first, 60);
    assert_eq!(status.code(), Some(130), "{}", first.stderr());
    let before = bits(&out);

    // Run 2: a late copy of an earlier run's unit with another unit's
    // values: refused, exit 1, the file as it was.
    let before_second = head();
    let mut second = queue_sweep(CLUSTER_SETS, &url, &out, &store);
    published(units - half, &before_second);
    add_swapped_payload(port, saved, &sweep_key(port, "results"));
    let status = exit_of(&mut second, 60);
    let err = second.stderr();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains("differs from the one an earlier run wrote"),
        "{err}"
    );
    assert_same_bits(&out, &before, "after the refused copy");
    // The failed coordinator gave its lease back (before, it stayed: for
    // 30 s on another host).
    let lease = redis_cli(&at(port), &["GET", "capfarm:queue:lease"]);
    assert!(
        lease.is_empty(),
        "the failed coordinator's lease is held: {lease}"
    );

    // Run 3: every result of run 1 arrives: the second half is written,
    // the first half's copies are checked equal to the file and dropped.
    let before_third = head();
    let mut third = queue_sweep(CLUSTER_SETS, &url, &out, &store);
    published(units - half, &before_third);
    copy_entries(port, saved, &sweep_key(port, "results"), units);
    let status = exit_of(&mut third, 60);
    let err = third.stderr();
    assert!(status.success(), "{err}");
    assert!(
        err.contains(&format!("{half} duplicate results checked and dropped")),
        "{err}"
    );
    assert_same_bits(&out, &bits(&reference), "from the local sweep");
}
