//! A configuration's attributes and the factors a report can group by.

use super::attrs;
use hdf5::Location;

/// The factors of a configuration, in the order they are shown.
pub const FACTORS: [&str; 6] = [
    "task",
    "algorithm",
    "init_policy",
    "true_capabilities",
    "estimator",
    "exploration",
];

/// The attributes of `/configs/<id>`.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct ConfigAttrs {
    /// `navigation`, `manipulation`, …
    pub task: String,
    /// `q`, `dqn`, …
    pub algorithm: String,
    /// `"11"`, `"00"`, `"random"`.
    pub init_policy: String,
    /// One 0/1 per capability, in capability order.
    pub true_capabilities: Vec<u8>,
    /// `action`, `state_policy`, `policy`.
    pub estimator: String,
    /// `rl`, `rlc`, `rlc_policy`.
    pub exploration: String,
}

impl ConfigAttrs {
    /// Read them from a configuration's group.
    pub fn read(g: &Location, where_: &str) -> Result<Self, String> {
        Ok(Self {
            task: attrs::string(g, "task", where_)?,
            algorithm: attrs::string(g, "algorithm", where_)?,
            init_policy: attrs::string(g, "init_policy", where_)?,
            true_capabilities: attrs::bits(g, "true_capabilities", where_)?,
            estimator: attrs::string(g, "estimator", where_)?,
            exploration: attrs::string(g, "exploration", where_)?,
        })
    }

    /// The true capabilities as bits in capability order, e.g. `"10"`.
    pub fn caps_bits(&self) -> String {
        self.true_capabilities
            .iter()
            .map(|b| if *b != 0 { '1' } else { '0' })
            .collect()
    }

    /// The value of factor `name` (one of [`FACTORS`]).
    pub fn factor(&self, name: &str) -> String {
        match name {
            "task" => self.task.clone(),
            "algorithm" => self.algorithm.clone(),
            "init_policy" => self.init_policy.clone(),
            "true_capabilities" => self.caps_bits(),
            "estimator" => self.estimator.clone(),
            "exploration" => self.exploration.clone(),
            _ => String::new(),
        }
    }

    /// The same configuration except for `skip` (every factor but it equal).
    pub fn same_except(&self, other: &Self, skip: &str) -> bool {
        FACTORS
            .iter()
            .filter(|f| **f != skip)
            .all(|f| self.factor(f) == other.factor(f))
    }

    /// `estimator=policy, init_policy=11, …` over `factors`.
    pub fn key(&self, factors: &[String]) -> String {
        factors
            .iter()
            .map(|f| format!("{f}={}", self.factor(f)))
            .collect::<Vec<_>>()
            .join(",")
    }

    /// All factors, short: `navigation/q init=11 caps=10 est=policy expl=rlc`.
    pub fn describe(&self) -> String {
        format!(
            "{}/{} init={} caps={} est={} expl={}",
            self.task,
            self.algorithm,
            self.init_policy,
            self.caps_bits(),
            self.estimator,
            self.exploration
        )
    }
}

/// Parse a `--by` list (`estimator,init_policy`); an unknown factor is a
/// one-line error listing the valid ones.
pub fn parse_by(by: &str) -> Result<Vec<String>, String> {
    let mut out: Vec<String> = Vec::new();
    for f in by.split(',').map(str::trim).filter(|f| !f.is_empty()) {
        if !FACTORS.contains(&f) {
            return Err(format!(
                "unknown --by factor `{f}`; valid factors: {}",
                FACTORS.join(", ")
            ));
        }
        if !out.iter().any(|o| o == f) {
            out.push(f.to_owned());
        }
    }
    if out.is_empty() {
        return Err(format!(
            "--by needs at least one factor; valid factors: {}",
            FACTORS.join(", ")
        ));
    }
    Ok(out)
}

/// Human names used in figures and tables.
pub fn pretty(factor: &str, value: &str) -> String {
    match (factor, value) {
        ("estimator", "action") => "EST-Action".into(),
        ("estimator", "state_policy") => "EST-State-Policy".into(),
        ("estimator", "policy") => "EST-Policy".into(),
        ("exploration", "rl") => "RL".into(),
        ("exploration", "rlc") => "RLC".into(),
        ("exploration", "rlc_policy") => "RLC-Policy".into(),
        ("init_policy", v) => format!(
            "π*(a|s, {})",
            if v == "random" {
                v.to_string()
            } else {
                braces(v)
            }
        ),
        _ => value.to_owned(),
    }
}

fn braces(bits: &str) -> String {
    let inner: Vec<String> = bits.chars().map(|c| c.to_string()).collect();
    format!("{{{}}}", inner.join(","))
}
