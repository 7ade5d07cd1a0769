//! `capfarm collect OUT.h5` and `capfarm status OUT.h5`: the per-unit
//! result files of a cluster sweep merged into the one results file through
//! its single writer (`capfarm_results::ResultsStore`), duplicates checked
//! equal; and what is done, finished, running and missing
//! (docs/cluster.md).

use crate::exit::BadInput;
use crate::out::outln;
use anyhow::{anyhow, bail, Result};
use capfarm_cluster::{Manifest, Spool, SweepDir};
use capfarm_results::{ResultsFile, ResultsStore};
use clap::Args;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// Arguments of `capfarm collect`.
#[derive(Args, Debug)]
pub struct CollectArgs {
    /// The results file of a submitted sweep.
    pub file: PathBuf,
    /// Make the results file anew when it is gone (deleted, or moved away
    /// because it was damaged): from the copy the first submit kept in the
    /// sweep directory and every unit result there.
    #[arg(long)]
    pub rebuild: bool,
}

/// Arguments of `capfarm status`.
#[derive(Args, Debug)]
pub struct StatusArgs {
    /// The results file of a submitted sweep.
    pub file: PathBuf,
}

/// The sweep directory of `out`, which must hold a manifest.
/// Every way this fails is bad input (exit 2): no such file, no sweep
/// directory beside it, or a directory of another grid.
pub fn sweep_dir(out: &Path) -> Result<(SweepDir, Manifest)> {
    not_a_directory(out)?;
    let dir = SweepDir::of(out);
    check_not_orphaned(out, &dir)?;
    if !out.exists() {
        return Err(BadInput::wrap(anyhow!(
            "{}: no such results file (a Slurm sweep's file is made by `capfarm submit GRID --slurm --out FILE`)",
            out.display()
        )));
    }
    if !dir.exists() {
        return Err(no_sweep_dir(out, &dir));
    }
    let m = dir.manifest().map_err(|e| BadInput::wrap(anyhow!("{e}")))?;
    let header = capfarm_results::read_header(out).map_err(|e| {
        // A damaged file: the sweep directory can make it anew.
        let rebuild = rebuild_hint(out, &dir)
            .map(|h| format!("; if it is damaged, move it away and {h}"))
            .unwrap_or_default();
        BadInput::wrap(anyhow!("{e}{rebuild}"))
    })?;
    belong_together(out, &header, &m)?;
    Ok((dir, m))
}

/// The line for a results file `out` without its sweep directory `dir`.
fn no_sweep_dir(out: &Path, dir: &SweepDir) -> anyhow::Error {
    BadInput::wrap(anyhow!(
        "{}: no sweep directory `{}` next to it; it is made by `capfarm submit GRID --slurm --out {}`",
        out.display(),
        dir.root().display(),
        out.display()
    ))
}

/// How to make `out` anew, when its sweep directory `dir` can
/// ([`SweepDir::origin`]).
fn rebuild_hint(out: &Path, dir: &SweepDir) -> Option<String> {
    dir.origin().exists().then(|| {
        format!(
            "`capfarm collect {} --rebuild` makes it anew from the directory",
            out.display()
        )
    })
}

/// Bad input when `out` is a directory.
fn not_a_directory(out: &Path) -> Result<()> {
    if out.is_dir() {
        return Err(BadInput::wrap(anyhow!(
            "{}: is a directory, not a results file (give the file `submit --out` named)",
            out.display()
        )));
    }
    Ok(())
}

/// Refuses a sweep directory whose results file is gone (bad input): every
/// task skips the units it had merged (their copies in `merged/` count as
/// done), so a new file would never get them.
pub fn check_not_orphaned(out: &Path, dir: &SweepDir) -> Result<()> {
    if dir.exists() && !out.exists() {
        let rebuild = rebuild_hint(out, dir)
            .map(|h| format!("{h}, or "))
            .unwrap_or_default();
        return Err(BadInput::wrap(anyhow!(
            "{}: the results file is gone, but the sweep directory `{}` of an earlier submission is there (the units it had merged would never be run again into a new file): {rebuild}remove the directory to submit from the start",
            out.display(),
            dir.root().display()
        )));
    }
    Ok(())
}

