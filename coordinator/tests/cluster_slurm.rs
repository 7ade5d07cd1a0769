//! Issue 14 on a real 2-node Slurm cluster (slurm-wlm's slurmctld, two
//! slurmd, munged, all started and stopped by scripts/slurm-test-cluster.sh
//! by pid): the real `capfarm` binary submits job arrays whose tasks run
//! real worker processes over iceoryx2; the collected HDF5 file is compared
//! bit for bit with a local `capfarm sweep` of the same grid. The tests
//! share the one cluster, so they take turns (a lock), each on a fresh one.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

use common::{CLUSTER_GRID as GRID, CLUSTER_SETS as SETS};
const UNITS: usize = 24;

fn script() -> PathBuf {
    repo().join("scripts/slurm-test-cluster.sh")
}

/// The test cluster, started fresh; stopped (every daemon and job process,
/// by pid) when dropped.
struct Cluster {
    conf: String,
    _turn: MutexGuard<'static, ()>,
}

impl Cluster {
    fn start() -> Cluster {
        Self::start_with(None)
    }

    /// A cluster whose MaxArraySize is `max_array` (Slurm's 1001 if none).
    fn start_with(max_array: Option<usize>) -> Cluster {
        static TURN: Mutex<()> = Mutex::new(());
        let turn = TURN.lock().unwrap_or_else(|p| p.into_inner());
        let mut start = Command::new("bash");
        start.arg(script()).arg("start");
        if let Some(n) = max_array {
            start.env("CAPFARM_SLURM_MAX_ARRAY", n.to_string());
        }
        let o = start.output().unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success(),
            "the test cluster did not start: {text} {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let conf = text
            .trim()
            .strip_prefix("export SLURM_CONF=")
            .expect("the script prints SLURM_CONF")
            .to_string();
        Cluster { conf, _turn: turn }
    }

    fn script(&self, args: &[&str]) {
        let o = Command::new("bash")
            .arg(script())
            .args(args)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "slurm-test-cluster.sh {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }

    fn capfarm(&self) -> Command {
        let mut c = capfarm();
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn slurm(&self, prog: &str, args: &[&str]) -> String {
        let o = Command::new(prog)
            .args(args)
            .env("SLURM_CONF", &self.conf)
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout).into_owned()
    }

    /// Nothing is left for the next test: every job of the sweep of `out`
    /// cancelled, and Slurm's queue empty.
    fn cancel_all(&self, out: &Path) {
        self.slurm(
            "scancel",
            &jobs(out).iter().map(String::as_str).collect::<Vec<_>>(),
        );
        wait_for("an empty Slurm queue", out, 60, || {
            self.slurm("squeue", &["-h"]).trim().is_empty()
        });
    }

    /// Requeued tasks are held ~2 minutes by Slurm: let them start now.
    fn release(&self, job: &str) {
        self.slurm(
            "scontrol",
            &["update", &format!("jobid={job}"), "starttime=now"],
        );
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new("bash").arg(script()).arg("stop").output();
    }
}

fn ok(o: Output) -> Output {
    assert!(
        o.status.success(),
        "capfarm failed: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// The local sweep of the grid and its store (the stages the cluster runs
/// reuse).
fn reference() -> &'static (PathBuf, PathBuf) {
    static R: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    R.get_or_init(|| local_sweep("slurm-reference", SETS))
}

fn local_sweep(name: &str, sets: &[&str]) -> (PathBuf, PathBuf) {
    let dir = scratch(name);
    let (out, store) = (dir.join("ref.h5"), dir.join("policies.zarr"));
    ok(run(capfarm()
        .args(["sweep", GRID, "--workers", "2", "--quiet"])
        .args(sets)
        .arg("--out")
        .arg(&out)
        .arg("--store")
        .arg(&store)));
    (out, store)
}

fn submit(c: &Cluster, out: &Path, extra: &[&str]) -> Command {
    submit_sets(c, out, SETS, &reference().1, extra)
}

fn submit_sets(c: &Cluster, out: &Path, sets: &[&str], store: &Path, extra: &[&str]) -> Command {
    let mut cmd = c.capfarm();
    cmd.args(["submit", GRID, "--slurm"])
        .args(sets)
        .arg("--out")
        .arg(out)
        .arg("--store")
        .arg(store)
        .args(extra);
    cmd
}

fn sweep_dir(out: &Path) -> PathBuf {
    PathBuf::from(format!("{}.cluster", out.display()))
}

fn count(dir: &Path) -> usize {
    std::fs::read_dir(dir).map(|d| d.count()).unwrap_or(0)
}

/// Results finished so far (collected or not).
fn finished(out: &Path) -> usize {
    let d = sweep_dir(out);
    count(&d.join("done")) + count(&d.join("merged"))
}

/// The job ids recorded in the sweep directory.
fn jobs(out: &Path) -> Vec<String> {
    std::fs::read_to_string(sweep_dir(out).join("jobs.jsonl"))
        .unwrap_or_default()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["job_id"].as_str().unwrap().to_string()
        })
        .collect()
}

/// Every task log, concatenated.
fn logs(out: &Path) -> String {
    log_files(out).into_values().collect::<Vec<_>>().concat()
}

