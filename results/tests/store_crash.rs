//! Crash safety: a writer killed with SIGKILL at random moments never leaves
//! a file HDF5 cannot open, never a `done` trial with partial data, and the
//! resumed sweep ends bit-identical to an uninterrupted one. Plus targeted
//! cases: a torn journal tail, a kill between the rename and the journal
//! truncation.

mod store_util;

use std::fs;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use capfarm_results::{ResultsStore, SweepHeader};
use store_util::*;

const CHILD_ENV: &str = "CAPFARM_STORE_CRASH_CHILD";
const ORDER_ENV: &str = "CAPFARM_STORE_CRASH_ORDER";

fn sweep() -> SweepHeader {
    header(4, 6, 4000, "crash-grid")
}

/// Writes `h`'s units in order with one checkpoint (in this process).
fn reference(path: &Path, h: &SweepHeader) {
    let mut s = ResultsStore::open(path, h, false).unwrap();
    for (c, t) in all_units(h) {
        s.write_unit(&unit(h, c, t).rec()).unwrap();
    }
    s.finish().unwrap();
}

/// The child of `killed_writer_never_corrupts_and_resume_is_bit_identical`:
/// resumes the sweep at `$CAPFARM_STORE_CRASH_CHILD` and writes the
/// remaining units in a shuffled order, in batches of 1–3, checkpointing
/// every third write. Run on its own (no such variable), it writes a whole
/// sweep that way, which must equal the reference written in order.
#[test]
fn crash_child() {
    let Ok(path) = std::env::var(CHILD_ENV) else {
        let dir = tempfile::tempdir().unwrap();
        let (out, refp) = (dir.path().join("shuffled.h5"), dir.path().join("ref.h5"));
        write_rest(&out, 3);
        reference(&refp, &sweep());
        assert_identical(&out, &refp);
        return;
    };
    let seed: u64 = std::env::var(ORDER_ENV)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    write_rest(Path::new(&path), seed);
}

/// Opens (or resumes) the sweep at `path` and writes the units not yet
/// done in the order `seed` shuffles them (see [`crash_child`]).
fn write_rest(path: &Path, seed: u64) {
    let h = sweep();
    let mut s = ResultsStore::open(path, &h, false).unwrap();
    let todo: Vec<_> = shuffled(all_units(&h), seed)
        .into_iter()
        .filter(|&(c, t)| !s.is_done(c, t))
        .collect();
    let mut i = 0;
    let mut round = seed as usize;
    let mut since_checkpoint = round % 3;
    while i < todo.len() {
        let k = (1 + round % 3).min(todo.len() - i);
        let units: Vec<Unit> = todo[i..i + k]
            .iter()
            .map(|&(c, t)| unit(&h, c, t))
            .collect();
        let recs: Vec<_> = units.iter().map(Unit::rec).collect();
        s.write_units(&recs).unwrap();
        i += k;
        round += 1;
        since_checkpoint += 1;
        if since_checkpoint == 3 {
            s.checkpoint().unwrap();
            since_checkpoint = 0;
        }
    }
    s.finish().unwrap();
}

