//! A task definition as plain data: everything needed to build the
//! environment in any process (the coordinator ships it to the workers).

use crate::navigation::{NavigationEnv, NavigationMap, NavigationParams};
use serde::{Deserialize, Serialize};

/// A task and its parameters, self-contained (the map's text included).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "task", rename_all = "snake_case")]
pub enum TaskDef {
    /// The navigation task (thesis §4.5.1, §5.2).
    Navigation {
        /// The `[task]` table of the grid file.
        params: NavigationParams,
        /// The map file's text.
        map_text: String,
    },
}

impl TaskDef {
    /// The task's name as used in grid files and results.
    pub fn name(&self) -> &'static str {
        match self {
            TaskDef::Navigation { .. } => "navigation",
        }
    }

    /// Builds the navigation environment (errors name the reason).
    pub fn navigation(&self) -> Result<NavigationEnv, String> {
        match self {
            TaskDef::Navigation { params, map_text } => {
                let map = NavigationMap::parse(map_text).map_err(|e| format!("map `{}`: {e}", params.map))?;
                NavigationEnv::new(map, params.clone())
            }
        }
    }
}
