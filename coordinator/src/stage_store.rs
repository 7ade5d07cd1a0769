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

/// The stage kind of pre-trained DQN weights: array `weights` f32
/// `[K+1, n_params]` (docs/zarr-store.md).
#[cfg_attr(not(feature = "dqn"), allow(dead_code))]
pub const DQN_KIND: &str = "dqn_pretrain";

/// Stages cached in a Zarr v3 store; remembers what it saved.
pub struct ZarrCache {
    store: PolicyStore,
    /// Sizes of the stages saved by this process.
    pub saved: Vec<(String, SavedSize)>,
}

impl ZarrCache {
    /// Opens (or creates) the store at `path`.
    pub fn open(path: &Path) -> Result<ZarrCache> {
        let store = PolicyStore::open(path).map_err(|e| match e {
            // A path that is no capfarm store (a file, another program's
            // Zarr) was given where the store goes: bad input (exit 2).
            capfarm_policy_store::StoreError::NotAStore { .. }
            | capfarm_policy_store::StoreError::UnsupportedVersion { .. } => {
                crate::exit::BadInput::wrap(anyhow::anyhow!("{e}"))
            }
            e => anyhow::anyhow!("{e}"),
        })?;
        Ok(ZarrCache {
            store,
            saved: Vec::new(),
        })
    }

    /// Takes array `name` of `shape` out of `stage`.
    fn take_array(stage: &mut Stage, name: &str, shape: &[u64]) -> Result<ArrayData> {
        let i = stage.arrays.iter().position(|a| a.name == name);
        match i.map(|i| &stage.arrays[i]) {
            Some(a) if a.shape == shape => Ok(stage.arrays.swap_remove(i.expect("found")).data),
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

/// The shape of the pre-trained Q-tables, `[K+1, S, A]`.
fn q_shape(d: TableDims) -> [u64; 3] {
    [
        d.n_combinations() as u64 + 1,
        d.n_states as u64,
        d.n_actions as u64,
    ]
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

/// A damaged entry (a flipped bit, a truncated chunk: the store's checks)
/// is a miss: one warning line naming it, and the stage is computed again
/// and saved over it — the same bits, as every stage is deterministic in
/// its key; other errors stay errors.
fn damaged_is_miss<T>(
    r: std::result::Result<T, capfarm_policy_store::StoreError>,
    miss: T,
) -> Result<T> {
    match r {
        Err(capfarm_policy_store::StoreError::DamagedEntry {
            kind,
            key,
            path,
            reason,
        }) => {
            crate::out::errln!(
                "warning: {}: damaged policy-store entry {kind}/{key} ({reason}): computing it again",
                path.display()
            );
            Ok(miss)
        }
        r => r.map_err(|e| anyhow::anyhow!("{e}")),
    }
}

impl StageCache for ZarrCache {
    fn has_q(&mut self, key: &str, d: TableDims) -> Result<bool> {
        // Decoded here, not only when the tables are filled: a damaged
        // entry is then still a miss.
        damaged_is_miss(
            self.store.verify_f32("pretrain", key, "q", &q_shape(d)),
            false,
        )
    }

    fn load_q_into(&mut self, key: &str, d: TableDims, out: &mut [f32]) -> Result<bool> {
        self.store
            .load_f32_into("pretrain", key, "q", &q_shape(d), out)
            .map_err(|e| anyhow::anyhow!("{e}"))
    }

    fn save_q(&mut self, key: &str, d: TableDims, q: &[f32], grid: &Grid) -> Result<()> {
        let arrays = vec![NamedArray {
            name: "q".into(),
            shape: q_shape(d).to_vec(),
            data: ArrayData::F32(q.to_vec()),
        }];
        #[allow(irrefutable_let_patterns)]
        let crate::grid::Algo::Q { pretrain, .. } = &grid.algo
        else {
            bail!("save_q: grid `{}` has no tabular pre-training", grid.name)
        };
        let attrs = attributes(grid, json!(pretrain));
        self.save("pretrain", key, attrs, arrays)
    }

    fn load_weights_into(&mut self, key: &str, n_params: usize, out: &mut [f32]) -> Result<bool> {
        let policies = (out.len() / n_params.max(1)) as u64;
        damaged_is_miss(
            self.store
                .load_f32_into(DQN_KIND, key, "weights", &[policies, n_params as u64], out),
            false,
        )
    }

    fn save_weights(
        &mut self,
        key: &str,
        n_params: usize,
        weights: &[f32],
        attributes: Map<String, Value>,
    ) -> Result<()> {
        let arrays = vec![NamedArray {
            name: "weights".into(),
            shape: vec![(weights.len() / n_params.max(1)) as u64, n_params as u64],
            data: ArrayData::F32(weights.to_vec()),
        }];
        self.save(DQN_KIND, key, attributes, arrays)
    }

    fn load_counts(&mut self, key: &str, d: TableDims) -> Result<Option<SampleCounts>> {
        let Some(mut stage) = damaged_is_miss(self.store.load("sampling", key), None)? else {
            return Ok(None);
        };
        let k = d.n_combinations() as u64;
        let a = Self::take_array(&mut stage, "action_counts", &[k, d.n_actions as u64])?;
        let s = Self::take_array(&mut stage, "state_counts", &[k, d.n_states as u64])?;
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
        #[allow(irrefutable_let_patterns)]
        let crate::grid::Algo::Q { sampling, .. } = &grid.algo
        else {
            bail!("save_counts: grid `{}` has no sampling", grid.name)
        };
        let attrs = attributes(grid, json!(sampling));
        self.save("sampling", key, attrs, arrays)
    }
}
