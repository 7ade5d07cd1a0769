//! The sweep plan shared with every worker.

use capfarm_method::tables::TableDims;
use capfarm_method::{run_trial, TablesView, TrialOutput, TrialSpec};
use capfarm_tasks::TaskDef;
use serde::{Deserialize, Serialize};

/// Everything a worker needs besides the tables themselves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepPlan {
    /// The task, self-contained.
    pub task: TaskDef,
    /// Dimensions of the shared table block.
    pub dims: TableDims,
    /// One spec per configuration, indexed by configuration id.
    pub specs: Vec<TrialSpec>,
}

/// Runs configuration `config`'s trial with `seed` against `tables`.
pub fn run_unit(plan: &SweepPlan, tables: &TablesView<'_>, config: usize, seed: u64) -> Result<TrialOutput, String> {
    let spec = plan
        .specs
        .get(config)
        .ok_or_else(|| format!("configuration {config} is not in the plan (0..{})", plan.specs.len()))?;
    match &plan.task {
        TaskDef::Navigation { .. } => {
            let mut env = plan.task.navigation()?;
            Ok(run_trial(&mut env, tables, spec, seed))
        }
    }
}