fn child(path: &Path, order: u64) -> Command {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args(["crash_child", "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, path)
        .env(ORDER_ENV, order.to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    cmd
}

fn remove_sweep(path: &Path) {
    for ext in ["", ".journal", ".tmp", ".lock"] {
        let _ = fs::remove_file(format!("{}{ext}", path.display()));
    }
}

fn side(path: &Path, ext: &str) -> PathBuf {
    PathBuf::from(format!("{}{ext}", path.display()))
}

#[test]
fn killed_writer_never_corrupts_and_resume_is_bit_identical() {
    let dir = tempfile::tempdir().unwrap();
    let h = sweep();
    let total = all_units(&h).len();
    let refp = dir.path().join("reference.h5");
    reference(&refp, &h);

    // An uninterrupted child run: checks the child and times it.
    let calib = dir.path().join("calibration.h5");
    let t0 = Instant::now();
    let out = child(&calib, 7).output().unwrap();
    let full = t0.elapsed();
    assert!(
        out.status.success(),
        "child failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_identical(&calib, &refp);

    let mut seed: u64 = std::env::var("CAPFARM_CRASH_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    eprintln!("crash test: uninterrupted child run {full:?}; CAPFARM_CRASH_SEED={seed}");
    let mut rand = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };

    let target = dir.path().join("killed.h5");
    let (mut kills, mut rounds, mut sweeps) = (0, 0u64, 0);
    while kills < 12 || rounds == 0 {
        rounds += 1;
        let delay = Duration::from_micros(rand() % (full.as_micros() as u64 * 3 / 4).max(1));
        let mut c = child(&target, rounds).spawn().unwrap();
        std::thread::sleep(delay);
        let finished = match c.try_wait().unwrap() {
            Some(_) => true,
            None => {
                c.kill().unwrap(); // SIGKILL
                false
            }
        };
        let status = c.wait().unwrap();
        if finished || status.success() {
            let mut err = String::new();
            c.stderr.take().unwrap().read_to_string(&mut err).unwrap();
            assert!(status.success(), "child failed on its own: {err}");
        } else {
            kills += 1;
        }
        let done = if target.exists() {
            check_file(&target, &h)
        } else {
            0
        };
        eprintln!(
            "round {rounds}: {} after {delay:?}, {done}/{total} trials done in the .h5, journal {} bytes",
            if status.success() { "finished" } else { "killed" },
            fs::metadata(side(&target, ".journal")).map(|m| m.len()).unwrap_or(0)
        );
        if status.success() {
            assert_eq!(done, total);
            assert_identical(&target, &refp);
            assert!(!side(&target, ".journal").exists() && !side(&target, ".tmp").exists());
            sweeps += 1;
            remove_sweep(&target); // and start another sweep
        }
        assert!(rounds < 400, "no progress");
    }
    // Resume the last, interrupted sweep to the end.
    let out = child(&target, 999).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(check_file(&target, &h), total);
    assert_identical(&target, &refp);
    eprintln!(
        "crash test: {kills} kills over {rounds} rounds, {sweeps} sweeps completed between kills"
    );
}

#[test]
fn torn_or_damaged_journal_tail_is_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let h = header(2, 3, 300, "torn");
    let refp = dir.path().join("ref.h5");
    reference(&refp, &h);

    let base = dir.path().join("base.h5");
    let mut s = ResultsStore::open(&base, &h, false).unwrap();
    let order = shuffled(all_units(&h), 3);
    s.write_unit(&unit(&h, order[0].0, order[0].1).rec())
        .unwrap();
    s.checkpoint().unwrap();
    let mut ends = vec![fs::metadata(side(&base, ".journal")).unwrap().len()];
    for &(c, t) in &order[1..4] {
        s.write_unit(&unit(&h, c, t).rec()).unwrap();
        ends.push(fs::metadata(side(&base, ".journal")).unwrap().len());
    }
    drop(s); // killed: three units in the journal only
    let h5 = fs::read(&base).unwrap();
    let journal = fs::read(side(&base, ".journal")).unwrap();

    let case = dir.path().join("case.h5");
    let cuts: Vec<u64> = (0..journal.len() as u64)
        .step_by(997)
        .chain([
            ends[1],
            ends[2],
            ends[2] + 1,
            ends[3] - 1,
            ends[3],
            10,
            24,
            0,
        ])
        .collect();
    for cut in cuts {
        for damage in [false, true] {
            remove_sweep(&case);
            fs::write(&case, &h5).unwrap();
            let mut j = journal[..cut as usize].to_vec();
            if damage && !j.is_empty() {
                let last = j.len() - 1;
                j[last] ^= 0x40; // a flipped bit in the last byte kept
            }
            fs::write(side(&case, ".journal"), &j).unwrap();
            let s = ResultsStore::open(&case, &h, false).unwrap();
            // The whole records before the cut survive, less the last one
            // if the flipped bit fell into it.
            let whole = ends[1..].iter().filter(|&&e| e <= cut).count();
            let want = if damage && ends[1..].contains(&cut) {
                whole - 1
            } else {
                whole
            };
            let got = s.done_count() - 1;
            assert_eq!(got, want, "cut at byte {cut}, damaged: {damage}");
            drop(s);
            assert_eq!(check_file(&case, &h), 1 + got);
            // …and the sweep resumes to the end, identical to the reference.
            let mut s = ResultsStore::open(&case, &h, false).unwrap();
            for (c, t) in s.pending() {
                s.write_unit(&unit(&h, c, t).rec()).unwrap();
            }
            s.finish().unwrap();
            assert_identical(&case, &refp);
        }
    }
}

#[test]
fn kill_after_rename_before_journal_truncation_merges_again_harmlessly() {
    let dir = tempfile::tempdir().unwrap();
    let h = header(3, 2, 500, "rename");
    let refp = dir.path().join("ref.h5");
    reference(&refp, &h);

    let p = dir.path().join("p.h5");
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    let order = shuffled(all_units(&h), 11);
    for &(c, t) in &order[..4] {
        s.write_unit(&unit(&h, c, t).rec()).unwrap();
    }
    let journal = fs::read(side(&p, ".journal")).unwrap();
    s.checkpoint().unwrap();
    drop(s);
    // As if killed between the rename and the truncation: the merged units
    // are still in the journal.
    fs::write(side(&p, ".journal"), &journal).unwrap();
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    assert_eq!(s.done_count(), 4);
    for (c, t) in s.pending() {
        s.write_unit(&unit(&h, c, t).rec()).unwrap();
    }
    s.finish().unwrap();
    assert_identical(&p, &refp);
}