/// Each task log's text, by file name.
fn log_files(out: &Path) -> std::collections::BTreeMap<String, String> {
    std::fs::read_dir(sweep_dir(out).join("logs"))
        .unwrap()
        .flatten()
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read_to_string(e.path()).unwrap_or_default(),
            )
        })
        .collect()
}

/// Waits until `cond` holds (panics after `secs`, with the task logs).
fn wait_for(what: &str, out: &Path, secs: u64, mut cond: impl FnMut() -> bool) {
    let t = Instant::now();
    while !cond() {
        assert!(
            t.elapsed() < Duration::from_secs(secs),
            "timed out waiting for {what}; task logs:\n{}",
            logs(out)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// `capfarm collect` until every unit is in the file, releasing requeued
/// tasks meanwhile; returns the duplicate copies it checked.
fn collect_all(c: &Cluster, out: &Path, units: usize, secs: u64) -> usize {
    let t = Instant::now();
    let mut dups = 0;
    loop {
        let o = ok(run(c.capfarm().arg("collect").arg(out)));
        let text = String::from_utf8_lossy(&o.stdout);
        dups += text
            .split(" units (")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse::<usize>().ok())
            .unwrap_or(0);
        if text.contains(&format!("{units} of {units} units done")) {
            return dups;
        }
        assert!(
            t.elapsed() < Duration::from_secs(secs),
            "not every unit arrived: {text}; task logs:\n{}",
            logs(out)
        );
        for j in jobs(out) {
            c.release(&j);
        }
        std::thread::sleep(Duration::from_secs(1));
    }
}

fn spawn(cmd: &mut Command) -> Child {
    cmd.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn a_small_grid_on_two_slurm_nodes_is_bit_identical_to_a_local_sweep() {
    let (reference, _) = reference();
    let c = Cluster::start();
    let dir = scratch("slurm-basic");
    // --dry-run prints the script and writes nothing.
    let dry = dir.join("dry.h5");
    let o = ok(run(&mut submit(
        &c,
        &dry,
        &[
            "--units-per-task",
            "3",
            "--array-parallelism",
            "3",
            "--dry-run",
        ],
    )));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("#SBATCH --array=0-7%3"), "{text}");
    assert!(text.contains("#SBATCH --requeue"), "{text}");
    assert!(text.contains("worker --slurm-task"), "{text}");
    assert!(
        !dry.exists() && !sweep_dir(&dry).exists(),
        "--dry-run wrote files"
    );

    let out = dir.join("slurm.h5");
    let o = ok(run(&mut submit(
        &c,
        &out,
        &["--units-per-task", "3", "--cpus-per-task", "2", "--wait"],
    )));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("24 units to run in 8 tasks"), "{text}");
    assert!(text.contains("all 24 units done"), "{text}");
    assert_same_bits(&out, &bits(reference), "from the local sweep (collected)");
    let log = logs(&out);
    assert!(
        log.contains("on node node1") && log.contains("on node node2"),
        "both nodes ran tasks: {log}"
    );
    assert!(
        log.contains("2 workers"),
        "one worker per allocated CPU: {log}"
    );
    let s = ok(run(c.capfarm().arg("status").arg(&out)));
    let st = String::from_utf8_lossy(&s.stdout);
    assert!(
        st.contains("24 units: 24 done, 0 finished (not collected), 0 running, 0 missing"),
        "{st}"
    );
    assert!(st.contains(&jobs(&out)[0]), "status names the job: {st}");
    // Nothing is left to submit.
    let o = ok(run(c.capfarm().arg("resume").arg(&out).arg("--slurm")));
    assert!(String::from_utf8_lossy(&o.stdout).contains("nothing to submit"));
    // Submitting it again with another task size: one line, nothing changed.
    let before = std::fs::read(&out).unwrap();
    let o = run(&mut submit(&c, &out, &["--units-per-task", "4"]));
    assert_one_line_error(&o, "with 3 units per task was submitted here before");
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "the refused file changed"
    );
    // Its results file gone, the sweep directory is refused, not resumed
    // into a new file (whose units merged before no task would run again).
    let kept = dir.join("kept.h5");
    std::fs::rename(&out, &kept).unwrap();
    let o = run(&mut submit(&c, &out, &["--units-per-task", "3"]));
    assert_one_line_error(&o, "is gone");
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists(), "a new results file was made");
    assert_eq!(count(&sweep_dir(&out).join("merged")), UNITS);
    assert!(jobs(&out).len() == 1, "a job was submitted");
    for cmd in [&["status"][..], &["collect"], &["resume", "--slurm"]] {
        let o = run(c.capfarm().arg(cmd[0]).arg(&out).args(&cmd[1..]));
        assert_one_line_error(&o, "--rebuild` makes it anew from the directory");
        assert_eq!(o.status.code(), Some(2), "{cmd:?}");
    }
    // `collect --rebuild` makes it anew from the copy the first submit
    // kept and the 24 units of `merged/`: the same bits.
    let o = ok(run(c.capfarm().arg("collect").arg(&out).arg("--rebuild")));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("merged 24 units"), "{text}");
    assert!(text.contains("24 of 24 units done, 0 missing"), "{text}");
    assert_same_bits(&out, &bits(reference), "from the local sweep (rebuilt)");
    // Refused while the file is there (nothing is overwritten).
    let before = std::fs::read(&out).unwrap();
    let o = run(c.capfarm().arg("collect").arg(&out).arg("--rebuild"));
    assert_one_line_error(&o, "move a damaged file away first");
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "--rebuild changed the file"
    );
    // A file put back from an older copy (here: the one from before any
    // unit) gets the units it lacks from `merged/` by a plain collect,
    // which also counts them as finished, not missing, before.
    std::fs::copy(sweep_dir(&out).join("origin.h5"), &out).unwrap();
    let s = ok(run(c.capfarm().arg("status").arg(&out)));
    let st = String::from_utf8_lossy(&s.stdout);
    assert!(
        st.contains("24 units: 0 done, 24 finished (not collected)"),
        "{st}"
    );
    let o = ok(run(c.capfarm().arg("collect").arg(&out)));
    assert!(String::from_utf8_lossy(&o.stdout).contains("merged 24 units"));
    assert_same_bits(&out, &bits(reference), "from the local sweep (older copy)");
    // A damaged file: the line says how to go on.
    std::fs::write(&out, b"not an HDF5 file").unwrap();
    let o = run(c.capfarm().arg("status").arg(&out));
    assert_one_line_error(&o, "if it is damaged, move it away and `capfarm collect");
    assert_eq!(o.status.code(), Some(2));
    // Without the copy (a sweep directory of an older capfarm), one line.
    std::fs::remove_file(&out).unwrap();
    let origin = sweep_dir(&out).join("origin.h5");
    std::fs::rename(&origin, dir.join("origin.h5")).unwrap();
    let o = run(c.capfarm().arg("collect").arg(&out).arg("--rebuild"));
    assert_one_line_error(&o, "cannot be rebuilt");
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists(), "a results file was made");
    let o = run(c.capfarm().arg("status").arg(&out));
    assert_one_line_error(&o, ": remove the directory to submit from the start");
    std::fs::rename(dir.join("origin.h5"), &origin).unwrap();
    std::fs::rename(&kept, &out).unwrap();
    // A file another capfarm build started is neither resumed nor
    // submitted again (exit 2, one line, the file untouched).
    let f = capfarm_results::ResultsFile::open(&out).unwrap();
    let mut s = capfarm_results::ResultsStore::open(&out, f.header(), false).unwrap();
    drop(f);
    s.set_root_attributes(&[(
        "code_versions",
        capfarm_results::store::AttrValue::Str("pretrain v1, sampling v1".into()),
    )])
    .unwrap();
    s.finish().unwrap();
    let before = std::fs::read(&out).unwrap();
    let o = run(c.capfarm().arg("resume").arg(&out).arg("--slurm"));
    assert_one_line_error(&o, "computed with pretrain v1");
    assert_eq!(o.status.code(), Some(2));
    let o = run(&mut submit(&c, &out, &["--units-per-task", "3"]));
    assert_one_line_error(&o, "computed with pretrain v1");
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "the refused file changed"
    );
}

