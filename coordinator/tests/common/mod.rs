//! Helpers for the end-to-end tests: they run the real `capfarm` binary.

#![allow(dead_code)]

use capfarm_results::{DatasetBits, ResultsFile};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The `capfarm` binary under test.
pub fn capfarm() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_capfarm"));
    c.current_dir(repo());
    c
}

/// The repository root (grid files are under `configs/`).
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A fresh scratch directory under the target directory.
pub fn scratch(name: &str) -> PathBuf {
    let dir = repo()
        .join("target")
        .join("test-scratch")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small navigation sweep: all 108 configurations, short schedules
/// (a few seconds on two cores).
pub const SMALL: &[&str] = &[
    "--set",
    "trials=4",
    "--set",
    "deploy.episodes=4000",
    "--set",
    "pretrain.episodes=30000",
    "--set",
    "sampling.episodes=3000",
];

/// Runs the command and returns its output.
pub fn run(c: &mut Command) -> Output {
    c.output().expect("capfarm runs")
}

/// Runs the command, which must succeed, and returns its output.
pub fn ok(c: &mut Command) -> Output {
    let o = run(c);
    assert!(
        o.status.success(),
        "capfarm failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Asserts a failed command: exit ≠ 0, one line on stderr naming `needle`,
/// and no panic.
pub fn assert_one_line_error(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "expected a failure, got success; stderr: {err}"
    );
    assert!(!err.contains("panicked"), "panic: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one line expected: {err}"
    );
    assert!(err.contains(needle), "`{needle}` not in: {err}");
}

/// Runs the bash `script` in a private mount namespace (its tmpfs mounts
/// are seen by nothing else), from the repository root.
pub fn in_namespace(script: &str) -> Output {
    Command::new("unshare")
        .args(["-m", "--propagation", "private", "bash", "-c", script])
        .current_dir(repo())
        .output()
        .expect("unshare runs (needs root)")
}

/// Runs the bash `command` with a tmpfs mounted at `mnt` with `options`
/// (e.g. `size=64k`), in a private mount namespace.
pub fn on_tmpfs(mnt: &Path, options: &str, command: &str) -> Output {
    std::fs::create_dir_all(mnt).unwrap();
    in_namespace(&format!(
        "mount -t tmpfs -o {options} tmpfs {} || exit 99; {command}",
        mnt.display()
    ))
}

/// Shell to append to a command run [`on_tmpfs`]: prints `left:` and what
/// is left in `mnt`, and exits with the command's status.
pub fn then_list(mnt: &Path) -> String {
    format!(
        "; rc=$?; echo \"left: $(ls -A {} | tr '\\n' ' ')\"; exit $rc",
        mnt.display()
    )
}

/// Asserts a command refused for a disk too full for its new results file:
/// one line saying so and to run it again (not to resume a file that holds
/// nothing), and nothing left on the disk: its script printed `left:` and
/// the names in the mount after it (none, [`then_list`]).
pub fn assert_nothing_written_for_space(o: &Output, size: &str) {
    assert_one_line_error(o, "no space left");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("run the command again"), "{size}: {err}");
    assert!(!err.contains("capfarm resume"), "{size}: {err}");
    // What the command printed before (a stage's progress), then the list.
    let left = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        left.trim_end().lines().last(),
        Some("left:"),
        "{size}: {err}"
    );
}

/// The pids whose parent is `pid` (from /proc), e.g. a coordinator's workers.
pub fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
            continue;
        };
        let after = &stat[stat.rfind(')').unwrap() + 2..];
        if after.split(' ').nth(1).and_then(|x| x.parse().ok()) == Some(pid) {
            out.push(p);
        }
    }
    out
}

/// The grid of the cluster tests (Slurm and queue): 12 configurations × 2
/// trials = 24 units of about a second each.
pub const CLUSTER_GRID: &str = "configs/navigation_q.toml";
/// Its overrides.
pub const CLUSTER_SETS: &[&str] = &[
    "--set",
    "trials=2",
    "--set",
    "deploy.episodes=6000",
    "--set",
    "pretrain.episodes=3000",
    "--set",
    "sampling.episodes=300",
    "--set",
    "grid.estimators=[\"policy\"]",
    "--set",
    "grid.explorations=[\"rlc\"]",
    "--set",
    "expect_configs=12",
];

/// Short schedules of either task: a sweep of every configuration in
/// seconds on two cores (give the trials beside them).
pub const SHORT_SCHEDULES: [&str; 6] = [
    "--set",
    "deploy.episodes=200",
    "--set",
    "pretrain.episodes=20000",
    "--set",
    "sampling.episodes=2000",
];

/// A small sweep: 2 trials of [`SHORT_SCHEDULES`].
pub const SHORT: [&str; 8] = {
    let mut a = ["--set", "trials=2", "", "", "", "", "", ""];
    let mut i = 0;
    while i < SHORT_SCHEDULES.len() {
        a[2 + i] = SHORT_SCHEDULES[i];
        i += 1;
    }
    a
};

