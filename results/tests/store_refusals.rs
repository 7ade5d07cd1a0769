//! What `ResultsStore::open` refuses, and that a refusal changes nothing.

mod store_util;

use std::fs;
use std::path::{Path, PathBuf};

use capfarm_results::{ResultsStore, StoreError};
use store_util::*;

fn side_files(p: &Path) -> Vec<PathBuf> {
    [".journal", ".tmp", ".lock"]
        .iter()
        .map(|e| PathBuf::from(format!("{}{e}", p.display())))
        .filter(|q| q.exists())
        .collect()
}

fn one_line(e: &StoreError) -> String {
    let m = e.to_string();
    assert!(!m.contains('\n'), "message is not one line: {m}");
    eprintln!("message: {m}");
    m
}

#[test]
fn another_grid_is_refused_unless_fresh() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("g.h5");
    let ha = header(2, 2, 40, "aaaa1111");
    let mut s = ResultsStore::open(&p, &ha, false).unwrap();
    s.write_unit(&unit(&ha, 0, 0).rec()).unwrap();
    s.checkpoint().unwrap();
    s.write_unit(&unit(&ha, 1, 1).rec()).unwrap(); // left in the journal
    drop(s);
    let before = fs::read(&p).unwrap();
    let journal_before = fs::read(format!("{}.journal", p.display())).unwrap();

    let mut hb = header(3, 2, 40, "bbbb2222");
    hb.grid = "other_grid".into();
    let e = ResultsStore::open(&p, &hb, false).unwrap_err();
    let m = one_line(&e);
    assert!(matches!(e, StoreError::GridMismatch { .. }), "{m}");
    // What to do about it is the sweep's to say (`--fresh`, `--out`).
    for needle in ["aaaa1111", "bbbb2222", "test_grid", "other_grid", "g.h5"] {
        assert!(m.contains(needle), "`{needle}` missing from: {m}");
    }
    assert_eq!(fs::read(&p).unwrap(), before, "refused file changed");
    assert_eq!(
        fs::read(format!("{}.journal", p.display())).unwrap(),
        journal_before
    );

    // --fresh replaces it (and the old journal's units do not come back).
    let s = ResultsStore::open(&p, &hb, true).unwrap();
    assert_eq!(s.done_count(), 0);
    s.finish().unwrap();
    assert_eq!(capfarm_results::read_header(&p).unwrap(), hb);
    assert_eq!(check_file(&p, &hb), 0);
    let s = ResultsStore::open(&p, &hb, false).unwrap();
    assert_eq!(s.done_count(), 0);
    drop(s);
}

#[test]
fn fresh_on_the_same_grid_starts_over() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("same.h5");
    let h = header(2, 2, 40, "same");
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    s.write_unit(&unit(&h, 0, 0).rec()).unwrap();
    s.checkpoint().unwrap();
    s.write_unit(&unit(&h, 0, 1).rec()).unwrap(); // journal only
    drop(s);
    let s = ResultsStore::open(&p, &h, true).unwrap();
    assert_eq!(s.done_count(), 0);
    drop(s); // not finished: the (new, empty) journal stays; the old one is gone
    let s = ResultsStore::open(&p, &h, false).unwrap();
    assert_eq!(
        s.done_count(),
        0,
        "a stale journal of the replaced file was merged"
    );
    s.finish().unwrap();
    assert_eq!(check_file(&p, &h), 0);
}

#[test]
fn not_hdf5_is_refused_and_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let h = header(1, 1, 10, "h");
    for (name, bytes) in [
        ("notes.h5", b"these are my notes, not HDF5\n".to_vec()),
        ("empty.h5", Vec::new()),
        ("short.h5", vec![0x89, b'H', b'D']),
    ] {
        let p = dir.path().join(name);
        fs::write(&p, &bytes).unwrap();
        for fresh in [false, true] {
            let e = ResultsStore::open(&p, &h, fresh).unwrap_err();
            let m = one_line(&e);
            assert!(matches!(e, StoreError::NotHdf5 { .. }), "{name}: {m}");
            assert!(m.contains(name) && m.contains("not an HDF5 file"), "{m}");
            assert_eq!(fs::read(&p).unwrap(), bytes, "{name} changed");
            assert!(side_files(&p).is_empty(), "{name}: {:?}", side_files(&p));
        }
    }
}

#[test]
fn foreign_hdf5_is_refused_and_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("foreign.h5");
    {
        let f = hdf5::File::create(&p).unwrap();
        f.new_dataset_builder()
            .with_data(&[1.0f64, 2.0, 3.0][..])
            .create("x")
            .unwrap();
        f.new_attr::<u64>()
            .shape(())
            .create("grid_hash")
            .unwrap()
            .write_scalar(&7u64)
            .unwrap();
    }
    let bytes = fs::read(&p).unwrap();
    let h = header(1, 1, 10, "h");
    for fresh in [false, true] {
        let e = ResultsStore::open(&p, &h, fresh).unwrap_err();
        let m = one_line(&e);
        assert!(matches!(e, StoreError::NotCapfarm { .. }), "{m}");
        assert!(m.contains("not a capfarm results file"), "{m}");
        assert_eq!(fs::read(&p).unwrap(), bytes);
        assert!(side_files(&p).is_empty());
    }
    assert!(capfarm_results::read_header(&p).is_err());
}