#[test]
fn a_killed_slurmd_requeues_its_tasks_and_every_unit_is_written_once() {
    // Units of a few hundred milliseconds, so that the task frozen below is
    // still mid-way (with 6,000 episodes its 12 units could all be done
    // before the freeze, and no duplicate was made: 4 of 8 full runs).
    let sets = [SETS, &["--set", "deploy.episodes=60000"]].concat();
    let (reference, store) = local_sweep("slurm-node-fail-reference", &sets);
    let c = Cluster::start();
    let dir = scratch("slurm-node-fail");
    let out = dir.join("slurm.h5");
    // Two tasks, one per node (`--exclusive`, passed through to sbatch).
    ok(run(&mut submit_sets(
        &c,
        &out,
        &sets,
        &store,
        &["--units-per-task", "12", "--", "--exclusive"],
    )));
    let on_node1 = || -> Option<u32> {
        let d = std::fs::read_dir(sweep_dir(&out).join("running")).ok()?;
        d.flatten().find_map(|e| {
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(e.path()).ok()?).ok()?;
            v["host"]
                .as_str()?
                .starts_with("node1")
                .then(|| v["pid"].as_u64().unwrap() as u32)
        })
    };
    wait_for("a task running on node1", &out, 60, || on_node1().is_some());
    let task = on_node1().unwrap();
    // The node fails: its slurmd is killed, and its task freezes (as on a
    // node that hangs) until Slurm has requeued it elsewhere.
    c.script(&["kill-node", "1"]);
    let frozen: Vec<u32> = std::iter::once(task).chain(children(task)).collect();
    let signal = |sig: &str| {
        for p in &frozen {
            let _ = Command::new("kill").args([sig, &p.to_string()]).status();
        }
    };
    signal("-STOP");
    wait_for("the requeued task", &out, 120, || {
        for j in jobs(&out) {
            c.release(&j);
        }
        logs(&out).contains("restart 1")
    });
    // The node comes back: its old run finishes too, and writes copies of
    // units the requeued run also wrote.
    signal("-CONT");
    wait_for("the old run to end", &out, 60, || {
        !Path::new(&format!("/proc/{task}")).exists()
    });
    let mut dups = collect_all(&c, &out, UNITS, 180);
    // Every unit is in the file, but the requeued run may still be writing
    // copies of units the old run wrote (CI saw 3 left in `done/`): once
    // Slurm's queue is empty, the last of them are collected (and checked).
    wait_for("an empty Slurm queue", &out, 120, || {
        for j in jobs(&out) {
            c.release(&j);
        }
        c.slurm("squeue", &["-h"]).trim().is_empty()
    });
    dups += collect_all(&c, &out, UNITS, 60);
    assert_same_bits(&out, &bits(&reference), "from the local sweep");
    assert!(dups > 0, "no duplicate copies were made (and checked)");
    // Each unit is in the file once, one copy kept.
    assert_eq!(count(&sweep_dir(&out).join("merged")), UNITS);
    assert_eq!(count(&sweep_dir(&out).join("done")), 0);
}

