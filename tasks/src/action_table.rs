//! A task's `[task.actions]` table: which capabilities each action needs
//! (thesis §4.3, Table 4.1; §5.3.2; §5.4.2), checked and turned into bit
//! masks, one function for every task.

use crate::env::Collaboration;
use crate::error::ParamError;
use std::collections::BTreeMap;

impl Collaboration {
    /// A task's collaboration from its `[task.actions]` table (see
    /// [`required_capabilities`]), with a human of no capability until
    /// [`crate::Env::set_capabilities`].
    pub fn new<const N: usize>(
        task: &str,
        table: &BTreeMap<String, Vec<String>>,
        actions: &'static [&'static str; N],
        capabilities: &'static [&'static str],
    ) -> Result<Self, ParamError> {
        Ok(Collaboration {
            required: required_capabilities(task, table, actions, capabilities)?.to_vec(),
            capability_names: capabilities,
            action_names: actions,
            capabilities: 0,
        })
    }
}

/// The capability mask each of `actions` requires, in `actions`' order.
/// `table` must list exactly `actions`, each with capabilities among
/// `capabilities` (bit `i` = `capabilities[i]`); `task` names the task in
/// the one-line error.
pub fn required_capabilities<const N: usize>(
    task: &str,
    table: &BTreeMap<String, Vec<String>>,
    actions: &[&str; N],
    capabilities: &[&str],
) -> Result<[u32; N], ParamError> {
    for name in table.keys() {
        if !actions.contains(&name.as_str()) {
            return Err(format!(
                "task.actions: unknown action `{name}`; the {task} actions are {}",
                actions.join(", ")
            )
            .into());
        }
    }
    let mut required = [0u32; N];
    for (a, name) in actions.iter().enumerate() {
        let caps = table.get(*name).ok_or_else(|| {
            format!(
                "task.actions must list all {N} actions; `{name}` is missing (valid: {})",
                actions.join(", ")
            )
        })?;
        for c in caps {
            let bit = capabilities.iter().position(|n| n == c).ok_or_else(|| {
                format!(
                    "task.actions.{name}: unknown capability `{c}` (valid: {})",
                    capabilities.join(", ")
                )
            })?;
            required[a] |= 1 << bit;
        }
    }
    Ok(required)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(rows: &[(&str, &[&str])]) -> BTreeMap<String, Vec<String>> {
        rows.iter()
            .map(|(a, c)| (a.to_string(), c.iter().map(|s| s.to_string()).collect()))
            .collect()
    }

    #[test]
    fn masks_follow_the_capability_order() {
        let t = table(&[("go", &[]), ("jump", &["b"]), ("fly", &["a", "b"])]);
        let r = required_capabilities("toy", &t, &["go", "jump", "fly"], &["a", "b"]).unwrap();
        assert_eq!(r, [0b00, 0b10, 0b11]);
    }

    #[test]
    fn unknown_missing_and_bad_capabilities_are_named() {
        let acts = ["go", "jump"];
        let caps = ["a"];
        let e = required_capabilities(
            "toy",
            &table(&[("go", &[]), ("jump", &[]), ("x", &[])]),
            &acts,
            &caps,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("unknown action `x`") && e.contains("toy actions"),
            "{e}"
        );
        let e = required_capabilities("toy", &table(&[("go", &[])]), &acts, &caps)
            .unwrap_err()
            .to_string();
        assert!(e.contains("all 2 actions; `jump` is missing"), "{e}");
        let e = required_capabilities(
            "toy",
            &table(&[("go", &[]), ("jump", &["z"])]),
            &acts,
            &caps,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("task.actions.jump: unknown capability `z`"),
            "{e}"
        );
    }
}