/// `capfarm collect --rebuild`: a results file that is gone made anew from
/// the sweep directory's copy of it as first submitted
/// ([`SweepDir::origin`]); the [`merge`] that follows puts every unit of
/// `merged/` and `done/` back. Bad input when the file is there (a damaged
/// file is moved away first: nothing is overwritten) or the directory has
/// no copy (made by a capfarm before it kept one).
fn rebuild(out: &Path) -> Result<()> {
    not_a_directory(out)?;
    let dir = SweepDir::of(out);
    if out.exists() {
        return Err(BadInput::wrap(anyhow!(
            "{}: exists; --rebuild makes a results file that is gone anew (move a damaged file away first; units a file lacks are merged by `capfarm collect {}` alone)",
            out.display(),
            out.display()
        )));
    }
    if !dir.exists() {
        return Err(no_sweep_dir(out, &dir));
    }
    let origin = dir.origin();
    if !origin.exists() {
        return Err(BadInput::wrap(anyhow!(
            "{}: the sweep directory holds no copy of the results file as it was submitted (`{}`; a capfarm before 2026-12-25 kept none), so the file cannot be rebuilt: remove the directory to submit from the start",
            out.display(),
            origin.display()
        )));
    }
    capfarm_cluster::sweep_dir::copy_atomic(&origin, out).map_err(|e| anyhow!("{e}"))
}

/// A results file and a sweep directory's manifest of one grid (bad input
/// otherwise: their units would not be the same units).
fn belong_together(out: &Path, header: &capfarm_results::SweepHeader, m: &Manifest) -> Result<()> {
    if header.grid_hash != m.grid_hash {
        return Err(BadInput::wrap(anyhow!(
            "{}: holds grid {} ({}), the sweep directory `{}` grid {} ({}); they do not belong together",
            out.display(),
            header.grid,
            header.grid_hash,
            SweepDir::of(out).root().display(),
            m.grid,
            m.grid_hash
        )));
    }
    Ok(())
}

/// The unit results to merge into a file that holds `done`: every file of
/// `done/`, and the merged copy of each unit of `merged/` the file lacks (a
/// rebuilt file, or one put back from an older copy: every task skips
/// the units of `merged/`, so nothing else would bring them back).
fn to_merge(spool: &Spool, done: &HashSet<u64>) -> Result<capfarm_cluster::spool::Scan> {
    let mut scan = spool.scan().map_err(|e| anyhow!("{e}"))?;
    for unit in spool.merged().map_err(|e| anyhow!("{e}"))?.into_keys() {
        if !done.contains(&unit) {
            scan.entry(unit).or_default();
        }
    }
    Ok(scan)
}

/// Units of the results file that are done.
pub fn done_in_file(out: &Path) -> Result<HashSet<u64>> {
    let f = ResultsFile::open(out).map_err(|e| anyhow!("{e}"))?;
    let h = f.header();
    let mut done = HashSet::new();
    for c in &h.configs {
        let flags = f.done(c.id).map_err(|e| anyhow!("{e}"))?;
        for (t, &d) in flags.iter().enumerate() {
            if d != 0 {
                done.insert(capfarm_cluster::UnitId::number(c.id, t, h.trials));
            }
        }
    }
    Ok(done)
}

/// Where the units of a cluster sweep stand.
#[derive(Debug, Clone, Default)]
pub struct Counts {
    /// In the results file.
    pub done: usize,
    /// Finished (a result file waits in `done/`), not merged yet.
    pub finished: usize,
    /// Neither.
    pub missing: Vec<u64>,
    /// All units.
    pub total: usize,
}

/// Counts of `out`'s sweep.
pub fn counts(out: &Path, m: &Manifest, spool: &Spool) -> Result<Counts> {
    let done = done_in_file(out)?;
    let scan = to_merge(spool, &done)?;
    let mut c = Counts {
        total: m.units.len(),
        ..Counts::default()
    };
    for u in &m.units {
        if done.contains(&u.unit) {
            c.done += 1;
        } else if scan.contains_key(&u.unit) {
            c.finished += 1;
        } else {
            c.missing.push(u.unit);
        }
    }
    Ok(c)
}

/// What one merge did.
#[derive(Debug, Clone, Default)]
pub struct Merged {
    /// Units written into the results file.
    pub written: usize,
    /// Extra copies found equal and dropped.
    pub duplicates: usize,
}

