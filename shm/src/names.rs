//! Service names: every sweep has its own id, so two sweeps never collide.

use std::collections::hash_map::RandomState;
use std::hash::{BuildHasher, Hasher};
use std::time::{SystemTime, UNIX_EPOCH};

/// A fresh sweep id: `<pid>-<random hex>`, the hex std's randomly keyed
/// hash of the time (every `RandomState` has keys of its own), so that two
/// sweeps, in one process or in two, get different ids.
pub fn new_sweep_id() -> String {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let mut h = RandomState::new().build_hasher();
    h.write_u128(nanos);
    format!("{}-{:08x}", std::process::id(), h.finish() as u32)
}

/// The names of one sweep's services, all under `<prefix>/<sweep id>/`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    /// `<prefix>/<sweep id>`: what a worker is given as `--service`.
    pub base: String,
}

impl ServiceNames {
    /// Names under `base` (e.g. `capfarm/1234-9f3a0c11`).
    pub fn new(base: impl Into<String>) -> Self {
        ServiceNames { base: base.into() }
    }
    /// The plan header of the table segment.
    pub fn header(&self) -> String {
        format!("{}/header", self.base)
    }
    /// The table block.
    pub fn block(&self) -> String {
        format!("{}/tables", self.base)
    }
    /// Units to worker slot `slot`.
    pub fn units(&self, slot: usize) -> String {
        format!("{}/w{slot}/units", self.base)
    }
    /// Results from worker slot `slot`.
    pub fn results(&self, slot: usize) -> String {
        format!("{}/w{slot}/results", self.base)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweep_ids_differ_and_names_nest() {
        let (a, b) = (new_sweep_id(), new_sweep_id());
        assert_ne!(a, b);
        assert!(a.starts_with(&format!("{}-", std::process::id())));
        let n = ServiceNames::new("capfarm/x");
        assert_eq!(n.units(3), "capfarm/x/w3/units");
        assert_eq!(n.results(3), "capfarm/x/w3/results");
        assert_ne!(n.header(), n.block());
    }
}
