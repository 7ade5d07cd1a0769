//! How a grid file's errors name their source: the full key path of a
//! value at fault and its valid type in words, the range a negative count's
//! own check declares, the option (`--set`, `--sweep`) that gives a value,
//! the included file that holds a value, and a `--set` number as typed.

use super::load::{self, nearest};
use capfarm_tasks::ParamError;
use serde::de::DeserializeOwned;
use std::path::Path;
use toml::Table;

/// The keys options add to a grid file: `("--set", key)`, `("--sweep", key)`.
pub(super) type Added = Vec<(&'static str, String)>;

/// Why a grid value could not be read as its key's type.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum ReadError {
    /// A negative integer where the key takes a count (an unsigned
    /// type whose largest value TOML can write is `max`).
    Negative {
        /// The full key path, e.g. `deploy.episodes`.
        at: String,
        /// The value given.
        value: i64,
        /// The type's largest value.
        max: u64,
    },
    /// Anything else, one line with the full key path and the valid type
    /// in words.
    Other(String),
}

impl std::fmt::Display for ReadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadError::Negative { at, value, max } if *max == i64::MAX as u64 => {
                write!(f, "{at} = {value}: must be a non-negative integer")
            }
            ReadError::Negative { at, value, max } => {
                write!(f, "{at} = {value}: must be an integer in 0..={max}")
            }
            ReadError::Other(line) => f.write_str(line),
        }
    }
}

/// An error of a value of grid file `.0` whose cause a later step reads:
/// [`ReadError`] or [`ParamError`]. Prints as `file: error`.
#[derive(Debug)]
pub(super) struct InFile<E>(pub String, pub E);

impl<E: std::fmt::Display> std::fmt::Display for InFile<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.0, self.1)
    }
}

impl<E: std::fmt::Debug + std::fmt::Display> std::error::Error for InFile<E> {}

/// `e` as an error of grid file `path` (`file: e`), its cause kept.
pub(super) fn in_file<E>(path: &Path) -> impl FnOnce(E) -> anyhow::Error + '_
where
    E: std::fmt::Debug + std::fmt::Display + Send + Sync + 'static,
{
    move |e| anyhow::Error::new(InFile(path.display().to_string(), e))
}

/// Reads `v`, the grid's value at dotted `key`; an error names the full
/// key path of the value at fault (`deploy.episodes`,
/// `task.rewards.goal`, `deploy.thresholds[0]`) and the valid type in
/// words.
pub(super) fn read_at<T: DeserializeOwned>(v: &toml::Value, key: &str) -> Result<T, ReadError> {
    serde_path_to_error::deserialize(v.clone()).map_err(|e| {
        let path = e.path().to_string();
        let at = if path == "." {
            key.to_string()
        } else {
            format!("{key}.{path}")
        };
        let msg = e.inner().message().trim();
        if msg == "invalid type: unit variant, expected string only"
            || msg.ends_with("expected variant identifier")
        {
            // A number, boolean or array where a key takes one of a few
            // names: serde names them for a string that is none of them.
            if let Some(names) = variant_names::<T>(v, e.path()) {
                return ReadError::Other(format!("{at}: expected {names}"));
            }
        }
        match negative(msg) {
            Some((value, max)) => ReadError::Negative { at, value, max },
            None => ReadError::Other(format!("{at}: {}", in_words(msg))),
        }
    })
}

/// The names an enum key at `path` of `v` takes (`` `all` or `enabled` ``,
/// `` one of `none`, `linear`, `exponential` ``): serde's answer for an
/// empty string there.
fn variant_names<T: DeserializeOwned>(
    v: &toml::Value,
    path: &serde_path_to_error::Path,
) -> Option<String> {
    use serde_path_to_error::Segment;
    let mut probe = v.clone();
    let mut cur = &mut probe;
    for seg in path.iter() {
        cur = match seg {
            Segment::Map { key } => cur.as_table_mut()?.get_mut(key)?,
            Segment::Seq { index } => cur.as_array_mut()?.get_mut(*index)?,
            _ => return None,
        };
    }
    *cur = toml::Value::String(String::new());
    let e = serde_path_to_error::deserialize::<_, T>(probe).err()?;
    e.inner()
        .message()
        .strip_prefix("unknown variant ``, expected ")
        .map(str::to_string)
}

