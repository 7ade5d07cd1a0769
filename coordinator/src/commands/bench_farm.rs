//! `capfarm bench farm`: the farm's benchmarks (README, Performance). Each part runs
//! real `capfarm sweep` child processes of this executable, with their
//! results files and Zarr stores in a temporary directory under
//! `runs/bench/` that is removed afterwards, and prints what it measured.
//! Nothing here asserts a speed: the goals are printed next to the figures.
//!
//! Parts (`--only full,speedup,memory,overhead`; all by default):
//!
//! * `full`: the whole grid (default `configs/navigation_q.toml`) with a
//!   fresh Zarr store, so pre-training and sampling are computed; wall time
//!   of the `capfarm sweep` process (goal ≤ 5 min).
//! * `speedup`: the same grid with `--set trials=10` and its stages cached,
//!   1 worker against 2; speed-up of the wall time and of the deployment
//!   time (wall time less the stage-loading time the sweep reports) (goal
//!   ≥ 1.8×).
//! * `memory`: a generated corridor map of 140,000 nodes and 2 doors
//!   (tables ≥ 512 MiB), 8 configurations × 2 trials of 2000 episodes, 20
//!   pre-training and 20 sampling episodes; the stages are computed by a
//!   first run (1 worker, its peak reported but not held to the goal), then
//!   runs with 2 and 4 workers sample the PSS (`/proc/<pid>/smaps_rollup`)
//!   of the coordinator and every worker 20 times a second; the peak of
//!   the sum against 1.2 × table bytes + 32 MiB per worker.
//! * `overhead`: 3240 units of 1 deployment episode (stages cached), 2
//!   workers, start-up included; the same units are also run in this
//!   process to measure their compute time; overhead per unit =
//!   (wall − stage time − compute / workers) / units (goal ≤ 1 ms).

use crate::grid::Grid;
use crate::out::{errln, outln};
use crate::stage_store::ZarrCache;
use crate::stages;
use anyhow::{anyhow, bail, Context, Result};
use capfarm_method::tables::TableDims;
use clap::{Args, ValueEnum};
use serde_json::{json, Map, Value};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Options of `capfarm bench farm`.
#[derive(Args, Debug, Clone, Default)]
pub struct FarmArgs {
    /// Farm benchmark parts to run (comma-separated; default: all).
    #[arg(long, value_delimiter = ',', value_name = "PART")]
    only: Vec<Part>,
}

/// A part of `capfarm bench farm`.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// The whole grid, stages computed, default workers.
    Full,
    /// 1 against 2 workers, stages cached.
    Speedup,
    /// PSS of a sweep over a large synthetic map, 2 and 4 workers.
    Memory,
    /// Per-unit orchestration overhead of 3240 near-empty units.
    Overhead,
}

/// Nodes of the memory benchmark's map (2 of them doors).
const MEMORY_NODES: usize = 140_000;
const MIB: f64 = 1024.0 * 1024.0;

/// Runs `capfarm bench farm` on `grid` (with `sets` applied to every sweep).
pub fn run(grid: &Path, sets: &[String], json_out: bool, a: &FarmArgs) -> Result<()> {
    let parts: Vec<Part> = if a.only.is_empty() {
        Part::value_variants().to_vec()
    } else {
        a.only.clone()
    };
    let grid = grid
        .canonicalize()
        .with_context(|| format!("cannot read grid file `{}`", grid.display()))?;
    Grid::load(&grid, sets)?; // bad input fails here, before any sweep starts
    let tmp = TempDir::create()?;
    let b = Bench {
        exe: std::env::current_exe().context("cannot find the capfarm executable")?,
        grid,
        sets: sets.to_vec(),
        tmp: tmp.0.clone(),
        say: !json_out,
    };
    let mut figures: Vec<Figure> = Vec::new();
    // Other work on the machine skews every figure: say how busy it was.
    let load_before = load_average();
    let mut out = Map::new();
    // The stages of `grid` cached in this store once `full` (or a warm-up)
    // has run.
    let mut cached_store: Option<PathBuf> = None;
    for part in parts {
        let (v, f) = match part {
            Part::Full => b.full(&mut cached_store)?,
            Part::Speedup => b.speedup(&mut cached_store)?,
            Part::Memory => b.memory()?,
            Part::Overhead => b.overhead(&mut cached_store)?,
        };
        out.insert(format!("{part:?}").to_lowercase(), v);
        figures.extend(f);
    }
    drop(tmp);
    let load_after = load_average();
    out.insert(
        "load_average".into(),
        json!({ "before": load_before, "after": load_after }),
    );
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    figures.push(figure(
        "machine load (1-minute average) before / after",
        format!("{} / {}", fmt_load(load_before), fmt_load(load_after)),
        format!("{cores} cores; other work skews the figures"),
        None,
    ));
    if json_out {
        outln!("{}", Value::Object(out));
    } else {
        print_table(&figures)?;
    }
    Ok(())
}

