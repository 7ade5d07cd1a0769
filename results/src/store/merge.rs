//! Writing units into an open results file at a checkpoint: each unit's
//! pre-encoded chunks of the episode series go in as they are
//! (`H5Dwrite_chunk`), its rows of the small datasets through memory (the
//! layout: `layout.rs`, docs/results.md).

use std::collections::BTreeMap;

use hdf5::File;

use super::layout::{chunk_layout, group_name};
use super::{EncodedUnit, SweepHeader};
use capfarm_chunk_codec::ChunkLayout;

/// The datasets of one configuration, opened once per checkpoint; the small
/// ones (metrics, `episodes`, `done`) held in memory and written back whole
/// by [`Merger::finish`].
struct ConfigSets {
    ret: hdf5::Dataset,
    steps: hdf5::Dataset,
    belief: hdf5::Dataset,
    metrics: [(hdf5::Dataset, Vec<f32>); 4],
    episodes: (hdf5::Dataset, Vec<u32>),
    done: (hdf5::Dataset, Vec<u8>),
}

const METRICS: [&str; 4] = ["accuracy", "precision", "recall", "hamming"];

/// Writes units into an open (read-write) results file.
pub(crate) struct Merger<'a> {
    f: &'a File,
    h: &'a SweepHeader,
    layout: ChunkLayout,
    open: BTreeMap<usize, ConfigSets>,
}

impl<'a> Merger<'a> {
    pub(crate) fn new(f: &'a File, h: &'a SweepHeader) -> Self {
        Merger {
            f,
            h,
            layout: chunk_layout(h),
            open: BTreeMap::new(),
        }
    }

    fn sets(&mut self, config: usize) -> hdf5::Result<&mut ConfigSets> {
        if !self.open.contains_key(&config) {
            let g = self.f.group(&group_name(config))?;
            let small = |name: &str| -> hdf5::Result<(hdf5::Dataset, Vec<f32>)> {
                let d = g.dataset(name)?;
                let v = d.read_raw::<f32>()?;
                Ok((d, v))
            };
            let metrics = [
                small(METRICS[0])?,
                small(METRICS[1])?,
                small(METRICS[2])?,
                small(METRICS[3])?,
            ];
            let ep = g.dataset("episodes")?;
            let ep_v = ep.read_raw::<u32>()?;
            let done = g.dataset("done")?;
            let done_v = done.read_raw::<u8>()?;
            let sets = ConfigSets {
                ret: g.dataset("return")?,
                steps: g.dataset("steps")?,
                belief: g.dataset("belief")?,
                metrics,
                episodes: (ep, ep_v),
                done: (done, done_v),
            };
            self.open.insert(config, sets);
        }
        Ok(self.open.get_mut(&config).expect("just inserted"))
    }

    /// Writes one unit: its chunks of the episode series (encoded by the
    /// caller with this file's [`chunk_layout`], NaN/0-padded), its rows of
    /// the metrics, `episodes[trial]`, and `done[trial] = 1` (the small
    /// datasets reach the file in [`finish`](Self::finish)).
    pub(crate) fn write(&mut self, u: &EncodedUnit) -> hdf5::Result<()> {
        let (k, t) = (self.h.intervals, u.trial as u64);
        let (ce, cb) = (
            self.layout.series_chunk as u64,
            self.layout.belief_chunk as u64,
        );
        let sets = self.sets(u.config)?;
        for (i, c) in u.series.returns.iter().enumerate() {
            write_chunk(&sets.ret, &[t, i as u64 * ce], c)?;
        }
        for (i, c) in u.series.steps.iter().enumerate() {
            write_chunk(&sets.steps, &[t, i as u64 * ce], c)?;
        }
        for (i, c) in u.series.beliefs.iter().enumerate() {
            write_chunk(&sets.belief, &[t, i as u64 * cb, 0], c)?;
        }
        let t = u.trial;
        for (i, v) in [&u.accuracy, &u.precision, &u.recall, &u.hamming]
            .into_iter()
            .enumerate()
        {
            sets.metrics[i].1[t * k..(t + 1) * k].copy_from_slice(v);
        }
        sets.episodes.1[t] = u.series.episodes as u32;
        sets.done.1[t] = 1;
        Ok(())
    }

    /// Writes the small datasets of every configuration touched, `done` last.
    pub(crate) fn finish(self) -> hdf5::Result<()> {
        for sets in self.open.values() {
            for (d, v) in &sets.metrics {
                d.write_raw(v.as_slice())?;
            }
            sets.episodes.0.write_raw(sets.episodes.1.as_slice())?;
            sets.done.0.write_raw(sets.done.1.as_slice())?;
        }
        Ok(())
    }
}

/// Stores `bytes` as the chunk of `d` that starts at `offset`, as they are:
/// they went through the dataset's filters already (`H5Dwrite_chunk` with
/// filter mask 0).
fn write_chunk(d: &hdf5::Dataset, offset: &[u64], bytes: &[u8]) -> hdf5::Result<()> {
    use hdf5_sys::h5d::H5Dwrite_chunk;
    use hdf5_sys::h5p::H5P_DEFAULT;
    let status = hdf5::sync::sync(|| unsafe {
        // SAFETY: `d` is an open dataset whose rank is `offset.len()`;
        // `offset` and `bytes` outlive the call, which only reads them.
        H5Dwrite_chunk(
            d.id(),
            H5P_DEFAULT,
            0,
            offset.as_ptr(),
            bytes.len(),
            bytes.as_ptr().cast(),
        )
    });
    if status < 0 {
        return Err(hdf5::Error::Internal(format!(
            "H5Dwrite_chunk at {offset:?} of {} failed",
            d.name()
        )));
    }
    Ok(())
}
