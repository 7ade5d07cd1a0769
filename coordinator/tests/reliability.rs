//! The failures of the attack campaign in docs/reliability.md, each with the real
//! binary, real worker processes, real Redis and real tmpfs mounts (in a
//! private mount namespace, `unshare -m`, as root): bad parameters, a
//! poisoned Redis, a stopped worker, too many workers, `--fresh`, the
//! Redis password, a symlinked `--out`, a full /dev/shm, a full disk,
//! litter, and random SIGKILLs (`capfarm bench soak`).

mod common;

use capfarm_results::ResultsFile;
use capfarm_shm::SHM_DIR;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const NAV: &str = "configs/navigation_q.toml";
const MANIP: &str = "configs/manipulation_q.toml";

/// A tiny navigation sweep (108 units, about a second).
const TINY: &[&str] = &[
    "--set",
    "trials=1",
    "--set",
    "deploy.episodes=500",
    "--set",
    "pretrain.episodes=3000",
    "--set",
    "sampling.episodes=300",
];

fn sweep(grid: &str, sets: &[&str], out: &Path, store: &Path) -> Command {
    sweep_command(grid, 2, sets, out, store)
}

/// The uninterrupted SMALL navigation sweep and its store.
fn reference() -> &'static (PathBuf, PathBuf) {
    static R: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    R.get_or_init(|| {
        let dir = scratch("rel-reference");
        let (out, store) = (dir.join("ref.h5"), dir.join("policies.zarr"));
        ok(&mut sweep(NAV, SMALL, &out, &store));
        (out, store)
    })
}

fn alive(pid: u32) -> bool {
    // A zombie (exited, not yet reaped) counts as gone.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            let after = &s[s.rfind(')').unwrap() + 2..];
            !after.starts_with('Z')
        })
        .unwrap_or(false)
}

fn signal(pid: u32, sig: &str) {
    Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
}

// ---- item 3 and 7: declared ranges, one line, nothing written ----------

#[test]
fn out_of_range_parameters_are_one_line_and_write_nothing() {
    let dir = scratch("rel-params");
    let out = dir.join("never.h5");
    let store = dir.join("p.zarr");
    let nav: &[(&str, &str)] = &[
        ("deploy.alpha=nan", "deploy.alpha"),
        ("deploy.alpha=1.5", "deploy.alpha"),
        ("deploy.gamma=-0.1", "deploy.gamma"),
        ("pretrain.alpha=0", "pretrain.alpha"),
        ("pretrain.gamma=1.5", "pretrain.gamma"),
        ("pretrain.epsilon_start=2", "pretrain.epsilon_start"),
        ("pretrain.episodes=0", "pretrain.episodes"),
        ("sampling.episodes=0", "sampling.episodes"),
        ("sampling.tau=0", "sampling.tau"),
        ("sampling.laplace=0", "sampling.laplace"),
        ("sampling.laplace=-1", "sampling.laplace"),
        ("deploy.intervals=5000", "deploy.intervals"),
        ("deploy.thresholds=[0.5, 1.5]", "deploy.thresholds[1]"),
        (
            "deploy.kappa_decay={kind=\"exponential\", rate=2.0}",
            "deploy.kappa_decay.rate",
        ),
        ("task.door_open_prob=2", "task.door_open_prob"),
        ("task.human_slow_step_prob=-3", "task.human_slow_step_prob"),
        ("task.max_steps=0", "task.max_steps"),
        ("task.distance_noise_sigma=inf", "task.distance_noise_sigma"),
        ("task.rewards.goal=1e300", "task.rewards.goal"),
        ("task.rewards.step=nan", "task.rewards.step"),
        ("trials=1000000000", "trials"),
        ("prior.11=1e308", "prior"),
    ];
    for (set, needle) in nav {
        let mut c = sweep(NAV, &["--set", "deploy.episodes=4000"], &out, &store);
        c.args(["--set", set]);
        if set.starts_with("prior") {
            c.args(["--set", "prior.10=1e308"]);
        }
        let o = run(&mut c);
        assert_one_line_error(&o, needle);
        assert!(!out.exists(), "--set {set}: a results file was written");
    }
    let manip: &[(&str, &str)] = &[
        ("task.human_improve_prob=1.5", "task.human_improve_prob"),
        ("task.max_steps=0", "task.max_steps"),
        ("task.max_empty_slots=7", "task.max_empty_slots"),
        ("task.rewards.no_change=-inf", "task.rewards.no_change"),
    ];
    for (set, needle) in manip {
        let mut c = sweep(MANIP, &[], &out, &store);
        c.args(["--set", set]);
        assert_one_line_error(&run(&mut c), needle);
        assert!(!out.exists(), "--set {set}: a results file was written");
    }
    // The Scavenger Hunt's rewards too: a non-finite one would also name
    // the same stage-cache entry as any other (JSON writes it `null`).
    for (set, needle) in [
        (
            "task.rewards.located_accept=inf",
            "task.rewards.located_accept",
        ),
        (
            "task.rewards.drive_fast_far=nan",
            "task.rewards.drive_fast_far",
        ),
        (
            "task.rewards.absent_reject=-1e9",
            "task.rewards.absent_reject",
        ),
    ] {
        let mut c = sweep("configs/scavenger_q.toml", &[], &out, &store);
        c.args(["--set", set]);
        assert_one_line_error(&run(&mut c), needle);
        assert!(!out.exists(), "--set {set}: a results file was written");
        let o = run(capfarm().args([
            "trial",
            "configs/scavenger_q.toml",
            "--config",
            "0",
            "--set",
            set,
        ]));
        assert_one_line_error(&o, needle);
    }
    // `capfarm trial` reads grids the same way.
    let o = run(capfarm().args([
        "trial",
        NAV,
        "--config",
        "0",
        "--set",
        "pretrain.epsilon_start=2",
    ]));
    assert_one_line_error(&o, "pretrain.epsilon_start");
}

