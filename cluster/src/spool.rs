//! Per-unit result files of the cluster paths (docs/cluster.md).
//!
//! An array task (or a queue coordinator's writer) stores each unit's
//! result as one file, written under `tmp/` and renamed into `done/` once
//! complete and fsync'd, so a file in `done/` is always whole: a task
//! killed mid-write leaves only a `tmp/` file, which never counts. A unit
//! may get several files (a requeued task that ran twice, a duplicate
//! delivery): [`Spool::scan`] groups them by unit id and [`Spool::merged`]
//! checks the copies are byte-equal before the merge keeps one.
//!
//! File format (little endian): `CFS1`, unit u64, config u32, trial u32,
//! seed u64, payload length u64, the payload (a worker's `Done` message,
//! `capfarm_worker::wire`), CRC-32 of everything before.

use crate::error::{ClusterError, Result};
use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

pub use capfarm_unit::UnitId;

const MAGIC: &[u8; 4] = b"CFS1";
const HEAD: usize = 4 + 8 + 4 + 4 + 8 + 8;

/// One result file read back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpoolResult {
    /// The unit.
    pub id: UnitId,
    /// The worker's encoded result.
    pub payload: Vec<u8>,
}

/// Encodes a result file's bytes.
pub fn encode(id: &UnitId, payload: &[u8]) -> Vec<u8> {
    let mut b = Vec::with_capacity(HEAD + payload.len() + 4);
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&id.unit.to_le_bytes());
    b.extend_from_slice(&id.config.to_le_bytes());
    b.extend_from_slice(&id.trial.to_le_bytes());
    b.extend_from_slice(&id.seed.to_le_bytes());
    b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    b.extend_from_slice(payload);
    let crc = crc32fast::hash(&b);
    b.extend_from_slice(&crc.to_le_bytes());
    b
}

/// Decodes a result file's bytes (`path` for the message).
pub fn decode(bytes: &[u8], path: &Path) -> Result<SpoolResult> {
    let bad = |what: &str| ClusterError::Corrupt {
        path: path.to_path_buf(),
        what: what.to_string(),
    };
    if bytes.len() < HEAD + 4 || &bytes[..4] != MAGIC {
        return Err(bad("not a capfarm unit result (CFS1)"));
    }
    let (body, crc) = bytes.split_at(bytes.len() - 4);
    if crc32fast::hash(body) != u32::from_le_bytes(crc.try_into().expect("4 bytes")) {
        return Err(bad("checksum mismatch (damaged file)"));
    }
    let u64_at = |o: usize| u64::from_le_bytes(body[o..o + 8].try_into().expect("8 bytes"));
    let u32_at = |o: usize| u32::from_le_bytes(body[o..o + 4].try_into().expect("4 bytes"));
    let id = UnitId {
        unit: u64_at(4),
        config: u32_at(12),
        trial: u32_at(16),
        seed: u64_at(20),
    };
    let len = u64_at(28) as usize;
    if body.len() != HEAD + len {
        return Err(bad("length mismatch (damaged file)"));
    }
    Ok(SpoolResult {
        id,
        payload: body[HEAD..].to_vec(),
    })
}

/// The result files of one sweep: `<root>/tmp`, `<root>/done`,
/// `<root>/merged`.
#[derive(Debug, Clone)]
pub struct Spool {
    root: PathBuf,
}

/// The files of `done/`, grouped by unit id.
pub type Scan = BTreeMap<u64, Vec<PathBuf>>;

impl Spool {
    /// The spool under `root` (created if missing).
    pub fn open(root: &Path) -> Result<Spool> {
        for d in ["tmp", "done", "merged"] {
            let p = root.join(d);
            fs::create_dir_all(&p).map_err(ClusterError::io("create the directory", &p))?;
        }
        Ok(Spool {
            root: root.to_path_buf(),
        })
    }

    /// `done/`.
    pub fn done_dir(&self) -> PathBuf {
        self.root.join("done")
    }

