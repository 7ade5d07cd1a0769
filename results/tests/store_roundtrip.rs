//! Round trip through real HDF5 files: the datasets do not depend on the
//! order units arrive in, nor on when checkpoints happen.

mod store_util;

use capfarm_results::{read_header, EncodedUnit, ResultsFile, ResultsStore, StoreError};
use store_util::*;

#[test]
fn shuffled_with_checkpoints_equals_in_order_with_one_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let h = header(5, 4, 1500, "hash-a");
    // Leave a few units undone in both files.
    let skip = |c: usize, t: usize| (c * 7 + t) % 6 == 5;
    let units: Vec<_> = all_units(&h)
        .into_iter()
        .filter(|&(c, t)| !skip(c, t))
        .collect();

    let a = dir.path().join("a.h5");
    let mut s = ResultsStore::open(&a, &h, false).unwrap();
    for &(c, t) in &units {
        s.write_unit(&unit(&h, c, t).rec()).unwrap();
    }
    s.finish().unwrap();

    let b = dir.path().join("sub/b.h5"); // parent directory created on demand
    let mut s = ResultsStore::open(&b, &h, false).unwrap();
    let order = shuffled(units.clone(), 42);
    let mut i = 0;
    let mut round = 0;
    while i < order.len() {
        let k = (1 + round % 3).min(order.len() - i); // batches of 1, 2, 3 units
        let batch: Vec<Unit> = order[i..i + k]
            .iter()
            .map(|&(c, t)| unit(&h, c, t))
            .collect();
        let recs: Vec<_> = batch.iter().map(Unit::rec).collect();
        if k == 1 {
            s.write_unit(&recs[0]).unwrap();
        } else {
            s.write_units(&recs).unwrap();
        }
        i += k;
        round += 1;
        if round % 2 == 0 {
            s.checkpoint().unwrap();
            s.checkpoint().unwrap(); // a second one with nothing new is a no-op
        }
    }
    drop(s); // no finish: the journal's tail is merged by the next open
    let s = ResultsStore::open(&b, &h, false).unwrap();
    assert_eq!(s.done_count(), units.len());
    assert_eq!(s.journal_units(), 0, "open merges the journal");
    s.finish().unwrap();

    assert_identical(&a, &b);
    assert_eq!(check_file(&a, &h), units.len());
    assert_eq!(check_file(&b, &h), units.len());
    for p in [&a, &b] {
        for ext in [".journal", ".tmp", ".lock"] {
            let side = format!("{}{ext}", p.display());
            assert!(!std::path::Path::new(&side).exists(), "{side} left behind");
        }
    }
}

#[test]
fn layout_header_and_read_side() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("r.h5");
    let h = header(3, 3, 100, "hash-l");
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    assert_eq!(s.pending().len(), 9);
    // Units with (c + t) % 4 == 3 are shorter than `episodes`: (1, 2), (2, 1).
    for (c, t) in [(1, 2), (2, 1), (0, 0)] {
        s.write_unit(&unit(&h, c, t).rec()).unwrap();
        assert!(s.is_done(c, t));
    }
    assert!(!s.is_done(0, 1));
    assert!(!s.is_done(99, 0));
    assert_eq!(s.pending().len(), 6);
    assert_eq!(s.pending()[0], (0, 1));
    s.checkpoint().unwrap();

    // A reader sees the checkpointed units while the writer is still open.
    let f = ResultsFile::open(&p).unwrap();
    assert_eq!(f.header(), &h);
    let ep = f.dataset_u32(1, "episodes").unwrap();
    assert_eq!(ep.shape, vec![3]);
    assert_eq!(ep.values, vec![0, 0, 100 - 1 - 2]);
    let ret = f.dataset_f32(1, "return").unwrap();
    assert_eq!(ret.shape, vec![3, 100]);
    let row = &ret.values[200..300];
    assert!(row[..97]
        .iter()
        .zip(&unit(&h, 1, 2).returns)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    assert!(
        row[97..].iter().all(|x| x.to_bits() == NAN_BITS),
        "short unit padded with NaN"
    );
    let bel = f.dataset_f32(1, "belief").unwrap();
    assert_eq!(bel.shape, vec![3, 100, 2]);
    assert_eq!(f.dataset_f32(1, "hamming").unwrap().shape, vec![3, 20]);
    assert_eq!(f.done(1).unwrap(), vec![0, 0, 1]);
    assert_eq!(f.done(0).unwrap(), vec![1, 0, 0]);
    drop(f);
    assert_eq!(read_header(&p).unwrap(), h);
    assert_eq!(check_file(&p, &h), 3);

    // Resume: done units are known, the rest pending.
    s.finish().unwrap();
    let s = ResultsStore::open(&p, &h, false).unwrap();
    assert!(s.is_done(1, 2) && s.is_done(2, 1) && s.is_done(0, 0));
    assert_eq!(s.pending().len(), 6);
    s.finish().unwrap();
}

