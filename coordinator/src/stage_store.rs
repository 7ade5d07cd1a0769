//! The Zarr cache of the stages (`capfarm_policy_store`), behind
//! [`StageCache`]. Array names: `q` f32 `[K+1, S, A]` under kind
//! `pretrain`; `action_counts` u64 `[K, A]` and `state_counts` u64 `[K, S]`
//! under kind `sampling` (docs/results.md).

use crate::grid::Grid;
use crate::stages::StageCache;
use anyhow::{bail, Result};
use capfarm_method::pretrain::SampleCounts;
use capfarm_method::tables::TableDims;
use capfarm_policy_store::{ArrayData, NamedArray, PolicyStore, SavedSize, Stage};
use serde_json::{json, Map, Value};
use std::path::Path;

/// Stages cached in a Zarr v3 store; remembers what it saved.
pub struct ZarrCache {
    store: PolicyStore,
    /// Sizes of the stages saved by this process.
    pub saved: Vec<(String, SavedSize)>,
}

impl ZarrCache {
    /// Opens (or creates) the store at `path`.
    pub fn open(path: &Path) -> Result<ZarrCache> {
        let store = PolicyStore::open(path).map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(ZarrCache {
            store,
            saved: Vec::new(),
        })
    }

    fn array(stage: &Stage, name: &str, shape: &[u64]) -> Result<ArrayData> {
        let a = stage.arrays.iter().find(|a| a.name == name);
        match a {
            Some(a) if a.shape == shape => Ok(a.data.clone()),
            Some(a) => bail!(
                "policy store: {}/{} array `{name}` has shape {:?}, this task needs {:?}",
                stage.kind,
                stage.key,
                a.shape,
                shape
            ),
            None => bail!(
                "policy store: {}/{} has no array `{name}`",
                stage.kind,
                stage.key
            ),
        }
    }

    fn save(
        &mut self,
        kind: &str,
        key: &str,
        attributes: Map<String, Value>,
        arrays: Vec<NamedArray>,
    ) -> Result<()> {
        let stage = Stage {
            kind: kind.into(),
            key: key.into(),
            attributes,
            arrays,
        };
        let size = self
            .store
            .save(&stage)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        self.saved.push((kind.to_string(), size));
        Ok(())
    }
}

fn attributes(grid: &Grid, what: Value) -> Map<String, Value> {
    let mut m = Map::new();
    m.insert("task".into(), json!(grid.task.name()));
    m.insert("capabilities".into(), json!(grid.capabilities));
    m.insert("seed".into(), json!(grid.seed));
    m.insert("params".into(), what);
    m.insert("capfarm_version".into(), json!(env!("CARGO_PKG_VERSION")));
    m
}

impl StageCache for ZarrCache {
    fn load_q(&mut self, key: &str, d: TableDims) -> Result<Option<Vec<f32>>> {
        let Some(stage) = self
            .store
            .load("pretrain", key)
            .map_err(|e| anyhow::anyhow!("{e}"))?
        else {
            return Ok(None);
        };
        let shape = [
            d.n_combinations() as u64 + 1,
            d.n_states as u64,
            d.n_actions as u64,
        ];
        match Self::array(&stage, "q", &shape)? {
            ArrayData::F32(v) => Ok(Some(v)),
            _ => bail!("policy store: pretrain/{key} array `q` is not float32"),
        }
    }

    fn save_q(&mut self, key: &str, d: TableDims, q: &[f32], grid: &Grid) -> Result<()> {
        let shape = vec![
            d.n_combinations() as u64 + 1,
            d.n_states as u64,
            d.n_actions as u64,
        ];
        let arrays = vec![NamedArray {
            name: "q".into(),
            shape,
            data: ArrayData::F32(q.to_vec()),
        }];
        let attrs = attributes(grid, json!(grid.pretrain));
        self.save("pretrain", key, attrs, arrays)
    }

    fn load_counts(&mut self, key: &str, d: TableDims) -> Result<Option<SampleCounts>> {
        let Some(stage) = self
            .store
            .load("sampling", key)
            .map_err(|e| anyhow::anyhow!("{e}"))?
        else {
            return Ok(None);
        };
        let k = d.n_combinations() as u64;
        let a = Self::array(&stage, "action_counts", &[k, d.n_actions as u64])?;
        let s = Self::array(&stage, "state_counts", &[k, d.n_states as u64])?;
        match (a, s) {
            (ArrayData::U64(actions), ArrayData::U64(states)) => {
                Ok(Some(SampleCounts { actions, states }))
            }
            _ => bail!("policy store: sampling/{key} counts are not uint64"),
        }
    }

    fn save_counts(
        &mut self,
        key: &str,
        d: TableDims,
        c: &SampleCounts,
        grid: &Grid,
    ) -> Result<()> {
        let k = d.n_combinations() as u64;
        let arrays = vec![
            NamedArray {
                name: "action_counts".into(),
                shape: vec![k, d.n_actions as u64],
                data: ArrayData::U64(c.actions.clone()),
            },
            NamedArray {
                name: "state_counts".into(),
                shape: vec![k, d.n_states as u64],
                data: ArrayData::U64(c.states.clone()),
            },
        ];
        let attrs = attributes(grid, json!(grid.sampling));
        self.save("sampling", key, attrs, arrays)
    }
}
