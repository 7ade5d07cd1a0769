//! `capfarm bench soak`: fault injection. One uninterrupted reference
//! sweep, then the same sweep SIGKILLed `--kills` times at random moments
//! (pre-training and sampling included: every few kills start from an
//! empty stage store; checkpoints every second) and resumed each time by
//! re-running the command; at the end the results must equal the
//! reference bit for bit. Real processes, real files (docs/reliability.md).

use crate::out::outln;
use anyhow::{anyhow, bail, Context, Result};
use capfarm_results::ResultsFile;
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Options of `capfarm bench soak`.
#[derive(Args, Debug, Clone)]
pub struct SoakArgs {
    /// SIGKILLs of the coordinator (soak).
    #[arg(long, default_value_t = 100)]
    pub kills: usize,
    /// Seed of the kill moments (soak).
    #[arg(long, default_value_t = 0)]
    pub soak_seed: u64,
    /// Every this many kills start from an empty stage store, so kills
    /// also land in pre-training, sampling and stage writes (soak).
    #[arg(long, default_value_t = 4)]
    pub fresh_store_every: usize,
    /// Worker processes of each sweep (soak).
    #[arg(long, default_value_t = 2)]
    pub soak_workers: usize,
    /// Keep the scratch directory (soak).
    #[arg(long)]
    pub keep: bool,
}

/// What a soak did.
#[derive(Debug, Default)]
struct Tally {
    kills: usize,
    before_units: usize,
    during_units: usize,
    during_checkpoint: usize,
    finished_early: usize,
    runs: usize,
}