    /// Stores one unit's result as `done/u<unit>-<tag>.cfr` (tag: who
    /// wrote it, e.g. `<job>-r<restart>`), atomically: written to `tmp/`,
    /// fsync'd, renamed.
    pub fn write(&self, id: &UnitId, payload: &[u8], tag: &str) -> Result<PathBuf> {
        let name = format!("u{:010}-{tag}.cfr", id.unit);
        // `<name>.<pid>.<host>`: the sweep directory is shared by every
        // node, and a pid is unique only on its own (see `clean_tmp`).
        let tmp = self.root.join("tmp").join(format!(
            "{name}.{}.{}",
            std::process::id(),
            crate::hostname()
        ));
        let done = self.done_dir().join(&name);
        let bytes = encode(id, payload);
        let written = fs::File::create(&tmp)
            .and_then(|mut f| f.write_all(&bytes).and_then(|()| f.sync_all()));
        if let Err(e) = written {
            let _ = fs::remove_file(&tmp);
            return Err(ClusterError::io("write the unit result", &tmp)(e));
        }
        fs::rename(&tmp, &done).map_err(ClusterError::io("rename the unit result to", &done))?;
        fsync_dir(&self.done_dir())?;
        Ok(done)
    }

    /// Every complete result file in `done/`, by unit.
    pub fn scan(&self) -> Result<Scan> {
        scan_dir(&self.done_dir())
    }

    /// Units already merged (a copy kept in `merged/`).
    pub fn merged(&self) -> Result<Scan> {
        scan_dir(&self.root.join("merged"))
    }

    /// Reads one file.
    pub fn read(path: &Path) -> Result<SpoolResult> {
        let bytes = fs::read(path).map_err(ClusterError::io("read", path))?;
        decode(&bytes, path)
    }

    /// Reads every copy of one unit (and its merged copy, if any) and
    /// checks they are byte-equal; returns one.
    pub fn read_checked(&self, unit: u64, copies: &[PathBuf]) -> Result<SpoolResult> {
        let merged = self.merged_copy(unit)?;
        let mut first: Option<(PathBuf, SpoolResult)> = None;
        for p in merged.iter().chain(copies) {
            let r = Self::read(p)?;
            if r.id.unit != unit {
                return Err(ClusterError::Corrupt {
                    path: p.clone(),
                    what: format!("holds unit {}, its name says {unit}", r.id.unit),
                });
            }
            match &first {
                None => first = Some((p.clone(), r)),
                Some((fp, f)) if *f != r => {
                    return Err(ClusterError::Differs {
                        unit,
                        a: fp.clone(),
                        b: p.clone(),
                    })
                }
                Some(_) => {}
            }
        }
        first.map(|(_, r)| r).ok_or_else(|| ClusterError::Corrupt {
            path: self.done_dir(),
            what: format!("no file of unit {unit}"),
        })
    }

    fn merged_copy(&self, unit: u64) -> Result<Option<PathBuf>> {
        let p = self.merged_path(unit);
        Ok(p.exists().then_some(p))
    }

    /// Where the merged copy of `unit` is kept: `merged/u<unit>.cfr`.
    pub fn merged_path(&self, unit: u64) -> PathBuf {
        self.root.join("merged").join(format!("u{unit:010}.cfr"))
    }

    /// After the results file holds `unit`: keeps one copy as
    /// `merged/u<unit>.cfr` (later duplicates are checked against it) and
    /// removes the others.
    pub fn retire(&self, unit: u64, copies: &[PathBuf]) -> Result<()> {
        let keep = self.merged_path(unit);
        for (i, p) in copies.iter().enumerate() {
            if i == 0 && !keep.exists() {
                fs::rename(p, &keep)
                    .map_err(ClusterError::io("move the merged result to", &keep))?;
            } else {
                fs::remove_file(p).map_err(ClusterError::io("remove the merged result", p))?;
            }
        }
        Ok(())
    }

    /// Removes the `tmp/` files of processes that no longer run (a killed
    /// task's partial output): this node's whose process is gone, and any
    /// node's older than [`STALE_TMP`] (a unit's file is written and
    /// renamed in milliseconds). Another node's recent files are left
    /// alone: its pids cannot be checked from here, and it may be writing
    /// them now.
    pub fn clean_tmp(&self) -> Result<usize> {
        let dir = self.root.join("tmp");
        let host = crate::hostname();
        let mut n = 0;
        for e in fs::read_dir(&dir)
            .map_err(ClusterError::io("list", &dir))?
            .flatten()
        {
            let name = e.file_name().to_string_lossy().to_string();
            let writer = name
                .split_once(".cfr.")
                .and_then(|(_, w)| w.split_once('.'))
                .and_then(|(pid, h)| Some((pid.parse::<u32>().ok()?, h)));
            let dead_here = writer.is_some_and(|(pid, h)| h == host && !crate::process_alive(pid));
            let stale = e
                .metadata()
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok())
                .is_some_and(|age| age > STALE_TMP);
            if (dead_here || stale) && fs::remove_file(e.path()).is_ok() {
                n += 1;
            }
        }
        Ok(n)
    }
}

