//! Writing units ([`ResultsStore::write_unit`] and its batch forms) to the
//! journal, root attributes, and checkpointing them into the `.h5`.

use std::fs;
use std::os::unix::fs::FileExt;

use rayon::prelude::*;

use super::files::{fsync_dir, fsync_file, parent_dir};
#[cfg(doc)] // for doc links
use super::ConfigMeta;
use super::{
    attrs, journal, layout, merge, provenance, AttrValue, EncodedSeries, Provenance, ResultsStore,
    StoreError,
};

/// The results of one unit (configuration × trial), borrowed from the caller.
#[derive(Debug, Clone, Copy)]
pub struct UnitRecord<'a> {
    /// Configuration id ([`ConfigMeta::id`]).
    pub config: usize,
    /// Trial index, `0..trials`.
    pub trial: usize,
    /// Return of each episode (length = this unit's episode count, ≤ `episodes`).
    pub returns: &'a [f32],
    /// Environment steps of each episode (same length as `returns`).
    pub steps: &'a [u32],
    /// Belief after each episode, `[episodes][n_caps]` row-major.
    pub beliefs: &'a [f32],
    /// Accuracy per interval (`intervals` values).
    pub accuracy: &'a [f32],
    /// Precision per interval.
    pub precision: &'a [f32],
    /// Recall per interval.
    pub recall: &'a [f32],
    /// Hamming distance per interval.
    pub hamming: &'a [f32],
}

/// The results of one unit with its episode series already encoded as the
/// file's chunks (by a worker, with [`ResultsStore::chunk_layout`]), owned.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedUnit {
    /// Configuration id ([`ConfigMeta::id`]).
    pub config: usize,
    /// Trial index, `0..trials`.
    pub trial: usize,
    /// `return`, `steps` and `belief`, chunk by chunk.
    pub series: EncodedSeries,
    /// Accuracy per interval (`intervals` values).
    pub accuracy: Vec<f32>,
    /// Precision per interval.
    pub precision: Vec<f32>,
    /// Recall per interval.
    pub recall: Vec<f32>,
    /// Hamming distance per interval.
    pub hamming: Vec<f32>,
}

impl ResultsStore {
    fn check_position(&self, config: usize, trial: usize) -> Result<(), StoreError> {
        if !self.index.contains_key(&config) {
            return Err(StoreError::BadRecord(format!(
                "config id {config} is not in the grid"
            )));
        }
        if trial >= self.header.trials {
            return Err(StoreError::BadRecord(format!(
                "trial {trial} of config {config} (the grid has {} trials)",
                self.header.trials
            )));
        }
        Ok(())
    }

    fn check(&self, u: &EncodedUnit) -> Result<(), StoreError> {
        let bad = |m: String| Err(StoreError::BadRecord(m));
        self.check_position(u.config, u.trial)?;
        let (l, h) = (self.chunk_layout(), &self.header);
        let s = &u.series;
        if s.episodes > h.episodes {
            return bad(format!(
                "unit ({}, {}) has {} episodes, the file has room for {}",
                u.config, u.trial, s.episodes, h.episodes
            ));
        }
        let want = (l.series_chunks(), l.series_chunks(), l.belief_chunks());
        if (s.returns.len(), s.steps.len(), s.beliefs.len()) != want {
            return bad(format!(
                "unit ({}, {}): {} / {} / {} chunks of return / steps / belief, the file's layout has {} / {} / {}",
                u.config,
                u.trial,
                s.returns.len(),
                s.steps.len(),
                s.beliefs.len(),
                want.0,
                want.1,
                want.2
            ));
        }
        for (name, v) in [
            ("accuracy", &u.accuracy),
            ("precision", &u.precision),
            ("recall", &u.recall),
            ("hamming", &u.hamming),
        ] {
            if v.len() != h.intervals {
                return bad(format!(
                    "unit ({}, {}): {name} has {} values, want {}",
                    u.config,
                    u.trial,
                    v.len(),
                    h.intervals
                ));
            }
        }
        Ok(())
    }

