//! Reading a grid file: `include` of shared bases, then `--set` overrides.
//!
//! A grid file may name another file in `include = "path"` (relative to
//! itself), or several, `include = ["a.toml", "b.toml"]`; the included files
//! are read first, in order, and each later one and then the including
//! file's values override the earlier ones, table by table (arrays and
//! plain values are replaced).
//! Overrides `--set path.to.key=value` then replace single values: the key
//! must exist in the resolved grid and the value must have its type.

use anyhow::{bail, Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use toml::{Table, Value};

/// The file each dotted key path of a merged grid comes from (the last
/// file that sets it: `path` itself or one of its includes).
pub type Origins = BTreeMap<String, PathBuf>;

/// Reads `path` and everything it includes, merged, with the file that
/// sets each key.
pub fn read_with_origins(path: &Path) -> Result<(Table, Origins)> {
    let mut origins = Origins::new();
    let table = read_inner(path, &mut Vec::new(), &mut origins)?;
    Ok((table, origins))
}

fn read_inner(path: &Path, chain: &mut Vec<PathBuf>, origins: &mut Origins) -> Result<Table> {
    let canonical = path
        .canonicalize()
        .with_context(|| format!("cannot read grid file `{}`", path.display()))?;
    if chain.contains(&canonical) {
        bail!(
            "grid file `{}` includes itself (through {})",
            path.display(),
            chain.len()
        );
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read grid file `{}`", path.display()))?;
    let mut table: Table = text
        .parse()
        .map_err(|e: toml::de::Error| toml_error(path, &text, &e))?;
    let Some(include) = table.remove("include") else {
        record(origins, &table, path);
        return Ok(table);
    };
    let rels: Vec<String> = match include {
        Value::String(rel) => vec![rel],
        Value::Array(items) => items
            .into_iter()
            .map(|v| match v {
                Value::String(rel) => Ok(rel),
                other => bail!(
                    "{}: `include` must be a path string or an array of them, found {}",
                    path.display(),
                    other.type_str()
                ),
            })
            .collect::<Result<_>>()?,
        other => bail!(
            "{}: `include` must be a path string or an array of them, found {}",
            path.display(),
            other.type_str()
        ),
    };
    // Bases are merged in the order listed (a later one overrides an
    // earlier one), then the including file over all of them.
    let mut base = Table::new();
    chain.push(canonical);
    for rel in rels {
        let base_path = path.parent().unwrap_or(Path::new(".")).join(&rel);
        let one = read_inner(&base_path, chain, origins)
            .with_context(|| format!("{}: in `include = \"{rel}\"`", path.display()))?;
        merge(&mut base, one);
    }
    chain.pop();
    // The file's own keys over its bases'.
    record(origins, &table, path);
    merge(&mut base, table);
    Ok(base)
}

/// Records `path` as the origin of every key path of `table`.
fn record(origins: &mut Origins, table: &Table, path: &Path) {
    for k in key_paths(table) {
        origins.insert(k, path.to_path_buf());
    }
}

/// One line: file, line, column and the parser's message.
fn toml_error(path: &Path, text: &str, e: &toml::de::Error) -> anyhow::Error {
    let msg = e.message().replace('\n', " ");
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            anyhow::anyhow!("{}:{line}:{col}: malformed TOML: {msg}", path.display())
        }
        None => anyhow::anyhow!("{}: malformed TOML: {msg}", path.display()),
    }
}

