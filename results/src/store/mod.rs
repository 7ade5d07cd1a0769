//! The HDF5 results file of one sweep.
//!
//! One writer ([`ResultsStore`]) per file; any number of readers
//! ([`ResultsFile`], [`read_header`]). Layout and crash-safety design are
//! documented in `docs/results.md`; in short:
//!
//! * `<file>` is only ever replaced whole, by `rename(2)` of a finished and
//!   fsync'd `<file>.tmp`, so it is always a complete HDF5 file;
//! * [`ResultsStore::write_unit`] appends the unit to `<file>.journal`
//!   (length-prefixed, CRC-32-checked, fdatasync'd) and returns: the unit is
//!   durable and counts as done from then on;
//! * [`ResultsStore::checkpoint`] copies `<file>` to `<file>.tmp`, writes the
//!   journal's units into the copy, fsyncs it, renames it over `<file>` and
//!   empties the journal;
//! * [`ResultsStore::open`] on an existing file merges a journal left by a
//!   killed run (ignoring a torn last record) before anything else.
//!
//! A unit's values go to its own rows only, so the datasets do not depend on
//! the order units arrive in or on when checkpoints happen.

mod attrs;
mod error;
pub(crate) mod journal;
mod layout;
mod provenance;
#[cfg(test)]
mod test_header;
#[cfg(test)]
mod test_open;

use std::collections::HashMap;
use std::fs::{self, OpenOptions};
use std::io;
use std::os::unix::fs::{FileExt, MetadataExt};
use std::path::{Path, PathBuf};

use rayon::prelude::*;

pub use attrs::AttrValue;
pub use capfarm_chunk_codec::{ChunkLayout, EncodedSeries};
pub use error::StoreError;
pub use layout::DATASETS;
pub use provenance::{Provenance, SourceFile};

/// One configuration of the grid, as stored in the attributes of
/// `/configs/<id>`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ConfigMeta {
    /// Configuration id; the group is `/configs/<id>` zero-padded to 4 digits.
    pub id: usize,
    /// Task name, e.g. `navigation`.
    pub task: String,
    /// Algorithm, e.g. `q`.
    pub algorithm: String,
    /// Initial policy: `"11"`, `"00"`, `"random"`, ….
    pub init_policy: String,
    /// The true capability vector, one 0/1 per capability, in the header's order.
    pub true_capabilities: Vec<u8>,
    /// Estimator: `action`, `state_policy`, `policy`.
    pub estimator: String,
    /// Exploration: `rl`, `rlc`, `rlc_policy`.
    pub exploration: String,
    /// The grid's extra axes (docs/grids.md): `(dotted key, value)`, e.g.
    /// `("deploy.kappa", "0.3")`, in the grid's axis order; empty for the
    /// thesis grids. Factors like the fixed ones ([`ConfigMeta::factor`]).
    pub params: Vec<(String, String)>,
}

/// The fixed factors of a configuration (its attributes but the id and
/// the extra axes' [`ConfigMeta::params`]), in the order reports show them.
pub const FACTORS: [&str; 6] = [
    "task",
    "algorithm",
    "init_policy",
    "true_capabilities",
    "estimator",
    "exploration",
];

impl ConfigMeta {
    /// The true capabilities as bits in capability order, e.g. `"10"`.
    pub fn caps_bits(&self) -> String {
        self.true_capabilities
            .iter()
            .map(|b| if *b != 0 { '1' } else { '0' })
            .collect()
    }

    /// The value of factor `name` (one of [`FACTORS`] or of the extra
    /// axes' [`params`](Self::params); empty for another).
    pub fn factor(&self, name: &str) -> String {
        match name {
            "task" => self.task.clone(),
            "algorithm" => self.algorithm.clone(),
            "init_policy" => self.init_policy.clone(),
            "true_capabilities" => self.caps_bits(),
            "estimator" => self.estimator.clone(),
            "exploration" => self.exploration.clone(),
            _ => self
                .params
                .iter()
                .find(|(k, _)| k == name)
                .map(|(_, v)| v.clone())
                .unwrap_or_default(),
        }
    }

    /// Its factors: [`FACTORS`], then the extra axes' keys.
    pub fn factor_names(&self) -> Vec<String> {
        factor_names([self])
    }

    /// Every factor equal (the id aside): the same configuration, e.g. in
    /// two files.
    pub fn same_factors(&self, other: &Self) -> bool {
        factor_names([self, other])
            .iter()
            .all(|f| self.factor(f) == other.factor(f))
    }

    /// Every factor but `skip` equal.
    pub fn same_except(&self, other: &Self, skip: &str) -> bool {
        factor_names([self, other])
            .iter()
            .filter(|f| *f != skip)
            .all(|f| self.factor(f) == other.factor(f))
    }

    /// `estimator=policy,init_policy=11` over `factors`.
    pub fn key(&self, factors: &[String]) -> String {
        factors
            .iter()
            .map(|f| format!("{f}={}", self.factor(f)))
            .collect::<Vec<_>>()
            .join(",")
    }

