//! A task definition as plain data: everything needed to build the
//! environment in any process (the coordinator ships it to the workers).
//!
//! Code that must work with every task's environment type, monomorphised
//! (no `dyn Env` in hot loops), implements [`WithEnv`] and hands it to
//! [`TaskDef::with_env`].

use crate::env::Env;
use crate::error::ParamError;
use crate::manipulation::{ManipulationEnv, ManipulationParams, PlanCache};
use crate::navigation::{NavigationEnv, NavigationMap, NavigationParams};
use crate::scavenger::{ScavengerEnv, ScavengerParams};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// A task and its parameters, self-contained (the map included, parsed and
/// validated: it serialises in its compiled form, see [`NavigationMap`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "task", rename_all = "snake_case")]
pub enum TaskDef {
    /// The navigation task (thesis §4.5.1, §5.2).
    Navigation {
        /// The `[task]` table of the grid file.
        params: NavigationParams,
        /// The waypoint graph named by `params.map`.
        map: Arc<NavigationMap>,
    },
    /// The manipulation task (thesis §5.3). Its plan cache is not part of
    /// the definition: it never changes results, so each process chooses
    /// its own ([`TaskDef::with_env`]).
    Manipulation {
        /// The `[task]` table of the grid file.
        params: ManipulationParams,
    },
    /// The Scavenger Hunt (thesis §5.4), in simulation.
    Scavenger {
        /// The `[task]` table of the grid file.
        params: ScavengerParams,
    },
}

/// Work generic over a task's environment type: [`TaskDef::with_env`]
/// calls [`run`](WithEnv::run) with a factory of fresh environments of the
/// task's concrete type.
pub trait WithEnv {
    /// What the work produces.
    type Output;
    /// Does the work; `make_env` returns a fresh environment each call.
    fn run<E: Env + Send, F: Fn() -> E + Sync>(self, make_env: F) -> Self::Output;
}

impl TaskDef {
    /// The task's name as used in grid files and results.
    pub fn name(&self) -> &'static str {
        match self {
            TaskDef::Navigation { .. } => "navigation",
            TaskDef::Manipulation { .. } => "manipulation",
            TaskDef::Scavenger { .. } => "scavenger",
        }
    }

    /// Whether the task asks a motion planner (and so uses a plan cache).
    pub fn uses_plan_cache(&self) -> bool {
        matches!(self, TaskDef::Manipulation { .. })
    }

    /// Builds the navigation environment (errors name the reason; another
    /// task is an error).
    pub fn navigation(&self) -> Result<NavigationEnv, ParamError> {
        match self {
            TaskDef::Navigation { params, map } => {
                NavigationEnv::new(Arc::clone(map), params.clone())
            }
            other => Err(ParamError::WrongTask {
                is: other.name(),
                wanted: "navigation",
            }),
        }
    }

    /// Builds the manipulation environment on `cache` (errors name the
    /// reason; another task is an error).
    pub fn manipulation(&self, cache: Arc<PlanCache>) -> Result<ManipulationEnv, ParamError> {
        match self {
            TaskDef::Manipulation { params } => ManipulationEnv::new(params.clone(), cache),
            other => Err(ParamError::WrongTask {
                is: other.name(),
                wanted: "manipulation",
            }),
        }
    }

    /// Builds the Scavenger Hunt environment (errors name the reason;
    /// another task is an error).
    pub fn scavenger(&self) -> Result<ScavengerEnv, ParamError> {
        match self {
            TaskDef::Scavenger { params } => ScavengerEnv::new(params.clone()),
            other => Err(ParamError::WrongTask {
                is: other.name(),
                wanted: "scavenger",
            }),
        }
    }

    /// Validates the task, then runs `work` with a factory of its
    /// environments. `cache` is the plan cache of tasks that plan (every
    /// environment made shares it); other tasks ignore it.
    pub fn with_env<W: WithEnv>(
        &self,
        cache: &Arc<PlanCache>,
        work: W,
    ) -> Result<W::Output, ParamError> {
        Ok(self.prototype(cache)?.with_env(work))
    }

    /// Builds the task's environment once (parsing and validating it), to
    /// be cloned for every trial: see [`EnvPrototype`].
    pub fn prototype(&self, cache: &Arc<PlanCache>) -> Result<EnvPrototype, ParamError> {
        Ok(match self {
            TaskDef::Navigation { .. } => EnvPrototype::Navigation(self.navigation()?),
            TaskDef::Manipulation { .. } => {
                EnvPrototype::Manipulation(self.manipulation(Arc::clone(cache))?)
            }
            TaskDef::Scavenger { .. } => EnvPrototype::Scavenger(self.scavenger()?),
        })
    }

    /// The task's shape: (states, actions, capability names).
    pub fn shape(&self) -> Result<TaskShape, ParamError> {
        // Building a manipulation environment computes no plan: a cache
        // that holds nothing is enough.
        Ok(self.prototype(&Arc::new(PlanCache::in_process(0)))?.shape())
    }
}

/// The sizes and capability names of a task.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TaskShape {
    /// Number of states `|S|`.
    pub n_states: usize,
    /// Number of actions `|A|`.
    pub n_actions: usize,
    /// Capability names, in bit order.
    pub capabilities: Vec<&'static str>,
}

/// A built environment of any task, cloned for each piece of work (a
/// clone shares the parsed task definition, so it is cheap).
#[derive(Debug, Clone)]
pub enum EnvPrototype {
    /// The navigation task.
    Navigation(crate::navigation::NavigationEnv),
    /// The manipulation task.
    Manipulation(crate::manipulation::ManipulationEnv),
    /// The Scavenger Hunt.
    Scavenger(crate::scavenger::ScavengerEnv),
}

impl EnvPrototype {
    /// Runs `work` on clones of this environment, monomorphised.
    pub fn with_env<W: WithEnv>(&self, work: W) -> W::Output {
        match self {
            EnvPrototype::Navigation(env) => work.run(|| env.clone()),
            EnvPrototype::Manipulation(env) => work.run(|| env.clone()),
            EnvPrototype::Scavenger(env) => work.run(|| env.clone()),
        }
    }

    /// The environment's shape: (states, actions, capability names).
    pub fn shape(&self) -> TaskShape {
        fn of<E: Env>(env: &E) -> TaskShape {
            TaskShape {
                n_states: env.n_states(),
                n_actions: env.n_actions(),
                capabilities: env.capability_names().to_vec(),
            }
        }
        match self {
            EnvPrototype::Navigation(env) => of(env),
            EnvPrototype::Manipulation(env) => of(env),
            EnvPrototype::Scavenger(env) => of(env),
        }
    }
}
