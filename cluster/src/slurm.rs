//! Slurm: the sbatch script of a job array, `--array` values, chunking by
//! the cluster's MaxArraySize, the array task's environment, and the few
//! Slurm commands used (`sbatch`, `scontrol show config`, `squeue`).
//! Slurm's own state is never trusted for what is done: the results file
//! and the sweep directory are (docs/cluster.md).

use crate::error::{ClusterError, Result};
use crate::JobRecord;
use std::collections::{BTreeSet, HashMap};
use std::path::Path;
use std::process::Command;

/// `--array` text for task indices (sorted, deduplicated): runs of
/// consecutive indices become ranges, e.g. `0-4,7,9-10`.
pub fn array_spec(indices: &[usize]) -> String {
    let mut v = indices.to_vec();
    v.sort_unstable();
    v.dedup();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < v.len() {
        let start = v[i];
        let mut end = start;
        while i + 1 < v.len() && v[i + 1] == end + 1 {
            i += 1;
            end = v[i];
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    parts.join(",")
}

/// Splits task indices into jobs whose array indices stay below
/// `max_array_size` (Slurm's MaxArraySize: the largest index is one less):
/// each job is `(offset, array indices)`, task = offset + index.
pub fn split_jobs(tasks: &[usize], max_array_size: usize) -> Vec<(usize, Vec<usize>)> {
    let m = max_array_size.max(1);
    let mut jobs: Vec<(usize, Vec<usize>)> = Vec::new();
    let mut v = tasks.to_vec();
    v.sort_unstable();
    v.dedup();
    for t in v {
        let offset = t / m * m;
        match jobs.last_mut() {
            Some((o, idx)) if *o == offset => idx.push(t - offset),
            _ => jobs.push((offset, vec![t - offset])),
        }
    }
    jobs
}

/// What goes into the sbatch script besides the array.
#[derive(Debug, Clone, Default)]
pub struct ScriptOptions {
    /// Job name.
    pub job_name: String,
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time`.
    pub time: Option<String>,
    /// `--cpus-per-task` (one worker process per CPU).
    pub cpus_per_task: usize,
    /// `%K` of `--array`: at most this many tasks at once (0: no limit).
    pub array_parallelism: usize,
}

/// Quotes `s` for a POSIX shell.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-=:,+@%".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The sbatch script of one job array: tasks `offset + SLURM_ARRAY_TASK_ID`
/// run `exe worker --slurm-task <dir> --task-offset <offset>`.
pub fn script(
    exe: &Path,
    sweep_dir: &Path,
    offset: usize,
    array: &str,
    o: &ScriptOptions,
) -> String {
    let mut s = String::from("#!/bin/bash\n");
    s.push_str(&format!(
        "#SBATCH --job-name={}\n",
        shell_quote(&o.job_name)
    ));
    let limit = if o.array_parallelism > 0 {
        format!("%{}", o.array_parallelism)
    } else {
        String::new()
    };
    s.push_str(&format!("#SBATCH --array={array}{limit}\n"));
    s.push_str("#SBATCH --requeue\n");
    s.push_str(&format!(
        "#SBATCH --cpus-per-task={}\n",
        o.cpus_per_task.max(1)
    ));
    s.push_str("#SBATCH --ntasks=1\n");
    if let Some(p) = &o.partition {
        s.push_str(&format!("#SBATCH --partition={}\n", shell_quote(p)));
    }
    if let Some(t) = &o.time {
        s.push_str(&format!("#SBATCH --time={}\n", shell_quote(t)));
    }
    s.push_str(&format!(
        "#SBATCH --output={}\n#SBATCH --open-mode=append\n",
        shell_quote(&sweep_dir.join("logs").join("%A_%a.out").to_string_lossy())
    ));
    s.push_str(&format!(
        "# capfarm array task: a small local farm on this node (docs/cluster.md)\nexec {} worker --slurm-task {} --task-offset {offset}\n",
        shell_quote(&exe.to_string_lossy()),
        shell_quote(&sweep_dir.to_string_lossy())
    ));
    s
}

fn run(cmd: &mut Command, what: &str) -> Result<String> {
    let out = cmd.output().map_err(|e| {
        ClusterError::Slurm(format!(
            "cannot run `{what}`: {e} (is Slurm installed and on PATH?)"
        ))
    })?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(ClusterError::Slurm(format!(
            "`{what}` failed ({}): {}",
            out.status,
            err.trim().replace('\n', " ")
        )));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Checks that Slurm can be asked (its configuration exists, `scontrol`
/// answers within 20 s) and returns the cluster's MaxArraySize (1001,
/// Slurm's default, when the configuration does not say). Called before
/// anything is written.
pub fn probe() -> Result<usize> {
    if let Some(conf) = std::env::var_os("SLURM_CONF") {
        if !Path::new(&conf).exists() {
            return Err(ClusterError::Slurm(format!(
                "SLURM_CONF={}: no such file; point it at the cluster's slurm.conf (or unset it)",
                Path::new(&conf).display()
            )));
        }
    }
    let mut child = Command::new("scontrol")
        .args(["show", "config"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| {
            ClusterError::Slurm(format!(
                "cannot run `scontrol`: {e}; is Slurm installed and on PATH (submit from a login node)?"
            ))
        })?;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    loop {
        match child.try_wait() {
            Ok(Some(_)) => break,
            Ok(None) if std::time::Instant::now() < deadline => {
                std::thread::sleep(std::time::Duration::from_millis(50))
            }
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(ClusterError::Slurm(
                    "`scontrol show config` did not answer in 20 s; is slurmctld reachable from here?".into(),
                ));
            }
        }
    }
    let out = child
        .wait_with_output()
        .map_err(|e| ClusterError::Slurm(format!("scontrol: {e}")))?;
    if !out.status.success() {
        return Err(ClusterError::Slurm(format!(
            "`scontrol show config` failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
                .trim()
                .replace('\n', " ")
        )));
    }
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .find(|l| l.trim_start().starts_with("MaxArraySize"))
        .and_then(|l| l.split('=').nth(1))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(1001))
}

/// Submits `script` (a file) with extra sbatch options; returns the job id.
pub fn sbatch(script: &Path, extra: &[String]) -> Result<String> {
    let out = run(
        Command::new("sbatch")
            .arg("--parsable")
            .args(extra)
            .arg(script),
        "sbatch",
    )?;
    let id = out.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(ClusterError::Slurm(format!(
            "sbatch printed `{}`, not a job id",
            out.trim()
        )));
    }
    Ok(id)
}

/// Cancels job `job_id` (`scancel`): a job Slurm took that the sweep
/// directory could not record.
pub fn scancel(job_id: &str) -> Result<()> {
    run(Command::new("scancel").arg(job_id), "scancel").map(|_| ())
}

/// A partition's node with the most CPUs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LargestNode {
    /// The partition(s) asked about, as Slurm names them (the default
    /// partition's name when none was given).
    pub partition: String,
    /// The node's name.
    pub node: String,
    /// Its CPUs (Slurm's count).
    pub cpus: usize,
}

/// The node with the most CPUs in `partitions` (comma-separated, as
/// sbatch takes them; the default partition when `None`), from `sinfo -a
/// -h -N -o '%P %N %c'`; `None` when sinfo cannot be asked or does not
/// list the partition (sbatch then says what is wrong).
pub fn largest_node(partitions: Option<&str>) -> Option<LargestNode> {
    let out = run(
        Command::new("sinfo").args(["-a", "-h", "-N", "-o", "%P %N %c"]),
        "sinfo",
    )
    .ok()?;
    largest_in(&out, partitions)
}

/// [`largest_node`] of sinfo's output (`%P %N %c` lines: the default
/// partition's name ends in `*`).
pub fn largest_in(sinfo: &str, partitions: Option<&str>) -> Option<LargestNode> {
    let rows: Vec<(&str, bool, &str, usize)> = sinfo
        .lines()
        .filter_map(|l| {
            let mut f = l.split_whitespace();
            let (p, node, cpus) = (f.next()?, f.next()?, f.next()?);
            let cpus = cpus.trim_end_matches('+').parse().ok()?;
            let default = p.ends_with('*');
            Some((p.trim_end_matches('*'), default, node, cpus))
        })
        .collect();
    let wanted: Vec<String> = match partitions {
        Some(p) => p.split(',').map(|s| s.trim().to_string()).collect(),
        None => {
            let d = rows.iter().find(|r| r.1)?.0.to_string();
            vec![d]
        }
    };
    if wanted
        .iter()
        .any(|w| !rows.iter().any(|r| r.0 == w.as_str()))
    {
        return None;
    }
    rows.iter()
        .filter(|r| wanted.iter().any(|w| w.as_str() == r.0))
        .max_by_key(|r| r.3)
        .map(|r| LargestNode {
            partition: wanted.join(","),
            node: r.2.to_string(),
            cpus: r.3,
        })
}

/// The array tasks of `jobs` (the sweep directory `root`'s) that Slurm
/// still lists (pending, held or requeued included, or running), as the
/// sweep's task indices (array index + the job's offset); `None` when
/// squeue cannot be asked (never taken as "done": only results count).
/// Jobs Slurm no longer knows (`Invalid job id specified`: they ended more
/// than `MinJobAge` ago) list nothing, and a job id Slurm gave again to
/// another job (a cluster whose state was lost) is not this sweep's: its
/// script is not in `root`.
pub fn tasks_listed(jobs: &[JobRecord], root: &Path) -> Option<BTreeSet<usize>> {
    if jobs.is_empty() {
        return Some(BTreeSet::new());
    }
    let ids: Vec<&str> = jobs.iter().map(|j| j.job_id.as_str()).collect();
    match run(
        Command::new("squeue").args(["-h", "-r", "-o", "%F %K %o", "-j", &ids.join(",")]),
        "squeue",
    ) {
        Ok(text) => Some(listed_tasks(&text, jobs, root)),
        Err(e) if e.to_string().contains("Invalid job id specified") => Some(BTreeSet::new()),
        Err(_) => None,
    }
}

/// The task indices in squeue's `-r -o "%F %K %o"` lines (array job id,
/// array index, batch script) of `jobs` whose script is in `root`.
pub fn listed_tasks(squeue: &str, jobs: &[JobRecord], root: &Path) -> BTreeSet<usize> {
    let offset: HashMap<&str, usize> = jobs.iter().map(|j| (j.job_id.as_str(), j.offset)).collect();
    squeue
        .lines()
        .filter_map(|l| {
            let mut f = l.splitn(3, ' ');
            let (job, index, script) = (f.next()?, f.next()?, f.next()?);
            if !Path::new(script.trim_end()).starts_with(root) {
                return None;
            }
            Some(offset.get(job)? + index.parse::<usize>().ok()?)
        })
        .collect()
}

/// Releases requeued tasks of `job_id` that Slurm holds back (a requeued
/// job gets a begin time ~2 minutes ahead): `scontrol update jobid=J
/// starttime=now`. Best effort.
pub fn release(job_id: &str) {
    let _ = Command::new("scontrol")
        .args(["update", &format!("jobid={job_id}"), "starttime=now"])
        .output();
}

/// What an array task knows from its environment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TaskEnv {
    /// `SLURM_ARRAY_TASK_ID`.
    pub array_index: usize,
    /// `<SLURM_ARRAY_JOB_ID>_<SLURM_ARRAY_TASK_ID>`.
    pub job: String,
    /// `SLURM_RESTART_COUNT` (0 on the first run).
    pub restart: u32,
    /// `SLURM_CPUS_PER_TASK`, if set.
    pub cpus: Option<usize>,
    /// `SLURMD_NODENAME` (the node's name in Slurm), else `?`.
    pub node: String,
}

impl TaskEnv {
    /// Reads the variables through `get` (`std::env::var` in a task).
    pub fn from(get: impl Fn(&str) -> Option<String>) -> Result<TaskEnv> {
        let index = get("SLURM_ARRAY_TASK_ID").ok_or_else(|| {
            ClusterError::Env(
                "--slurm-task: SLURM_ARRAY_TASK_ID is not set; this runs inside a Slurm array task (`capfarm submit ... --slurm`)".into(),
            )
        })?;
        let array_index = index.trim().parse().map_err(|_| {
            ClusterError::Env(format!(
                "--slurm-task: SLURM_ARRAY_TASK_ID=`{index}` is not a task index (0, 1, ...)"
            ))
        })?;
        let array_job = get("SLURM_ARRAY_JOB_ID")
            .or_else(|| get("SLURM_JOB_ID"))
            .unwrap_or_else(|| "local".into());
        let restart = get("SLURM_RESTART_COUNT")
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or(0);
        let cpus = get("SLURM_CPUS_PER_TASK")
            .and_then(|v| v.trim().parse().ok())
            .filter(|&n: &usize| n > 0);
        Ok(TaskEnv {
            array_index,
            job: format!("{array_job}_{array_index}"),
            restart,
            cpus,
            node: get("SLURMD_NODENAME").unwrap_or_else(|| "?".into()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn listed_array_tasks_are_the_sweeps_tasks_of_its_jobs() {
        let job = |id: &str, offset| JobRecord {
            job_id: id.into(),
            array: String::new(),
            offset,
            tasks: 0,
            units: 0,
            kind: "submit".into(),
            submitted_unix: 0,
        };
        let jobs = [job("12", 0), job("15", 1001), job("16", 0)];
        let root = Path::new("/runs/my sweep.h5.cluster");
        // squeue -h -r -o "%F %K %o": one line per array task, pending ones
        // too. Not this sweep's: another job (13), a line that is no array
        // task (14), and job 16, whose id Slurm gave to another job.
        let text = "12 3 /runs/my sweep.h5.cluster/job-submit-0-7.sh\n\
                    12 4 /runs/my sweep.h5.cluster/job-submit-0-7.sh\n\
                    15 0 /runs/my sweep.h5.cluster/job-resume-1001-9.sh\n\
                    15 2 /runs/my sweep.h5.cluster/job-resume-1001-9.sh\n\
                    13 1 /runs/my sweep.h5.cluster/job-submit-0-8.sh\n\
                    14 N/A /runs/my sweep.h5.cluster/x.sh\n\
                    16 0 /home/other/job.sh\n\n";
        assert_eq!(
            listed_tasks(text, &jobs, root)
                .into_iter()
                .collect::<Vec<_>>(),
            [3, 4, 1001, 1003]
        );
        assert!(listed_tasks("", &jobs, root).is_empty());
    }

    #[test]
    fn array_specs_compress_runs() {
        assert_eq!(array_spec(&[3, 17, 42]), "3,17,42");
        assert_eq!(array_spec(&[0, 1, 2, 3, 7, 9, 10]), "0-3,7,9-10");
        assert_eq!(array_spec(&[5, 4, 4]), "4-5");
        assert_eq!(array_spec(&[]), "");
    }

    #[test]
    fn jobs_respect_max_array_size() {
        let tasks: Vec<usize> = (0..2500).collect();
        let jobs = split_jobs(&tasks, 1001);
        assert_eq!(jobs.len(), 3);
        assert_eq!(jobs[1].0, 1001);
        assert!(jobs.iter().all(|(_, idx)| idx.iter().all(|&i| i < 1001)));
        let back: Vec<usize> = jobs
            .iter()
            .flat_map(|(o, idx)| idx.iter().map(move |i| o + i))
            .collect();
        assert_eq!(back, tasks);
        assert_eq!(
            split_jobs(&[3, 1500], 1001),
            vec![(0, vec![3]), (1001, vec![499])]
        );
    }

    #[test]
    fn the_largest_node_is_found_in_the_partitions_asked() {
        let sinfo = "cpu* n1 8\ncpu* n2 16\ngpu g1 64\ngpu n2 16\n";
        let big = |p| largest_in(sinfo, p).map(|n| (n.partition, n.node, n.cpus));
        assert_eq!(big(None), Some(("cpu".into(), "n2".into(), 16)));
        assert_eq!(big(Some("gpu")), Some(("gpu".into(), "g1".into(), 64)));
        assert_eq!(
            big(Some("cpu,gpu")),
            Some(("cpu,gpu".into(), "g1".into(), 64))
        );
        // A partition sinfo does not list is left to sbatch to refuse.
        assert_eq!(big(Some("nope")), None);
        assert_eq!(big(Some("cpu,nope")), None);
        assert_eq!(largest_in("", None), None);
    }

    #[test]
    fn the_task_env_is_read_and_checked() {
        let env = |k: &str| match k {
            "SLURM_ARRAY_TASK_ID" => Some("4".to_string()),
            "SLURM_ARRAY_JOB_ID" => Some("77".to_string()),
            "SLURM_RESTART_COUNT" => Some("1".to_string()),
            "SLURM_CPUS_PER_TASK" => Some("2".to_string()),
            _ => None,
        };
        let t = TaskEnv::from(env).unwrap();
        assert_eq!(
            (t.array_index, t.job.as_str(), t.restart, t.cpus),
            (4, "77_4", 1, Some(2))
        );
        assert!(TaskEnv::from(|_| None)
            .unwrap_err()
            .to_string()
            .contains("SLURM_ARRAY_TASK_ID"));
    }

    #[test]
    fn the_script_runs_the_task_with_its_offset() {
        let o = ScriptOptions {
            job_name: "capfarm-x".into(),
            cpus_per_task: 2,
            array_parallelism: 4,
            partition: Some("cpu".into()),
            time: None,
        };
        let s = script(
            Path::new("/bin/capfarm"),
            Path::new("/shared/x.h5.cluster"),
            1001,
            "0-3",
            &o,
        );
        assert!(s.contains("#SBATCH --array=0-3%4\n"), "{s}");
        assert!(s.contains("#SBATCH --requeue\n"));
        assert!(s.contains("--cpus-per-task=2"));
        assert!(s.contains(
            "exec /bin/capfarm worker --slurm-task /shared/x.h5.cluster --task-offset 1001\n"
        ));
    }
}
