//! Extra axes: any scalar key of a grid file swept beside the four thesis
//! axes (docs/grids.md).
//!
//! In the file, a quoted dotted key in `[grid]` (`"deploy.kappa" = [0.3,
//! 0.5, 0.7]`); on the command line `--sweep deploy.kappa=0.3,0.5,0.7`,
//! which writes that key into `[grid]` (replacing one the file has) and
//! multiplies `expect_configs` by its number of values. The
//! extra axes vary slowest, in the order of their keys (TOML tables are
//! sorted), the first slowest; the thesis axes vary fastest inside each
//! combination, so a grid without extra axes has exactly the ids it always
//! had.

use super::load::{key_paths, nearest, parse_value};
use anyhow::{bail, Result};
use toml::{Table, Value};

/// The four thesis axes of `[grid]`.
pub const THESIS_AXES: [&str; 4] = [
    "init_policies",
    "true_capabilities",
    "estimators",
    "explorations",
];

/// Keys that cannot be axes, and why.
const FIXED: &[(&str, &str)] = &[
    ("name", "a grid has one name"),
    (
        "algorithm",
        "a grid has one algorithm: write one grid file per algorithm",
    ),
    (
        "trials",
        "every configuration of a results file has the same number of trials",
    ),
    ("expect_configs", "it checks the whole grid's count"),
    (
        "task.name",
        "a grid has one task: write one grid file per task",
    ),
    (
        "deploy.episodes",
        "every configuration of a results file has room for the same number of episodes",
    ),
    (
        "deploy.intervals",
        "every configuration of a results file has the same number of intervals",
    ),
    (
        "deploy.steps",
        "a DQN grid's step budget is the results file's room, the same for every configuration",
    ),
];

/// One extra axis: a dotted key and its values (of the key's type).
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The dotted key, e.g. `deploy.kappa`.
    pub key: String,
    /// Its values, in the order given.
    pub values: Vec<Value>,
}

/// A value as a factor reads: TOML, strings without their quotes.
pub fn text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The leaf at dotted `key` of `t`, if any.
pub(crate) fn leaf<'a>(t: &'a Table, key: &str) -> Option<&'a Value> {
    let mut parts = key.split('.');
    let mut v = t.get(parts.next()?)?;
    for p in parts {
        v = v.as_table()?.get(p)?;
    }
    Some(v)
}

/// Sets the existing leaf at dotted `key` of `t` to `v`.
pub fn set(t: &mut Table, key: &str, v: Value) {
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = t;
    for p in &parts[..parts.len() - 1] {
        match cur.get_mut(*p) {
            Some(Value::Table(sub)) => cur = sub,
            _ => unreachable!("checked by `take`: `{key}` names a leaf"),
        }
    }
    cur.insert(parts[parts.len() - 1].to_string(), v);
}

/// Coerces axis value `v` to the type of the grid's value `old` (an
/// integer is a valid float).
fn coerce(key: &str, old: &Value, v: Value) -> Result<Value, String> {
    match (old, v) {
        (Value::Float(_), Value::Integer(i)) => Ok(Value::Float(i as f64)),
        (o, n) if std::mem::discriminant(o) == std::mem::discriminant(&n) => Ok(n),
        (o, n) => Err(format!(
            "\"{key}\": expected values of type {} (as `{key}` has), got {} `{n}`",
            o.type_str(),
            n.type_str()
        )),
    }
}

/// Takes the extra axes out of `grid` (the `[grid]` table: every key but
/// the four thesis axes), checking each against the grid file `table`:
/// the key must name a scalar of the file that may vary (or a key of one
/// of its tables at its default there), the values be a
/// non-empty array of that type without repeats. Errors are one line,
/// without the file name.
pub fn take(grid: &mut Table, table: &Table) -> Result<Vec<Axis>, String> {
    let extra: Vec<String> = grid
        .keys()
        .filter(|k| !THESIS_AXES.contains(&k.as_str()))
        .cloned()
        .collect();
    let mut axes = Vec::new();
    for key in extra {
        let raw = grid.remove(&key).expect("listed above");
        let old = check_key(&key, table)?;
        let Value::Array(items) = raw else {
            return Err(format!(
                "\"{key}\": an axis is an array of values, e.g. \"{key}\" = [{}, …]",
                old.map_or("…".to_string(), |v| v.to_string())
            ));
        };
        if items.is_empty() {
            return Err(format!("\"{key}\": the axis has no value"));
        }
        let mut values: Vec<Value> = Vec::with_capacity(items.len());
        for v in items {
            let v = match old {
                Some(old) => coerce(&key, old, v)?,
                // A key at its default: its table's check takes the value.
                None => v,
            };
            if values.iter().any(|x| text(x) == text(&v)) {
                return Err(format!("\"{key}\": the value {v} appears twice"));
            }
            values.push(v);
        }
        axes.push(Axis { key, values });
    }
    Ok(axes)
}