#[test]
fn damaged_capfarm_file_is_refused_and_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cut.h5");
    let h = header(2, 2, 500, "h");
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    s.write_unit(&unit(&h, 0, 0).rec()).unwrap();
    s.finish().unwrap();
    let whole = fs::read(&p).unwrap();
    fs::write(&p, &whole[..whole.len() / 2]).unwrap();
    let cut = fs::read(&p).unwrap();
    let e = ResultsStore::open(&p, &h, false).unwrap_err();
    one_line(&e);
    assert_eq!(fs::read(&p).unwrap(), cut);
}

#[test]
fn unwritable_places_give_one_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let h = header(1, 1, 10, "h");
    // A parent that is a regular file (fails even for root).
    let blocker = dir.path().join("blocker");
    fs::write(&blocker, "x").unwrap();
    let e = ResultsStore::open(&blocker.join("out.h5"), &h, false).unwrap_err();
    let m = one_line(&e);
    assert!(
        matches!(e, StoreError::Io { .. }) && m.contains("blocker"),
        "{m}"
    );
    assert_eq!(fs::read(&blocker).unwrap(), b"x");

    // A read-only directory (root may write there anyway: then skip this part).
    let ro = dir.path().join("ro");
    fs::create_dir(&ro).unwrap();
    use std::os::unix::fs::PermissionsExt;
    fs::set_permissions(&ro, fs::Permissions::from_mode(0o555)).unwrap();
    if fs::write(ro.join("probe"), "x").is_err() {
        let e = ResultsStore::open(&ro.join("out.h5"), &h, false).unwrap_err();
        let m = one_line(&e);
        assert!(
            m.contains("cannot create the results file") && m.contains("out.h5"),
            "{m}"
        );
    } else {
        eprintln!("running as root: read-only directory part skipped");
    }
    fs::set_permissions(&ro, fs::Permissions::from_mode(0o755)).unwrap();
}

#[test]
fn a_second_writer_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("busy.h5");
    let h = header(1, 2, 10, "h");
    let s = ResultsStore::open(&p, &h, false).unwrap();
    let e = ResultsStore::open(&p, &h, false).unwrap_err();
    let m = one_line(&e);
    assert!(matches!(e, StoreError::Locked { .. }), "{m}");
    drop(s);
    ResultsStore::open(&p, &h, false).unwrap().finish().unwrap();
}

#[test]
fn bad_headers_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("hdr.h5");
    let mut h = header(2, 2, 10, "h");
    h.configs[1].true_capabilities.push(1);
    assert!(matches!(
        ResultsStore::open(&p, &h, false),
        Err(StoreError::BadHeader(_))
    ));
    let mut h = header(2, 2, 10, "h");
    h.configs[1].id = 0;
    assert!(matches!(
        ResultsStore::open(&p, &h, false),
        Err(StoreError::BadHeader(_))
    ));
    let h = header(2, 0, 10, "h");
    assert!(matches!(
        ResultsStore::open(&p, &h, false),
        Err(StoreError::BadHeader(_))
    ));
    assert!(!p.exists());
}

#[test]
fn leftovers_of_a_killed_checkpoint_are_cleaned() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("left.h5");
    let h = header(1, 2, 10, "h");
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    s.write_unit(&unit(&h, 0, 1).rec()).unwrap();
    drop(s);
    fs::write(format!("{}.tmp", p.display()), b"half a checkpoint").unwrap();
    let s = ResultsStore::open(&p, &h, false).unwrap();
    assert!(s.is_done(0, 1));
    s.finish().unwrap();
    assert!(side_files(&p).is_empty());
    assert_eq!(check_file(&p, &h), 1);
}

#[test]
fn info_says_journal_only_while_units_lie_in_it() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("j.h5");
    let h = header(2, 2, 40, "cccc3333");
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    s.write_unit(&unit(&h, 0, 0).rec()).unwrap();
    s.checkpoint().unwrap();
    // Merged: the journal is its bare header, nothing to resume from it.
    let (_, sum) = capfarm_results::info::summary(&p).unwrap();
    assert!(!sum.journal, "an emptied journal counts as unmerged units");
    s.write_unit(&unit(&h, 1, 1).rec()).unwrap();
    drop(s);
    let (_, sum) = capfarm_results::info::summary(&p).unwrap();
    assert!(sum.journal, "a unit in the journal is not reported");
}
