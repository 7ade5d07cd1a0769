//! What a results file is for: the sweep header ([`SweepHeader`]) and its
//! configurations ([`ConfigMeta`]) with their factors.

#[cfg(doc)] // for doc links
use super::read_header;

/// One configuration of the grid, as stored in the attributes of
/// `/configs/<id>`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ConfigMeta {
    /// Configuration id; the group is `/configs/<id>` zero-padded to 4 digits.
    pub id: usize,
    /// Task name, e.g. `navigation`.
    pub task: String,
    /// Algorithm, e.g. `q`.
    pub algorithm: String,
    /// Initial policy: `"11"`, `"00"`, `"random"`, ….
    pub init_policy: String,
    /// The true capability vector, one 0/1 per capability, in the header's order.
    pub true_capabilities: Vec<u8>,
    /// Estimator: `action`, `state_policy`, `policy`.
    pub estimator: String,
    /// Exploration: `rl`, `rlc`, `rlc_policy`.
    pub exploration: String,
    /// The grid's extra axes (docs/grids.md): `(dotted key, value)`, e.g.
    /// `("deploy.kappa", "0.3")`, in the grid's axis order; empty for the
    /// thesis grids. Factors like the fixed ones ([`ConfigMeta::factor`]).
    pub params: Vec<(String, String)>,
}

/// The fixed factors of a configuration (its attributes but the id and
/// the extra axes' [`ConfigMeta::params`]), in the order reports show them.
pub const FACTORS: [&str; 6] = [
    "task",
    "algorithm",
    "init_policy",
    "true_capabilities",
    "estimator",
    "exploration",
];

impl ConfigMeta {
    /// The true capabilities as bits in capability order, e.g. `"10"`.
    pub fn caps_bits(&self) -> String {
        self.true_capabilities
            .iter()
            .map(|b| if *b != 0 { '1' } else { '0' })
            .collect()
    }

    /// The value of factor `name` (one of [`FACTORS`] or of the extra
    /// axes' [`params`](Self::params); empty for another).
    pub fn factor(&self, name: &str) -> String {
        match name {
            "task" => self.task.clone(),
            "algorithm" => self.algorithm.clone(),
            "init_policy" => self.init_policy.clone(),
            "true_capabilities" => self.caps_bits(),
            "estimator" => self.estimator.clone(),
            "exploration" => self.exploration.clone(),
            _ => self
                .params
                .iter()
                .find(|(k, _)| k == name)
                .map(|(_, v)| v.clone())
                .unwrap_or_default(),
        }
    }

    /// Its factors: [`FACTORS`], then the extra axes' keys.
    pub fn factor_names(&self) -> Vec<String> {
        factor_names([self])
    }

    /// Every factor equal (the id aside): the same configuration, e.g. in
    /// two files.
    pub fn same_factors(&self, other: &Self) -> bool {
        factor_names([self, other])
            .iter()
            .all(|f| self.factor(f) == other.factor(f))
    }

    /// Every factor but `skip` equal.
    pub fn same_except(&self, other: &Self, skip: &str) -> bool {
        factor_names([self, other])
            .iter()
            .filter(|f| *f != skip)
            .all(|f| self.factor(f) == other.factor(f))
    }

    /// `estimator=policy,init_policy=11` over `factors`.
    pub fn key(&self, factors: &[String]) -> String {
        factors
            .iter()
            .map(|f| format!("{f}={}", self.factor(f)))
            .collect::<Vec<_>>()
            .join(",")
    }

    /// All factors, short: `navigation/q init=11 caps=10 est=policy
    /// expl=rlc`, then the extra axes (` deploy.kappa=0.3`).
    pub fn describe(&self) -> String {
        let mut s = format!(
            "{}/{} init={} caps={} est={} expl={}",
            self.task,
            self.algorithm,
            self.init_policy,
            self.caps_bits(),
            self.estimator,
            self.exploration
        );
        for (k, v) in &self.params {
            s.push_str(&format!(" {k}={v}"));
        }
        s
    }
}

/// The factors of some configurations: [`FACTORS`], then every extra axis
/// key, in order of first appearance.
pub fn factor_names<'a>(configs: impl IntoIterator<Item = &'a ConfigMeta>) -> Vec<String> {
    let mut out: Vec<String> = FACTORS.iter().map(|f| f.to_string()).collect();
    for c in configs {
        for (k, _) in &c.params {
            if !out.contains(k) {
                out.push(k.clone());
            }
        }
    }
    out
}

impl SweepHeader {
    /// The file's factors: [`FACTORS`], then the extra axes' keys.
    pub fn factors(&self) -> Vec<String> {
        factor_names(&self.configs)
    }
}

/// What a results file is for: stored as root attributes and `/configs/<id>`
/// group attributes, and given back by [`read_header`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SweepHeader {
    /// capfarm's version that created the file.
    pub capfarm_version: String,
    /// Grid name (e.g. `navigation_q`).
    pub grid: String,
    /// Hash of the fully resolved grid; a file is resumed only by the same hash.
    pub grid_hash: String,
    /// The fully resolved grid, as TOML.
    pub grid_toml: String,
    /// Capability names, in order.
    pub capabilities: Vec<String>,
    /// The configurations ([`read_header`] returns them sorted by id).
    pub configs: Vec<ConfigMeta>,
    /// Trials per configuration.
    pub trials: usize,
    /// Episodes per trial (the maximum; shorter units are NaN-padded).
    pub episodes: usize,
    /// Metric intervals per trial (20 in the thesis).
    pub intervals: usize,
}