/// A directory under `runs/bench/`, removed when dropped (errors too).
struct TempDir(PathBuf);

impl TempDir {
    fn create() -> Result<TempDir> {
        let dir = PathBuf::from(format!("runs/bench/farm-{}", std::process::id()));
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create `{}`", dir.display()))?;
        let dir = dir
            .canonicalize()
            .with_context(|| format!("cannot resolve `{}`", dir.display()))?;
        Ok(TempDir(dir))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
        // `runs/bench` itself goes too if nothing else is in it.
        if let Some(parent) = self.0.parent() {
            let _ = std::fs::remove_dir(parent);
        }
    }
}

/// One row of the final table.
struct Figure {
    what: String,
    value: String,
    goal: String,
    met: Option<bool>,
}

fn figure(
    what: impl Into<String>,
    value: impl Into<String>,
    goal: impl Into<String>,
    met: Option<bool>,
) -> Figure {
    Figure {
        what: what.into(),
        value: value.into(),
        goal: goal.into(),
        met,
    }
}

/// The 1-minute load average (`/proc/loadavg`).
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

fn fmt_load(l: Option<f64>) -> String {
    l.map_or_else(|| "?".into(), |l| format!("{l:.2}"))
}

fn print_table(figures: &[Figure]) -> Result<()> {
    let w = figures
        .iter()
        .map(|f| f.what.chars().count())
        .max()
        .unwrap_or(0);
    let v = figures
        .iter()
        .map(|f| f.value.chars().count())
        .max()
        .unwrap_or(0);
    outln!();
    for f in figures {
        let met = match f.met {
            Some(true) => "met",
            Some(false) => "NOT met",
            None => "",
        };
        let pad_w = w - f.what.chars().count();
        let pad_v = v - f.value.chars().count();
        outln!(
            "{}{}  {}{}  {}{}",
            f.what,
            " ".repeat(pad_w),
            " ".repeat(pad_v),
            f.value,
            f.goal,
            if met.is_empty() {
                String::new()
            } else {
                format!(" ({met})")
            }
        );
    }
    Ok(())
}

/// What one `capfarm sweep` child reported and how long it ran.
#[derive(Debug, Default)]
struct SweepRun {
    /// Wall time of the child process, seconds.
    wall: f64,
    /// The stage line's seconds (computing or loading pre-training and
    /// sampling).
    stage_secs: f64,
    /// Whether both stages came from the cache.
    stages_cached: bool,
    /// Units written.
    units: usize,
    /// The sweep's own aggregate rate, M env steps/s.
    msteps: f64,
    /// PSS samples, when asked for.
    pss: Option<PssPeak>,
}

/// The peak of the summed PSS of a sweep's processes, and what it held.
#[derive(Debug, Default, Clone)]
struct PssPeak {
    samples: usize,
    /// Most workers seen at once.
    most_workers: usize,
    /// Peak of coordinator + workers over the whole run, KiB.
    total_kib: u64,
    /// The coordinator's and each worker's PSS at that peak, KiB.
    coordinator_kib: u64,
    workers_kib: Vec<u64>,
    /// At that peak: shared memory (`Pss_Shmem`, the table segment) of all
    /// processes, and private memory (`Pss_Anon`) of the coordinator and
    /// of all workers, KiB.
    shmem_kib: u64,
    coordinator_anon_kib: u64,
    workers_anon_kib: u64,
}

