//! Opening a results file for writing ([`ResultsStore::open`]): creating
//! it, or checking and resuming it and merging the journal a killed run
//! left; what the open store knows.

use std::collections::HashMap;
use std::fs::{self, OpenOptions};
use std::io;
use std::os::unix::fs::FileExt;
use std::path::Path;

use super::files::{fsync_dir, fsync_file, new_store_id, parent_dir, sibling, take_lock};
#[cfg(doc)] // for doc links
use super::EncodedUnit;
use super::{journal, layout, ChunkLayout, ResultsStore, StoreError, SweepHeader};

impl ResultsStore {
    /// Opens `path` for this sweep.
    ///
    /// * absent: creates it (and missing parent directories);
    /// * a capfarm results file with the same `grid_hash`: resumes it, first
    ///   merging any journal a killed run left (a torn last record is
    ///   ignored);
    /// * a capfarm results file with another `grid_hash`: refused
    ///   ([`StoreError::GridMismatch`], naming both grids and `--fresh`)
    ///   unless `fresh`; with `fresh` (whatever the hash) the old file is
    ///   replaced, by rename, only once the new one is complete on disk;
    /// * not HDF5, or HDF5 but not capfarm's: refused, even with `fresh`, and
    ///   left untouched ([`StoreError::NotHdf5`], [`StoreError::NotCapfarm`]).
    ///
    /// A second writer on the same file is refused ([`StoreError::Locked`]).
    pub fn open(path: &Path, header: &SweepHeader, fresh: bool) -> Result<Self, StoreError> {
        layout::validate_header(header)?;
        let path = path.to_path_buf();
        let exists = match fs::symlink_metadata(&path) {
            Ok(_) => true,
            Err(e) if e.kind() == io::ErrorKind::NotFound => false,
            Err(e) => return Err(StoreError::io("open the results file", &path)(e)),
        };
        // Read-only checks first: a refusal must leave everything untouched.
        let mut resume = false;
        if exists {
            let f = layout::open_existing(&path)?;
            let info = layout::read_info(&f, &path, false)?;
            drop(f);
            if info.header.grid_hash != header.grid_hash && !fresh {
                return Err(StoreError::GridMismatch {
                    path,
                    file_grid: info.header.grid,
                    file_hash: info.header.grid_hash,
                    grid: header.grid.clone(),
                    hash: header.grid_hash.clone(),
                });
            }
            resume = !fresh;
        }
        let dir = parent_dir(&path);
        fs::create_dir_all(&dir).map_err(StoreError::io("create the directory", &dir))?;
        let lock_path = sibling(&path, ".lock");
        let lock = take_lock(&lock_path, &path, !exists)?;
        if !exists && fs::symlink_metadata(&path).is_ok() {
            // Another sweep created the file (and let go of it) while this
            // one waited for the lock: decide again, on what is there now,
            // rather than rename a new file over its results.
            drop(lock);
            return Self::open(&path, header, fresh);
        }
        let tmp = sibling(&path, ".tmp");
        let journal_path = sibling(&path, ".journal");
        match fs::remove_file(&tmp) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(StoreError::io("remove the stale", &tmp)(e)),
        }

        let n_caps = header.capabilities.len();
        let index: HashMap<usize, usize> = header
            .configs
            .iter()
            .enumerate()
            .map(|(i, c)| (c.id, i))
            .collect();
        let mut done = vec![vec![false; header.trials]; header.configs.len()];

        let store_id;
        if resume {
            // Re-read under the lock: this is the state we continue from.
            let f = layout::open_existing(&path)?;
            let info = layout::read_info(&f, &path, true)?;
            drop(f);
            check_same_shape(&path, &info.header, header)?;
            store_id = info.store_id;
            for (id, flags) in &info.done {
                let pos = index[id];
                for (t, &d) in flags.iter().enumerate() {
                    done[pos][t] = d != 0;
                }
            }
        } else {
            store_id = new_store_id();
            let made = layout::create(&tmp, header, store_id)
                .and_then(|()| fsync_file(&tmp))
                .and_then(|()| {
                    fs::rename(&tmp, &path)
                        .map_err(StoreError::io("create the results file", &path))
                });
            if let Err(e) = made {
                // Nothing of this open is left (a full disk): no partial
                // file, and no lock file (removed while we hold it, as
                // `finish` does).
                let _ = fs::remove_file(&tmp);
                let _ = fs::remove_file(&lock_path);
                return Err(e);
            }
            fsync_dir(&dir)?;
        }

