//! `scripts/fidelity.py --scavenger FILE` (docs/fidelity.md, "Scavenger
//! Hunt") on a real, short `scavenger_q` sweep: its §5.4.9 row counts the
//! beliefs that `capfarm report` gives on the correct side, and its §5.4.10
//! row compares the Returns the report gives.

mod common;
use common::{ok, repo, run, scratch};
use std::process::Command;

fn python() -> Command {
    let mut c = Command::new("python3");
    c.current_dir(repo());
    c
}

/// The report's CSV as rows of (true combination, exploration, metric,
/// interval, mean), for EST-Policy.
fn report_rows(out: &std::path::Path) -> Vec<(String, String, String, usize, f64)> {
    let o = ok(common::capfarm().arg("report").arg(out).args([
        "--by",
        "estimator,exploration,true_capabilities",
        "--bootstrap",
        "0",
        "--format",
        "csv",
    ]));
    let text = String::from_utf8(o.stdout).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let (t, e, x, m, i, v) = (
        col("true_capabilities"),
        col("estimator"),
        col("exploration"),
        col("metric"),
        col("interval"),
        col("mean"),
    );
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r[e] == "policy" && r[i].chars().all(|c| c.is_ascii_digit()))
        .map(|r| {
            (
                r[t].to_string(),
                r[x].to_string(),
                r[m].to_string(),
                r[i].parse().unwrap(),
                r[v].parse().unwrap_or(f64::NAN),
            )
        })
        .collect()
}

#[test]
fn the_scavenger_rows_agree_with_the_report() {
    let dir = scratch("fidelity-scavenger");
    let out = dir.join("s.h5");
    ok(common::capfarm()
        .args([
            "sweep",
            "configs/scavenger_q.toml",
            "--workers",
            "2",
            "--quiet",
        ])
        .args(["--set", "pretrain.episodes=20000", "--out"])
        .arg(&out)
        .arg("--store")
        .arg(dir.join("store")));
    let rows = report_rows(&out);

    // What the §5.4.9 row must count: RLC-Policy's final beliefs.
    let caps = ["c_fast", "c_color", "c_sight", "c_sound"];
    let (mut n, mut correct) = (0, 0);
    for (t, x, m, i, v) in &rows {
        if let Some(c) = caps.iter().position(|c| *m == format!("belief_{c}")) {
            if x == "rlc_policy" && *i == 19 {
                n += 1;
                correct += ((*v > 0.5) == (t.as_bytes()[c] == b'1')) as usize;
            }
        }
    }
    assert_eq!(n, 12, "3 true combinations × 4 capabilities");
    // What the §5.4.10 row must compare: the mean Return over the 20
    // intervals, RLC-Policy against RL, per true combination.
    let mean = |t: &str, x: &str| {
        let r: Vec<f64> = rows
            .iter()
            .filter(|r| r.0 == t && r.1 == x && r.2 == "return")
            .map(|r| r.4)
            .collect();
        assert_eq!(r.len(), 20);
        r.iter().sum::<f64>() / 20.0
    };
    let above = ["0101", "1110", "0110"]
        .iter()
        .all(|t| mean(t, "rlc_policy") > mean(t, "rl"));

    let o = python()
        .arg("scripts/fidelity.py")
        .arg("--capfarm")
        .arg(env!("CARGO_BIN_EXE_capfarm"))
        .arg("--scavenger")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 4, "header, rule and two rows: {text}");
    let beliefs = lines[2];
    assert!(beliefs.contains("§5.4.9"), "{beliefs}");
    assert!(
        beliefs.contains(&format!("| {correct}/12 correct")),
        "{correct}/12 from the report: {beliefs}"
    );
    let verdict = |l: &str| {
        l.trim_end_matches(" |")
            .rsplit("| ")
            .next()
            .unwrap()
            .to_string()
    };
    assert_eq!(
        verdict(beliefs),
        if correct == 12 {
            "holds"
        } else {
            "**does not hold**"
        }
    );
    let ret = lines[3];
    assert!(ret.contains("§5.4.10"), "{ret}");
    let rl = mean("0101", "rl");
    let shown: f64 = ret
        .split("0101 RL ")
        .nth(1)
        .and_then(|r| r.split(',').next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("no RL Return of 0101: {ret}"));
    assert!((shown - rl).abs() <= 0.051, "{rl} from the report: {ret}");
    assert_eq!(
        verdict(ret),
        if above { "holds" } else { "**does not hold**" }
    );

    // The §5.2–§5.3 files go together: one of them alone is refused.
    let o = run(python()
        .arg("scripts/fidelity.py")
        .arg("--capfarm")
        .arg(env!("CARGO_BIN_EXE_capfarm"))
        .arg(&out));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("give all three or none"), "{err}");
}