#[test]
fn attributes_and_compression_as_documented() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("attrs.h5");
    let h = header(2, 2, 20_000, "hash-x");
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    s.write_unit(&unit(&h, 1, 1).rec()).unwrap();
    s.finish().unwrap();

    let f = hdf5::File::open(&p).unwrap();
    let s = |name: &str| -> String {
        f.attr(name)
            .unwrap()
            .read_scalar::<hdf5::types::VarLenUnicode>()
            .unwrap()
            .to_string()
    };
    assert_eq!(s("grid"), "test_grid");
    assert_eq!(s("grid_hash"), "hash-x");
    assert_eq!(s("capfarm_version"), "0.1.0-test");
    assert!(s("grid_toml").contains("trials = 2"));
    let caps: Vec<String> = f
        .attr("capabilities")
        .unwrap()
        .read_raw::<hdf5::types::VarLenUnicode>()
        .unwrap()
        .iter()
        .map(|v| v.to_string())
        .collect();
    assert_eq!(caps, ["c_fast", "c_open"]);
    let g = f.group("configs/0001").unwrap();
    assert_eq!(
        g.attr("true_capabilities")
            .unwrap()
            .read_raw::<u8>()
            .unwrap(),
        vec![1, 0]
    );
    assert_eq!(
        g.attr("exploration")
            .unwrap()
            .read_scalar::<hdf5::types::VarLenUnicode>()
            .unwrap()
            .as_str(),
        "rl"
    );
    for (name, chunk) in [
        ("return", vec![1, 16_384]),
        ("steps", vec![1, 16_384]),
        ("belief", vec![1, 8192, 2]),
    ] {
        let d = g.dataset(name).unwrap();
        assert_eq!(d.chunk(), Some(chunk), "{name} chunks");
        let filters = d.filters();
        assert!(
            filters
                .iter()
                .any(|f| matches!(f, hdf5::filters::Filter::Shuffle)),
            "{name}: {filters:?}"
        );
        assert!(
            filters
                .iter()
                .any(|f| matches!(f, hdf5::filters::Filter::Deflate(_))),
            "{name}: {filters:?}"
        );
    }
    assert_eq!(g.dataset("steps").unwrap().dtype().unwrap().size(), 4);
    assert_eq!(g.dataset("done").unwrap().dtype().unwrap().size(), 1);
}

#[test]
fn bad_records_are_refused_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.h5");
    let h = header(2, 2, 50, "hash-b");
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    let u = unit(&h, 0, 0);
    let mut r = u.rec();
    r.config = 5;
    assert!(matches!(s.write_unit(&r), Err(StoreError::BadRecord(_))));
    let mut r = u.rec();
    r.trial = 2;
    assert!(matches!(s.write_unit(&r), Err(StoreError::BadRecord(_))));
    let mut r = u.rec();
    r.steps = &u.steps[1..];
    assert!(matches!(s.write_unit(&r), Err(StoreError::BadRecord(_))));
    let mut r = u.rec();
    r.hamming = &u.metrics[3][1..];
    let e = s.write_units(&[u.rec(), r]).unwrap_err();
    assert!(e.to_string().contains("hamming"), "{e}");
    let long = vec![0.0f32; 51];
    let mut r = u.rec();
    r.returns = &long;
    assert!(matches!(s.write_unit(&r), Err(StoreError::BadRecord(_))));
    assert_eq!(s.done_count(), 0, "a refused batch writes nothing");
    s.finish().unwrap();
    assert_eq!(check_file(&p, &h), 0);
}