/// A sweep to run.
struct Sweep<'a> {
    grid: &'a Path,
    sets: Vec<String>,
    out: PathBuf,
    store: PathBuf,
    workers: usize,
    sample_pss: bool,
}

struct Bench {
    exe: PathBuf,
    grid: PathBuf,
    sets: Vec<String>,
    tmp: PathBuf,
    say: bool,
}

impl Bench {
    fn note(&self, msg: String) {
        if self.say {
            errln!("bench farm: {msg}");
        }
    }

    fn sets(&self, extra: &[&str]) -> Vec<String> {
        self.sets
            .iter()
            .cloned()
            .chain(extra.iter().map(|s| s.to_string()))
            .collect()
    }

    fn sweep(&self, s: &Sweep<'_>) -> Result<SweepRun> {
        let mut cmd = Command::new(&self.exe);
        cmd.arg("sweep").arg(s.grid);
        for kv in &s.sets {
            cmd.arg("--set").arg(kv);
        }
        cmd.arg("--out")
            .arg(&s.out)
            .arg("--store")
            .arg(&s.store)
            .arg("--workers")
            .arg(s.workers.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let line = format!(
            "capfarm sweep {}{} --workers {}",
            s.grid.display(),
            s.sets
                .iter()
                .map(|kv| format!(" --set {kv}"))
                .collect::<String>(),
            s.workers
        );
        self.note(format!("running {line}"));
        let started = Instant::now();
        let mut child = cmd
            .spawn()
            .with_context(|| format!("cannot start `{line}`"))?;
        let mut stderr = child
            .stderr
            .take()
            .ok_or_else(|| anyhow!("no stderr pipe for `{line}`"))?;
        let reader = std::thread::spawn(move || {
            let mut text = String::new();
            let _ = stderr.read_to_string(&mut text);
            text
        });
        let mut peak = s.sample_pss.then(PssPeak::default);
        let status = loop {
            if let Some(status) = child
                .try_wait()
                .with_context(|| format!("waiting for `{line}`"))?
            {
                break status;
            }
            match peak.as_mut() {
                Some(p) => {
                    sample(child.id(), p);
                    std::thread::sleep(Duration::from_millis(50));
                }
                None => std::thread::sleep(Duration::from_millis(5)),
            }
        };
        let wall = started.elapsed().as_secs_f64();
        let text = reader
            .join()
            .map_err(|_| anyhow!("the stderr reader of `{line}` panicked"))?;
        if !status.success() {
            let last = text
                .lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("(no output)");
            bail!("`{line}` failed ({status}): {last}");
        }
        let mut r =
            parse_sweep_output(&text).with_context(|| format!("reading the output of `{line}`"))?;
        r.wall = wall;
        r.pss = peak;
        self.note(format!(
            "{} units in {wall:.2} s (stages {} {:.2} s)",
            r.units,
            if r.stages_cached {
                "loaded in"
            } else {
                "computed in"
            },
            r.stage_secs
        ));
        Ok(r)
    }

    /// A store holding the stages of the benchmark grid: the one `full`
    /// filled, or a new one filled by a short warm-up sweep.
    fn cached_store(&self, cached: &mut Option<PathBuf>) -> Result<PathBuf> {
        if let Some(s) = cached {
            return Ok(s.clone());
        }
        let store = self.tmp.join("stages.zarr");
        self.note("computing the grid's stages once (warm-up sweep, 1 trial, 1 episode)".into());
        self.sweep(&Sweep {
            grid: &self.grid,
            sets: self.sets(&["trials=1", "deploy.episodes=1", "deploy.intervals=1"]),
            out: self.tmp.join("warmup.h5"),
            store: store.clone(),
            workers: 2,
            sample_pss: false,
        })?;
        *cached = Some(store.clone());
        Ok(store)
    }

    fn full(&self, cached: &mut Option<PathBuf>) -> Result<(Value, Vec<Figure>)> {
        let store = self.tmp.join("full.zarr");
        let workers = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        let r = self.sweep(&Sweep {
            grid: &self.grid,
            sets: self.sets(&[]),
            out: self.tmp.join("full.h5"),
            store: store.clone(),
            workers,
            sample_pss: false,
        })?;
        if r.stages_cached {
            bail!("the full sweep found its stages cached in a fresh store");
        }
        *cached = Some(store);
        let v = json!({
            "units": r.units, "workers": workers, "wall_s": r.wall,
            "stage_s": r.stage_secs, "m_env_steps_per_s": r.msteps, "goal_s": 300.0,
        });
        let f = vec![
            figure(
                format!(
                    "full grid, {} units, {workers} workers, stages computed: wall",
                    r.units
                ),
                format!("{:.1} s", r.wall),
                "goal ≤ 300 s",
                Some(r.wall <= 300.0),
            ),
            figure(
                "  of which pre-training + sampling",
                format!("{:.1} s", r.stage_secs),
                "",
                None,
            ),
            figure(
                "  deployment rate (sweep's own figure)",
                format!("{:.1} M env steps/s", r.msteps),
                "",
                None,
            ),
        ];
        Ok((v, f))
    }

    fn speedup(&self, cached: &mut Option<PathBuf>) -> Result<(Value, Vec<Figure>)> {
        let store = self.cached_store(cached)?;
        let mut runs = Vec::new();
        for workers in [1usize, 2] {
            runs.push(self.sweep(&Sweep {
                grid: &self.grid,
                sets: self.sets(&["trials=10"]),
                out: self.tmp.join(format!("speedup-{workers}.h5")),
                store: store.clone(),
                workers,
                sample_pss: false,
            })?);
        }
        let (one, two) = (&runs[0], &runs[1]);
        let wall = one.wall / two.wall;
        let deploy = (one.wall - one.stage_secs) / (two.wall - two.stage_secs);
        let v = json!({
            "units": one.units, "trials": 10, "stages": "cached",
            "wall_1_s": one.wall, "wall_2_s": two.wall,
            "stage_1_s": one.stage_secs, "stage_2_s": two.stage_secs,
            "speedup_wall": wall, "speedup_deployment": deploy, "goal": 1.8,
        });
        let f = vec![
            figure(
                format!(
                    "1 → 2 workers, {} units (trials=10, stages cached): wall",
                    one.units
                ),
                format!("{:.2} s → {:.2} s = {wall:.2}×", one.wall, two.wall),
                "goal ≥ 1.8×",
                Some(wall >= 1.8),
            ),
            figure(
                "  deployment only (wall − stage loading)",
                format!(
                    "{:.2} s → {:.2} s = {deploy:.2}×",
                    one.wall - one.stage_secs,
                    two.wall - two.stage_secs
                ),
                "goal ≥ 1.8×",
                Some(deploy >= 1.8),
            ),
        ];
        Ok((v, f))
    }

    fn memory(&self) -> Result<(Value, Vec<Figure>)> {
        let dir = self.tmp.join("memory");
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create `{}`", dir.display()))?;
        let map = dir.join("corridor.toml");
        std::fs::write(&map, corridor_map(MEMORY_NODES))
            .with_context(|| format!("cannot write `{}`", map.display()))?;
        let grid_file = dir.join("grid.toml");
        let grid_text = format!(
            "# capfarm bench farm: {} with a {MEMORY_NODES}-node corridor map\n\
             # and 8 of its configurations (every unit parses the map again).\n\
             include = {}\nexpect_configs = 8\n\n[task]\nmap = \"corridor.toml\"\n\n\
             [grid]\ninit_policies = [\"11\"]\ntrue_capabilities = [\"11\", \"10\", \"01\", \"00\"]\n\
             estimators = [\"action\", \"policy\"]\nexplorations = [\"rlc\"]\n",
            self.grid.display(),
            toml::Value::String(self.grid.display().to_string())
        );
        std::fs::write(&grid_file, grid_text)
            .with_context(|| format!("cannot write `{}`", grid_file.display()))?;
        let sets = self.sets(&[
            "trials=2",
            "pretrain.episodes=20",
            "sampling.episodes=20",
            "deploy.episodes=2000",
            "deploy.intervals=10",
        ]);
        let g = Grid::load(&grid_file, &sets)?;
        let env = g.task.navigation().map_err(|e| anyhow!(e))?;
        let dims = TableDims::of_env(&env);
        drop(env);
        let table_bytes = dims.block_len() as u64 * 4;
        self.note(format!(
            "memory: {} states, table block {:.1} MiB",
            dims.n_states,
            table_bytes as f64 / MIB
        ));
        let store = dir.join("stages.zarr");
        let mut v = Map::new();
        let mut f = Vec::new();
        v.insert("nodes".into(), json!(MEMORY_NODES));
        v.insert("states".into(), json!(dims.n_states));
        v.insert("table_bytes".into(), json!(table_bytes));
        f.push(figure(
            format!(
                "memory: {MEMORY_NODES}-node map, {} states: table block",
                dims.n_states
            ),
            format!("{:.1} MiB", table_bytes as f64 / MIB),
            "≥ 512 MiB",
            Some(table_bytes >= 512 << 20),
        ));
        // Computes the stages (coordinator only for most of it).
        let first = self.sweep(&Sweep {
            grid: &grid_file,
            sets: sets.clone(),
            out: dir.join("stages.h5"),
            store: store.clone(),
            workers: 1,
            sample_pss: true,
        })?;
        let p = first.pss.clone().unwrap_or_default();
        v.insert(
            "stages_run".into(),
            json!({ "workers": 1, "wall_s": first.wall, "stage_s": first.stage_secs, "peak_pss_kib": p.total_kib, "samples": p.samples }),
        );
        f.push(figure(
            "  stages computed (1 worker): peak PSS sum, whole run",
            format!("{:.0} MiB", p.total_kib as f64 / 1024.0),
            "(not a goal)",
            None,
        ));
        for workers in [2usize, 4] {
            let r = self.sweep(&Sweep {
                grid: &grid_file,
                sets: sets.clone(),
                out: dir.join(format!("memory-{workers}.h5")),
                store: store.clone(),
                workers,
                sample_pss: true,
            })?;
            let p = r.pss.clone().unwrap_or_default();
            let goal_kib = (1.2 * table_bytes as f64 / 1024.0) as u64 + 32 * 1024 * workers as u64;
            let mib = |k: u64| format!("{:.0}", k as f64 / 1024.0);
            let list = |w: &[u64]| w.iter().map(|&k| mib(k)).collect::<Vec<_>>().join("+");
            v.insert(
                format!("workers_{workers}"),
                json!({
                    "wall_s": r.wall, "stage_s": r.stage_secs, "samples": p.samples,
                    "most_workers_seen": p.most_workers,
                    "peak_pss_kib": p.total_kib, "coordinator_kib": p.coordinator_kib, "workers_kib": p.workers_kib,
                    "shmem_kib": p.shmem_kib, "coordinator_anon_kib": p.coordinator_anon_kib,
                    "workers_anon_kib": p.workers_anon_kib, "goal_kib": goal_kib,
                }),
            );
            f.push(figure(
                format!("  {workers} workers (stages cached): peak PSS sum"),
                format!(
                    "{} MiB (coordinator {} + workers {})",
                    mib(p.total_kib),
                    mib(p.coordinator_kib),
                    list(&p.workers_kib)
                ),
                format!("goal ≤ {} MiB", mib(goal_kib)),
                Some(p.total_kib <= goal_kib && p.most_workers == workers),
            ));
            f.push(figure(
                "    of which shared tables / coordinator heap / workers' heaps",
                format!(
                    "{} / {} / {} MiB",
                    mib(p.shmem_kib),
                    mib(p.coordinator_anon_kib),
                    mib(p.workers_anon_kib)
                ),
                format!("{} samples, {} workers seen", p.samples, p.most_workers),
                None,
            ));
        }
        Ok((Value::Object(v), f))
    }

    fn overhead(&self, cached: &mut Option<PathBuf>) -> Result<(Value, Vec<Figure>)> {
        let store = self.cached_store(cached)?;
        let extra = ["deploy.episodes=1", "deploy.intervals=1"];
        let workers = 2usize;
        let r = self.sweep(&Sweep {
            grid: &self.grid,
            sets: self.sets(&extra),
            out: self.tmp.join("overhead.h5"),
            store: store.clone(),
            workers,
            sample_pss: false,
        })?;
        let compute = self.in_process_compute(&store, &extra)?;
        let n = r.units.max(1) as f64;
        let overhead = (r.wall - r.stage_secs - compute / workers as f64) / n;
        let v = json!({
            "units": r.units, "workers": workers, "wall_s": r.wall, "stage_s": r.stage_secs,
            "compute_s": compute, "overhead_ms_per_unit": overhead * 1e3,
            "wall_ms_per_unit": r.wall / n * 1e3, "goal_ms": 1.0,
        });
        let f = vec![
            figure(
                format!(
                    "overhead, {} units of 1 episode, {workers} workers: per unit",
                    r.units
                ),
                format!("{:.3} ms", overhead * 1e3),
                "goal ≤ 1 ms",
                Some(overhead <= 1e-3),
            ),
            figure(
                "  wall / stage loading / in-process compute",
                format!("{:.2} s / {:.2} s / {:.2} s", r.wall, r.stage_secs, compute),
                "",
                None,
            ),
        ];
        Ok((v, f))
    }

    /// Seconds to run every unit of the grid (with `extra` overrides) in
    /// this process, one after the other.
    fn in_process_compute(&self, store: &Path, extra: &[&str]) -> Result<f64> {
        let g = Grid::load(&self.grid, &self.sets(extra))?;
        let mut cache = ZarrCache::open(store)?;
        let tables = stages::prepare(&g, &mut cache)?;
        let plan = capfarm_worker::SweepPlan {
            task: g.task.clone(),
            dims: tables.dims,
            specs: g.configs.iter().map(|c| g.spec(c)).collect(),
            dqn: None,
        };
        let view = tables.view();
        let started = Instant::now();
        for c in &g.configs {
            for t in 0..g.trials {
                capfarm_worker::run_unit(&plan, &view, c.id, g.unit_seed(c, t))
                    .map_err(|e| anyhow!("{e}"))?;
            }
        }
        Ok(started.elapsed().as_secs_f64())
    }
}

/// Reads the stage line and the summary line of a sweep's stderr.
fn parse_sweep_output(text: &str) -> Result<SweepRun> {
    let stage = text
        .lines()
        .find(|l| l.starts_with("stages: "))
        .ok_or_else(|| anyhow!("no `stages:` line"))?;
    let stage_secs = between(stage, "(", " s)")
        .ok_or_else(|| anyhow!("cannot read the stage time in `{stage}`"))?;
    let summary = text
        .lines()
        .find(|l| l.contains(" units written in "))
        .ok_or_else(|| anyhow!("no `units written` line"))?;
    let units = summary
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .ok_or_else(|| anyhow!("cannot read the unit count in `{summary}`"))?;
    // `progress::rate_text`: "21.3 M env steps/s", or "3210 env steps/s".
    let msteps = between(summary, " s (", " M env")
        .or_else(|| between(summary, " s (", " env steps/s").map(|r| r / 1e6))
        .ok_or_else(|| anyhow!("cannot read the rate in `{summary}`"))?;
    Ok(SweepRun {
        stage_secs,
        stages_cached: !stage.contains("computed"),
        units,
        msteps,
        ..SweepRun::default()
    })
}

fn between(s: &str, open: &str, close: &str) -> Option<f64> {
    let start = s.find(open)? + open.len();
    let end = start + s[start..].find(close)?;
    s[start..end].trim().parse().ok()
}

/// One PSS sample of `pid` and its children (the workers).
fn sample(pid: u32, peak: &mut PssPeak) {
    let Some(coordinator) = rollup(pid) else {
        return;
    };
    let kids: Vec<Rollup> = children(pid).into_iter().filter_map(rollup).collect();
    let total = coordinator.pss + kids.iter().map(|k| k.pss).sum::<u64>();
    peak.samples += 1;
    peak.most_workers = peak.most_workers.max(kids.len());
    if total > peak.total_kib {
        peak.total_kib = total;
        peak.coordinator_kib = coordinator.pss;
        peak.workers_kib = kids.iter().map(|k| k.pss).collect();
        peak.shmem_kib = coordinator.shmem + kids.iter().map(|k| k.shmem).sum::<u64>();
        peak.coordinator_anon_kib = coordinator.anon;
        peak.workers_anon_kib = kids.iter().map(|k| k.anon).sum();
    }
}

/// Lines of `/proc/<pid>/smaps_rollup`, KiB.
struct Rollup {
    pss: u64,
    anon: u64,
    shmem: u64,
}

fn rollup(pid: u32) -> Option<Rollup> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/smaps_rollup")).ok()?;
    let field = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|n| n.parse::<u64>().ok())
    };
    Some(Rollup {
        pss: field("Pss:")?,
        anon: field("Pss_Anon:").unwrap_or(0),
        shmem: field("Pss_Shmem:").unwrap_or(0),
    })
}