        // The journal: keep it if it belongs to this very file, else start anew.
        let journal = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&journal_path)
            .map_err(StoreError::io("open the journal", &journal_path))?;
        let mut journal_len = 0;
        let mut journal_units = 0;
        if resume {
            if let Some(scan) = journal::read(&journal_path, |_| Ok(()))? {
                if scan.store_id == Some(store_id) {
                    journal_len = scan.valid_len;
                    journal_units = scan.units.len();
                    for (c, t) in scan.units {
                        match index.get(&c) {
                            Some(&pos) if t < header.trials => done[pos][t] = true,
                            _ => {
                                return Err(StoreError::Layout {
                                    path: journal_path,
                                    what: format!("journal holds unit ({c}, {t}) outside the grid"),
                                })
                            }
                        }
                    }
                    if scan.torn_bytes > 0 {
                        journal
                            .set_len(journal_len)
                            .and_then(|()| journal.sync_data())
                            .map_err(StoreError::io("cut the torn tail of", &journal_path))?;
                    }
                }
            }
        }
        if journal_len == 0 {
            journal
                .set_len(0)
                .and_then(|()| journal.write_all_at(&journal::header(store_id), 0))
                .and_then(|()| journal.sync_all())
                .map_err(StoreError::io("write the journal", &journal_path))?;
            fsync_dir(&dir)?;
            journal_len = journal::HEADER_LEN;
        }

        let mut store = ResultsStore {
            path,
            tmp,
            journal_path,
            lock_path,
            header: header.clone(),
            n_caps,
            index,
            done,
            journal,
            journal_len,
            journal_units,
            _lock: lock,
            buf: Vec::new(),
            attrs: Vec::new(),
            created: !resume,
        };
        if store.journal_units > 0 {
            store.checkpoint()?;
        }
        Ok(store)
    }

    /// The results file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether this open created the file (there was none, or `fresh`
    /// replaced it), decided under the lock: a file another sweep created
    /// while this one waited for the lock is resumed, not created.
    pub fn created(&self) -> bool {
        self.created
    }

    /// The sweep header the store was opened with.
    pub fn header(&self) -> &SweepHeader {
        &self.header
    }

    /// Whether unit (`config` id, `trial`) is written (in the file or in the
    /// journal). Unknown ids and trials are not done.
    pub fn is_done(&self, config: usize, trial: usize) -> bool {
        self.index
            .get(&config)
            .and_then(|&p| self.done[p].get(trial))
            .copied()
            .unwrap_or(false)
    }

    /// The units still to run, as (config id, trial), in header order.
    pub fn pending(&self) -> Vec<(usize, usize)> {
        let mut v = Vec::new();
        for (p, c) in self.header.configs.iter().enumerate() {
            for (t, &d) in self.done[p].iter().enumerate() {
                if !d {
                    v.push((c.id, t));
                }
            }
        }
        v
    }

    /// Number of units done (in the file or in the journal).
    pub fn done_count(&self) -> usize {
        self.done
            .iter()
            .map(|r| r.iter().filter(|&&d| d).count())
            .sum()
    }

    /// Units written since the last checkpoint (waiting in the journal).
    pub fn journal_units(&self) -> usize {
        self.journal_units
    }

    /// Bytes of the journal (its header included).
    pub fn journal_bytes(&self) -> u64 {
        self.journal_len
    }

    /// The chunk geometry and compression of this file's episode series:
    /// what [`EncodedUnit`]s must be encoded with.
    pub fn chunk_layout(&self) -> ChunkLayout {
        layout::chunk_layout(&self.header)
    }
}

fn check_same_shape(path: &Path, file: &SweepHeader, want: &SweepHeader) -> Result<(), StoreError> {
    let mut diffs = Vec::new();
    if file.capabilities != want.capabilities {
        diffs.push(format!(
            "capabilities {:?} vs {:?}",
            file.capabilities, want.capabilities
        ));
    }
    for (name, a, b) in [
        ("trials", file.trials, want.trials),
        ("episodes", file.episodes, want.episodes),
        ("intervals", file.intervals, want.intervals),
    ] {
        if a != b {
            diffs.push(format!("{name} {a} vs {b}"));
        }
    }
    let mut ids_file: Vec<usize> = file.configs.iter().map(|c| c.id).collect();
    let mut ids_want: Vec<usize> = want.configs.iter().map(|c| c.id).collect();
    ids_file.sort_unstable();
    ids_want.sort_unstable();
    if ids_file != ids_want {
        diffs.push(format!(
            "{} vs {} configurations",
            ids_file.len(),
            ids_want.len()
        ));
    }
    if diffs.is_empty() {
        Ok(())
    } else {
        Err(StoreError::Layout {
            path: path.into(),
            what: format!(
                "same grid hash {} but the file's shape differs from this sweep's ({}); rerun with --fresh to replace it",
                want.grid_hash,
                diffs.join(", ")
            ),
        })
    }
}
