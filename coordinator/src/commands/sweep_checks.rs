//! Checks a sweep makes before it writes anything, and the wording of the
//! failures it can meet while writing (docs/reliability.md).

use crate::exit::BadInput;
use anyhow::{bail, Result};
use std::path::{Path, PathBuf};

/// Most worker processes per available core: more only add start-up and
/// scheduling overhead (each worker maps the tables and runs one unit at
/// a time), and thousands of processes exhaust the machine before any unit
/// runs (docs/reliability.md).
pub const MAX_WORKERS_PER_CORE: usize = 4;

/// The number of workers: `--workers N` (1 ..= 4 × cores) or one per core;
/// any other `N` is bad input (exit 2).
pub fn workers(opt: Option<usize>) -> Result<usize> {
    worker_count(opt).map_err(BadInput::wrap)
}

fn worker_count(opt: Option<usize>) -> Result<usize> {
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let most = MAX_WORKERS_PER_CORE * cores;
    match opt {
        Some(0) => bail!("--workers 0: a sweep needs at least 1 worker process"),
        Some(n) if n > most => bail!(
            "--workers {n}: at most {most} on this machine ({MAX_WORKERS_PER_CORE} per core, {cores} cores); more processes than that only slow a sweep down"
        ),
        Some(n) => Ok(n),
        None => Ok(cores),
    }
}

/// The file a sweep really writes: `out` with every symbolic link resolved
/// (also a link to a file that does not exist yet), so that writing
/// replaces the link's target, not the link, and the lock is the target's
/// (docs/reliability.md).
pub fn real_out(out: &Path) -> Result<PathBuf> {
    let mut path = out.to_path_buf();
    for _ in 0..40 {
        match std::fs::read_link(&path) {
            Ok(target) => {
                path = match path.parent() {
                    Some(dir) if target.is_relative() => dir.join(target),
                    _ => target,
                };
            }
            Err(_) => break,
        }
    }
    if std::fs::symlink_metadata(&path)
        .map(|m| m.file_type().is_symlink())
        .unwrap_or(false)
    {
        return Err(BadInput::wrap(anyhow::anyhow!(
            "--out {}: too many levels of symbolic links",
            out.display()
        )));
    }
    if path.is_dir() {
        return Err(BadInput::wrap(anyhow::anyhow!(
            "{} is a directory: give the results file's path, e.g. {}",
            out.display(),
            out.join("results.h5").display()
        )));
    }
    // The directory may hold links too: resolve it once it exists.
    let name = path.file_name().map(|n| n.to_os_string());
    match (path.parent(), name) {
        (Some(dir), Some(name)) if !dir.as_os_str().is_empty() => {
            match std::fs::canonicalize(dir) {
                Ok(dir) => Ok(dir.join(name)),
                Err(_) => Ok(path),
            }
        }
        _ => Ok(path),
    }
}

/// `--fresh` replaces a results file of a *different* grid. On a file of
/// this very grid it would throw away finished units: refused, with the
/// ways out (docs/reliability.md).
pub fn check_fresh(out: &Path, grid_hash: &str, fresh: bool) -> Result<()> {
    if !fresh || !out.exists() {
        return Ok(());
    }
    let Ok(f) = capfarm_results::ResultsFile::open(out) else {
        // Not a readable results file: the store gives its own refusal.
        return Ok(());
    };
    if f.header().grid_hash != grid_hash {
        return Ok(());
    }
    let (configs, trials) = (f.header().configs.len(), f.header().trials);
    let done: usize = (0..configs)
        .map(|c| {
            f.done(c)
                .map_or(0, |d| d.iter().filter(|&&x| x == 1).count())
        })
        .sum();
    bail!(
        "--fresh: {} already holds this grid's results ({done} of {} units done), which --fresh would discard; to continue it, run without --fresh (or `capfarm resume {}`); to start over, move or delete it first",
        out.display(),
        configs * trials,
        out.display()
    )
}

/// The root attribute naming the code versions of the stages a file's
/// units were computed on ([`crate::stages::code_versions`]).
pub const CODE_VERSIONS_ATTR: &str = "code_versions";

