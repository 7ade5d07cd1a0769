//! The sweep header the store's unit tests write (one configuration, one
//! trial of one episode).

use super::{ConfigMeta, SweepHeader};

/// A header of one navigation configuration.
pub(crate) fn one_config() -> SweepHeader {
    SweepHeader {
        capfarm_version: "test".into(),
        grid: "g".into(),
        grid_hash: "h".into(),
        grid_toml: "name = \"g\"\n".into(),
        capabilities: vec!["c".into()],
        configs: vec![ConfigMeta {
            id: 0,
            task: "navigation".into(),
            algorithm: "q".into(),
            init_policy: "1".into(),
            true_capabilities: vec![1],
            estimator: "action".into(),
            exploration: "rl".into(),
            params: Vec::new(),
        }],
        trials: 1,
        episodes: 1,
        intervals: 1,
    }
}