/// The grid file's value at `key`, if `key` may be an axis: `None` for a
/// key of one of the file's tables that the file leaves at its default
/// (`pretrain.actions`), whose table's own check at load takes each value
/// or names the valid keys.
fn check_key<'a>(key: &str, table: &'a Table) -> Result<Option<&'a Value>, String> {
    if let Some((_, why)) = FIXED.iter().find(|(k, _)| *k == key) {
        return Err(format!("\"{key}\" cannot be an axis: {why}"));
    }
    if key == "grid" || key.starts_with("grid.") {
        return Err(format!(
            "\"{key}\": the thesis axes are lists already ({})",
            THESIS_AXES.join(", ")
        ));
    }
    let parent = key.rsplit_once('.').map(|(p, _)| p);
    let Some(v) = leaf(table, key) else {
        if parent.is_some_and(|p| matches!(leaf(table, p), Some(Value::Table(_)))) {
            return Ok(None);
        }
        let all: Vec<String> = key_paths(table)
            .into_iter()
            .filter(|k| !k.starts_with("grid"))
            .collect();
        let mut valid: Vec<String> = THESIS_AXES.iter().map(|s| s.to_string()).collect();
        valid.extend(nearest(key, &all));
        return Err(format!(
            "unknown key \"{key}\": `[grid]` holds the thesis axes and swept keys of the file; nearest valid keys: {}",
            valid.join(", ")
        ));
    };
    match v {
        Value::String(_) | Value::Integer(_) | Value::Float(_) | Value::Boolean(_) => Ok(Some(v)),
        other => Err(format!(
            "\"{key}\" is {} {}; only a single value (number, string, boolean) can be an axis",
            if matches!(other, Value::Array(_)) {
                "an"
            } else {
                "a"
            },
            other.type_str()
        )),
    }
}

/// Applies `--sweep key=v1,v2,…` options: each writes `"key" = [v1, v2, …]`
/// into `[grid]` (values as in `--set`: TOML, a bare word is a string);
/// checked with the file's axes by [`take`]. Returns the keys written.
pub fn apply_sweeps(t: &mut Table, sweeps: &[String]) -> Result<Vec<String>> {
    let mut keys = Vec::with_capacity(sweeps.len());
    for s in sweeps {
        let Some((key, raw)) = s.split_once('=') else {
            bail!(
                "--sweep `{s}`: expected key=value,value,…, e.g. --sweep deploy.kappa=0.3,0.5,0.7"
            );
        };
        let key = key.trim();
        if key.is_empty() || raw.trim().is_empty() {
            bail!(
                "--sweep `{s}`: expected key=value,value,…, e.g. --sweep deploy.kappa=0.3,0.5,0.7"
            );
        }
        if keys.iter().any(|k| k == key) {
            bail!(
                "--sweep {key} is given twice (only one would be used); give all its values in one --sweep {key}=v1,v2,…"
            );
        }
        let raws: Vec<&str> = raw.split(',').map(str::trim).collect();
        if let Some(i) = raws.iter().position(|v| v.is_empty()) {
            bail!(
                "--sweep {key}: value {} of `{raw}` is empty; give the values separated by single commas, e.g. --sweep {key}=v1,v2",
                i + 1
            );
        }
        let values: Vec<Value> = raws.into_iter().map(parse_value).collect();
        let n = values.len() as i64;
        let replaced = match t.get_mut("grid") {
            Some(Value::Table(g)) => g
                .insert(key.to_string(), Value::Array(values))
                .map_or(1, |old| old.as_array().map_or(1, |a| a.len().max(1)) as i64),
            _ => bail!("--sweep {key}: the grid has no `[grid]` table"),
        };
        // The file's count times the new axis's values: the resolved grid
        // stays consistent (a wrong count of the file stays wrong).
        if let Some(Value::Integer(e)) = t.get_mut("expect_configs") {
            if *e % replaced == 0 {
                *e = *e / replaced * n;
            }
        }
        keys.push(key.to_string());
    }
    Ok(keys)
}

