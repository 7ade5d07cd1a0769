//! The factors a report can group by (the attributes of a configuration,
//! [`ConfigMeta`](crate::store::ConfigMeta), but its id: the fixed
//! [`FACTORS`] and the file's extra axes, `SweepHeader::factors`) and
//! their names in figures and tables.

pub use crate::store::FACTORS;
use crate::ReportError;

/// Parse a `--by` list (`estimator,init_policy`, `deploy.kappa`) against
/// the file's factors `valid`; an unknown factor is a one-line error
/// listing the valid ones.
pub fn parse_by(by: &str, valid: &[String]) -> Result<Vec<String>, ReportError> {
    let mut out: Vec<String> = Vec::new();
    for f in by.split(',').map(str::trim).filter(|f| !f.is_empty()) {
        if !valid.iter().any(|v| v == f) {
            return Err(ReportError::Invalid(format!(
                "unknown --by factor `{f}`; valid factors: {}",
                valid.join(", ")
            )));
        }
        if !out.iter().any(|o| o == f) {
            out.push(f.to_owned());
        }
    }
    if out.is_empty() {
        return Err(ReportError::Invalid(format!(
            "--by needs at least one factor; valid factors: {}",
            valid.join(", ")
        )));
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