/// Every dataset of every configuration of the results file at `path`, as
/// raw bits (and shapes): equal exactly when the results are.
pub fn bits(path: &Path) -> Vec<DatasetBits> {
    ResultsFile::open(path)
        .and_then(|f| f.all_bits())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Asserts that every dataset of `out` has the bits of `want`, naming the
/// first that differs; `when` says after what.
pub fn assert_same_bits(out: &Path, want: &[DatasetBits], when: &str) {
    let got = bits(out);
    assert_eq!(got.len(), want.len(), "{}: datasets {when}", out.display());
    for (g, w) in got.iter().zip(want) {
        assert!(
            g == w,
            "{}: /configs/{:04}/{} differs {when}",
            out.display(),
            g.config,
            g.name
        );
    }
}

/// `path` with `ext` appended (`r.h5` → `r.h5.journal`).
pub fn sibling(path: &Path, ext: &str) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(ext);
    PathBuf::from(s)
}

/// Waits until the sweep `child` writing `out` has journaled a unit (its
/// workers are running then); fails if it ends first or takes two minutes.
pub fn wait_for_units(child: &mut Child, out: &Path) {
    let journal = sibling(out, ".journal");
    let t = Instant::now();
    // The journal starts as a 24-byte header; units follow it.
    while !std::fs::metadata(&journal).is_ok_and(|m| m.len() > 24) {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the sweep ended before it wrote a unit"
        );
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "no unit was written"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The URL of the shared test Redis (`CAPFARM_TEST_REDIS_URL`, started by
/// `scripts/redis-test-server.sh`) on database `db`: each test binary has
/// its own.
pub fn test_redis(db: u32) -> String {
    let url = std::env::var("CAPFARM_TEST_REDIS_URL").expect(
        "CAPFARM_TEST_REDIS_URL is not set: `eval \"$(bash scripts/redis-test-server.sh start)\"`",
    );
    let base = match url.rsplit_once('/') {
        Some((head, db)) if db.chars().all(|c| c.is_ascii_digit()) && head.len() > 8 => head,
        _ => url.trim_end_matches('/'),
    };
    format!("{base}/{db}")
}

/// `redis-cli -u url args…`, which must reach the server; its output,
/// trimmed (an error reply is output too: redis-cli exits 0 with it).
pub fn redis_cli(url: &str, args: &[&str]) -> String {
    redis_cli_try(url, args).unwrap_or_else(|e| panic!("redis-cli {args:?}: {e}"))
}

/// [`redis_cli`], or what redis-cli said when it could not reach the
/// server (one still starting, or gone).
pub fn redis_cli_try(url: &str, args: &[&str]) -> Result<String, String> {
    let o = Command::new("redis-cli")
        .args(["-u", url])
        .args(args)
        .output()
        .expect("redis-cli runs");
    if o.status.success() {
        Ok(String::from_utf8_lossy(&o.stdout).trim().to_string())
    } else {
        Err(String::from_utf8_lossy(&o.stderr).trim().to_string())
    }
}

/// A TCP port free on this machine just now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A reference sweep: `sweep(out, store)` into `<dir>/ref.h5`, then again
/// from the stages it cached into `<dir>/again.h5`, which must give the
/// same datasets. Returns the first file, the store and how long the sweep
/// with cached stages took.
pub fn reference_sweep(
    dir: &str,
    sweep: impl Fn(&Path, &Path) -> Command,
) -> (PathBuf, PathBuf, Duration) {
    let dir = scratch(dir);
    let (out, store) = (dir.join("ref.h5"), dir.join("policies.zarr"));
    let o = run(&mut sweep(&out, &store));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let again = dir.join("again.h5");
    let t = Instant::now();
    let o = run(&mut sweep(&again, &store));
    let took = t.elapsed();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        bits(&again) == bits(&out),
        "cached stages give the same datasets as computed ones"
    );
    (out, store, took)
}

/// `capfarm sweep <grid> --workers N --quiet <sets…> --out OUT --store
/// STORE`; the caller adds the rest.
pub fn sweep_command(
    grid: impl AsRef<std::ffi::OsStr>,
    workers: usize,
    sets: &[&str],
    out: &Path,
    store: &Path,
) -> Command {
    let mut c = capfarm();
    c.arg("sweep")
        .arg(grid)
        .args(["--workers", &workers.to_string(), "--quiet"])
        .args(sets)
        .arg("--out")
        .arg(out)
        .arg("--store")
        .arg(store);
    c
}

/// Runs `c` (its output discarded) and SIGKILLs it after `after`; waits
/// (at most 30 s) until it is gone.
pub fn kill_after(mut c: Command, after: Duration) {
    let mut child = c
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(after);
    Command::new("kill")
        .args(["-9", &child.id().to_string()])
        .status()
        .unwrap();
    let t = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(t.elapsed() < Duration::from_secs(30), "timed out");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `capfarm resume OUT` with two workers and the policy store `store`,
/// which must succeed; then every dataset of `out` must have the bits of
/// `want`.
pub fn resume_to(out: &Path, store: &Path, want: &[DatasetBits]) {
    ok(capfarm()
        .arg("resume")
        .arg(out)
        .args(["--workers", "2", "--quiet", "--store"])
        .arg(store));
    assert_same_bits(out, want, "after kill and resume");
}

/// A chunk file of Zarr array `array` (its `c/…` tree: the first file
/// down it).
pub fn a_chunk(array: &Path) -> PathBuf {
    let mut p = array.join("c");
    while p.is_dir() {
        p = std::fs::read_dir(&p)
            .unwrap()
            .flatten()
            .next()
            .unwrap()
            .path();
    }
    p
}