/// A disk too small for a new results file: `submit` says so in one line,
/// leaves nothing there and submits nothing, as a local sweep does
/// (docs/reliability.md).
#[test]
fn a_disk_too_full_for_a_new_file_makes_submit_leave_nothing() {
    let (_, store) = reference();
    let c = Cluster::start();
    let mnt = scratch("slurm-newfull").join("mnt");
    let sets: Vec<String> = SETS.iter().map(|a| format!("'{a}'")).collect();
    // Every size from one too small for the new file to one that holds
    // the sweep directory too, 4 KiB apart: each step of submit (the new
    // file, the copy that stamps it, `origin.h5`, the manifest, the job
    // script, the job's record after sbatch took it) in turn is the one
    // that finds the disk full. Each either submits, or says so in one
    // line and leaves nothing: no file and no job.
    let (mut refused, mut submitted) = (Vec::new(), Vec::new());
    for kib in std::iter::once(64).chain((128..=192).step_by(4)) {
        let size = format!("{kib}k");
        let o = on_tmpfs(
            &mnt,
            &format!("size={size}"),
            &format!(
                "SLURM_CONF={conf} {bin} submit {GRID} --slurm {sets} --out {out} \
                 --store {store} --units-per-task 3{then}",
                conf = c.conf,
                bin = env!("CARGO_BIN_EXE_capfarm"),
                sets = sets.join(" "),
                out = mnt.join("new.h5").display(),
                store = store.display(),
                then = then_list(&mnt),
            ),
        );
        if o.status.success() {
            // Its tasks find no sweep directory outside the namespace and
            // fail at once, so the job may have left the queue already;
            // Slurm keeps its record for `scontrol` (MinJobAge).
            submitted.push(kib);
            let stdout = String::from_utf8_lossy(&o.stdout);
            let id = stdout
                .split("submitted job ")
                .nth(1)
                .and_then(|s| s.split_whitespace().next())
                .unwrap_or_else(|| panic!("{size}: submitted, but no job id: {stdout}"));
            let record = c.slurm("scontrol", &["show", "job", id]);
            assert!(
                record.contains(&format!("JobId={id} ")),
                "{size}: submitted job {id}, but Slurm has no record of it: {record}"
            );
            c.slurm("scancel", &[id]);
            wait_for("an empty Slurm queue", &mnt, 60, || {
                c.slurm("squeue", &["-h"]).trim().is_empty()
            });
            continue;
        }
        refused.push(kib);
        assert_nothing_written_for_space(&o, &size);
        assert_eq!(
            c.slurm("squeue", &["-h"]).trim(),
            "",
            "{size}: a job was left in Slurm"
        );
    }
    // Measured: refused up to 152 KiB (the file at 64–132, `origin.h5` at
    // 136–140, the manifest, the script, the job's record at 152: the job
    // is cancelled), submitted from 156 KiB.
    assert!(
        refused.contains(&64) && refused.contains(&128),
        "{refused:?}"
    );
    assert_eq!(submitted.last(), Some(&192), "{submitted:?}");
}

#[test]
fn a_restarted_slurmctld_loses_nothing() {
    let (reference, _) = reference();
    let c = Cluster::start();
    let dir = scratch("slurm-ctld");
    let out = dir.join("slurm.h5");
    ok(run(&mut submit(
        &c,
        &out,
        &["--units-per-task", "3", "--array-parallelism", "2"],
    )));
    wait_for("the first results", &out, 60, || finished(&out) > 0);
    assert!(finished(&out) < UNITS, "the array ended before the restart");
    c.script(&["restart-ctld"]);
    collect_all(&c, &out, UNITS, 180);
    assert_same_bits(&out, &bits(reference), "from the local sweep");
    assert_eq!(jobs(&out).len(), 1, "nothing was resubmitted");
}