/// serde's "invalid value: integer `-5`, expected usize": the value and
/// the largest value of the unsigned type.
fn negative(msg: &str) -> Option<(i64, u64)> {
    let (value, ty) = msg
        .strip_prefix("invalid value: integer `")?
        .split_once("`, expected ")?;
    let max = match ty {
        "usize" | "u64" => i64::MAX as u64,
        "u32" => u32::MAX.into(),
        "u16" => u16::MAX.into(),
        "u8" => u8::MAX.into(),
        _ => return None,
    };
    value
        .parse()
        .ok()
        .filter(|v: &i64| *v < 0)
        .map(|v| (v, max))
}

/// serde's Rust type names as the valid values they stand for.
fn in_words(msg: &str) -> String {
    let mut msg = msg.to_string();
    for (rust, words) in [
        ("expected usize", "expected a non-negative integer"),
        ("expected u64", "expected a non-negative integer"),
        ("expected u32", "expected an integer in 0..=4294967295"),
        ("expected f64", "expected a number"),
        ("expected f32", "expected a number"),
        ("expected i64", "expected an integer"),
        // `deploy.kappa_decay = { kind = "none", … }`.
        ("there are no fields", "this kind has no other key"),
    ] {
        if let Some(rest) = msg.strip_suffix(rust) {
            msg = format!("{rest}{words}");
        }
    }
    msg
}

/// A negative integer where a key takes a count gets the range the key's
/// own check declares: `load` loads grid table `t` with the key at `v`
/// (0, then the type's largest value), and where that is refused by
/// the key's own check (a [`ParamError`] `key = v: must be …`) the line
/// gives what it says (`deploy.episodes = -5: must be an integer in
/// 1..=100000000`). A key whose every non-negative value is valid, or
/// whose check another error hides, keeps its type's range.
pub(super) fn count_range(
    e: anyhow::Error,
    t: &Table,
    load: impl Fn(Table) -> Option<anyhow::Error>,
) -> anyhow::Error {
    let Some(InFile(file, ReadError::Negative { at, value, max })) = e
        .chain()
        .find_map(|c| c.downcast_ref::<InFile<ReadError>>())
    else {
        return e;
    };
    for v in [0, i64::try_from(*max).unwrap_or(i64::MAX)] {
        let Some(refused) = with_integer(t, at, v).and_then(&load) else {
            continue;
        };
        let head = format!("{at} = {v}: must be ");
        let valid = refused.chain().find_map(|c| {
            let InFile(_, check) = c.downcast_ref::<InFile<ParamError>>()?;
            check.to_string().strip_prefix(&head).map(str::to_string)
        });
        if let Some(valid) = valid {
            return anyhow::anyhow!("{file}: {at} = {value}: must be {valid}");
        }
    }
    e
}

/// `t` with the integer at dotted `key` set to `v`; `None` where `key`
/// names no integer of `t`.
fn with_integer(t: &Table, key: &str, v: i64) -> Option<Table> {
    let mut t = t.clone();
    let (tables, leaf) = key.rsplit_once('.').map_or(("", key), |(p, l)| (p, l));
    let mut cur = &mut t;
    for part in tables.split('.').filter(|p| !p.is_empty()) {
        cur = cur.get_mut(part)?.as_table_mut()?;
    }
    match cur.get_mut(leaf)? {
        x @ toml::Value::Integer(_) => *x = toml::Value::Integer(v),
        _ => return None,
    }
    Some(t)
}

