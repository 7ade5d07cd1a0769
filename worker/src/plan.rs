//! The sweep plan shared with every worker, the plan-cache choice, and the
//! [`UnitRunner`] a process runs its units with.

use crate::UnitError;
use capfarm_method::tables::TableDims;
use capfarm_method::{run_trial, TablesView, TrialOutput, TrialSpec};
use capfarm_plan_redis::CacheError;
use capfarm_planner::{CacheSettings, CacheStats, PlanCache};
use capfarm_tasks::task_def::{EnvPrototype, WithEnv};
use capfarm_tasks::{Env, TaskDef};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

/// The one line a build without the `dqn` feature answers a DQN plan with.
pub const NO_DQN: &str = "this capfarm was built without DQN: build it with the `dqn` cargo feature (`eval \"$(bash scripts/setup-torch.sh --env)\"`, then `cargo build --release --features dqn`; docs/dqn-farm.md)";

/// Entries of the in-process plan-cache tier: the whole key space (4096
/// layouts × 2 perceptions × 16 questions), so a long-lived process never
/// evicts.
pub const DEFAULT_LOCAL_CAPACITY: usize = 1 << 17;

/// Everything a worker needs besides the tables themselves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepPlan {
    /// The task, self-contained.
    pub task: TaskDef,
    /// Dimensions of the shared table block.
    pub dims: TableDims,
    /// One spec per configuration, indexed by configuration id (for DQN
    /// the estimation and exploration parameters; `deploy.episodes` is
    /// then the results file's room, the step budget).
    pub specs: Vec<TrialSpec>,
    /// `Some` for a DQN sweep: the units run `capfarm_dqn::run_trial`, and
    /// the shared block holds the pre-trained weights after the tables.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dqn: Option<DqnPlan>,
}

/// What a DQN unit needs besides the tables: the learner and the shape of
/// the pre-trained networks whose weights follow the tables in the shared
/// block (`[K+1][n_params]` f32, the layout of `capfarm_dqn`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DqnPlan {
    /// The grid's `[dqn]` section (`capfarm_dqn::DqnParams`), as JSON:
    /// decoded by the worker's `dqn` feature, so a worker built without it
    /// still reads the plan and refuses its units with one line.
    pub learner: serde_json::Value,
    /// Network inputs (the task's observation features).
    pub inputs: usize,
    /// Network outputs (`|A|`).
    pub outputs: usize,
    /// Weights per network.
    pub n_params: usize,
    /// Deployment step budget per trial.
    pub steps: u64,
}

impl SweepPlan {
    /// Values in the shared block: the tables, then (DQN) the weights of
    /// the `K + 1` pre-trained networks.
    pub fn block_len(&self) -> usize {
        self.dims.block_len() + self.weights_len()
    }

    /// Values of the pre-trained weights in the shared block (0 unless DQN).
    pub fn weights_len(&self) -> usize {
        self.dqn
            .as_ref()
            .map_or(0, |d| (self.dims.n_combinations() + 1) * d.n_params)
    }

    /// Splits a shared block into the tables and the pre-trained weights
    /// (empty unless DQN); fails if its length does not match the plan.
    pub fn split_block<'b>(
        &self,
        block: &'b [f32],
    ) -> Result<(TablesView<'b>, &'b [f32]), UnitError> {
        if block.len() != self.block_len() {
            return Err(UnitError::BlockLength {
                have: block.len(),
                need: self.block_len(),
                tables: self.dims.block_len(),
                weights: self.weights_len(),
            });
        }
        let (tables, weights) = block.split_at(self.dims.block_len());
        Ok((TablesView::new(self.dims, tables)?, weights))
    }
}

/// Where a process gets motion plans from (`--plan-cache`). Never changes
/// results: the cache holds candidate lists, the caller's seeded RNG picks.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanCacheChoice {
    /// No cache: every lookup runs the planner (for measurements).
    Off,
    /// The in-process tier only (the default).
    #[default]
    Memory,
    /// The in-process tier in front of Redis at this URL
    /// (`redis://[user:password@]host:port/db`), shared by every process.
    Redis(String),
}

