//! DQN units (feature `dqn`): one deployment trial of `capfarm_dqn`, its
//! online network starting from the initial policy's pre-trained weights,
//! borrowed read-only from the shared block; it learns in private memory.

use crate::plan::DqnPlan;
use crate::UnitError;
use capfarm_dqn::{DqnParams, DqnTrialSpec};
use capfarm_method::{TablesView, TrialOutput, TrialSpec};
use capfarm_tasks::task_def::WithEnv;
use capfarm_tasks::Env;

/// One DQN trial, ready to run on the task's environment.
pub struct DqnUnit<'a, 'b> {
    tables: &'a TablesView<'b>,
    init_weights: &'a [f32],
    spec: DqnTrialSpec,
    seed: u64,
}

impl<'a, 'b> DqnUnit<'a, 'b> {
    /// The unit of configuration `spec` (its estimation and exploration
    /// parameters) with the plan's learner and step budget; `weights` are
    /// the `K + 1` pre-trained networks of the shared block.
    pub fn new(
        plan: &DqnPlan,
        tables: &'a TablesView<'b>,
        weights: &'a [f32],
        spec: &TrialSpec,
    ) -> Result<Self, UnitError> {
        let learner: DqnParams =
            serde_json::from_value(plan.learner.clone()).map_err(UnitError::DqnLearner)?;
        let k = tables.dims.n_combinations();
        let index = spec.init_policy.table_index(k);
        let n = plan.n_params;
        if weights.len() != (k + 1) * n {
            return Err(UnitError::DqnWeights {
                have: weights.len(),
                networks: k + 1,
                n_params: n,
                need: (k + 1) * n,
            });
        }
        Ok(DqnUnit {
            tables,
            init_weights: &weights[index * n..(index + 1) * n],
            spec: trial_spec(spec, learner, plan.steps),
            seed: 0,
        })
    }

    /// The unit with its seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
}

impl WithEnv for DqnUnit<'_, '_> {
    type Output = TrialOutput;
    fn run<E: Env + Send, F: Fn() -> E + Sync>(self, make_env: F) -> TrialOutput {
        capfarm_dqn::run_trial(
            &mut make_env(),
            self.init_weights,
            self.tables,
            &self.spec,
            self.seed,
        )
    }
}

/// The DQN trial spec of a configuration: its estimation and exploration
/// parameters (the method's `TrialSpec`) with the learner and step budget.
pub fn trial_spec(spec: &TrialSpec, learner: DqnParams, steps: u64) -> DqnTrialSpec {
    let d = &spec.deploy;
    DqnTrialSpec {
        estimator: spec.estimator,
        exploration: spec.exploration,
        init_policy: spec.init_policy,
        true_capabilities: spec.true_capabilities,
        prior: spec.prior.clone(),
        deploy: capfarm_dqn::DqnDeployParams {
            steps,
            learner,
            batch_len: d.batch_len,
            kappa: d.kappa,
            kappa_pre: d.kappa_pre,
            thresholds: d.thresholds.clone(),
            belief: d.belief,
            mask_exploitation: d.mask_exploitation,
            intervals: d.intervals,
        },
    }
}
