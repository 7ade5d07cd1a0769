//! `capfarm bench plan-cache`: the wall time of one whole manipulation
//! sweep with the plan cache off, in memory, and in Redis (cold: empty;
//! warm: filled by the cold run, as a second sweep or another machine
//! would find it), side by side in one run, with every mode's hit rates
//! and a check that all modes wrote the same datasets.
//!
//! The stages are computed once beforehand (and reported apart), so the
//! times are those of the deployment farm. Each mode is a real
//! `capfarm sweep` process with its own workers. Redis: the URL in
//! `CAPFARM_BENCH_REDIS_URL`, else a private `redis-server` on a free
//! loopback port (skipped, and said so, when there is none).

use crate::grid::Grid;
use crate::out::outln;
use crate::stage_store::ZarrCache;
use crate::stages;
use anyhow::{anyhow, bail, Context, Result};
use capfarm_results::ResultsFile;
use capfarm_worker::{CacheStats, PlanCacheChoice};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::time::Instant;

/// The grid measured when `bench`'s default (navigation) grid is given.
const MANIPULATION_GRID: &str = "configs/manipulation_q.toml";

/// One measured mode.
struct Mode {
    name: &'static str,
    cache: String,
    secs: f64,
    stats: CacheStats,
}

/// Runs the benchmark on `grid` (with `sets`); `workers` per sweep.
pub fn run(grid: &Path, sets: &[String], workers: Option<usize>, json_out: bool) -> Result<()> {
    let mut path = grid.to_path_buf();
    let mut g = Grid::load(&path, sets)?;
    if !g.task.uses_plan_cache() {
        if grid != Path::new("configs/navigation_q.toml") {
            bail!("bench plan-cache: grid `{}` has task `{}`, which plans nothing; give a manipulation grid", grid.display(), g.task.name());
        }
        path = PathBuf::from(MANIPULATION_GRID);
        g = Grid::load(&path, sets)?;
    }
    let workers = workers.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let dir = Scratch::create()?;
    let store = dir.0.join("stages.zarr");
    let say = |m: String| -> std::io::Result<()> {
        if !json_out {
            crate::out::line(format_args!("{m}"))?;
        }
        Ok(())
    };
    say(format!(
        "bench plan-cache: {} ({} configurations × {} trials = {} units, {} deployment episodes each), {workers} workers per sweep",
        g.name,
        g.configs.len(),
        g.trials,
        g.configs.len() * g.trials,
        g.deploy.episodes
    ))?;
    let t = Instant::now();
    let stage_cache = Arc::new(
        PlanCacheChoice::Memory
            .connect(g.task.name())
            .map_err(|e| anyhow!("{e}"))?,
    );
    stages::prepare_with(&g, &mut ZarrCache::open(&store)?, &stage_cache)?;
    say(format!(
        "stages (once, not timed below): {:.1} s",
        t.elapsed().as_secs_f64()
    ))?;

    let (redis_url, _redis) = match std::env::var("CAPFARM_BENCH_REDIS_URL") {
        Ok(url) => (Some(url), None),
        Err(_) => match capfarm_plan_redis::PrivateRedis::start(&[]) {
            Ok(r) => (Some(r.url()), Some(r)),
            Err(why) => {
                say(format!("Redis modes skipped: {why}"))?;
                (None, None)
            }
        },
    };
    let mut plan: Vec<(&'static str, String)> =
        vec![("off", "off".into()), ("memory", "memory".into())];
    if let Some(url) = &redis_url {
        flush(url)?;
        plan.push(("redis (cold)", url.clone()));
        plan.push(("redis (warm)", url.clone()));
    }
    let exe = std::env::current_exe().context("finding the capfarm executable")?;
    let mut modes = Vec::new();
    for (i, (name, cache)) in plan.into_iter().enumerate() {
        let out = dir.0.join(format!("mode{i}.h5"));
        let t = Instant::now();
        let o = Command::new(&exe)
            .arg("sweep")
            .arg(&path)
            .args(sets.iter().flat_map(|s| ["--set", s.as_str()]))
            .args([
                "--workers",
                &workers.to_string(),
                "--quiet",
                "--plan-cache",
                &cache,
                "--out",
            ])
            .arg(&out)
            .arg("--store")
            .arg(&store)
            .output()
            .context("running capfarm sweep")?;
        let secs = t.elapsed().as_secs_f64();
        if !o.status.success() {
            bail!(
                "bench plan-cache: the {name} sweep failed: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            );
        }
        let stats = read_stats(&out)?;
        say(format!("{name:<13} {secs:>8.1} s  {stats:.3}"))?;
        modes.push((
            Mode {
                name,
                cache,
                secs,
                stats,
            },
            out,
        ));
    }
    let identical = modes.windows(2).try_fold(true, |same, w| {
        Ok::<_, anyhow::Error>(same && same_datasets(&w[0].1, &w[1].1)?)
    })?;
    say(format!(
        "datasets identical across modes: {}",
        if identical { "yes" } else { "NO" }
    ))?;
    if let Some(base) = modes
        .iter()
        .find(|(m, _)| m.name == "off")
        .map(|(m, _)| m.secs)
    {
        for (m, _) in &modes {
            say(format!(
                "{:<13} {:>5.2}× the time with the cache off",
                m.name,
                m.secs / base
            ))?;
        }
    }
    if json_out {
        let v: Vec<_> = modes
            .iter()
            .map(|(m, _)| {
                json!({ "mode": m.name, "plan_cache": PlanCacheChoice::parse(&m.cache).map(|c| c.describe()).unwrap_or_default(),
                        "wall_secs": m.secs, "stats": m.stats })
            })
            .collect();
        outln!(
            "{}",
            json!({ "grid": g.name, "trials": g.trials, "workers": workers, "modes": v, "identical": identical })
        );
    }
    if !identical {
        bail!("bench plan-cache: the modes wrote different datasets (a determinism bug)");
    }
    Ok(())
}

fn read_stats(out: &Path) -> Result<CacheStats> {
    let f = ResultsFile::open(out).map_err(|e| anyhow!("{e}"))?;
    Ok(super::sweep::stats_in(&f))
}

fn same_datasets(a: &Path, b: &Path) -> Result<bool> {
    Ok(super::bench::result_bits(a)? == super::bench::result_bits(b)?)
}

fn flush(url: &str) -> Result<()> {
    let o = Command::new("redis-cli")
        .args(["-u", url, "FLUSHDB"])
        .output()
        .context("running redis-cli")?;
    if !o.status.success() {
        bail!(
            "bench plan-cache: cannot empty Redis at {}",
            capfarm_worker::PlanCacheChoice::Redis(url.into()).describe()
        );
    }
    Ok(())
}

/// A scratch directory, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn create() -> Result<Scratch> {
        let p =
            std::env::temp_dir().join(format!("capfarm-bench-plan-cache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).with_context(|| format!("creating `{}`", p.display()))?;
        Ok(Scratch(p))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
