//! Reading a results file back ([`ResultsFile`], [`read_header`]).

use std::path::{Path, PathBuf};

#[cfg(doc)] // for doc links
use super::ResultsStore;
use super::{
    attrs, layout, provenance, AttrValue, ChunkLayout, EncodedUnit, Provenance, StoreError,
    SweepHeader, DATASETS,
};
use capfarm_chunk_codec::decode_chunks;

/// One dataset read back: its shape and its values, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Data<T> {
    /// The dataset's shape, e.g. `[trials, episodes]`.
    pub shape: Vec<usize>,
    /// The values, row-major.
    pub values: Vec<T>,
}

/// A results file opened for reading. Sees what was checkpointed; units of a
/// running sweep that are still in the journal are not visible yet.
#[derive(Debug)]
pub struct ResultsFile {
    path: PathBuf,
    file: hdf5::File,
    header: SweepHeader,
}

impl ResultsFile {
    /// Opens a capfarm results file read-only (refusing what is not one),
    /// checking that every dataset has the shape its header implies.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let file = layout::open_existing(path)?;
        let info = layout::read_info(&file, path, false)?;
        Ok(ResultsFile {
            path: path.into(),
            file,
            header: info.header,
        })
    }

    /// The header stored in the file (configs sorted by id).
    pub fn header(&self) -> &SweepHeader {
        &self.header
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The chunk geometry of the file's episode series (`return`, `steps`:
    /// `[1, series_chunk]`; `belief`: `[1, belief_chunk, capabilities]`).
    pub fn chunk_layout(&self) -> ChunkLayout {
        layout::chunk_layout(&self.header)
    }

    /// The episode count of each trial of `/configs/<config>` (0 for a
    /// trial not done; at most the header's `episodes`, the rest of the row
    /// is padding).
    pub fn episodes(&self, config: usize) -> Result<Vec<usize>, StoreError> {
        let max = self.header.episodes;
        Ok(self
            .read::<u32>(config, "episodes")?
            .values
            .into_iter()
            .map(|e| (e as usize).min(max))
            .collect())
    }

    /// One block of an episode series of `/configs/<config>` (`return`,
    /// `steps` or `belief`) as f32: trials `trials`, episodes `episodes`
    /// (and every capability for `belief`), row-major.
    pub fn series_block(
        &self,
        config: usize,
        name: &str,
        trials: std::ops::Range<usize>,
        episodes: std::ops::Range<usize>,
    ) -> Result<Vec<f32>, StoreError> {
        use ndarray::IxDyn;
        let d = self.dataset(config, name)?;
        let block = if name == "belief" {
            d.read_slice::<f32, _, IxDyn>((trials, episodes, ..))
        } else {
            d.read_slice::<f32, _, IxDyn>((trials, episodes))
        }
        .map_err(StoreError::h5("read a dataset of", &self.path))?;
        Ok(block.as_standard_layout().iter().copied().collect())
    }

    /// One block of `/configs/<config>/steps` as stored (u32): trial
    /// `trial`, episodes `episodes`.
    pub fn steps_block(
        &self,
        config: usize,
        trial: usize,
        episodes: std::ops::Range<usize>,
    ) -> Result<Vec<u32>, StoreError> {
        use ndarray::IxDyn;
        let block = self
            .dataset(config, "steps")?
            .read_slice::<u32, _, IxDyn>((trial..trial + 1, episodes))
            .map_err(StoreError::h5("read a dataset of", &self.path))?;
        Ok(block.as_standard_layout().iter().copied().collect())
    }

    fn dataset(&self, config: usize, name: &str) -> Result<hdf5::Dataset, StoreError> {
        self.file
            .dataset(&format!("{}/{name}", layout::group_name(config)))
            .map_err(StoreError::h5("find a dataset in", &self.path))
    }

    fn read<T: hdf5::H5Type>(&self, config: usize, name: &str) -> Result<Data<T>, StoreError> {
        let d = self.dataset(config, name)?;
        let values = d
            .read_raw::<T>()
            .map_err(StoreError::h5("read a dataset of", &self.path))?;
        Ok(Data {
            shape: d.shape(),
            values,
        })
    }

    /// An f32 dataset of `/configs/<config>` whole: `return`, `belief`,
    /// `accuracy`, `precision`, `recall`, `hamming` (`[trials, intervals]`).
    pub fn dataset_f32(&self, config: usize, name: &str) -> Result<Data<f32>, StoreError> {
        self.read(config, name)
    }

    /// A u32 dataset of `/configs/<config>`: `steps`, `episodes`.
    pub fn dataset_u32(&self, config: usize, name: &str) -> Result<Data<u32>, StoreError> {
        self.read(config, name)
    }

    /// Root attribute `name` (a u64 or a string, as set by
    /// [`ResultsStore::set_root_attributes`] or the store's own); `None`
    /// when absent.
    pub fn root_attribute(&self, name: &str) -> Option<AttrValue> {
        attrs::read(&self.file, name)
    }

    /// The sweep's source files, as stored by
    /// [`ResultsStore::set_provenance`]; `None` for a file without them.
    pub fn provenance(&self) -> Result<Option<Provenance>, StoreError> {
        provenance::read(&self.file, &self.path)
    }

    /// The `done` flags of `/configs/<config>`, one per trial.
    pub fn done(&self, config: usize) -> Result<Vec<u8>, StoreError> {
        Ok(self.read::<u8>(config, "done")?.values)
    }

    /// Any dataset of `/configs/<config>` as raw little-endian bits, one `u32`
    /// per element (`u8` `done` widened), for bit-for-bit comparisons.
    pub fn dataset_bits(&self, config: usize, name: &str) -> Result<Data<u32>, StoreError> {
        match name {
            "steps" | "episodes" => self.dataset_u32(config, name),
            "done" => {
                let d = self.read::<u8>(config, name)?;
                Ok(Data {
                    shape: d.shape,
                    values: d.values.into_iter().map(u32::from).collect(),
                })
            }
            _ => {
                let d = self.dataset_f32(config, name)?;
                Ok(Data {
                    shape: d.shape,
                    values: d.values.into_iter().map(f32::to_bits).collect(),
                })
            }
        }
    }
}