    /// Writes one unit; it is durable (fdatasync'd in the journal) when this
    /// returns, and [`is_done`](Self::is_done) from then on. It reaches the
    /// `.h5` at the next [`checkpoint`](Self::checkpoint). Writing a unit
    /// again replaces it (the later write wins).
    pub fn write_unit(&mut self, rec: &UnitRecord<'_>) -> Result<(), StoreError> {
        self.write_units(std::slice::from_ref(rec))
    }

    /// Writes several units with one fdatasync: the cheap way to store many
    /// small units. Their series are encoded here (in parallel); a sweep
    /// hands over units its workers encoded ([`Self::write_encoded`]). All
    /// are checked before any is written; all are durable when this
    /// returns.
    pub fn write_units(&mut self, recs: &[UnitRecord<'_>]) -> Result<(), StoreError> {
        let layout = self.chunk_layout();
        let units = recs
            .par_iter()
            .map(|r| {
                self.check_position(r.config, r.trial)?;
                if r.returns.len() > self.header.episodes {
                    return Err(StoreError::BadRecord(format!(
                        "unit ({}, {}) has {} episodes, the file has room for {}",
                        r.config,
                        r.trial,
                        r.returns.len(),
                        self.header.episodes
                    )));
                }
                let series = layout.encode(r.returns, r.steps, r.beliefs).map_err(|e| {
                    StoreError::BadRecord(format!("unit ({}, {}): {e}", r.config, r.trial))
                })?;
                Ok(EncodedUnit {
                    config: r.config,
                    trial: r.trial,
                    series,
                    accuracy: r.accuracy.to_vec(),
                    precision: r.precision.to_vec(),
                    recall: r.recall.to_vec(),
                    hamming: r.hamming.to_vec(),
                })
            })
            .collect::<Result<Vec<_>, StoreError>>()?;
        self.write_encoded(&units)
    }

    /// Writes units whose series are encoded with [`Self::chunk_layout`],
    /// with one fdatasync; all are checked before any is written, and all
    /// are durable when this returns. Writing a unit again replaces it.
    pub fn write_encoded(&mut self, units: &[EncodedUnit]) -> Result<(), StoreError> {
        for u in units {
            self.check(u)?;
        }
        if units.is_empty() {
            return Ok(());
        }
        self.buf.clear();
        for u in units {
            journal::encode(u, self.n_caps, &mut self.buf);
        }
        let written = self
            .journal
            .write_all_at(&self.buf, self.journal_len)
            .and_then(|()| self.journal.sync_data());
        if let Err(e) = written {
            // Leave no partial record behind for later appends to follow.
            let _ = self.journal.set_len(self.journal_len);
            return Err(StoreError::io("append to the journal", &self.journal_path)(
                e,
            ));
        }
        self.journal_len += self.buf.len() as u64;
        self.journal_units += units.len();
        for u in units {
            self.done[self.index[&u.config]][u.trial] = true;
        }
        if self.buf.capacity() > (64 << 20) {
            self.buf = Vec::new();
        }
        Ok(())
    }

    /// Sets extra root attributes (e.g. the sweep's `plan_cache_*`
    /// statistics), replacing earlier values of the same names. They reach
    /// the `.h5` at the next [`checkpoint`](Self::checkpoint) (or
    /// [`finish`](Self::finish)), in the same atomic replacement as the
    /// units; until then a crash loses them, never the file. The store's
    /// own attributes (`grid`, `trials`, …) are refused.
    pub fn set_root_attributes(&mut self, attrs: &[(&str, AttrValue)]) -> Result<(), StoreError> {
        for (name, value) in attrs {
            attrs::check_name(name)?;
            if matches!(value, AttrValue::Str(s) if s.contains('\0')) {
                return Err(StoreError::BadAttribute(format!(
                    "`{name}` holds a NUL character"
                )));
            }
        }
        for (name, value) in attrs {
            self.attrs.retain(|(n, _)| n != name);
            self.attrs.push((name.to_string(), value.clone()));
        }
        Ok(())
    }

    /// Stores the sweep's source files ([`Provenance`]); like the extra
    /// root attributes they reach the `.h5` at the next checkpoint,
    /// replacing what the file held.
    pub fn set_provenance(&mut self, p: &Provenance) -> Result<(), StoreError> {
        let v = p.to_attr()?;
        self.attrs.retain(|(n, _)| n != provenance::ATTR);
        self.attrs.push((provenance::ATTR.to_string(), v));
        Ok(())
    }

    /// Makes the `.h5` hold every written unit: copies it to `<file>.tmp`,
    /// writes the journal's units into the copy, fsyncs and renames it over
    /// the file, then empties the journal. Costs one copy of the file plus
    /// the new units (and the root attributes set since the last one); does
    /// nothing if neither changed.
    pub fn checkpoint(&mut self) -> Result<(), StoreError> {
        if self.journal_units == 0 && self.attrs.is_empty() {
            return Ok(());
        }
        let merged = self.merge_into_tmp();
        if let Err(e) = merged {
            let _ = fs::remove_file(&self.tmp);
            return Err(e);
        }
        fs::rename(&self.tmp, &self.path).map_err(|e| {
            let _ = fs::remove_file(&self.tmp);
            StoreError::io("replace the results file", &self.path)(e)
        })?;
        fsync_dir(&parent_dir(&self.path))?;
        // Only now may the journal go: until the rename it was the only copy.
        // The units are in the file: whatever the sync below says, the
        // journal is empty from here on, and new units follow its header
        // (not the old end, which would leave zeros a replay stops at).
        self.attrs.clear();
        self.journal
            .set_len(journal::HEADER_LEN)
            .map_err(StoreError::io("empty the journal", &self.journal_path))?;
        self.journal_len = journal::HEADER_LEN;
        self.journal_units = 0;
        self.journal
            .sync_data()
            .map_err(StoreError::io("empty the journal", &self.journal_path))
    }

    fn merge_into_tmp(&self) -> Result<(), StoreError> {
        let tmp = &self.tmp;
        fs::copy(&self.path, tmp).map_err(StoreError::io("copy the results file to", tmp))?;
        let f =
            layout::h5_file(tmp, hdf5::OpenMode::ReadWrite).map_err(StoreError::h5("open", tmp))?;
        let mut merger = merge::Merger::new(&f, &self.header);
        journal::read(&self.journal_path, |rec| {
            let u = &rec.unit;
            if rec.n_caps != self.n_caps || self.check(u).is_err() {
                return Err(StoreError::Layout {
                    path: self.journal_path.clone(),
                    what: format!(
                        "journal record of unit ({}, {}) does not fit the sweep ({} episodes, {} capabilities, {} intervals)",
                        u.config, u.trial, u.series.episodes, rec.n_caps, u.accuracy.len()
                    ),
                });
            }
            merger
                .write(u)
                .map_err(StoreError::h5("write a unit into", tmp))
        })?;
        merger
            .finish()
            .map_err(StoreError::h5("write a unit into", tmp))?;
        attrs::write(&f, &self.attrs).map_err(StoreError::h5("write root attributes of", tmp))?;
        f.close().map_err(StoreError::h5("close", tmp))?;
        fsync_file(tmp)
    }

    /// Checkpoints, then removes the journal and the lock file: leaves the
    /// `.h5` alone.
    pub fn finish(mut self) -> Result<(), StoreError> {
        self.checkpoint()?;
        fs::remove_file(&self.journal_path)
            .map_err(StoreError::io("remove the journal", &self.journal_path))?;
        let _ = fs::remove_file(&self.lock_path);
        fsync_dir(&parent_dir(&self.path))
    }
}
