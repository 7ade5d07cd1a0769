//! Why a unit, a worker process or the plan-cache statistics failed (the
//! pool's own failures are [`crate::pool::PoolError`], a malformed result
//! is [`crate::wire::WireError`]).

use std::path::PathBuf;

/// Why one unit could not run. Its text is the failure message the worker
/// sends to the coordinator ([`capfarm_shm::FromWorker::Failed`]).
#[derive(Debug, thiserror::Error)]
pub enum UnitError {
    /// The shared block does not have the plan's length.
    #[error("the shared block holds {have} values, the plan needs {need} ({tables} of tables, {weights} of weights)")]
    BlockLength {
        /// Values in the block.
        have: usize,
        /// Values the plan needs.
        need: usize,
        /// Of which tables.
        tables: usize,
        /// Of which DQN weights.
        weights: usize,
    },
    /// The tables part of the block does not match the plan's dimensions.
    #[error(transparent)]
    Tables(#[from] capfarm_method::TablesError),
    /// The plan's task does not build.
    #[error(transparent)]
    Task(#[from] capfarm_tasks::ParamError),
    /// The shared tables were made for another task shape.
    #[error("the shared tables were made for {tables_states} states × {tables_actions} actions, the plan's task has {task_states} × {task_actions}")]
    Shape {
        /// States of the tables.
        tables_states: usize,
        /// Actions of the tables.
        tables_actions: usize,
        /// States of the task.
        task_states: usize,
        /// Actions of the task.
        task_actions: usize,
    },
    /// A DQN unit was run without the block that holds its weights.
    #[error("a DQN unit needs the pre-trained weights: run it with run_block")]
    NeedsWeights,
    /// A DQN plan reached a build without the `dqn` feature.
    #[error("{}", crate::NO_DQN)]
    NoDqn,
    /// The unit names a configuration the plan does not have.
    #[error("configuration {config} is not in the plan (0..{n})")]
    UnknownConfig {
        /// The configuration asked for.
        config: usize,
        /// Configurations in the plan.
        n: usize,
    },
    /// The plan's DQN learner does not decode.
    #[error("the plan's DQN learner does not decode: {0}")]
    DqnLearner(#[source] serde_json::Error),
    /// The block's weights do not hold `K + 1` networks of the plan's size.
    #[error(
        "the shared block holds {have} weights, {networks} networks of {n_params} need {need}"
    )]
    DqnWeights {
        /// Weights in the block.
        have: usize,
        /// Networks needed (`K + 1`).
        networks: usize,
        /// Parameters per network.
        n_params: usize,
        /// Weights needed.
        need: usize,
    },
    /// The unit's series do not fit the results file's chunk layout.
    #[error(transparent)]
    Chunks(#[from] capfarm_chunk_codec::SeriesMismatch),
    /// The unit panicked (the worker goes on with the next one).
    #[error("{0}")]
    Panicked(String),
}

/// Why a worker process stopped before the coordinator told it to.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// Shared memory (iceoryx2): attaching, a channel.
    #[error(transparent)]
    Shm(#[from] capfarm_shm::ShmError),
    /// The plan in the shared header is refused.
    #[error("worker {index}: {source}")]
    Plan {
        /// The worker's slot.
        index: usize,
        /// Why.
        source: HeaderError,
    },
    /// The plan cannot run here (block length, task, shape).
    #[error("worker {index}: {source}")]
    Unit {
        /// The worker's slot.
        index: usize,
        /// Why.
        source: UnitError,
    },
    /// The plan cache could not be set up.
    #[error(transparent)]
    PlanCache(#[from] capfarm_plan_redis::CacheError),
    /// The plan-cache statistics could not be written or read.
    #[error("worker {index}: {source}")]
    Stats {
        /// The worker's slot.
        index: usize,
        /// Why.
        source: StatsError,
    },
}

/// Why the plan-cache statistics ([`crate::stats`]) could not be written,
/// read or given a directory.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    /// A file or directory operation.
    #[error("{what} `{}`: {source}", path.display())]
    Io {
        /// What was being done ("cannot write plan-cache statistics", …).
        what: &'static str,
        /// Where.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A worker's file does not decode.
    #[error("`{}` does not decode: {source}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// No free directory name in the temporary directory.
    #[error("cannot create a plan-statistics directory in `{}`", base.display())]
    NoDirectory {
        /// The temporary directory.
        base: PathBuf,
    },
}

impl StatsError {
    /// A closure for `map_err` of an I/O error at `path`.
    pub(crate) fn io(
        what: &'static str,
        path: &std::path::Path,
    ) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.to_path_buf();
        move |source| StatsError::Io { what, path, source }
    }
}

/// Why a published header was refused.
#[derive(Debug, thiserror::Error)]
pub enum HeaderError {
    /// It is not a plan.
    #[error("the sweep's plan does not decode: {0}")]
    Decode(#[source] serde_json::Error),
    /// It was made by another version of the unit code.
    #[error("the sweep's plan is for unit code v{plan}, this worker runs v{worker}: run coordinator and workers of the same capfarm build")]
    Version {
        /// The plan's version.
        plan: u32,
        /// This worker's.
        worker: u32,
    },
}