#[test]
fn a_huge_bootstrap_count_is_refused_not_overflowed() {
    let dir = scratch("rel-bootstrap");
    let out = dir.join("t.h5");
    ok(&mut sweep(NAV, TINY, &out, &dir.join("p.zarr")));
    let o = run(capfarm()
        .arg("report")
        .arg(&out)
        .args(["--bootstrap", "1000000000000000"]));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("0..=1000000"), "{err}");
}

// ---- item 1: a poisoned Redis changes nothing, stages included ---------

#[test]
fn a_poisoned_redis_changes_no_result_and_no_stage() {
    let dir = scratch("rel-poison");
    let url = test_redis(5);
    redis_cli(&url, &["FLUSHDB"]);
    let reference = dir.join("memory.h5");
    ok(&mut sweep(MANIP, &SHORT, &reference, &dir.join("a.zarr")));
    // Fill Redis, then rewrite every value as a well-formed candidate list
    // with no plan in it (decodes; each of its plans is legal: there are
    // none), as the campaign did.
    ok(
        sweep(MANIP, &SHORT, &dir.join("fill.h5"), &dir.join("b.zarr"))
            .args(["--plan-cache", &url]),
    );
    let keys = redis_cli(
        &url,
        &["--scan", "--pattern", "capfarm:plan:v*:manipulation:*"],
    );
    let keys: Vec<&str> = keys.lines().collect();
    assert!(keys.len() > 100, "the sweep stored plans: {}", keys.len());
    let mut cmds = String::new();
    for k in &keys {
        cmds.push_str(&format!("SET {k} \"\\x01\\x00\"\n"));
    }
    let mut cli = Command::new("redis-cli")
        .args(["-u", &url])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    std::io::Write::write_all(cli.stdin.as_mut().unwrap(), cmds.as_bytes()).unwrap();
    drop(cli.stdin.take());
    assert!(cli.wait().unwrap().success());
    assert_eq!(
        Command::new("redis-cli")
            .args(["-u", &url, "GET", keys[0]])
            .output()
            .unwrap()
            .stdout,
        b"\x01\x00\n"
    );
    // A Redis-backed sweep on an empty stage store: stages and units both
    // go through the poisoned values.
    let store = dir.join("c.zarr");
    let poisoned = dir.join("poisoned.h5");
    ok(sweep(MANIP, &SHORT, &poisoned, &store).args(["--plan-cache", &url]));
    assert!(
        bits(&poisoned) == bits(&reference),
        "a poisoned Redis changed results"
    );
    let rejected = match ResultsFile::open(&poisoned)
        .unwrap()
        .root_attribute("plan_cache_rejected")
    {
        Some(capfarm_results::store::AttrValue::U64(v)) => v,
        other => panic!("plan_cache_rejected is {other:?}"),
    };
    assert!(rejected > 0, "the poisoned entries were not counted");
    // The stages it stored are right: a memory sweep on that store, Redis
    // flushed, gives the reference too.
    redis_cli(&url, &["FLUSHDB"]);
    let after = dir.join("after.h5");
    ok(&mut sweep(MANIP, &SHORT, &after, &store));
    assert!(
        bits(&after) == bits(&reference),
        "a poisoned stage entered the store"
    );
}