#[test]
fn a_stopped_cluster_restarted_then_resume_runs_only_the_missing_units() {
    let (reference, _) = reference();
    let dir = scratch("slurm-stop");
    let out = dir.join("slurm.h5");
    {
        let c = Cluster::start();
        ok(run(&mut submit(
            &c,
            &out,
            &["--units-per-task", "3", "--array-parallelism", "2"],
        )));
        wait_for("the first results", &out, 60, || finished(&out) >= 3);
        // Dropping the cluster stops every daemon and kills every task.
    }
    let c = Cluster::start();
    let before = finished(&out);
    assert!(before < UNITS, "the array ended before the stop");
    let before_logs = log_files(&out);
    let mut child = spawn(
        c.capfarm()
            .arg("resume")
            .arg(&out)
            .arg("--slurm")
            .arg("--wait"),
    );
    // The fresh cluster has no state: the resumed tasks start at once.
    let status = child.wait().unwrap();
    let mut text = String::new();
    std::io::Read::read_to_string(child.stdout.as_mut().unwrap(), &mut text).unwrap();
    assert!(
        status.success(),
        "resume failed: {text}; logs:\n{}",
        logs(&out)
    );
    let missing = UNITS - before;
    assert!(text.contains(&format!("{missing} units to run")), "{text}");
    assert!(text.contains("all 24 units done"), "{text}");
    assert_same_bits(&out, &bits(reference), "from the local sweep");
    // The resumed job's tasks ran exactly the missing units (the fresh
    // cluster numbers jobs from 1 again: only the log lines added count).
    let mut ran = 0;
    let added = log_files(&out).into_iter().flat_map(|(name, text)| {
        let old = before_logs.get(&name).map_or(0, |t| t.lines().count());
        text.lines()
            .skip(old)
            .map(str::to_string)
            .collect::<Vec<_>>()
    });
    for line in added {
        if let Some(n) = line
            .split(" units, ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse::<usize>().ok())
        {
            ran += n;
        }
    }
    assert_eq!(
        ran, missing,
        "the resumed tasks ran other units than the missing ones"
    );
}

/// More tasks than the cluster's MaxArraySize (5 here: 8 tasks) run as
/// several array jobs on a real Slurm, the second offset by the first's
/// indices; a resume of a sweep whose jobs were cancelled before they ran
/// splits the missing tasks the same way, and every unit is written once,
/// bit-identical to the local sweep.
#[test]
fn more_tasks_than_max_array_size_run_as_several_array_jobs() {
    let (reference, _) = reference();
    let c = Cluster::start_with(Some(5));
    let out = scratch("slurm-split").join("slurm.h5");
    let o = ok(run(&mut submit(
        &c,
        &out,
        &["--units-per-task", "3", "--", "--hold"],
    )));
    let text = String::from_utf8_lossy(&o.stdout);
    for line in [
        "15 units to run in 5 tasks (≤ 3 units each; array job 1 of 2, 24 units in all)",
        "(--array=0-4)",
        "9 units to run in 3 tasks (≤ 3 units each; array job 2 of 2, 24 units in all)",
        "(--array=0-2)",
    ] {
        assert!(text.contains(line), "`{line}` not in: {text}");
    }
    assert_eq!(jobs(&out).len(), 2, "{text}");
    // Held, the tasks are still Slurm's: a resume does not submit them
    // again (their units would run twice).
    let o = ok(run(c.capfarm().arg("resume").arg(&out).arg("--slurm")));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("8 tasks of this sweep are still queued or running in Slurm")
            && text.contains("nothing to submit"),
        "{text}"
    );
    assert_eq!(jobs(&out).len(), 2, "a job was submitted again: {text}");
    // Cancelled while held: nothing ran.
    c.cancel_all(&out);
    assert_eq!(finished(&out), 0);
    let o = ok(run(c.capfarm().arg("resume").arg(&out).args([
        "--slurm",
        "--cpus-per-task",
        "2",
        "--wait",
    ])));
    let text = String::from_utf8_lossy(&o.stdout);
    for line in [
        "array job 1 of 2, 24 units in all",
        "array job 2 of 2, 24 units in all",
        "all 24 units done",
    ] {
        assert!(text.contains(line), "`{line}` not in: {text}");
    }
    assert_eq!(jobs(&out).len(), 4, "two jobs submitted, two resumed");
    assert_same_bits(&out, &bits(reference), "from the local sweep");
    // Each of the 8 tasks ran its own 3 units, once.
    let ran: usize = logs(&out)
        .lines()
        .filter_map(|l| {
            l.split(" units, ")
                .nth(1)?
                .split(' ')
                .next()?
                .parse::<usize>()
                .ok()
        })
        .sum();
    assert_eq!(ran, UNITS, "logs:\n{}", logs(&out));
}

/// A `deploy.tau` axis needs a table block per value (the log-policies are
/// taken at τ): every block is staged by `submit`, and a task whose units
/// span both runs a pool on each, so the file equals the local sweep's,
/// which runs one pool per block too (docs/grids.md, docs/cluster.md).
#[test]
fn a_grid_with_two_table_blocks_runs_each_unit_on_its_own_blocks_tables() {
    let axis: Vec<&str> = SETS
        .iter()
        .copied()
        .chain(["--set", "trials=1", "--sweep", "deploy.tau=0.01,0.5"])
        .collect();
    let (reference, store) = local_sweep("slurm-blocks-reference", &axis);
    let c = Cluster::start();
    let out = scratch("slurm-blocks").join("slurm.h5");
    // 24 units, 5 a task: task 2 holds units of both blocks.
    let o = ok(run(&mut submit_sets(
        &c,
        &out,
        &axis,
        &store,
        &["--units-per-task", "5", "--cpus-per-task", "2", "--wait"],
    )));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("all 24 units done"), "{text}");
    assert_same_bits(&out, &bits(&reference), "from the local sweep (collected)");
}