/// Deep-merges `over` into `base`: tables recursively, everything else
/// replaced.
pub fn merge(base: &mut Table, over: Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(Value::Table(b)), Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Every dotted key path of the leaves of `t` (tables that are values, like
/// `kappa_decay`, are leaves too when replaced whole).
pub fn key_paths(t: &Table) -> Vec<String> {
    fn walk(prefix: &str, t: &Table, out: &mut Vec<String>) {
        for (k, v) in t {
            let path = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            if let Value::Table(sub) = v {
                walk(&path, sub, out);
            }
            out.push(path);
        }
    }
    let mut out = Vec::new();
    walk("", t, &mut out);
    out
}

/// Applies `key=value` overrides. The value is TOML (`3`, `0.5`, `"x"`,
/// `[0.5, 0.5]`); a bare word is taken as a string. A key the file sets
/// keeps its type; a key the file leaves at its default (`pretrain.actions`
/// in a grid that does not name it) is added to its table, whose own check
/// at load then takes it, or names it and the valid keys. Returns the keys
/// added that way.
pub fn apply_overrides(t: &mut Table, sets: &[String]) -> Result<Vec<String>> {
    let mut added = Vec::new();
    for set in sets {
        let (key, raw) = set
            .split_once('=')
            .with_context(|| format!("--set `{set}`: expected key=value, e.g. --set trials=3"))?;
        let key = key.trim();
        let value = parse_value(raw.trim());
        let all = key_paths(t);
        let mut cur = &mut *t;
        let parts: Vec<&str> = key.split('.').collect();
        for (i, part) in parts.iter().enumerate() {
            let last = i + 1 == parts.len();
            if last && i > 0 && !cur.contains_key(*part) {
                // A leaf of a table the file has, at its default there.
                cur.insert(part.to_string(), value.clone());
                added.push(key.to_string());
                break;
            }
            if !cur.contains_key(*part) {
                if all.is_empty() {
                    bail!("--set {key}: unknown key; the grid file has no keys");
                }
                bail!(
                    "--set {key}: unknown key; nearest valid keys: {}",
                    nearest(key, &all).join(", ")
                );
            }
            if last {
                let old = cur.get(*part).expect("checked");
                let value = coerce(key, old, value.clone())?;
                cur.insert(part.to_string(), value);
            } else {
                match cur.get_mut(*part) {
                    Some(Value::Table(sub)) => cur = sub,
                    _ => bail!("--set {key}: `{}` is not a table", parts[..=i].join(".")),
                }
            }
        }
    }
    Ok(added)
}

pub(crate) fn parse_value(raw: &str) -> Value {
    format!("v = {raw}")
        .parse::<Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| Value::String(raw.to_string()))
}

fn coerce(key: &str, old: &Value, new: Value) -> Result<Value> {
    Ok(match (old, new) {
        (Value::Float(_), Value::Integer(i)) => Value::Float(i as f64),
        (o, n) if std::mem::discriminant(o) == std::mem::discriminant(&n) => n,
        // A string may be one of a few names (`deploy.belief`): the grid's
        // reading of the value names them.
        (Value::String(_), n) => n,
        (o, n) => bail!(
            "--set {key}: expected {}, got {} `{n}`",
            with_article(o.type_str()),
            n.type_str()
        ),
    })
}

/// "an integer", "a string": TOML's type names with their article.
fn with_article(kind: &str) -> String {
    match kind.chars().next() {
        Some('a' | 'e' | 'i' | 'o' | 'u') => format!("an {kind}"),
        _ => format!("a {kind}"),
    }
}

/// The up-to-three valid keys closest to `key` (Jaro–Winkler, `strsim`).
pub fn nearest(key: &str, valid: &[String]) -> Vec<String> {
    let mut scored: Vec<(f64, &String)> = valid
        .iter()
        .map(|v| (strsim::jaro_winkler(key, v), v))
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(b.1)));
    scored.into_iter().take(3).map(|(_, v)| v.clone()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(s: &str) -> Table {
        s.parse().unwrap()
    }

    #[test]
    fn merge_overrides_leaves_and_keeps_siblings() {
        let mut base = table("a = 1\n[t]\nx = 1\ny = [1, 2]\n");
        merge(&mut base, table("[t]\ny = [3]\n"));
        assert_eq!(base, table("a = 1\n[t]\nx = 1\ny = [3]\n"));
    }

    #[test]
    fn includes_merge_in_order_then_the_file_over_them() {
        let dir = std::env::temp_dir().join(format!("dqn-farm-include-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("a.toml"), "x = 1\ny = 1\n[t]\na = 1\n").unwrap();
        std::fs::write(dir.join("b.toml"), "y = 2\n[t]\nb = 2\n").unwrap();
        std::fs::write(
            dir.join("g.toml"),
            "include = [\"a.toml\", \"b.toml\"]\nz = 3\n[t]\na = 3\n",
        )
        .unwrap();
        let (t, origins) = read_with_origins(&dir.join("g.toml")).unwrap();
        assert_eq!(t, table("x = 1\ny = 2\nz = 3\n[t]\na = 3\nb = 2\n"));
        for (key, file) in [
            ("x", "a"),
            ("y", "b"),
            ("z", "g"),
            ("t.a", "g"),
            ("t.b", "b"),
        ] {
            assert_eq!(origins[key], dir.join(format!("{file}.toml")), "{key}");
        }
        std::fs::write(dir.join("bad.toml"), "include = [1]\n").unwrap();
        let e = read_with_origins(&dir.join("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("array of them, found integer"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn overrides_check_keys_and_types() {
        let mut t = table(
            "trials = 30\n[deploy]\nepisodes = 100\nalpha = 0.3\nbelief = \"deterministic\"\n",
        );
        apply_overrides(
            &mut t,
            &[
                "trials=3".into(),
                "deploy.alpha=1".into(),
                "deploy.belief=stochastic".into(),
            ],
        )
        .unwrap();
        assert_eq!(t["trials"].as_integer(), Some(3));
        assert_eq!(t["deploy"]["alpha"].as_float(), Some(1.0));
        assert_eq!(t["deploy"]["belief"].as_str(), Some("stochastic"));
        // A key of an existing table the file leaves out is added (its
        // table's check at load takes it or refuses it); one under a table
        // the file does not have, or at the top, is refused here.
        let added = apply_overrides(&mut t, &["deploy.kappa=0.4".into()]).unwrap();
        assert_eq!(added, ["deploy.kappa"]);
        assert_eq!(t["deploy"]["kappa"].as_float(), Some(0.4));
        let err = apply_overrides(&mut t, &["deplo.episodes=5".into()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("deploy.episodes"), "{err}");
        let err = apply_overrides(&mut t, &["trails=5".into()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("nearest valid keys: trials"), "{err}");
        let err = apply_overrides(&mut t, &["trials=many".into()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("expected an integer"), "{err}");
        // Of two `--set`s of one key the later holds (docs/grids.md), an
        // added key's too, and it is added once.
        let added = apply_overrides(
            &mut t,
            &[
                "trials=4".into(),
                "trials=5".into(),
                "deploy.tau=0.2".into(),
                "deploy.tau=0.1".into(),
            ],
        )
        .unwrap();
        assert_eq!(t["trials"].as_integer(), Some(5));
        assert_eq!(t["deploy"]["tau"].as_float(), Some(0.1));
        assert_eq!(added, ["deploy.tau"]);
    }
}
