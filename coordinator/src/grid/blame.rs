//! How a grid file's errors name their source: the full key path of a
//! value at fault and its valid type in words, the option (`--set`,
//! `--sweep`) that added a key, the included file that holds a value, and
//! a `--set` number as typed.

use super::load::{self, nearest};
use serde::de::DeserializeOwned;
use std::path::Path;

/// The keys options add to a grid file: `("--set", key)`, `("--sweep", key)`.
pub(super) type Added = Vec<(&'static str, String)>;

/// Reads `v`, the grid's value at dotted `key`; an error names the full
/// key path of the value at fault (`deploy.episodes`,
/// `task.rewards.goal`, `deploy.thresholds[0]`) and the valid type in
/// words.
pub(super) fn read_at<T: DeserializeOwned>(v: toml::Value, key: &str) -> Result<T, String> {
    serde_path_to_error::deserialize(v).map_err(|e| {
        let path = e.path().to_string();
        let at = if path == "." {
            key.to_string()
        } else {
            format!("{key}.{path}")
        };
        format!("{at}: {}", in_words(e.inner().message().trim()))
    })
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

/// An error of the grid's own checks that concerns a key an option added
/// (a key the file leaves at its default): says which option, and for an
/// unknown key the nearest valid ones of its table, as for a key the file
/// has.
pub(super) fn blame_added(e: anyhow::Error, added: &[(&'static str, String)]) -> anyhow::Error {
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

/// An error about a value that an included file holds names that file
/// (`base/navigation.toml: task.rewards.goal: …, included by grid.toml`)
/// instead of the grid file given.
pub(super) fn name_origin(e: anyhow::Error, path: &Path, origins: &load::Origins) -> anyhow::Error {
    let msg = format!("{e:#}");
    let head = format!("{}: ", path.display());
    let Some(rest) = msg.strip_prefix(&head) else {
        return e;
    };
    // The key the line is about: `task.rewards.goal: …`,
    // `deploy.thresholds[0]: …`, `deploy.gamma = 1.01: …`.
    let key = rest
        .split(|c: char| c == ':' || c == '[' || c.is_whitespace())
        .next()
        .unwrap_or("");
    match origins.get(key) {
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