#[test]
fn a_unit_written_twice_keeps_one_copy() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("twice.h5");
    let h = header(1, 2, 64, "hash-t");
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    s.write_unit(&unit(&h, 0, 1).rec()).unwrap();
    s.checkpoint().unwrap();
    s.write_unit(&unit(&h, 0, 1).rec()).unwrap();
    s.write_unit(&unit(&h, 0, 1).rec()).unwrap();
    s.finish().unwrap();
    assert_eq!(check_file(&p, &h), 1);
}

#[test]
fn readers_and_checkpoints_do_not_disturb_each_other() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rw.h5");
    let h = header(2, 3, 200, "hash-rw");
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    s.write_unit(&unit(&h, 0, 0).rec()).unwrap();
    s.checkpoint().unwrap();
    let old = ResultsFile::open(&p).unwrap();
    s.write_unit(&unit(&h, 1, 2).rec()).unwrap();
    s.checkpoint().unwrap(); // replaces the file the reader has open
    assert_eq!(
        old.done(1).unwrap(),
        vec![0, 0, 0],
        "an open reader keeps its snapshot"
    );
    assert_eq!(old.done(0).unwrap(), vec![1, 0, 0]);
    let new = ResultsFile::open(&p).unwrap();
    assert_eq!(new.done(1).unwrap(), vec![0, 0, 1]);
    s.write_unit(&unit(&h, 1, 0).rec()).unwrap();
    s.finish().unwrap();
    drop((old, new));
    assert_eq!(check_file(&p, &h), 3);
}

#[test]
fn the_writer_can_move_to_a_writer_thread() {
    fn send<T: Send>() {}
    send::<ResultsStore>();
    send::<ResultsFile>();
}

#[test]
fn a_late_copy_is_checked_against_the_file_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("check.h5");
    // 20,000 episodes: two chunks of `return` and three of `belief`.
    let h = header(1, 4, 20_000, "hash-check");
    let mut s = ResultsStore::open(&p, &h, false).unwrap();
    // Trial 3 of config 0 is a short unit (padding in its last chunks).
    let (full, short) = (unit(&h, 0, 0), unit(&h, 0, 3));
    assert!(
        short.returns.len() < h.episodes,
        "a short unit is exercised"
    );
    s.write_units(&[full.rec(), short.rec()]).unwrap();
    s.finish().unwrap();
    let f = ResultsFile::open(&p).unwrap();
    let encoded = |u: &Unit| EncodedUnit {
        config: u.config,
        trial: u.trial,
        series: f
            .chunk_layout()
            .encode(&u.returns, &u.steps, &u.beliefs)
            .unwrap(),
        accuracy: u.metrics[0].clone(),
        precision: u.metrics[1].clone(),
        recall: u.metrics[2].clone(),
        hamming: u.metrics[3].clone(),
    };
    for u in [&full, &short] {
        assert_eq!(
            f.differs_from(&encoded(u)).unwrap(),
            None,
            "trial {}",
            u.trial
        );
    }
    let changed = |what: &str, edit: &dyn Fn(&mut Unit)| {
        let mut u = full.clone();
        edit(&mut u);
        (what.to_string(), f.differs_from(&encoded(&u)).unwrap())
    };
    let late_episode = h.episodes - 1; // in the second chunk
    let cases = [
        (changed("-0.0 as +0.0", &|u| u.returns[2] = 0.0), "return"),
        (
            changed("a late return", &|u| u.returns[late_episode] += 1.0),
            "return",
        ),
        (changed("one step", &|u| u.steps[7] += 1), "steps"),
        (
            changed("a late belief", &|u| *u.beliefs.last_mut().unwrap() = 0.5),
            "belief",
        ),
        (changed("recall", &|u| u.metrics[2][19] += 0.001), "recall"),
        (
            changed("hamming", &|u| u.metrics[3][0] = -u.metrics[3][0] - 1.0),
            "hamming",
        ),
        (
            changed("one episode fewer", &|u| {
                u.returns.pop();
                u.steps.pop();
                u.beliefs.truncate(u.beliefs.len() - CAPS.len());
            }),
            "return",
        ),
    ];
    for ((what, got), want) in cases {
        assert_eq!(got, Some(want), "{what}");
    }
    // A unit the file does not hold differs too.
    let absent = unit(&h, 0, 1);
    assert!(f.differs_from(&encoded(&absent)).unwrap().is_some());
}