impl PlanCacheChoice {
    /// Parses `off`, `memory` or a `redis://` URL; the error is one line
    /// (and holds no password).
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "off" => Ok(PlanCacheChoice::Off),
            "memory" => Ok(PlanCacheChoice::Memory),
            url if url.starts_with("redis://") => {
                capfarm_plan_redis::check_url(url).map(|()| PlanCacheChoice::Redis(url.to_string()))
            }
            other => Err(format!(
                "--plan-cache `{}`: expected off, memory or redis://[user:password@]host:port/db",
                capfarm_plan_redis::redact_url(other)
            )),
        }
    }

    /// How it reads in output: `off`, `memory`, or the URL with its
    /// password redacted.
    pub fn describe(&self) -> String {
        match self {
            PlanCacheChoice::Off => "off".into(),
            PlanCacheChoice::Memory => "memory".into(),
            PlanCacheChoice::Redis(url) => capfarm_plan_redis::redact_url(url),
        }
    }

    /// What workers may be told through shared memory: the choice with the
    /// Redis password taken out, and the password (handed to the worker
    /// processes in [`PASSWORD_ENV`], never in shared memory or output).
    pub fn without_password(&self) -> (PlanCacheChoice, Option<String>) {
        match self {
            PlanCacheChoice::Redis(url) => {
                let (bare, password) = capfarm_plan_redis::split_password(url);
                (PlanCacheChoice::Redis(bare), password)
            }
            other => (other.clone(), None),
        }
    }

    /// The choice a worker received, with the password of [`PASSWORD_ENV`]
    /// (if set) put back.
    pub fn with_password_from_env(&self) -> PlanCacheChoice {
        match (self, std::env::var(PASSWORD_ENV)) {
            (PlanCacheChoice::Redis(url), Ok(pw)) if !pw.is_empty() => {
                PlanCacheChoice::Redis(capfarm_plan_redis::with_password(url, &pw))
            }
            (other, _) => other.clone(),
        }
    }

    /// Builds the cache for task `namespace`; with Redis, connects now and
    /// fails with one line naming the URL (password redacted) and how to
    /// start Redis or do without.
    pub fn connect(&self, namespace: &str) -> Result<PlanCache, CacheError> {
        match self {
            PlanCacheChoice::Off => Ok(PlanCache::in_process(0)),
            PlanCacheChoice::Memory => Ok(PlanCache::in_process(DEFAULT_LOCAL_CAPACITY)),
            PlanCacheChoice::Redis(url) => capfarm_plan_redis::connect(
                &CacheSettings {
                    redis_url: Some(url.clone()),
                    local_capacity: DEFAULT_LOCAL_CAPACITY,
                },
                namespace,
            ),
        }
    }
}

/// The environment variable that carries the Redis password from the
/// coordinator to its worker processes (docs/reliability.md).
pub const PASSWORD_ENV: &str = "CAPFARM_REDIS_PASSWORD";

/// Bump when what a unit computes changes — the deployment (the method's
/// trial, estimators, exploration, metrics, the DQN learner's trial) or a
/// task's environment — and record the new output in the coordinator's
/// unit fingerprint test, which fails until then. A results file records
/// it (`code_versions`, docs/results.md) and is continued only by the same
/// version; a worker refuses a plan of another version.
pub const UNIT_CODE_VERSION: u32 = 1;

/// What the coordinator publishes in the table segment's header: the plan
/// plus how workers get motion plans. Serde reads a bare [`SweepPlan`] as
/// one (cache: the default, no statistics, version 0), which
/// [`WorkerHeader::decode`] then refuses as another unit code's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkerHeader {
    /// The [`UNIT_CODE_VERSION`] of the coordinator that made the plan (0:
    /// a coordinator from before it was sent). A worker runs only its own.
    #[serde(default)]
    pub unit_code_version: u32,
    /// The sweep plan.
    #[serde(flatten)]
    pub plan: SweepPlan,
    /// The plan-cache choice of every worker.
    #[serde(default)]
    pub plan_cache: PlanCacheChoice,
    /// Where each worker keeps its plan-cache statistics
    /// (`worker-<pid>.json`, rewritten after every unit); `None`: nowhere.
    #[serde(default)]
    pub stats_dir: Option<PathBuf>,
    /// The results file's chunk layout: workers send each unit's episode
    /// series encoded as its chunks (see `wire`); `None`: raw.
    #[serde(default)]
    pub chunks: Option<capfarm_chunk_codec::ChunkLayout>,
}