/// An error about a value an option gives (`--set deploy.alpha=2`, a
/// value of `--sweep deploy.alpha=0.1,2`) names the option, not the grid
/// file, which holds another value or none: `--set deploy.alpha = 2: must
/// be in (0, 1]`; an error about a part of it names both (`--set
/// pretrain.prior: pretrain.prior."11" = -1: …`). Of a key the file
/// leaves at its default, an error that names the key less plainly (serde's
/// "unknown field", a check of its table) names the option too, and for
/// an unknown key the nearest valid ones of its table, as for a key the
/// file has.
pub(super) fn blame_options(
    e: anyhow::Error,
    path: &Path,
    given: &[(&'static str, String)],
    added: &[(&'static str, String)],
) -> anyhow::Error {
    let msg = format!("{e:#}");
    for (option, key) in added {
        let (table, leaf) = key.rsplit_once('.').unwrap_or(("", key));
        if msg.contains(&format!("unknown field `{leaf}`")) {
            // serde names the valid fields: "expected one of `a`, `b`".
            let valid: Vec<String> = msg
                .split_once("expected")
                .map_or("", |(_, rest)| rest)
                .split('`')
                .skip(1)
                .step_by(2)
                .map(|f| format!("{table}.{f}"))
                .collect();
            return anyhow::anyhow!(
                "{option} {key}: unknown key; nearest valid keys: {}",
                nearest(key, &valid).join(", ")
            );
        }
    }
    if let Some(rest) = msg.strip_prefix(&format!("{}: ", path.display())) {
        let at = leading_key(rest);
        for (option, key) in given {
            if at == key {
                // `deploy.alpha = 2: …` or `deploy.alpha: …`.
                return anyhow::anyhow!("{option} {rest}");
            }
            if at.starts_with(&format!("{key}.")) {
                return anyhow::anyhow!("{option} {key}: {rest}");
            }
        }
    }
    for (option, key) in added {
        let (table, leaf) = key.rsplit_once('.').unwrap_or(("", key));
        if msg.contains(&format!("`{leaf}`"))
            || msg.contains(key.as_str())
            || msg.contains(&format!("in `{table}`"))
            || msg.contains(&format!(": {table}: "))
        {
            return anyhow::anyhow!("{option} {key}: {msg}");
        }
    }
    e
}

/// The key an error line (after its file) is about: `task.rewards.goal`
/// of `task.rewards.goal: …`, `deploy.thresholds` of
/// `deploy.thresholds[0] = 1.5: …`, `deploy.gamma` of `deploy.gamma =
/// 1.01: …`.
fn leading_key(rest: &str) -> &str {
    rest.split(|c: char| c == ':' || c == '[' || c.is_whitespace())
        .next()
        .unwrap_or("")
}

/// An error about a value that an included file holds names that file
/// (`base/navigation.toml: task.rewards.goal: …, included by grid.toml`)
/// instead of the grid file given.
pub(super) fn name_origin(e: anyhow::Error, path: &Path, origins: &load::Origins) -> anyhow::Error {
    let msg = format!("{e:#}");
    let head = format!("{}: ", path.display());
    let Some(rest) = msg.strip_prefix(&head) else {
        return e;
    };
    match origins.get(leading_key(rest)) {
        Some(file) if file != path => anyhow::anyhow!(
            "{}: {rest} (included by {})",
            file.display(),
            path.display()
        ),
        _ => e,
    }
}

/// An error that echoes a `--set` number as read (`deploy.alpha = 0` for
/// `--set deploy.alpha=1e-400`, which is below the smallest float) gives
/// it as typed instead.
pub(super) fn as_typed(e: anyhow::Error, sets: &[String]) -> anyhow::Error {
    let mut msg = format!("{e:#}");
    let mut changed = false;
    let mut seen: Vec<&str> = Vec::new();
    // The last `--set` of a key is the one in the grid.
    for set in sets.iter().rev() {
        let Some((key, raw)) = set.split_once('=') else {
            continue;
        };
        let (key, raw) = (key.trim(), raw.trim());
        if seen.contains(&key) {
            continue;
        }
        seen.push(key);
        if !matches!(
            load::parse_value(raw),
            toml::Value::Float(_) | toml::Value::Integer(_)
        ) {
            continue;
        }
        let head = format!("{key} = ");
        let Some(at) = msg.find(&head).map(|i| i + head.len()) else {
            continue;
        };
        // A number ends at the first `:`, `,` or space.
        let end = msg[at..]
            .find(|c: char| c == ':' || c == ',' || c.is_whitespace())
            .map_or(msg.len(), |i| at + i);
        if msg[at..end] != *raw {
            msg.replace_range(at..end, raw);
            changed = true;
        }
    }
    if changed {
        anyhow::anyhow!(msg)
    } else {
        e
    }
}
