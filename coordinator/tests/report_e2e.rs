//! A real sweep → `capfarm report --format json` → the numbers equal a direct
//! computation from the HDF5 datasets; `capfarm plot` renders every family.

mod common;

use capfarm_results::ResultsFile;
use common::*;
use statrs::distribution::{ContinuousCDF, StudentsT};

fn t_interval(xs: &[f64]) -> (f64, f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let t = StudentsT::new(0.0, 1.0, n - 1.0)
        .unwrap()
        .inverse_cdf(0.975);
    let h = t * (var / n).sqrt();
    (mean, mean - h, mean + h)
}

#[test]
fn report_matches_the_datasets_and_plots_render() {
    let dir = scratch("report");
    let (out, store) = (dir.join("nav.h5"), dir.join("policies.zarr"));
    let mut sweep = sweep_command(
        "configs/navigation_q.toml",
        2,
        &["--set", "trials=3"],
        &out,
        &store,
    );
    let o = run(sweep.args(SHORT_SCHEDULES));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(capfarm().arg("report").arg(&out).args(["--format", "json"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).unwrap();
    let find = |config: &str, metric: &str, interval: serde_json::Value| {
        rows.iter()
            .find(|r| {
                r["statistic"] == "mean"
                    && r["config"].to_string().trim_matches('"') == config
                    && r["metric"] == metric
                    && r["interval"] == interval
            })
            .unwrap_or_else(|| panic!("no row for {config} {metric} {interval}"))
            .clone()
    };
    let f = ResultsFile::open(&out).unwrap();
    for config in [0usize, 41, 107] {
        // Accuracy per interval, as stored.
        let acc = f.dataset_f32(config, "accuracy").unwrap();
        let intervals = acc.shape[1];
        for x in [0usize, 7, 19] {
            let xs: Vec<f64> = (0..3)
                .map(|t| acc.values[t * intervals + x] as f64)
                .collect();
            let (m, lo, hi) = t_interval(&xs);
            let r = find(&format!("{config:04}"), "accuracy", serde_json::json!(x));
            assert_eq!(r["n"], 3);
            assert!((r["mean"].as_f64().unwrap() - m).abs() < 1e-9, "{r}");
            // Accuracy lies in [0, 1]: the t interval is clipped to it
            // (docs/reports.md).
            let (lo, hi) = (lo.clamp(0.0, 1.0), hi.clamp(0.0, 1.0));
            if hi > lo {
                assert!(
                    (r["ci_low"].as_f64().unwrap() - lo).abs() < 1e-6,
                    "{r} vs {lo}"
                );
                assert!(
                    (r["ci_high"].as_f64().unwrap() - hi).abs() < 1e-6,
                    "{r} vs {hi}"
                );
            }
        }
        // Return: the mean over the last interval's episodes, per trial.
        let ret = f.dataset_f32(config, "return").unwrap();
        let episodes = ret.shape[1];
        let last = 19 * episodes / 20..episodes;
        let xs: Vec<f64> = (0..3)
            .map(|t| {
                ret.values[t * episodes + last.start..t * episodes + last.end]
                    .iter()
                    .map(|&v| v as f64)
                    .sum::<f64>()
                    / last.len() as f64
            })
            .collect();
        let (m, _, _) = t_interval(&xs);
        let r = find(
            &format!("{config:04}"),
            "return",
            serde_json::json!("final"),
        );
        assert!(
            (r["mean"].as_f64().unwrap() - m).abs() < 1e-6 * m.abs().max(1.0),
            "{r} vs {m}"
        );
    }
    let figs = dir.join("figures");
    let o = run(capfarm().arg("plot").arg(&out).arg("--out").arg(&figs));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for family in [
        "precision_recall_policy",
        "accuracy_hamming_action",
        "beliefs_policy_random",
        "return_steps_state_policy",
    ] {
        let png = std::fs::read(figs.join(format!("{family}.png"))).unwrap();
        assert!(
            png.starts_with(b"\x89PNG") && png.len() > 20_000,
            "{family}.png"
        );
        let svg = std::fs::read_to_string(figs.join(format!("{family}.svg"))).unwrap();
        assert!(svg.matches("<text").count() > 20, "{family}.svg has labels");
    }
}

/// The file's dimensions are read from the file: a sweep with 10 intervals
/// (not the thesis's 20) and 3 trials of 150 episodes goes through
/// `report` (every format), `plot`, `compare` and `info`.
#[test]
fn non_default_intervals_go_through_every_command() {
    let dir = scratch("intervals10");
    let (out, store) = (dir.join("nav10.h5"), dir.join("policies.zarr"));
    let sets = ["--set", "trials=3", "--set", "deploy.intervals=10"];
    let mut sweep = sweep_command("configs/navigation_q.toml", 2, &sets, &out, &store);
    // 150 episodes, after the short schedules' 200 (overrides apply in order).
    let o = run(sweep
        .args(SHORT_SCHEDULES)
        .args(["--set", "deploy.episodes=150"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let f = ResultsFile::open(&out).unwrap();
    assert_eq!(f.header().intervals, 10);
    assert_eq!(f.dataset_f32(5, "accuracy").unwrap().shape, [3, 10]);
    drop(f);

    let o = run(capfarm().arg("report").arg(&out).args(["--format", "json"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).unwrap();
    let mut seen: Vec<String> = rows
        .iter()
        .filter(|r| r["statistic"] == "mean" && r["config"] == "0000" && r["metric"] == "return")
        .map(|r| r["interval"].to_string())
        .collect();
    seen.sort();
    let mut want: Vec<String> = (0..10).map(|i| i.to_string()).collect();
    want.push("\"final\"".into());
    want.sort();
    assert_eq!(seen, want, "intervals 0..9 and final, no more");
    for format in ["md", "csv"] {
        let o = run(capfarm().arg("report").arg(&out).args(["--format", format]));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(!o.stdout.is_empty());
    }
    let o = run(capfarm()
        .arg("report")
        .arg(&out)
        .args(["--by", "exploration"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("final interval (x = 9 of 10)"));

    let figs = dir.join("figures");
    let o = run(capfarm().arg("plot").arg(&out).arg("--out").arg(&figs));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(figs.join("return_steps_policy.svg").is_file());

    let o = run(capfarm()
        .arg("compare")
        .arg(&out)
        .arg(&out)
        .args(["--format", "json"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rows.len(), 108 * 8 * 11, "configs × metrics × (10 + final)");

    let o = run(capfarm().arg("info").arg(&out));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("units done:    324 of 324 (100.0 %)"),
        "{text}"
    );
    assert!(
        text.contains(
            "3 trials; 150 episodes (at most) per trial; 10 intervals; capabilities c_fast, c_open"
        ),
        "{text}"
    );
    assert!(text.contains("intervals = 10"), "the stored grid: {text}");
    let o = run(capfarm().arg("ls").arg(&dir));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.lines().any(|l| l.starts_with("nav10.h5")
            && l.contains("navigation_q")
            && l.contains("324/324")),
        "{text}"
    );

    // The tidy CSV loads in Python's csv module with the factors as columns.
    let csv = dir.join("r.csv");
    let o = run(capfarm()
        .arg("report")
        .arg(&out)
        .args(["--format", "csv", "--metric", "accuracy", "--out"])
        .arg(&csv));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let py = "import csv,sys\nrows=list(csv.DictReader(open(sys.argv[1])))\nassert {'task','algorithm','init_policy','true_capabilities','estimator','exploration','metric','interval','final','n','mean','ci_low','ci_high'} <= set(rows[0])\nassert len(rows)==108*10, len(rows)\nassert {r['exploration'] for r in rows}=={'rl','rlc','rlc_policy'}\nassert all(r['interval'].isdigit() for r in rows)\nassert sum(r['final']=='true' for r in rows)==108\nprint('ok', len(rows))\n";
    let o = run(std::process::Command::new("python3")
        .args(["-c", py])
        .arg(&csv));
    assert!(
        o.status.success(),
        "python3: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}