impl WorkerHeader {
    /// The header of `plan` made by this build: the default plan cache, no
    /// statistics, raw series.
    pub fn new(plan: SweepPlan) -> WorkerHeader {
        WorkerHeader {
            unit_code_version: UNIT_CODE_VERSION,
            plan,
            plan_cache: PlanCacheChoice::default(),
            stats_dir: None,
            chunks: None,
        }
    }

    /// What is published: the header as JSON.
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).expect("a header always encodes")
    }

    /// Decodes a published header; refuses one made by a coordinator whose
    /// units compute something else ([`UNIT_CODE_VERSION`]): its results
    /// would mix with those of this worker's code.
    pub fn decode(bytes: &[u8]) -> Result<WorkerHeader, crate::HeaderError> {
        let h: WorkerHeader = serde_json::from_slice(bytes).map_err(crate::HeaderError::Decode)?;
        if h.unit_code_version != UNIT_CODE_VERSION {
            return Err(crate::HeaderError::Version {
                plan: h.unit_code_version,
                worker: UNIT_CODE_VERSION,
            });
        }
        Ok(h)
    }
}

/// Runs units of one plan in one process: the plan cache is made once and
/// shared by every unit (each unit still gets a fresh environment, so a
/// unit's numbers depend only on its seed).
pub struct UnitRunner<'p> {
    plan: &'p SweepPlan,
    cache: Arc<PlanCache>,
    /// The task's environment, built once and cloned per unit.
    proto: EnvPrototype,
}

impl<'p> UnitRunner<'p> {
    /// A runner on `cache` (used only by tasks that plan). Checks that the
    /// plan's task matches its table dimensions.
    pub fn new(plan: &'p SweepPlan, cache: Arc<PlanCache>) -> Result<Self, UnitError> {
        let proto = plan.task.prototype(&cache)?;
        let shape = proto.shape();
        if shape.n_states != plan.dims.n_states || shape.n_actions != plan.dims.n_actions {
            return Err(UnitError::Shape {
                tables_states: plan.dims.n_states,
                tables_actions: plan.dims.n_actions,
                task_states: shape.n_states,
                task_actions: shape.n_actions,
            });
        }
        Ok(UnitRunner { plan, cache, proto })
    }

    /// Runs configuration `config`'s trial with `seed` against `tables`.
    pub fn run(
        &self,
        tables: &TablesView<'_>,
        config: usize,
        seed: u64,
    ) -> Result<TrialOutput, UnitError> {
        if self.plan.dqn.is_some() {
            return Err(UnitError::NeedsWeights);
        }
        let spec = self.spec(config)?;
        Ok(self.proto.with_env(Trial { tables, spec, seed }))
    }

    /// Runs configuration `config`'s trial with `seed` against a whole
    /// shared block (tables, and for DQN the pre-trained weights), as
    /// [`SweepPlan::split_block`] splits it.
    pub fn run_block(
        &self,
        block: &[f32],
        config: usize,
        seed: u64,
    ) -> Result<TrialOutput, UnitError> {
        let (tables, weights) = self.plan.split_block(block)?;
        match &self.plan.dqn {
            None => self.run(&tables, config, seed),
            Some(dqn) => self.run_dqn(dqn, &tables, weights, config, seed),
        }
    }

    #[cfg(feature = "dqn")]
    fn run_dqn(
        &self,
        dqn: &DqnPlan,
        tables: &TablesView<'_>,
        weights: &[f32],
        config: usize,
        seed: u64,
    ) -> Result<TrialOutput, UnitError> {
        let spec = self.spec(config)?;
        let unit = crate::dqn::DqnUnit::new(dqn, tables, weights, spec)?;
        Ok(self.proto.with_env(unit.with_seed(seed)))
    }

    #[cfg(not(feature = "dqn"))]
    fn run_dqn(
        &self,
        _: &DqnPlan,
        _: &TablesView<'_>,
        _: &[f32],
        _: usize,
        _: u64,
    ) -> Result<TrialOutput, UnitError> {
        Err(UnitError::NoDqn)
    }

