//! The farm end to end: real worker processes, real iceoryx2 shared memory,
//! real HDF5 and Zarr files. A coordinator killed with SIGKILL part-way and
//! resumed ends bit-identical to an uninterrupted sweep; a killed worker's
//! units are re-run elsewhere.

mod common;

use capfarm_results::ResultsFile;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn sweep(out: &Path, store: &Path) -> Command {
    let mut c = sweep_command("configs/navigation_q.toml", 2, SMALL, out, store);
    c.args(["--checkpoint-secs", "1"]);
    c
}

/// The uninterrupted reference sweep (its Zarr store is shared, so later
/// sweeps reuse the stages), and how long a sweep takes with cached stages.
fn reference() -> &'static (PathBuf, PathBuf, Duration) {
    static R: OnceLock<(PathBuf, PathBuf, Duration)> = OnceLock::new();
    R.get_or_init(|| {
        let (out, store, took) = reference_sweep("reference", sweep);
        // Re-running a finished sweep has nothing to do and changes nothing.
        let before = std::fs::read(&out).unwrap();
        let o = run(&mut sweep(&out, &store));
        assert!(o.status.success());
        assert_eq!(std::fs::read(&out).unwrap(), before);
        (out, store, took)
    })
}

#[test]
fn killed_coordinator_resumes_to_bit_identical_datasets() {
    let (ref_out, store, took) = reference().clone();
    let want = bits(&ref_out);
    let dir = scratch("killed");
    let out = dir.join("int.h5");
    // Kill at three different moments, resuming by re-running the same
    // command each time; then once more by `capfarm resume`.
    let mut interrupted = 0;
    for fraction in [0.25, 0.5, 0.8] {
        kill_after(sweep(&out, &store), took.mul_f64(fraction));
        if !out.exists() {
            interrupted += 1;
        } else {
            // The file always opens, and every trial marked done is whole.
            let f = ResultsFile::open(&out).expect("a killed sweep leaves a readable file");
            let done: usize = (0..f.header().configs.len())
                .map(|c| f.done(c).unwrap().iter().filter(|&&d| d == 1).count())
                .sum();
            if done < f.header().configs.len() * f.header().trials {
                interrupted += 1;
            }
            for c in 0..f.header().configs.len() {
                let done = f.done(c).unwrap();
                let got = f.dataset_bits(c, "return").unwrap().values;
                let reference = &want
                    .iter()
                    .find(|b| b.config == c && b.name == "return")
                    .unwrap()
                    .values;
                let per_trial = got.len() / done.len();
                for (t, &d) in done.iter().enumerate() {
                    if d == 1 {
                        assert_eq!(
                            got[t * per_trial..(t + 1) * per_trial],
                            reference[t * per_trial..(t + 1) * per_trial]
                        );
                    }
                }
            }
        }
    }
    assert!(
        interrupted >= 2,
        "the kills should land part-way ({interrupted} of 3 did)"
    );
    resume_to(&out, &store, &want);
}

#[test]
fn killed_worker_has_its_units_rerun() {
    let (ref_out, store, _) = reference().clone();
    let want = bits(&ref_out);
    let dir = scratch("worker-kill");
    let out = dir.join("w.h5");
    let (_, _, took) = reference().clone();
    let child = sweep(&out, &store)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the workers, then kill one part-way.
    let t = Instant::now();
    let victim = loop {
        let kids = children(child.id());
        if kids.len() >= 2 {
            std::thread::sleep(took.mul_f64(0.3));
            break kids[0];
        }
        assert!(t.elapsed() < Duration::from_secs(60), "no workers appeared");
        std::thread::sleep(Duration::from_millis(10));
    };
    Command::new("kill")
        .args(["-9", &victim.to_string()])
        .status()
        .unwrap();
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("died"), "the death is reported: {err}");
    assert_same_bits(&out, &want, "after a worker was killed");
}