/// Refuses to continue a results file whose units were computed by other
/// code ([`crate::stages::code_versions`]: the stages', or the code that
/// runs a unit): its finished units would mix with units of other tables or
/// another deployment, and "bit-identical on resume" would not hold. A file
/// that names no versions, or not every part (written before they were
/// stored), is continued.
pub fn check_code_versions(out: &Path, grid: &crate::grid::Grid, fresh: bool) -> Result<()> {
    if fresh || !out.exists() {
        return Ok(());
    }
    let want = crate::stages::code_versions(grid);
    let Ok(f) = capfarm_results::ResultsFile::open(out) else {
        return Ok(());
    };
    let Some(capfarm_results::store::AttrValue::Str(had)) = f.root_attribute(CODE_VERSIONS_ATTR)
    else {
        return Ok(());
    };
    match crate::stages::versions_conflict(&had, &want) {
        Some((had, want)) => bail!(
            "{}: its units were computed with {had}, this capfarm has {want}: continuing would mix results of two versions; finish it with the capfarm that started it, or move it away and run the sweep again",
            out.display()
        ),
        None => Ok(()),
    }
}

/// Stores in a results file this sweep created, before anything else runs,
/// the code versions of its stages ([`CODE_VERSIONS_ATTR`]) and, if given,
/// its source files — in the file at once (a checkpoint), so that a sweep
/// killed during its stages leaves a file that has them (it is never a new
/// file again).
fn stamp_new_file(
    store: &mut capfarm_results::ResultsStore,
    grid: &crate::grid::Grid,
    prov: Option<&capfarm_results::Provenance>,
) -> Result<(), capfarm_results::StoreError> {
    let versions = capfarm_results::store::AttrValue::Str(crate::stages::code_versions(grid));
    store.set_root_attributes(&[(CODE_VERSIONS_ATTR, versions)])?;
    if let Some(p) = prov {
        store.set_provenance(p)?;
    }
    store.checkpoint()
}

/// The files a sweep creates for a new results file; removed again when
/// the sweep fails before its workers start, so a corrected command is not
/// refused as "another grid" (docs/reliability.md).
pub struct NewFileGuard {
    paths: Vec<PathBuf>,
    armed: bool,
}

/// The results file `out`, its journal and its lock: what a new file that
/// holds no unit leaves behind.
pub fn with_journal_and_lock(out: &Path) -> Vec<PathBuf> {
    let sib = |ext: &str| {
        let mut s = out.as_os_str().to_owned();
        s.push(ext);
        PathBuf::from(s)
    };
    vec![out.to_path_buf(), sib(".journal"), sib(".lock")]
}

impl NewFileGuard {
    /// Armed when this sweep created `out` (it must hold its lock).
    pub fn new(out: &Path, created: bool) -> NewFileGuard {
        NewFileGuard {
            paths: with_journal_and_lock(out),
            armed: created,
        }
    }

    /// The files removed on drop while armed (none otherwise).
    pub fn files(&self) -> Vec<PathBuf> {
        if self.armed {
            self.paths.clone()
        } else {
            Vec::new()
        }
    }

    /// Keeps the files (units may now be written).
    pub fn disarm(&mut self) {
        self.armed = false;
    }
}

impl Drop for NewFileGuard {
    fn drop(&mut self) {
        if self.armed {
            for p in &self.paths {
                let _ = std::fs::remove_file(p);
            }
        }
    }
}

/// Free bytes for an unprivileged writer on the file system holding `path`
/// (or its nearest existing ancestor).
pub fn free_bytes(path: &Path) -> Option<u64> {
    let mut p = path;
    loop {
        if p.exists() {
            break;
        }
        p = p.parent()?;
        if p.as_os_str().is_empty() {
            p = Path::new(".");
        }
    }
    let c = std::ffi::CString::new(std::os::unix::ffi::OsStrExt::as_bytes(p.as_os_str())).ok()?;
    // SAFETY: statvfs fills the struct we own; `c` is a valid C string.
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut s) } != 0 {
        return None;
    }
    Some(s.f_bavail as u64 * s.f_frsize as u64)
}

/// Below this many free bytes a write error is taken for a full disk.
const NEARLY_FULL: u64 = 64 << 20;

/// Opens (or creates) the results file `out` of a sweep. A file that is
/// no results file or holds another grid is bad input (exit 2), with what
/// the user can do; the rest is [`store_error`].
fn open_out(
    out: &Path,
    header: &capfarm_results::SweepHeader,
    fresh: bool,
) -> Result<capfarm_results::ResultsStore> {
    use capfarm_results::StoreError as E;
    let existed = std::fs::symlink_metadata(out).is_ok();
    capfarm_results::ResultsStore::open(out, header, fresh).map_err(|e| match e {
        E::NotHdf5 { .. } | E::NotCapfarm { .. } => BadInput::wrap(anyhow::anyhow!(
            "{e}; choose another --out, or move it away"
        )),
        E::GridMismatch { .. } => BadInput::wrap(anyhow::anyhow!(
            "{e}; rerun with --fresh to replace it, or choose another --out"
        )),
        e if existed => store_error(e, out),
        e => new_file_error(e, out),
    })
}

