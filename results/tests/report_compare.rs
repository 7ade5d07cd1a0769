//! `compare` refuses two files whose capabilities differ in name or order:
//! bit `i` of `true_capabilities` and the `belief_<capability>` columns
//! would match configurations and metrics that mean different things.

use capfarm_results::report::compare::compare;
use capfarm_results::report::load;
use capfarm_results::report::synth::{write, SynthSpec};
use capfarm_results::ReportError;

fn spec(caps: &[&str]) -> SynthSpec {
    let mut s = SynthSpec::navigation(2, 20);
    s.capabilities = caps.iter().map(|c| c.to_string()).collect();
    s
}

#[test]
fn capabilities_in_another_order_or_named_otherwise_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.h5"), dir.path().join("b.h5"));
    write(&a, &spec(&["c_fast", "c_open"])).unwrap();
    let sa = load(&a).unwrap();
    for (caps, shown) in [
        (["c_open", "c_fast"], "[c_open, c_fast]"),
        (["c_fast", "c_door"], "[c_fast, c_door]"),
    ] {
        write(&b, &spec(&caps)).unwrap();
        match compare(&sa, &load(&b).unwrap()) {
            Err(ReportError::Invalid(m)) => {
                assert!(!m.contains('\n'), "not one line: {m}");
                assert!(
                    m.contains("has capabilities [c_fast, c_open]") && m.contains(shown),
                    "{m}"
                );
            }
            Err(e) => panic!("not Invalid: {e}"),
            Ok(rows) => panic!("{caps:?}: compared, {} rows", rows.len()),
        }
    }
    // The same capabilities in the same order still compare.
    write(&b, &spec(&["c_fast", "c_open"])).unwrap();
    assert!(!compare(&sa, &load(&b).unwrap()).unwrap().is_empty());
}

#[test]
fn a_file_that_fixes_a_string_axis_matches_that_value_of_a_file_that_sweeps_it() {
    // Before, the fixed value was read with its TOML quotes
    // (`"maps/b.toml"`) and the stored factor is without them: a file
    // that fixes `task.map` shared no configuration with one that sweeps it.
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.h5"), dir.path().join("b.h5"));
    write(&a, &SynthSpec::navigation(2, 20)).unwrap();
    let mut swept = SynthSpec::navigation(2, 20);
    let maps = vec!["maps/a.toml".to_string(), "maps/b.toml".to_string()];
    swept.axes = vec![("task.map".into(), maps)];
    write(&b, &swept).unwrap();
    let mut sa = load(&a).unwrap();
    // The grid `a` was run with: the second map.
    sa.header.grid_toml = "[task]\nmap = \"maps/b.toml\"\n".into();
    let rows = compare(&sa, &load(&b).unwrap()).unwrap();
    let ids: std::collections::BTreeSet<usize> =
        rows.iter().map(|r| r.id_b.parse().unwrap()).collect();
    // Each of `a`'s 108 configurations with its own on the second map.
    assert_eq!(ids, (108..216).collect(), "matched {ids:?}");
    for r in &rows {
        let (ia, ib): (usize, usize) = (r.id_a.parse().unwrap(), r.id_b.parse().unwrap());
        assert_eq!(ib, ia + 108, "{}", r.config);
    }
}