/// The child processes of `pid`, from every thread's `children` file.
fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in tasks.flatten() {
            if let Ok(text) = std::fs::read_to_string(t.path().join("children")) {
                out.extend(
                    text.split_whitespace()
                        .filter_map(|p| p.parse::<u32>().ok()),
                );
            }
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}

/// A corridor of `n` nodes (2 of them doors, side rooms off the corridor's
/// second and fourth node): a map with many states.
fn corridor_map(n: usize) -> String {
    use std::fmt::Write;
    let m = n - 2; // corridor nodes
    let mut s = String::with_capacity(n * 100);
    let _ = writeln!(
        s,
        "# capfarm bench farm: a corridor of {m} nodes and 2 doors."
    );
    let _ = writeln!(
        s,
        "start = \"n0\"\ngoal = \"n{}\"\ndoors = [\"D1\", \"D2\"]\nnodes = [",
        m - 1
    );
    for i in 0..m {
        let _ = writeln!(s, "  {{ name = \"n{i}\", x = {i}, y = 0 }},");
    }
    s += "  { name = \"D1\", x = 1, y = 1 },\n  { name = \"D2\", x = 3, y = 1 },\n]\nedges = [\n";
    for i in 0..m - 1 {
        let _ = writeln!(
            s,
            "  [\"n{i}\", \"n{}\", \"right\"],\n  [\"n{}\", \"n{i}\", \"left\"],",
            i + 1,
            i + 1
        );
    }
    s += "  [\"n1\", \"D1\", \"down\"],\n  [\"D1\", \"n1\", \"up\"],\n";
    s += "  [\"n3\", \"D2\", \"down\"],\n  [\"D2\", \"n3\", \"up\"],\n]\n";
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_sweeps_output() {
        let text = "capfarm sweep x: 108 configurations × 30 trials = 3240 units, 3240 to run, 2 workers → o.h5\n\
                    stages: pre-training computed, sampling computed (12.5 s); pretrain stored 1 of 2 bytes raw (50 % saved)\n\
                    3240 units written in 33.9 s (21.3 M env steps/s); 0 failed, 0 worker deaths (0 units re-run)\n";
        let r = parse_sweep_output(text).unwrap();
        assert_eq!((r.units, r.stages_cached), (3240, false));
        assert_eq!((r.stage_secs, r.msteps), (12.5, 21.3));
        let cached = parse_sweep_output(&text.replace("computed", "cached")).unwrap();
        assert!(cached.stages_cached);
        let slow = parse_sweep_output(&text.replace("21.3 M env", "4200 env")).unwrap();
        assert_eq!(slow.msteps, 0.0042);
    }

    #[test]
    fn the_memory_map_parses_and_is_large() {
        let text = corridor_map(1000);
        let map = capfarm_tasks::navigation::NavigationMap::parse(&text).unwrap();
        assert_eq!((map.nodes().len(), map.n_doors()), (1000, 2));
        // 140,000 nodes × 3 statuses × 2^2 door states × 85 floats per state.
        let dims = TableDims {
            n_states: MEMORY_NODES * 12,
            n_actions: 9,
            n_caps: 2,
        };
        assert!(dims.block_len() * 4 >= 512 << 20);
    }
}