/// Runs `cmd` (a `--wait` of held jobs) until it says that it waits, sends
/// it `sig`, and returns its output once it has ended.
fn signalled_wait(cmd: &mut Command, sig: &str) -> Output {
    use std::io::BufRead;
    let mut child = spawn(cmd);
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        let mut all = Vec::new();
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line.clone());
            all.extend_from_slice(line.as_bytes());
            all.push(b'\n');
        }
        all
    });
    let t = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_secs(1)) {
            Ok(line) if line.contains(": waiting, merging") => break,
            Ok(_) | Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                let _ = child.wait();
                let mut err = String::new();
                std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
                panic!("capfarm ended before it waited: {err}");
            }
        }
        assert!(
            t.elapsed() < Duration::from_secs(180),
            "capfarm did not start waiting"
        );
    }
    let killed = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success(), "kill {sig} failed");
    let mut stderr = Vec::new();
    std::io::Read::read_to_end(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    let status = child.wait().unwrap();
    Output {
        status,
        stdout: reader.join().unwrap(),
        stderr,
    }
}

/// Ctrl-C (SIGINT) or SIGTERM ends `submit --wait` and `resume --slurm
/// --wait`: exit 130 and one line saying that the jobs go on in Slurm and
/// naming `status` and `collect`; the jobs are still in Slurm's queue. They
/// are held (`sbatch --hold` after `--`), so that they are still pending
/// when the signal comes, and cancelled at the end: the queue is empty
/// before the cluster stops.
#[test]
fn a_signal_ends_the_wait_and_the_jobs_go_on_in_slurm() {
    let c = Cluster::start();
    let out = scratch("slurm-signal").join("slurm.h5");
    let mut resume = c.capfarm();
    resume
        .arg("resume")
        .arg(&out)
        .args(["--slurm", "--wait", "--", "--hold"]);
    let cases = [
        (
            submit(
                &c,
                &out,
                &["--units-per-task", "3", "--wait", "--", "--hold"],
            ),
            "-TERM",
            1,
            "24 units to run in 8 tasks",
        ),
        // The held tasks are still Slurm's: the resume submits nothing and
        // waits for them.
        (
            resume,
            "-INT",
            1,
            "8 tasks of this sweep are still queued or running in Slurm",
        ),
    ];
    for (mut cmd, sig, jobs_now, says) in cases {
        let o = signalled_wait(&mut cmd, sig);
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(text.contains(says), "{sig}: {text}");
        assert_one_line_error(&o, "interrupted; the sweep's jobs go on in Slurm");
        let err = String::from_utf8_lossy(&o.stderr);
        for named in ["capfarm status", "capfarm collect"] {
            assert!(err.contains(named), "{sig}: `{named}` not named: {err}");
        }
        assert_eq!(o.status.code(), Some(130), "{sig}: {err}");
        let ids = jobs(&out);
        assert_eq!(ids.len(), jobs_now, "{sig}: jobs recorded");
        let listed = c.slurm("squeue", &["-h", "-o", "%A %T", "-j", &ids.join(",")]);
        for id in &ids {
            assert!(
                listed
                    .lines()
                    .any(|l| l.starts_with(&format!("{id} PENDING"))),
                "{sig}: job {id} is not pending in Slurm any more: {listed}"
            );
        }
        let s = ok(run(c.capfarm().arg("status").arg(&out)));
        let st = String::from_utf8_lossy(&s.stdout);
        assert!(st.contains("24 missing"), "{sig}: {st}");
    }
    assert_eq!(finished(&out), 0, "a held task ran");
    c.cancel_all(&out);
}