/// Age past which a `tmp/` file of any node counts as left behind.
pub const STALE_TMP: std::time::Duration = std::time::Duration::from_secs(3600);

fn scan_dir(dir: &Path) -> Result<Scan> {
    let mut out = Scan::new();
    let rd = match fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(ClusterError::io("list", dir)(e)),
    };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let Some(rest) = name.strip_prefix('u').filter(|_| name.ends_with(".cfr")) else {
            continue;
        };
        let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
        if let Ok(unit) = digits.parse::<u64>() {
            out.entry(unit).or_default().push(e.path());
        }
    }
    for v in out.values_mut() {
        v.sort();
    }
    Ok(out)
}

/// fsyncs a directory (a rename into it is durable afterwards).
pub fn fsync_dir(dir: &Path) -> Result<()> {
    fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(ClusterError::io("fsync the directory", dir))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("capfarm-spool-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_result_file_round_trips_and_damage_is_found() {
        let id = UnitId {
            unit: 7,
            config: 3,
            trial: 1,
            seed: 99,
        };
        let b = encode(&id, b"payload");
        let r = decode(&b, Path::new("x")).unwrap();
        assert_eq!((r.id, r.payload.as_slice()), (id, &b"payload"[..]));
        let mut bad = b.clone();
        bad[HEAD + 2] ^= 1;
        assert!(decode(&bad, Path::new("x"))
            .unwrap_err()
            .to_string()
            .contains("checksum"));
        assert!(decode(&b[..b.len() - 1], Path::new("x")).is_err());
    }

    #[test]
    fn clean_tmp_removes_only_what_no_node_can_still_be_writing() {
        let d = tmpdir("clean");
        let s = Spool::open(&d).unwrap();
        let host = crate::hostname();
        let tmp = |n: &str| d.join("tmp").join(n);
        let me = std::process::id();
        let files = [
            format!("u0000000001-a.cfr.{me}.{host}"),       // live, here
            format!("u0000000002-a.cfr.4000000000.{host}"), // dead, here
            "u0000000003-a.cfr.4000000000.node-b.lan".to_string(), // another node
            "u0000000004-a.cfr.4000000000.node-b.lan".to_string(), // another node, old
        ];
        for f in &files {
            fs::write(tmp(f), b"partial").unwrap();
        }
        let old = std::time::SystemTime::now() - 2 * STALE_TMP;
        fs::File::options()
            .write(true)
            .open(tmp(&files[3]))
            .unwrap()
            .set_modified(old)
            .unwrap();
        assert_eq!(s.clean_tmp().unwrap(), 2);
        let left: Vec<bool> = files.iter().map(|f| tmp(f).exists()).collect();
        assert_eq!(left, [true, false, true, false]);
        // A written unit leaves nothing in tmp/ and names its node there
        // while it is written.
        let id = UnitId {
            unit: 9,
            config: 0,
            trial: 0,
            seed: 1,
        };
        s.write(&id, b"x", "t").unwrap();
        assert_eq!(fs::read_dir(d.join("tmp")).unwrap().count(), 2);
        let _ = fs::remove_dir_all(&d);
    }

    #[test]
    fn duplicates_are_grouped_checked_and_retired() {
        let d = tmpdir("dup");
        let s = Spool::open(&d).unwrap();
        let id = UnitId {
            unit: 5,
            config: 1,
            trial: 0,
            seed: 1,
        };
        s.write(&id, b"same", "a").unwrap();
        s.write(&id, b"same", "b").unwrap();
        let scan = s.scan().unwrap();
        assert_eq!(scan[&5].len(), 2);
        assert_eq!(s.read_checked(5, &scan[&5]).unwrap().payload, b"same");
        s.retire(5, &scan[&5]).unwrap();
        assert!(s.scan().unwrap().is_empty());
        // A later copy that differs from the merged one is refused.
        let p = s.write(&id, b"other", "c").unwrap();
        let e = s.read_checked(5, &[p]).unwrap_err();
        assert!(matches!(e, ClusterError::Differs { unit: 5, .. }), "{e}");
        let _ = fs::remove_dir_all(&d);
    }
}