/// Runs the soak on `grid` with `sets`.
pub fn run(grid: &Path, sets: &[String], a: &SoakArgs, json: bool) -> Result<()> {
    let exe = std::env::current_exe().context("finding the capfarm executable")?;
    let dir = std::env::temp_dir().join(format!("capfarm-bench-soak-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating `{}`", dir.display()))?;
    let result = soak(&exe, &dir, grid, sets, a, json);
    if !a.keep {
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}

fn sweep(exe: &Path, grid: &Path, sets: &[String], out: &Path, store: &Path, w: usize) -> Command {
    let mut c = Command::new(exe);
    c.arg("sweep")
        .arg(grid)
        .args(["--quiet", "--checkpoint-secs", "1", "--workers"])
        .arg(w.to_string());
    for s in sets {
        c.arg("--set").arg(s);
    }
    c.arg("--out")
        .arg(out)
        .arg("--store")
        .arg(store)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

fn sibling(p: &Path, ext: &str) -> PathBuf {
    let mut s = p.as_os_str().to_owned();
    s.push(ext);
    PathBuf::from(s)
}

fn soak(
    exe: &Path,
    dir: &Path,
    grid: &Path,
    sets: &[String],
    a: &SoakArgs,
    json: bool,
) -> Result<()> {
    let w = a.soak_workers;
    // The reference, from an empty store (stages computed), then once more
    // with cached stages: the two durations the kill moments are drawn in.
    let reference = dir.join("reference.h5");
    let t = Instant::now();
    finish(&mut sweep(
        exe,
        grid,
        sets,
        &reference,
        &dir.join("ref.zarr"),
        w,
    ))?;
    let with_stages = t.elapsed();
    let again = dir.join("again.h5");
    let t = Instant::now();
    finish(&mut sweep(
        exe,
        grid,
        sets,
        &again,
        &dir.join("ref.zarr"),
        w,
    ))?;
    let cached = t.elapsed();
    let want = super::bench::result_bits(&reference)?;
    if super::bench::result_bits(&again)? != want {
        bail!("bench soak: a sweep on cached stages differs from the reference");
    }

    let mut rng = Xoshiro256PlusPlus::seed_from_u64(a.soak_seed);
    let mut tally = Tally::default();
    let mut out_n = 0;
    let mut out = dir.join("soak-0.h5");
    let mut store = dir.join("stores-0.zarr");
    let started = Instant::now();
    while tally.kills < a.kills {
        let fresh = a.fresh_store_every > 0 && tally.kills % a.fresh_store_every == 0;
        if fresh {
            store = dir.join(format!("stores-{}.zarr", tally.kills));
        }
        let span = if fresh { with_stages } else { cached };
        let at = span.mul_f64(rng.random::<f64>());
        let mut child = sweep(exe, grid, sets, &out, &store, w)
            .spawn()
            .context("starting a sweep")?;
        tally.runs += 1;
        let t = Instant::now();
        let mut ended = None;
        while t.elapsed() < at {
            if let Some(s) = child.try_wait()? {
                ended = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        if ended.is_none() {
            // Where did it land? A checkpoint writes `<out>.tmp`; units
            // go to the journal after its 24-byte header.
            let in_checkpoint = sibling(&out, ".tmp").exists();
            let units_started = std::fs::metadata(sibling(&out, ".journal"))
                .map(|m| m.len() > 24)
                .unwrap_or(false)
                || out.exists() && done_units(&out).unwrap_or(0) > 0;
            // SAFETY: kill(2) on our own child's pid.
            unsafe {
                libc::kill(child.id() as i32, libc::SIGKILL);
            }
            ended = Some(child.wait()?);
            if ended.is_some_and(|s| std::os::unix::process::ExitStatusExt::signal(&s) == Some(9)) {
                tally.kills += 1;
                if in_checkpoint {
                    tally.during_checkpoint += 1;
                } else if units_started {
                    tally.during_units += 1;
                } else {
                    tally.before_units += 1;
                }
                // A killed sweep always leaves a readable file (or none).
                if out.exists() {
                    ResultsFile::open(&out)
                        .map_err(|e| anyhow!("bench soak: after kill {}: {e}", tally.kills))?;
                }
                continue;
            }
        }
        let status = ended.expect("set above");
        if !status.success() {
            let o = child.wait_with_output()?;
            bail!(
                "bench soak: a sweep failed ({status}): {}",
                String::from_utf8_lossy(&o.stderr).trim()
            );
        }
        // It finished before its kill: check it, go on in a new file.
        tally.finished_early += 1;
        if super::bench::result_bits(&out)? != want {
            bail!(
                "bench soak: {} differs from the reference after {} kills",
                out.display(),
                tally.kills
            );
        }
        out_n += 1;
        out = dir.join(format!("soak-{out_n}.h5"));
    }
    // Resume the last one to its end.
    finish(&mut sweep(exe, grid, sets, &out, &store, w))?;
    let identical = super::bench::result_bits(&out)? == want;
    let secs = started.elapsed().as_secs_f64();
    if json {
        outln!(
            "{}",
            serde_json::json!({
                "kills": tally.kills,
                "before_units": tally.before_units,
                "during_units": tally.during_units,
                "during_checkpoint": tally.during_checkpoint,
                "finished_before_kill": tally.finished_early,
                "runs": tally.runs + 1,
                "seconds": secs,
                "bit_identical": identical,
            })
        );
    } else {
        outln!(
            "bench soak: {} SIGKILLs of the coordinator ({} in start-up and stages, {} while units ran, {} during a checkpoint), {} sweeps finished before their kill, {} runs in {secs:.0} s; every killed file readable; results {} the uninterrupted sweep",
            tally.kills,
            tally.before_units,
            tally.during_units,
            tally.during_checkpoint,
            tally.finished_early,
            tally.runs + 1,
            if identical { "bit-identical to" } else { "DIFFERENT from" }
        );
    }
    if !identical {
        bail!("bench soak: the resumed results differ from the uninterrupted sweep");
    }
    Ok(())
}

fn finish(c: &mut Command) -> Result<()> {
    let o = c.output().context("running a sweep")?;
    if !o.status.success() {
        bail!(
            "bench soak: a sweep failed: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    Ok(())
}

fn done_units(path: &Path) -> Result<usize> {
    let f = ResultsFile::open(path).map_err(|e| anyhow!("{e}"))?;
    let mut n = 0;
    for c in 0..f.header().configs.len() {
        n += f
            .done(c)
            .map_err(|e| anyhow!("{e}"))?
            .iter()
            .filter(|&&d| d == 1)
            .count();
    }
    Ok(n)
}