/// Every combination of the axes' values, the first axis slowest: `(key,
/// value)` per axis. One empty combination when there is no axis.
pub fn combinations(axes: &[Axis]) -> Vec<Vec<(String, Value)>> {
    let mut out: Vec<Vec<(String, Value)>> = vec![Vec::new()];
    for a in axes {
        out = out
            .into_iter()
            .flat_map(|c| {
                a.values.iter().map(move |v| {
                    let mut c = c.clone();
                    c.push((a.key.clone(), v.clone()));
                    c
                })
            })
            .collect();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(s: &str) -> Table {
        s.parse().unwrap()
    }

    #[test]
    fn extra_axes_are_checked_against_the_file() {
        let file = table(
            "trials = 3\n[deploy]\nkappa = 0.5\nbatch_len = 4\nthresholds = [0.5]\nepisodes = 9\n[grid]\nestimators = [\"policy\"]\n",
        );
        let axes = |g: &str| take(&mut table(g), &file);
        let a = axes("estimators = [\"policy\"]\n\"deploy.kappa\" = [0, 0.7]\n").unwrap();
        assert_eq!(
            a,
            vec![Axis {
                key: "deploy.kappa".into(),
                values: vec![Value::Float(0.0), Value::Float(0.7)]
            }]
        );
        // A key of `[deploy]` the file leaves at its default may vary; its
        // table's check at load takes each value or names the valid keys.
        let a = axes("\"deploy.tau\" = [0.1, 1]\n").unwrap();
        assert_eq!(a[0].values, vec![Value::Float(0.1), Value::Integer(1)]);
        for (g, want) in [
            ("\"deplo.kappa\" = [1]", "nearest valid keys: init_policies"),
            ("\"deplo.kappa\" = [1]", "deploy.kappa"),
            ("\"deploy.episodes\" = [1, 2]", "cannot be an axis"),
            ("trials = [1, 2]", "cannot be an axis"),
            ("\"deploy.thresholds\" = [[0.1]]", "only a single value"),
            ("\"deploy.kappa\" = 0.3", "an axis is an array"),
            ("\"deploy.kappa\" = []", "no value"),
            ("\"deploy.kappa\" = [0.3, 0.3]", "appears twice"),
            (
                "\"deploy.batch_len\" = [2, 2.5]",
                "expected values of type integer",
            ),
            ("\"deploy\" = [1]", "only a single value"),
        ] {
            let e = axes(g).unwrap_err();
            assert!(e.contains(want), "{g}: {e}");
        }
    }

    #[test]
    fn combinations_vary_the_first_axis_slowest() {
        let ax = |k: &str, v: &[i64]| Axis {
            key: k.into(),
            values: v.iter().map(|&i| Value::Integer(i)).collect(),
        };
        let c = combinations(&[ax("a", &[1, 2]), ax("b", &[7, 8, 9])]);
        let flat: Vec<String> = c
            .iter()
            .map(|c| c.iter().map(|(k, v)| format!("{k}{v}")).collect())
            .collect();
        assert_eq!(flat, ["a1b7", "a1b8", "a1b9", "a2b7", "a2b8", "a2b9"]);
        assert_eq!(combinations(&[]), vec![Vec::new()]);
    }

    #[test]
    fn sweep_options_write_axes_into_the_grid_table() {
        let mut t = table(
            "expect_configs = 6\n[grid]\nestimators = [\"policy\"]\n\"deploy.tau\" = [1.0, 2.0]\n",
        );
        apply_sweeps(
            &mut t,
            &[
                "deploy.tau=0.01, 0.1".into(),
                "deploy.belief=stochastic".into(),
            ],
        )
        .unwrap();
        assert_eq!(
            t["grid"]["deploy.tau"],
            Value::Array(vec![Value::Float(0.01), Value::Float(0.1)])
        );
        assert_eq!(
            t["grid"]["deploy.belief"],
            Value::Array(vec![Value::String("stochastic".into())])
        );
        // 6 / 2 (the replaced τ axis) × 2 × 1.
        assert_eq!(t["expect_configs"].as_integer(), Some(6));
        assert!(apply_sweeps(&mut t, &["deploy.tau".into()]).is_err());
        assert!(apply_sweeps(&mut t, &["deploy.tau=".into()]).is_err());
    }
}
