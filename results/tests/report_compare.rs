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