#[test]
fn a_results_file_of_another_grid_is_refused_unchanged() {
    let (ref_out, store, _) = reference().clone();
    let dir = scratch("mismatch");
    let out = dir.join("other.h5");
    std::fs::copy(&ref_out, &out).unwrap();
    let before = std::fs::read(&out).unwrap();
    let mut c = sweep(&out, &store);
    c.args(["--set", "seed=7"]);
    let o = run(&mut c);
    assert_one_line_error(
        &o,
        "rerun with --fresh to replace it, or choose another --out",
    );
    assert_eq!(o.status.code(), Some(2), "bad input");
    // A file that is no HDF5 file: bad input too, the file untouched.
    let junk = dir.join("junk.h5");
    std::fs::write(&junk, b"not hdf5").unwrap();
    let o = run(&mut sweep(&junk, &store));
    assert_one_line_error(
        &o,
        "is not an HDF5 file; capfarm left it untouched; choose another --out",
    );
    assert_eq!(o.status.code(), Some(2), "bad input");
    assert_eq!(std::fs::read(&junk).unwrap(), b"not hdf5");
    // A directory as --out, a file as --store: bad input.
    let o = run(&mut sweep(&dir, &store));
    assert_one_line_error(&o, "is a directory: give the results file's path");
    assert_eq!(o.status.code(), Some(2), "bad input");
    let o = run(&mut sweep(&dir.join("x.h5"), &junk));
    assert_one_line_error(&o, "not a capfarm policy store");
    assert_eq!(o.status.code(), Some(2), "bad input");
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "the existing results are untouched"
    );
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), &target).unwrap();
        }
    }
}

/// A chunk file of the pre-trained Q-tables under a policy store.
fn a_q_chunk(store: &Path) -> PathBuf {
    let entry = std::fs::read_dir(store.join("pretrain"))
        .unwrap()
        .flatten()
        .find(|e| e.file_type().unwrap().is_dir())
        .expect("a pre-training entry")
        .path();
    a_chunk(&entry.join("q"))
}

#[test]
fn a_damaged_stage_store_entry_is_computed_again_with_a_warning() {
    let (ref_out, store, took) = reference().clone();
    let want = bits(&ref_out);
    let dir = scratch("damaged-store");
    let bad = dir.join("bad.zarr");
    copy_dir(&store, &bad);
    let chunk = a_q_chunk(&bad);
    std::fs::write(&chunk, b"not zstd").unwrap();
    // A results file that a killed sweep left part-way.
    let out = dir.join("partial.h5");
    let partial = [0.4, 0.2, 0.1].into_iter().any(|fraction| {
        let _ = std::fs::remove_file(&out);
        kill_after(sweep(&out, &store), took.mul_f64(fraction));
        out.exists() && {
            let f = ResultsFile::open(&out).unwrap();
            (0..f.header().configs.len()).any(|c| f.done(c).unwrap().contains(&0))
        }
    });
    assert!(partial, "no kill left the sweep part-way");
    // The dry run reads the entry as the sweep will: damaged, to compute
    // (before, it said "cached" because the entry exists).
    let dry = |store: &Path| {
        let o = run(sweep(&out, store).arg("--dry-run"));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        text.lines()
            .find(|l| l.starts_with("stages"))
            .unwrap_or_else(|| panic!("no stages line: {text}"))
            .to_string()
    };
    let line = dry(&bad);
    assert!(
        line.contains("pre-training damaged in the store") && line.contains("to compute again"),
        "{line}"
    );
    assert!(
        dry(&store).contains("pre-training cached"),
        "the good store"
    );
    // Resuming it with the damaged store: one warning naming the entry,
    // the tables computed again, and the results bit-identical to the
    // uninterrupted sweep (before, the sweep stopped: "delete it").
    let o = run(&mut sweep(&out, &bad));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let warnings: Vec<&str> = err.lines().filter(|l| l.contains("damaged")).collect();
    assert_eq!(warnings.len(), 1, "{err}");
    assert!(
        warnings[0].starts_with("warning: ") && warnings[0].contains("computing it again"),
        "{err}"
    );
    assert_same_bits(&out, &want, "resumed on a damaged store");
    // The entry was saved again, whole: the next sweep finds it.
    assert_ne!(std::fs::read(a_q_chunk(&bad)).unwrap(), b"not zstd");
    assert!(
        dry(&bad).contains("pre-training cached"),
        "the repaired store"
    );
    let again = dir.join("again.h5");
    let o = run(&mut sweep(&again, &bad));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && !err.contains("damaged"), "{err}");
    assert_same_bits(&again, &want, "on the repaired store");
}
