//! The four parts of `capfarm bench farm` (the module docs of
//! [`super`]): `full`, `speedup`, `memory`, `overhead`.

use super::child::Sweep;
use super::{figure, Bench, Figure};
use crate::grid::Grid;
use crate::stage_store::ZarrCache;
use crate::stages;
use anyhow::{anyhow, bail, Context, Result};
use capfarm_method::tables::TableDims;
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Nodes of the memory benchmark's map (2 of them doors).
const MEMORY_NODES: usize = 140_000;
const MIB: f64 = 1024.0 * 1024.0;

impl Bench {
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

    pub(super) fn full(&self, cached: &mut Option<PathBuf>) -> Result<(Value, Vec<Figure>)> {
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

    pub(super) fn speedup(&self, cached: &mut Option<PathBuf>) -> Result<(Value, Vec<Figure>)> {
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

    pub(super) fn memory(&self) -> Result<(Value, Vec<Figure>)> {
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

    pub(super) fn overhead(&self, cached: &mut Option<PathBuf>) -> Result<(Value, Vec<Figure>)> {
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
