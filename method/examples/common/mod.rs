//! What the examples share: reading a grid file the way `capfarm` does
//! (its `include` merged under it), without the coordinator.

use std::path::{Path, PathBuf};

/// The command line `GRID.toml [key=value…]` (values are numbers, `_`
/// allowed): the grid's path and the pairs, in order.
pub fn command_line(usage: &str) -> (PathBuf, Vec<(String, u64)>) {
    let mut argv = std::env::args().skip(1);
    let path = argv.next().expect(usage);
    let args = argv
        .map(|a| {
            let (k, v) = a.split_once('=').expect("key=value");
            (k.to_string(), v.replace('_', "").parse().expect("a number"))
        })
        .collect();
    (path.into(), args)
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// A grid file with its `include` (one base, relative to it) merged under it.
pub fn read(path: &Path) -> toml::Table {
    let mut t: toml::Table = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .parse()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    match t.remove("include") {
        Some(toml::Value::String(rel)) => {
            let mut base = read(&path.parent().unwrap().join(rel));
            merge(&mut base, t);
            base
        }
        _ => t,
    }
}