// ---- item 4: a stopped worker is killed, replaced, its units re-run ----

// Every worker is stopped, not one: under load one worker may still be
// attaching when the other has written units, and a worker stopped before
// it is ready holds no unit (the start timeout handles it) — the sweep
// would then end without a hang to detect. With all of them stopped, the
// ones holding units must be found hung, killed and replaced.
#[test]
fn a_stopped_worker_is_detected_replaced_and_its_units_rerun() {
    // Units ten times longer than SMALL's (the stages are the same, so they
    // come from the reference's store): the sweep lasts long enough that
    // the stopped workers surely hold units, whatever else the machine runs.
    const LONG: &[&str] = &[
        "--set",
        "trials=4",
        "--set",
        "deploy.episodes=40000",
        "--set",
        "pretrain.episodes=30000",
        "--set",
        "sampling.episodes=3000",
    ];
    let (_, store) = reference().clone();
    let dir = scratch("rel-stopped");
    let ref_out = dir.join("ref.h5");
    ok(&mut sweep(NAV, LONG, &ref_out, &store));
    let out = dir.join("s.h5");
    let mut child = sweep(NAV, LONG, &out, &store)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Once units are being written, stop every worker for good.
    wait_for_units(&mut child, &out);
    let victims = children(child.id());
    assert_eq!(victims.len(), 2, "two workers: {victims:?}");
    for &v in &victims {
        signal(v, "-STOP");
    }
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    // The worker that wrote units was ready and is given more: it is hung.
    let hung: Vec<u32> = victims
        .iter()
        .copied()
        .filter(|v| {
            err.lines()
                .any(|l| l.contains(&format!("(pid {v})")) && l.contains("hung"))
        })
        .collect();
    assert!(!hung.is_empty(), "no stopped worker was said hung: {err}");
    for &v in &victims {
        assert!(!alive(v), "the stopped worker {v} was not killed");
    }
    assert!(
        bits(&out) == bits(&ref_out),
        "results differ after a hung worker"
    );
}

// ---- item 5: worker counts are bounded; shutdown leaves no process -----

/// A sweep into `out` with a fresh store `store`, caught while it computes
/// its stages (pre-training of a few seconds, before any pool): its results
/// file exists, and 300 ms have passed since. Its stderr is piped.
fn in_its_stages(out: &Path, store: &Path) -> std::process::Child {
    const SLOW_STAGES: &[&str] = &["--set", "trials=1", "--set", "pretrain.episodes=3000000"];
    let child = sweep(NAV, SLOW_STAGES, out, store)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while !out.exists() {
        assert!(t.elapsed() < Duration::from_secs(60), "no results file");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(300));
    child
}

#[test]
fn a_signal_while_the_stages_are_computed_exits_130_and_removes_the_new_file() {
    // Pre-training of a few seconds in a fresh store: the signal comes
    // while the coordinator computes the stages, before any pool.
    let dir = scratch("rel-signal-stages");
    for sig in ["-TERM", "-INT"] {
        let out = dir.join(format!("s{sig}.h5"));
        let child = in_its_stages(&out, &dir.join(format!("st{sig}.zarr")));
        assert!(children(child.id()).is_empty(), "no worker runs yet");
        signal(child.id(), sig);
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(130), "{sig}: {err}");
        assert_eq!(err.lines().count(), 1, "{sig}: {err}");
        assert!(err.contains("interrupted before any unit ran"), "{err}");
        for f in [
            out.clone(),
            sibling(&out, ".journal"),
            sibling(&out, ".lock"),
        ] {
            assert!(!f.exists(), "{sig}: {} left behind", f.display());
        }
    }
}