impl ResultsFile {
    /// Whether the file holds exactly unit `u` (same configuration and
    /// trial, every value bit for bit, the series compared decoded, not as
    /// compressed bytes): `None` if it does, else the first dataset (of
    /// [`DATASETS`]) whose row differs. A late copy of a unit is checked
    /// against the file with it when the first copy is gone (a queue
    /// sweep's earlier run, docs/cluster.md).
    pub fn differs_from(&self, u: &EncodedUnit) -> Result<Option<&'static str>, StoreError> {
        let (c, t) = (u.config, u.trial);
        let l = self.chunk_layout();
        let (e, k) = (l.episodes, self.header.intervals);
        // Cut to the stored row's width (fewer values compare unequal).
        let decoded = |chunks: &[Vec<u8>], len: usize, keep: usize| -> Option<Vec<u32>> {
            let mut v = decode_chunks(chunks, len).ok()?;
            v.truncate(keep);
            Some(v)
        };
        let f32_bits = |v: Vec<f32>| -> Vec<u32> { v.into_iter().map(f32::to_bits).collect() };
        // The unit's rows of the episode series only (not every trial's).
        let series = [
            (
                "return",
                &u.series.returns,
                l.series_chunk,
                e,
                f32_bits(self.series_block(c, "return", t..t + 1, 0..e)?),
            ),
            (
                "steps",
                &u.series.steps,
                l.series_chunk,
                e,
                self.steps_block(c, t, 0..e)?,
            ),
            (
                "belief",
                &u.series.beliefs,
                l.belief_chunk * l.n_caps,
                e * l.n_caps,
                f32_bits(self.series_block(c, "belief", t..t + 1, 0..e)?),
            ),
        ];
        for (name, chunks, len, width, stored) in series {
            if decoded(chunks, len, width) != Some(stored) {
                return Ok(Some(name));
            }
        }
        // The small datasets (a few values per trial) whole.
        let row = |name: &str, width: usize| -> Result<Vec<u32>, StoreError> {
            let d = self.dataset_bits(c, name)?;
            Ok(d.values
                .get(t * width..(t + 1) * width)
                .map(<[u32]>::to_vec)
                .unwrap_or_default())
        };
        let metrics = [
            ("accuracy", &u.accuracy),
            ("precision", &u.precision),
            ("recall", &u.recall),
            ("hamming", &u.hamming),
        ];
        for (name, values) in metrics {
            let bits: Vec<u32> = values.iter().map(|v| v.to_bits()).collect();
            if bits != row(name, k)? {
                return Ok(Some(name));
            }
        }
        if row("episodes", 1)? != [u.series.episodes as u32] {
            return Ok(Some("episodes"));
        }
        if row("done", 1)? != [1] {
            return Ok(Some("done"));
        }
        Ok(None)
    }
}

impl ResultsFile {
    /// Every dataset of every configuration as raw bits and shape
    /// ([`Self::dataset_bits`]), configurations in id order, datasets in
    /// [`DATASETS`] order: two files hold the same results exactly when
    /// these are equal.
    pub fn all_bits(&self) -> Result<Vec<DatasetBits>, StoreError> {
        let mut all = Vec::with_capacity(self.header.configs.len() * DATASETS.len());
        for c in &self.header.configs {
            for name in DATASETS {
                let d = self.dataset_bits(c.id, name)?;
                all.push(DatasetBits {
                    config: c.id,
                    name,
                    shape: d.shape,
                    values: d.values,
                });
            }
        }
        Ok(all)
    }
}

/// One dataset of one configuration as raw bits ([`ResultsFile::all_bits`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatasetBits {
    /// The configuration's id.
    pub config: usize,
    /// The dataset, one of [`DATASETS`].
    pub name: &'static str,
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values, one `u32` each.
    pub values: Vec<u32>,
}

/// Reads the header of the results file at `path` (root and group
/// attributes); configs come back sorted by id.
pub fn read_header(path: &Path) -> Result<SweepHeader, StoreError> {
    Ok(ResultsFile::open(path)?.header)
}