    fn spec(&self, config: usize) -> Result<&TrialSpec, UnitError> {
        self.plan.specs.get(config).ok_or(UnitError::UnknownConfig {
            config,
            n: self.plan.specs.len(),
        })
    }

    /// The plan cache's statistics so far (all units of this runner).
    pub fn cache_stats(&self) -> CacheStats {
        self.cache.stats()
    }
}

/// One trial as work generic over the environment type.
struct Trial<'a, 'b> {
    tables: &'a TablesView<'b>,
    spec: &'a TrialSpec,
    seed: u64,
}

impl WithEnv for Trial<'_, '_> {
    type Output = TrialOutput;
    fn run<E: Env + Send, F: Fn() -> E + Sync>(self, make_env: F) -> TrialOutput {
        run_trial(&mut make_env(), self.tables, self.spec, self.seed)
    }
}

/// Runs configuration `config`'s trial with `seed` against `tables`, with a
/// fresh in-process plan cache (what `capfarm trial` and tests use; a
/// worker keeps one [`UnitRunner`] instead).
pub fn run_unit(
    plan: &SweepPlan,
    tables: &TablesView<'_>,
    config: usize,
    seed: u64,
) -> Result<TrialOutput, UnitError> {
    UnitRunner::new(
        plan,
        Arc::new(PlanCache::in_process(DEFAULT_LOCAL_CAPACITY)),
    )?
    .run(tables, config, seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_cache_choices_parse() {
        assert_eq!(PlanCacheChoice::parse("off"), Ok(PlanCacheChoice::Off));
        assert_eq!(
            PlanCacheChoice::parse("memory"),
            Ok(PlanCacheChoice::Memory)
        );
        assert_eq!(
            PlanCacheChoice::parse("redis://127.0.0.1:6379/0"),
            Ok(PlanCacheChoice::Redis("redis://127.0.0.1:6379/0".into()))
        );
        let e = PlanCacheChoice::parse("http://u:secret@h/0").unwrap_err();
        assert!(
            e.contains("expected off, memory or redis://") && !e.contains("secret"),
            "{e}"
        );
        let r = PlanCacheChoice::Redis("redis://u:secret@h:1/0".into());
        assert!(!r.describe().contains("secret"), "{}", r.describe());
    }

    /// A plan as JSON, without the header's fields.
    const BARE_PLAN: &str = r#"{"task":{"task":"manipulation","params":{"max_steps":1,"max_empty_slots":4,
            "human_improve_prob":0.9,"rewards":{"place":-1,"ask_swap_answered":-0.1,"swap":-2,
            "no_change":-10,"human_idle":-5,"goal":50},"actions":{}}},
            "dims":{"n_states":1,"n_actions":1,"n_caps":1},"specs":[]}"#;

    #[test]
    fn a_worker_runs_only_plans_of_its_own_unit_code() {
        let plan: SweepPlan = serde_json::from_str(BARE_PLAN).unwrap();
        let h = WorkerHeader::new(plan.clone());
        assert_eq!(WorkerHeader::decode(&h.to_json()).unwrap(), h);
        // A coordinator of other unit code, or one from before the version
        // was sent (a bare plan).
        for bytes in [
            WorkerHeader {
                unit_code_version: UNIT_CODE_VERSION + 1,
                ..h.clone()
            }
            .to_json(),
            serde_json::to_vec(&plan).unwrap(),
        ] {
            let e = WorkerHeader::decode(&bytes).unwrap_err().to_string();
            assert!(
                e.contains(&format!("this worker runs v{UNIT_CODE_VERSION}")),
                "{e}"
            );
        }
        let e = WorkerHeader::decode(b"{").unwrap_err().to_string();
        assert!(e.contains("does not decode"), "{e}");
    }

    #[test]
    fn a_bare_plan_decodes_as_a_header_with_the_default_cache() {
        let h: WorkerHeader = serde_json::from_str(BARE_PLAN).unwrap();
        assert_eq!(
            (&h.plan_cache, &h.stats_dir, &h.chunks),
            (&PlanCacheChoice::Memory, &None, &None)
        );
        let again: WorkerHeader =
            serde_json::from_str(&serde_json::to_string(&h).unwrap()).unwrap();
        assert_eq!(again, h);
    }
}
