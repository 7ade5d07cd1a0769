//! What opening a results file refuses in its header: a file whose
//! dimensions or configurations the store would not have created is a
//! [`StoreError::Layout`] in one line, never a panic later (a report of a
//! file with `intervals` = 0 indexed interval `0 - 1`).

use super::test_header::one_config;
use super::{layout, ResultsFile, StoreError, SweepHeader};
use hdf5::types::VarLenUnicode;
use std::path::Path;

/// Writes `h` as it is, past the store's own checks (as a foreign or
/// damaged writer could).
fn write_unchecked(p: &Path, h: &SweepHeader) {
    layout::create(p, h, 7).expect("layout::create");
}

/// Opens `p` and returns the one-line message of the Layout error it gives.
fn refused(p: &Path) -> String {
    match ResultsFile::open(p) {
        Err(e @ StoreError::Layout { .. }) => {
            let m = e.to_string();
            assert!(!m.contains('\n'), "not one line: {m}");
            assert!(m.contains(&p.display().to_string()), "no path: {m}");
            m
        }
        Err(e) => panic!("not a Layout error: {e}"),
        Ok(_) => panic!("{} opened", p.display()),
    }
}

#[test]
fn zero_intervals_are_refused_on_open() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("k0.h5");
    let mut h = one_config();
    h.intervals = 0;
    write_unchecked(&p, &h);
    let m = refused(&p);
    assert!(
        m.contains("intervals (0)") && m.contains("at least 1"),
        "{m}"
    );
    // The same header is refused when creating, too.
    assert!(matches!(
        layout::validate_header(&h),
        Err(StoreError::BadHeader(_))
    ));
}

#[test]
fn true_capabilities_of_another_length_are_refused_on_open() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("tc.h5");
    let mut h = one_config();
    h.configs[0].true_capabilities = vec![1, 0];
    write_unchecked(&p, &h);
    let m = refused(&p);
    assert!(
        m.contains("config 0 has 2 true_capabilities, the sweep has 1 capabilities"),
        "{m}"
    );
}

#[test]
fn no_capabilities_are_refused_on_open() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c0.h5");
    write_unchecked(&p, &one_config());
    {
        // No capability at all, and a `belief` of the shape that implies.
        let f = hdf5::File::open_rw(&p).unwrap();
        f.delete_attr("capabilities").unwrap();
        f.new_attr_builder()
            .with_data(&[] as &[VarLenUnicode])
            .create("capabilities")
            .unwrap();
        let g = f.group("configs/0000").unwrap();
        g.delete_attr("true_capabilities").unwrap();
        g.new_attr_builder()
            .with_data(&[] as &[u8])
            .create("true_capabilities")
            .unwrap();
        g.unlink("belief").unwrap();
        g.new_dataset::<f32>()
            .shape([1, 1, 0])
            .create("belief")
            .unwrap();
    }
    let m = refused(&p);
    assert!(m.contains("no capabilities"), "{m}");
}

#[test]
fn a_valid_header_still_opens() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("ok.h5");
    write_unchecked(&p, &one_config());
    assert_eq!(ResultsFile::open(&p).unwrap().header(), &one_config());
}