/// A submit that sbatch refuses (an unknown partition) is one line with
/// sbatch's error, and takes back what it created: a new results file and
/// sweep directory are removed, a results file or sweep directory that was
/// there before is kept as it was (docs/cluster.md).
#[test]
fn a_refused_sbatch_removes_only_what_the_submit_created() {
    let c = Cluster::start();
    let dir = scratch("slurm-refused");
    let nope = ["--units-per-task", "3", "--", "--partition", "nope"];
    // Nothing was there: nothing is left.
    let out = dir.join("new.h5");
    let o = run(&mut submit(&c, &out, &nope));
    assert_one_line_error(&o, "invalid partition specified: nope");
    assert_one_line_error(&o, "nothing was submitted");
    assert_eq!(o.status.code(), Some(1));
    assert!(!out.exists(), "the new results file is left");
    assert!(!sweep_dir(&out).exists(), "the new sweep directory is left");
    // More CPUs per task than any node has (2; sbatch itself takes 5, more
    // than the partition's 4, and it pends for ever): exit 2 before
    // anything is written, for the default partition or one named.
    let cpus = |n: &'static str| ["--units-per-task", "3", "--cpus-per-task", n];
    for args in [
        &cpus("3")[..],
        &cpus("5"),
        &[&cpus("64")[..], &["--", "-p", "test"]].concat(),
        &[&cpus("5")[..], &["--partition", "test"]].concat(),
    ] {
        let o = run(&mut submit(&c, &out, args));
        assert_one_line_error(&o, "the largest node of partition test has 2 CPUs");
        assert_eq!(o.status.code(), Some(2), "{args:?}: bad input");
        assert!(
            !out.exists() && !sweep_dir(&out).exists(),
            "{args:?}: files written"
        );
    }
    // A sweep with a job (held, so nothing runs) and a copy of its results
    // file without a sweep directory.
    let held = dir.join("held.h5");
    ok(run(&mut submit(
        &c,
        &held,
        &["--units-per-task", "3", "--", "--hold"],
    )));
    let o = run(c
        .capfarm()
        .arg("resume")
        .arg(&held)
        .args(["--slurm", "--cpus-per-task", "5"]));
    assert_one_line_error(&o, "has 2 CPUs (node");
    assert_eq!(o.status.code(), Some(2), "resume: bad input");
    let copy = dir.join("copy.h5");
    std::fs::copy(&held, &copy).unwrap();
    let bytes = std::fs::read(&held).unwrap();
    let o = run(&mut submit(&c, &copy, &nope));
    assert_one_line_error(&o, "invalid partition specified: nope");
    assert_eq!(
        std::fs::read(&copy).unwrap(),
        bytes,
        "the existing file changed"
    );
    assert!(
        !sweep_dir(&copy).exists(),
        "the new sweep directory is left"
    );
    let files = || {
        let mut f: Vec<String> = std::fs::read_dir(sweep_dir(&held))
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        f.sort();
        f
    };
    // Its job cancelled, the submit of the missing units goes to sbatch
    // (a held task would still be Slurm's, and not submitted again).
    c.cancel_all(&held);
    let (before, jobs_before) = (files(), jobs(&held));
    let o = run(&mut submit(&c, &held, &nope));
    assert_one_line_error(&o, "invalid partition specified: nope");
    assert!(
        !String::from_utf8_lossy(&o.stderr).contains("removed"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(
        std::fs::read(&held).unwrap(),
        bytes,
        "the existing file changed"
    );
    assert_eq!(files(), before, "the sweep directory's files changed");
    assert_eq!(jobs(&held), jobs_before);
}

/// Ctrl-C while `submit` prepares the stages (a pre-training of minutes,
/// before any sbatch): exit 130 at once with one line, and the results
/// file and sweep directory it created are removed, as a local sweep does
/// (before, the process died by the signal and left the new file).
#[test]
fn a_signal_while_the_stages_are_prepared_takes_back_what_submit_created() {
    let c = Cluster::start();
    let dir = scratch("slurm-signal-stages");
    let out = dir.join("new.h5");
    // A fresh store and a long pre-training: the stages take minutes.
    let sets = [SETS, &["--set", "pretrain.episodes=50000000"]].concat();
    let mut child = spawn(&mut submit_sets(
        &c,
        &out,
        &sets,
        &dir.join("policies.zarr"),
        &["--units-per-task", "3"],
    ));
    wait_for("the new results file", &out, 120, || out.exists());
    // The file is made, then stamped; the handlers follow at once.
    std::thread::sleep(Duration::from_millis(500));
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{err}");
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: ")
            && last.contains("interrupted while the stages were prepared; nothing was submitted"),
        "{err}"
    );
    assert!(!out.exists(), "the new results file is left");
    assert!(!sweep_dir(&out).exists(), "the new sweep directory is left");
    assert!(jobs(&out).is_empty());
}

// ---- bad input: one line, nothing written (no cluster needed) -------------

#[test]
fn cluster_commands_refuse_bad_input_in_one_line() {
    let dir = scratch("cluster-bad-input");
    let nothing = dir.join("none.h5");
    let o = run(capfarm().arg("collect").arg(&nothing));
    assert_one_line_error(&o, "no such results file");
    assert_eq!(o.status.code(), Some(2), "bad input");
    let o = run(capfarm().arg("status").arg(&nothing));
    assert_one_line_error(&o, "capfarm submit");
    assert_eq!(o.status.code(), Some(2), "bad input");
    // A directory, and `collect --rebuild` of a file without a sweep
    // directory.
    for cmd in [&["status"][..], &["collect"], &["collect", "--rebuild"]] {
        let o = run(capfarm().arg(cmd[0]).arg(&dir).args(&cmd[1..]));
        assert_one_line_error(&o, "is a directory, not a results file");
        assert_eq!(o.status.code(), Some(2), "{cmd:?}: bad input");
    }
    let o = run(capfarm().args(["collect", "--rebuild"]).arg(&nothing));
    assert_one_line_error(&o, "no sweep directory");
    assert_eq!(o.status.code(), Some(2), "bad input");
    // A results file without a sweep directory beside it.
    let alone = dir.join("alone.h5");
    std::fs::write(&alone, b"x").unwrap();
    for cmd in [&["status"][..], &["collect"], &["resume", "--slurm"]] {
        let o = run(capfarm().arg(cmd[0]).arg(&alone).args(&cmd[1..]));
        assert_one_line_error(&o, "no sweep directory");
        assert_eq!(o.status.code(), Some(2), "{cmd:?}: bad input");
    }
    // sbatch options that would override the job script's own.
    for extra in ["--array=0", "-a", "--no-requeue", "--output=x.log", "-c4"] {
        let o = run(capfarm()
            .args(["submit", GRID, "--slurm", "--dry-run"])
            .args(SETS)
            .args(["--", extra]));
        assert_one_line_error(&o, "capfarm's job script sets");
        assert_eq!(o.status.code(), Some(2), "{extra}: bad input");
    }
    // Numeric options out of their range are refused at parse, naming it.
    for (opt, value, range) in [
        ("--array-parallelism", "0", "from 1 to 4000000"),
        ("--array-parallelism", "4000001", "from 1 to 4000000"),
        ("--array-parallelism", "-1", "from 1 to 4000000"),
        ("--array-parallelism", "x", "from 1 to 4000000"),
        ("--cpus-per-task", "0", "from 1 to 4096"),
        ("--cpus-per-task", "-2", "from 1 to 4096"),
        ("--units-per-task", "0", "from 1 to 1000000"),
        ("--units-per-task", "1.5", "from 1 to 1000000"),
    ] {
        let o = run(capfarm()
            .args(["submit", GRID, "--slurm", "--dry-run"])
            .args(SETS)
            .args([opt, value]));
        assert_one_line_error(&o, range);
        assert_eq!(o.status.code(), Some(2), "{opt} {value}: bad input");
    }
    let o = run(capfarm()
        .arg("resume")
        .arg(&alone)
        .args(["--slurm", "--array-parallelism", "0"]));
    assert_one_line_error(&o, "from 1 to 4000000");
    assert_eq!(o.status.code(), Some(2), "resume: bad input");
    // --workers means nothing to a queue sweep (its workers are elsewhere).
    let o = run(capfarm()
        .args(["sweep", GRID, "--workers", "2"])
        .args(SETS)
        .args(["--queue", "redis://127.0.0.1:1/0"]));
    assert_one_line_error(&o, "--workers has no effect with --queue");
    assert_eq!(o.status.code(), Some(2));
    let o = run(capfarm()
        .args(["worker", "--slurm-task"])
        .arg(&dir)
        .env_remove("SLURM_ARRAY_TASK_ID"));
    assert_one_line_error(&o, "SLURM_ARRAY_TASK_ID is not set");
    // An unreachable queue: one line, no results file.
    let out = dir.join("q.h5");
    let o = run(capfarm()
        .args(["sweep", GRID, "--quiet"])
        .args(SETS)
        .args(["--queue", "redis://127.0.0.1:1/0", "--out"])
        .arg(&out)
        .arg("--store")
        .arg(dir.join("s.zarr")));
    assert_one_line_error(&o, "redis://127.0.0.1:1/0");
    assert!(!out.exists(), "a results file was written");
    // A grid needing two table blocks: the queue serves one (exit 2).
    let o = run(capfarm()
        .args(["sweep", GRID, "--quiet"])
        .args(SETS)
        .args(["--sweep", "deploy.tau=0.01,0.5"])
        .args(["--queue", "redis://127.0.0.1:1/0", "--out"])
        .arg(&out)
        .arg("--store")
        .arg(dir.join("s.zarr")));
    assert_one_line_error(&o, "needs 2 table blocks");
    assert_eq!(o.status.code(), Some(2), "bad input exits 2");
    assert!(!out.exists(), "a results file was written");
    // No Slurm to ask: one line, before anything is written.
    let o = run(capfarm()
        .args(["submit", GRID, "--slurm"])
        .args(SETS)
        .arg("--out")
        .arg(dir.join("s.h5"))
        .arg("--store")
        .arg(dir.join("s.zarr"))
        .env("SLURM_CONF", dir.join("no-such-slurm.conf")));
    assert_one_line_error(&o, "SLURM_CONF=");
    assert!(!dir.join("s.h5").exists(), "a results file was written");
}

/// A sweep of more tasks than MaxArraySize (1001 in a dry run) is split
/// into array jobs, and each job's line counts the units it runs (before,
/// every job's line counted the whole sweep).
#[test]
fn each_array_job_counts_its_own_units() {
    let o = ok(run(capfarm()
        .args(["submit", GRID, "--slurm", "--dry-run"])
        .args(SETS)
        .args(["--set", "trials=100", "--units-per-task", "1"])));
    let text = String::from_utf8_lossy(&o.stdout);
    for line in [
        "# 1001 units to run in 1001 tasks (≤ 1 units each; array job 1 of 2, 1200 units in all)",
        "# 199 units to run in 199 tasks (≤ 1 units each; array job 2 of 2, 1200 units in all)",
        "#SBATCH --array=0-1000\n",
        "#SBATCH --array=0-198\n",
        "--task-offset 1001\n",
    ] {
        assert!(text.contains(line), "`{line}` not in the dry run");
    }
}