/// Merges every finished unit of `out`'s sweep into `out`. All copies of a
/// unit are checked byte-equal first; a unit already in the file is only
/// checked. Units are durable in the store's journal before their files
/// are retired, so an interrupted merge loses nothing.
pub fn merge(out: &Path, m: &Manifest, spool: &Spool) -> Result<Merged> {
    let scan = to_merge(spool, &done_in_file(out)?)?;
    let mut merged = Merged::default();
    if scan.is_empty() {
        return Ok(merged);
    }
    let header = capfarm_results::read_header(out).map_err(|e| anyhow!("{e}"))?;
    belong_together(out, &header, m)?;
    let seeds: std::collections::HashMap<u64, u64> =
        m.units.iter().map(|u| (u.unit, u.seed)).collect();
    let mut store = ResultsStore::open(out, &header, false).map_err(|e| anyhow!("{e}"))?;
    const BATCH: usize = 256;
    let entries: Vec<_> = scan.into_iter().collect();
    for chunk in entries.chunks(BATCH) {
        let mut units = Vec::new();
        for (unit, copies) in chunk {
            let r = spool
                .read_checked(*unit, copies)
                .map_err(|e| anyhow!("{e}"))?;
            // A unit of `merged/` alone has no copy in `done/`.
            let source = copies
                .first()
                .cloned()
                .unwrap_or_else(|| spool.merged_path(*unit));
            if seeds.get(unit) != Some(&r.id.seed) {
                bail!(
                    "{}: unit {unit} (config {}, trial {}) has seed {}, this sweep gives it {:?}; the file belongs to another sweep",
                    source.display(),
                    r.id.config,
                    r.id.trial,
                    r.id.seed,
                    seeds.get(unit)
                );
            }
            if store.is_done(r.id.config as usize, r.id.trial as usize) {
                // Every copy is a late duplicate (checked against the kept one).
                merged.duplicates += copies.len();
                continue;
            }
            merged.duplicates += copies.len().saturating_sub(1);
            let res = capfarm_worker::wire::decode_result(&r.payload)
                .map_err(|e| anyhow!("{}: {e}", source.display()))?;
            let encoded = crate::farm_setup::encoded_unit(r.id.config, r.id.trial, res);
            units.push(encoded.ok_or_else(|| {
                anyhow!("{}: unit {unit} has no encoded series", source.display())
            })?);
        }
        store.write_encoded(&units).map_err(|e| anyhow!("{e}"))?;
        merged.written += units.len();
        for (unit, copies) in chunk {
            spool.retire(*unit, copies).map_err(|e| anyhow!("{e}"))?;
        }
    }
    store.finish().map_err(|e| anyhow!("{e}"))?;
    Ok(merged)
}

/// Runs `capfarm collect`.
pub fn run(a: &CollectArgs) -> Result<()> {
    if a.rebuild {
        rebuild(&a.file)?;
        outln!(
            "{}: made anew from `{}`; merging the units of the sweep directory",
            a.file.display(),
            SweepDir::of(&a.file).origin().display()
        );
    }
    let (dir, m) = sweep_dir(&a.file)?;
    let spool = dir.spool().map_err(|e| anyhow!("{e}"))?;
    let merged = merge(&a.file, &m, &spool)?;
    let c = counts(&a.file, &m, &spool)?;
    outln!(
        "{}: merged {} units ({} duplicate copies checked equal); {} of {} units done, {} missing{}",
        a.file.display(),
        merged.written,
        merged.duplicates,
        c.done,
        c.total,
        c.missing.len(),
        if c.missing.is_empty() {
            String::new()
        } else {
            format!(
                " (`capfarm resume {} --slurm` submits them)",
                a.file.display()
            )
        }
    );
    Ok(())
}

/// Runs `capfarm status`.
pub fn status(a: &StatusArgs) -> Result<()> {
    let (dir, m) = sweep_dir(&a.file)?;
    let spool = dir.spool().map_err(|e| anyhow!("{e}"))?;
    let c = counts(&a.file, &m, &spool)?;
    let running = dir.running().map_err(|e| anyhow!("{e}"))?;
    let missing: HashSet<u64> = c.missing.iter().copied().collect();
    let mut running_units = 0;
    for r in &running {
        running_units += m
            .task_units(r.task)
            .iter()
            .filter(|u| missing.contains(&u.unit))
            .count();
    }
    let mut text = format!(
        "{}: grid {}, {} units: {} done, {} finished (not collected), {} running, {} missing\n",
        a.file.display(),
        m.grid,
        c.total,
        c.done,
        c.finished,
        running_units,
        c.missing.len() - running_units.min(c.missing.len())
    );
    let now = capfarm_cluster::sweep_dir::now_unix();
    for r in &running {
        text.push_str(&format!(
            "  task {} running as job {} on {} (pid {}, restart {}, for {} s)\n",
            r.task,
            r.job,
            r.host,
            r.pid,
            r.restart,
            now.saturating_sub(r.started_unix)
        ));
    }
    let jobs = dir.jobs().map_err(|e| anyhow!("{e}"))?;
    if !jobs.is_empty() {
        text.push_str("Slurm jobs:");
        for j in &jobs {
            text.push_str(&format!(
                " {} ({}, --array={}, {} units)",
                j.job_id, j.kind, j.array, j.units
            ));
        }
        text.push('\n');
    }
    super::print(&text)
}