/// A results file open for a run, under its lock.
pub struct RunFile {
    /// Armed when this run created the file: removes it again (with its
    /// journal and lock) unless disarmed once units may be written.
    /// Declared first, so that it is dropped while `store` holds the lock.
    pub new_file: NewFileGuard,
    /// The file's single writer.
    pub store: capfarm_results::ResultsStore,
    /// Whether the file was there before this run (decided under the lock:
    /// another sweep may have made it since the checks).
    pub existed: bool,
}

/// Opens (or creates, [`open_out`]) the results file `out` of a run of
/// `grid`; a new one is stamped ([`stamp_new_file`]) with the guard armed,
/// so that a failed stamp leaves no file behind.
pub fn open_run(
    out: &Path,
    grid: &crate::grid::Grid,
    fresh: bool,
    prov: Option<&capfarm_results::Provenance>,
) -> Result<RunFile> {
    let mut store = open_out(out, &super::sweep::header(grid), fresh)?;
    let existed = !store.created();
    // Armed only once we hold the lock: a refused open touches nothing.
    let new_file = NewFileGuard::new(out, !existed);
    if !existed {
        stamp_new_file(&mut store, grid, prov).map_err(|e| new_file_error(e, out))?;
    }
    Ok(RunFile {
        new_file,
        store,
        existed,
    })
}

/// A results-file error, worded for the user: a full disk says so and how
/// to go on (docs/reliability.md); finished units stay in the journal.
pub fn store_error(e: impl std::fmt::Display, out: &Path) -> anyhow::Error {
    worded(e, out, true)
}

/// [`store_error`] for a results file this run was creating, before any
/// unit could be in it: the file goes again ([`NewFileGuard`]), so the way
/// on is to run the same command again, not `capfarm resume`.
pub fn new_file_error(e: impl std::fmt::Display, out: &Path) -> anyhow::Error {
    worded(e, out, false)
}

fn worded(e: impl std::fmt::Display, out: &Path, units_kept: bool) -> anyhow::Error {
    let msg = e.to_string();
    if !is_full(&msg, out) {
        return anyhow::anyhow!("{msg}");
    }
    // What is free now, once the partial file is gone.
    let free = free_bytes(out).map_or(String::new(), |b| format!(" ({b} bytes free now)"));
    let on = if units_kept {
        format!(
            "finished units are kept; free some space, then run `capfarm resume {}`",
            out.display()
        )
    } else {
        "nothing was written; free some space, then run the command again".to_string()
    };
    anyhow::anyhow!(
        "no space left on the device of {}{free}: {msg}; {on}",
        out.display()
    )
}

/// Whether `msg`, an error of writing `out`, is a full disk: it says so
/// (ENOSPC, EDQUOT), or it names no OS error at all and the disk is nearly
/// full (libhdf5 does not always pass the errno on). An error naming
/// another one (a read-only file system on a small disk) is not.
fn is_full(msg: &str, out: &Path) -> bool {
    const FULL: [&str; 5] = [
        "No space left",
        "os error 28",
        "errno = 28",
        "Disk quota exceeded",
        "os error 122",
    ];
    if FULL.iter().any(|s| msg.contains(s)) {
        return true;
    }
    let names_another = msg.contains("os error ") || msg.contains("errno = ");
    !names_another && free_bytes(out).is_some_and(|b| b < NEARLY_FULL)
}

/// Bytes of RAM available now (`MemAvailable`), if the kernel says.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Refuses a sweep whose memory needs exceed the available RAM, before
/// anything is allocated (docs/reliability.md): `fixed` bytes (the table
/// block), `per_unit` bytes per unit (the coordinator's unit bookkeeping)
/// and `per_worker` bytes per worker process (one unit's series).
pub fn check_memory(
    what: &str,
    fixed: u64,
    units: u64,
    per_unit: u64,
    workers: u64,
    per_worker: u64,
) -> Result<()> {
    let need = fixed
        .saturating_add(units.saturating_mul(per_unit))
        .saturating_add(workers.saturating_mul(per_worker));
    if let Some(have) = available_memory() {
        if need > have {
            bail!(
                "{what} needs about {:.1} GiB of memory ({units} units, {workers} workers), {:.1} GiB are available; use fewer trials, episodes or workers",
                need as f64 / (1u64 << 30) as f64,
                have as f64 / (1u64 << 30) as f64
            );
        }
    }
    Ok(())
}