    /// All factors, short: `navigation/q init=11 caps=10 est=policy
    /// expl=rlc`, then the extra axes (` deploy.kappa=0.3`).
    pub fn describe(&self) -> String {
        let mut s = format!(
            "{}/{} init={} caps={} est={} expl={}",
            self.task,
            self.algorithm,
            self.init_policy,
            self.caps_bits(),
            self.estimator,
            self.exploration
        );
        for (k, v) in &self.params {
            s.push_str(&format!(" {k}={v}"));
        }
        s
    }
}

/// The factors of some configurations: [`FACTORS`], then every extra axis
/// key, in order of first appearance.
pub fn factor_names<'a>(configs: impl IntoIterator<Item = &'a ConfigMeta>) -> Vec<String> {
    let mut out: Vec<String> = FACTORS.iter().map(|f| f.to_string()).collect();
    for c in configs {
        for (k, _) in &c.params {
            if !out.contains(k) {
                out.push(k.clone());
            }
        }
    }
    out
}

impl SweepHeader {
    /// The file's factors: [`FACTORS`], then the extra axes' keys.
    pub fn factors(&self) -> Vec<String> {
        factor_names(&self.configs)
    }
}

/// What a results file is for: stored as root attributes and `/configs/<id>`
/// group attributes, and given back by [`read_header`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SweepHeader {
    /// capfarm's version that created the file.
    pub capfarm_version: String,
    /// Grid name (e.g. `navigation_q`).
    pub grid: String,
    /// Hash of the fully resolved grid; a file is resumed only by the same hash.
    pub grid_hash: String,
    /// The fully resolved grid, as TOML.
    pub grid_toml: String,
    /// Capability names, in order.
    pub capabilities: Vec<String>,
    /// The configurations ([`read_header`] returns them sorted by id).
    pub configs: Vec<ConfigMeta>,
    /// Trials per configuration.
    pub trials: usize,
    /// Episodes per trial (the maximum; shorter units are NaN-padded).
    pub episodes: usize,
    /// Metric intervals per trial (20 in the thesis).
    pub intervals: usize,
}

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

/// The single writer of a sweep's results file. See the module docs.
///
/// Dropping it without [`finish`](Self::finish) loses nothing: written units
/// stay in the journal and are merged by the next [`open`](Self::open).
#[derive(Debug)]
pub struct ResultsStore {
    path: PathBuf,
    tmp: PathBuf,
    journal_path: PathBuf,
    lock_path: PathBuf,
    header: SweepHeader,
    n_caps: usize,
    index: HashMap<usize, usize>,
    /// `[config position][trial]`: in the file or in the journal.
    done: Vec<Vec<bool>>,
    journal: fs::File,
    journal_len: u64,
    journal_units: usize,
    _lock: fs::File,
    buf: Vec<u8>,
    /// Root attributes set since the last checkpoint.
    attrs: Vec<(String, AttrValue)>,
    /// Whether this open created the file (none was there, or `fresh`).
    created: bool,
}

/// `<file><suffix>`, e.g. `runs/x.h5.journal`.
fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

fn fsync_dir(dir: &Path) -> Result<(), StoreError> {
    fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(StoreError::io("fsync the directory", dir))
}

fn fsync_file(path: &Path) -> Result<(), StoreError> {
    fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(StoreError::io("fsync", path))
}

fn new_store_id() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    h.write_u128(now);
    h.write_u32(std::process::id());
    h.finish()
}

/// Takes the writer's lock `<file>.lock` (flock, released by the kernel when
/// the process dies).
fn take_lock(lock_path: &Path, path: &Path, creating: bool) -> Result<fs::File, StoreError> {
    let op = if creating {
        "create the results file"
    } else {
        "write next to the results file"
    };
    loop {
        let f = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(lock_path)
            .map_err(StoreError::io(op, path))?;
        // A held lock is retried for about 250 ms before we give up: a
        // process being spawned (by this process or a sibling thread) holds
        // copies of our descriptors, the lock's included, until its exec
        // closes them.
        let mut tries = 0;
        loop {
            // std's `try_lock` is flock(2) with LOCK_EX | LOCK_NB on Linux.
            match f.try_lock() {
                Ok(()) => break,
                Err(fs::TryLockError::WouldBlock) => {}
                Err(fs::TryLockError::Error(e)) => {
                    return Err(StoreError::io("lock", lock_path)(e))
                }
            }
            tries += 1;
            if tries > 25 {
                return Err(StoreError::Locked {
                    path: path.into(),
                    lock: lock_path.into(),
                });
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        // The lock file may have been removed (by a finishing writer) between
        // our open and flock: only a lock on the file the path names counts.
        let ours = f
            .metadata()
            .map_err(StoreError::io("lock", lock_path))?
            .ino();
        match fs::metadata(lock_path) {
            Ok(m) if m.ino() == ours => return Ok(f),
            _ => continue,
        }
    }
}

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
                let _ = fs::remove_file(&tmp);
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
        let mut merger = layout::Merger::new(&f, &self.header);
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