#[test]
fn a_sweep_killed_during_its_stages_leaves_a_file_with_its_sources() {
    // SIGKILL (no handler runs) while the stages are computed: the file
    // stays, and already holds the grid's source files, so that it can be
    // resumed from any directory (its provenance is never stored later).
    let dir = scratch("rel-kill-stages");
    let out = dir.join("k.h5");
    let child = in_its_stages(&out, &dir.join("st.zarr"));
    signal(child.id(), "-KILL");
    let _ = child.wait_with_output();
    let f = ResultsFile::open(&out).unwrap();
    let p = f
        .provenance()
        .unwrap()
        .expect("the provenance is in the file");
    assert!(
        p.file("grid")
            .is_some_and(|g| g.text.contains("navigation_q")),
        "{p:?}"
    );
    assert!(p.file("map").is_some(), "the map is stored");
}

#[test]
fn a_file_of_other_code_is_not_continued() {
    let (reference, store) = reference().clone();
    let f = ResultsFile::open(&reference).unwrap();
    let versions = match f.root_attribute("code_versions") {
        Some(capfarm_results::store::AttrValue::Str(v)) => v,
        other => panic!("the code versions are stored: {other:?}"),
    };
    let (stages, unit) = versions.rsplit_once(", ").unwrap();
    assert!(
        stages.starts_with("pretrain v") && unit.starts_with("unit v"),
        "{versions}"
    );
    let dir = scratch("rel-code-versions");
    // The same file as if another capfarm had started it.
    let as_if = |name: &str, versions: &str| {
        let out = dir.join(name);
        std::fs::copy(&reference, &out).unwrap();
        let mut s = capfarm_results::ResultsStore::open(&out, f.header(), false).unwrap();
        s.set_root_attributes(&[(
            "code_versions",
            capfarm_results::store::AttrValue::Str(versions.into()),
        )])
        .unwrap();
        s.finish().unwrap();
        out
    };
    // Other stage code, or other unit code: refused, the file untouched.
    for (name, versions, named) in [
        (
            "stages.h5",
            "pretrain v1, sampling v1".to_string(),
            "pretrain v1",
        ),
        ("unit.h5", format!("{stages}, unit v0"), "unit v0"),
    ] {
        let out = as_if(name, &versions);
        let before = std::fs::read(&out).unwrap();
        let o = run(&mut sweep(NAV, SMALL, &out, &store));
        assert_eq!(
            o.status.code(),
            Some(2),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert_one_line_error(&o, &format!("computed with {named}"));
        assert_eq!(std::fs::read(&out).unwrap(), before, "{name} changed");
        let o = run(capfarm().arg("resume").arg(&out).arg("--store").arg(&store));
        assert_one_line_error(&o, "continuing would mix results of two versions");
    }
    // A file from before the unit code was recorded is continued.
    let out = as_if("before.h5", stages);
    let o = run(capfarm().arg("resume").arg(&out).arg("--store").arg(&store));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn too_many_workers_are_refused_with_a_reason() {
    let dir = scratch("rel-many");
    let out = dir.join("m.h5");
    let mut c = capfarm();
    c.args(["sweep", NAV, "--workers", "1000", "--quiet"])
        .args(TINY)
        .arg("--out")
        .arg(&out);
    assert_one_line_error(&run(&mut c), "--workers 1000: at most");
    assert!(!out.exists());
}

#[test]
fn no_worker_outlives_the_coordinator_even_while_starting() {
    let (_, store) = reference().clone();
    let dir = scratch("rel-orphans");
    let cores = std::thread::available_parallelism().unwrap().get();
    let workers = (4 * cores).to_string();
    for (i, sig) in ["-TERM", "-KILL"].into_iter().enumerate() {
        let out = dir.join(format!("o{i}.h5"));
        let mut c = capfarm();
        c.args(["sweep", NAV, "--quiet", "--workers", &workers])
            .args(SMALL)
            .arg("--out")
            .arg(&out)
            .arg("--store")
            .arg(&store)
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        let mut child = c.spawn().unwrap();
        // Signal as soon as the workers exist (most are still attaching).
        let t = Instant::now();
        let kids = loop {
            let k = children(child.id());
            if !k.is_empty() {
                std::thread::sleep(Duration::from_millis(30));
                break children(child.id());
            }
            assert!(t.elapsed() < Duration::from_secs(60), "no workers appeared");
            std::thread::sleep(Duration::from_millis(2));
        };
        signal(child.id(), sig);
        let t = Instant::now();
        while child.try_wait().unwrap().is_none() {
            // Not a speed goal: before the fix each late worker cost 5 s
            // in turn; this only catches a coordinator that hangs.
            assert!(
                t.elapsed() < Duration::from_secs(30),
                "{sig}: the coordinator hangs"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let t = Instant::now();
        while kids.iter().any(|&k| alive(k)) {
            assert!(
                t.elapsed() < Duration::from_secs(5),
                "{sig}: workers outlived the coordinator: {:?}",
                kids.iter().filter(|&&k| alive(k)).collect::<Vec<_>>()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

// ---- item 2: --fresh never discards this grid's results ---------------

#[test]
fn fresh_on_a_file_of_the_same_grid_is_refused_and_keeps_it() {
    let dir = scratch("rel-fresh");
    let (out, store) = (dir.join("f.h5"), dir.join("p.zarr"));
    ok(&mut sweep(NAV, TINY, &out, &store));
    let before = std::fs::read(&out).unwrap();
    let o = run(sweep(NAV, TINY, &out, &store).arg("--fresh"));
    assert_one_line_error(&o, "already holds this grid's results");
    assert_eq!(std::fs::read(&out).unwrap(), before, "the file changed");
    // --fresh still replaces a file of another grid.
    ok(sweep(NAV, TINY, &out, &store).args(["--fresh", "--set", "seed=7"]));
}

// ---- item 8: the Redis password is never printed nor shared ------------

#[test]
fn the_redis_password_stays_out_of_output_and_shared_memory() {
    let dir = scratch("rel-password");
    let password = "s3cr/et-pw";
    let mut server = capfarm_plan_redis::PrivateRedis::start(&["--requirepass", password]).unwrap();
    let port = server.port();
    // A raw `/` in the password: the URL does not parse; the error must
    // not show the password (redaction used to stop at the first `/`).
    let raw = format!("redis://:{password}@127.0.0.1:{port}/0");
    let o =
        run(sweep(MANIP, &SHORT, &dir.join("x.h5"), &dir.join("p.zarr"))
            .args(["--plan-cache", &raw]));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("s3cr"), "the password leaked: {err}");
    // Percent-encoded it works; SIGKILL the sweep while it runs and read
    // every shared-memory segment it leaves.
    let url = format!("redis://:s3cr%2Fet-pw@127.0.0.1:{port}/0");
    let out = dir.join("p.h5");
    let before: Vec<_> = std::fs::read_dir(SHM_DIR)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    let mut child = sweep(MANIP, &SHORT, &out, &dir.join("p.zarr"))
        .args(["--plan-cache", &url])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_units(&mut child, &out);
    signal(child.id(), "-KILL");
    let o = child.wait_with_output().unwrap();
    let mut leaked = Vec::new();
    for e in std::fs::read_dir(SHM_DIR).unwrap().flatten() {
        if before.contains(&e.path()) {
            continue;
        }
        if let Ok(bytes) = std::fs::read(e.path()) {
            if bytes.windows(4).any(|w| w == b"s3cr") {
                leaked.push(e.path());
            }
        }
    }
    assert!(
        leaked.is_empty(),
        "the password is in shared memory: {leaked:?}"
    );
    assert!(!String::from_utf8_lossy(&o.stderr).contains("s3cr"));
    // Resumed to the end (not quiet), the output shows no password either.
    let o = ok(capfarm()
        .args(["sweep", MANIP, "--workers", "2", "--plan-cache", &url])
        .args(SHORT)
        .arg("--out")
        .arg(&out)
        .arg("--store")
        .arg(dir.join("p.zarr")));
    server.kill();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("redis://:***@"), "{err}");
    assert!(!err.contains("s3cr") && !err.contains("et-pw"), "{err}");
    match ResultsFile::open(&out)
        .unwrap()
        .root_attribute("plan_cache")
    {
        Some(capfarm_results::store::AttrValue::Str(s)) => assert!(!s.contains("s3cr"), "{s}"),
        other => panic!("plan_cache attribute {other:?}"),
    }
}

// ---- item 9: a symlinked --out writes and locks the real file ----------

#[test]
fn a_symlinked_out_writes_and_locks_its_target() {
    let (_, store) = reference().clone();
    let dir = scratch("rel-symlink");
    let target = dir.join("real.h5");
    let link = dir.join("link.h5");
    std::os::unix::fs::symlink("real.h5", &link).unwrap();
    ok(&mut sweep(NAV, TINY, &link, &store));
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink(),
        "the link was replaced by a file"
    );
    ResultsFile::open(&target).expect("the target holds the results");
    // Two sweeps into the same file, one through the link: one is refused.
    let target2 = dir.join("real2.h5");
    let link2 = dir.join("link2.h5");
    std::os::unix::fs::symlink(&target2, &link2).unwrap();
    let mut first = sweep(NAV, SMALL, &target2, &store)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while !sibling(&target2, ".lock").exists() {
        assert!(t.elapsed() < Duration::from_secs(60));
        std::thread::sleep(Duration::from_millis(5));
    }
    let o = run(&mut sweep(NAV, SMALL, &link2, &store));
    let still = first.try_wait().unwrap().is_none();
    assert!(first.wait().unwrap().success());
    if still {
        assert_one_line_error(&o, "real2.h5");
    }
    assert!(std::fs::symlink_metadata(&link2)
        .unwrap()
        .file_type()
        .is_symlink());
}

// ---- items 6 and 10: a full /dev/shm and a full disk, in a private mount
// namespace with small tmpfs mounts -----------------------------------------

/// Runs `capfarm sweep` of `NAV` with `sets` into `out` on a tmpfs mounted
/// at `mnt` with `options`, in a private mount namespace; `then` is shell
/// appended to the sweep's command line.
fn sweep_on_tmpfs(
    mnt: &Path,
    options: &str,
    sets: &[&str],
    out: &Path,
    store: &Path,
    then: &str,
) -> std::process::Output {
    on_tmpfs(
        mnt,
        options,
        &format!(
            "{bin} sweep {NAV} --workers 2 --quiet {sets} --out {out} --store {store}{then}",
            bin = env!("CARGO_BIN_EXE_capfarm"),
            sets = sets.join(" "),
            out = out.display(),
            store = store.display()
        ),
    )
}

#[test]
fn a_nearly_full_dev_shm_is_one_line_and_leaves_no_file() {
    let (_, store) = reference().clone();
    let dir = scratch("rel-shm");
    let out = dir.join("shm.h5");
    let script = format!(
        "set -e; mount -t tmpfs -o size=8m tmpfs /dev/shm; head -c 7500000 /dev/zero > /dev/shm/filler; \
         exec {} sweep {NAV} --workers 2 --quiet {} --out {} --store {}",
        env!("CARGO_BIN_EXE_capfarm"),
        TINY.join(" "),
        out.display(),
        store.display()
    );
    let o = in_namespace(&script);
    assert_ne!(o.status.code(), Some(135), "SIGBUS");
    assert_one_line_error(&o, "/dev/shm has");
    for ext in ["", ".journal", ".lock"] {
        assert!(!sibling(&out, ext).exists(), "{ext} left behind");
    }
    // The corrected command (enough space) is not refused as another grid.
    ok(&mut sweep(NAV, TINY, &out, &store));
}

#[test]
fn a_full_disk_says_no_space_and_how_to_resume() {
    let (_, store) = reference().clone();
    let mnt = scratch("rel-disk").join("mnt");
    // 1 MiB: the new file (about 500 KiB) and its first checkpoint fit,
    // the units do not (the journal fills up once units are written); a
    // disk too full for the new file itself is the next test's.
    let o = sweep_on_tmpfs(
        &mnt,
        "size=1m",
        SMALL,
        &mnt.join("full.h5"),
        &store,
        " 2>&1 >/dev/null | tail -1; exit ${PIPESTATUS[0]}",
    );
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "the sweep fitted in 1 MiB: {msg}");
    assert!(msg.contains("no space left"), "{msg}");
    assert!(msg.contains("capfarm resume"), "{msg}");
    assert!(!msg.contains("panicked"), "{msg}");
}

/// A disk too full for a new results file, or for the checkpoint that
/// stamps it with the grid's code versions and sources: one line that says
/// so and to run the command again (there is nothing to resume), and no
/// file left behind, so that a corrected command is not refused as another
/// grid. (Before, the stamp's failure left the new file, its journal and
/// its lock, and both failures advised `capfarm resume`.)
#[test]
fn a_disk_too_full_for_a_new_file_leaves_nothing_behind() {
    let (_, store) = reference().clone();
    let mnt = scratch("rel-newfull").join("mnt");
    // 256 KiB: the new file does not fit; 640 KiB: it does (about 500 KiB
    // for navigation_q's 108 configurations), its copy for the checkpoint
    // does not.
    for size in ["256k", "640k"] {
        let o = sweep_on_tmpfs(
            &mnt,
            &format!("size={size}"),
            TINY,
            &mnt.join("new.h5"),
            &store,
            &then_list(&mnt),
        );
        assert_nothing_written_for_space(&o, size);
    }
}

/// A read-only results directory on a small disk is one line naming the
/// real error, not a full disk (the free space alone used to decide).
#[test]
fn a_read_only_results_directory_is_not_called_full() {
    let (_, store) = reference().clone();
    let mnt = scratch("rel-ro").join("mnt");
    let o = sweep_on_tmpfs(&mnt, "size=1m,ro", TINY, &mnt.join("ro.h5"), &store, "");
    assert_one_line_error(&o, "Read-only file system");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("no space"), "{err}");
}

// ---- item 11: litter of killed runs is cleared ---------------------------

#[test]
fn litter_of_dead_runs_is_removed() {
    let (_, store) = reference().clone();
    let dir = scratch("rel-litter");
    // A pid that no longer runs.
    let mut gone = Command::new("true").spawn().unwrap();
    let dead = gone.id();
    gone.wait().unwrap();
    let tmp = dir.join("tmp");
    std::fs::create_dir_all(tmp.join(format!("capfarm-plan-stats-{dead}-0"))).unwrap();
    let live = tmp.join(format!("capfarm-plan-stats-{}-0", std::process::id()));
    std::fs::create_dir_all(&live).unwrap();
    let store2 = dir.join("s.zarr");
    ok(&mut sweep(NAV, TINY, &dir.join("a.h5"), &store2));
    // Temporary zarr.json files of a dead pid, written two minutes ago;
    // a fresh one of the same pid may be another node's, in flight.
    let two_minutes_ago = std::time::SystemTime::now() - Duration::from_secs(120);
    let tmp_json = |p: &Path, old: bool| {
        std::fs::write(p, b"{").unwrap();
        if old {
            std::fs::File::options()
                .write(true)
                .open(p)
                .unwrap()
                .set_modified(two_minutes_ago)
                .unwrap();
        }
    };
    let stale_json = store2.join(format!(".tmp-zarr.json-{dead}-0-1"));
    tmp_json(&stale_json, true);
    let stale_kind = store2
        .join("pretrain")
        .join(format!(".tmp-zarr.json-{dead}-0-2"));
    tmp_json(&stale_kind, true);
    let in_flight = store2.join(format!(".tmp-zarr.json-{dead}-0-3"));
    tmp_json(&in_flight, false);
    ok(sweep(MANIP, &SHORT, &dir.join("m.h5"), &store2).env("TMPDIR", &tmp));
    assert!(!tmp.join(format!("capfarm-plan-stats-{dead}-0")).exists());
    assert!(live.exists(), "a live process's directory was removed");
    assert!(
        !stale_json.exists() && !stale_kind.exists(),
        "stale temporary zarr.json kept"
    );
    assert!(
        in_flight.exists(),
        "a recent temporary zarr.json was removed"
    );
    let _ = store;
}

// ---- the fault-injection soak, sized for CI -------------------------------

#[test]
fn random_sigkills_of_the_coordinator_then_resume_are_bit_identical() {
    let o = ok(capfarm().args(["bench", "soak", "--kills", "8", "--soak-seed", "12"]));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("8 SIGKILLs") && text.contains("bit-identical"),
        "{text}"
    );
}
