//! End to end: a results file written here through the store, with
//! non-default dimensions (7 intervals, 45 episodes with shorter trials)
//! → `ReportArgs::run` (JSON) → every number
//! equals a direct computation from the datasets done in this test; the
//! same for groups, interrupted sweeps, `compare`, and the one-line
//! errors on bad input.

use capfarm_results::cli::{CompareArgs, ReportArgs, ReportFormat};
use capfarm_results::report::format::Format;
use capfarm_results::report::synth::{self, SynthSpec};
use capfarm_results::report::{load, load::load_with, FACTORS};
use capfarm_results::store::{ConfigMeta, ResultsFile, ResultsStore, SweepHeader, UnitRecord};
use capfarm_results::ReportError;
use serde_json::Value;
use statrs::distribution::{ContinuousCDF, StudentsT};
use std::path::{Path, PathBuf};

const T: usize = 4;
const E: usize = 45;
const N: usize = 2;
/// Learning intervals: not the thesis's 20, so a reader that assumes 20
/// fails.
const K: usize = 7;

struct Cfg {
    id: usize,
    init: &'static str,
    caps: [u8; 2],
    expl: &'static str,
}

/// The fixture's configurations, in id order.
fn cfgs(reverse: bool) -> Vec<Cfg> {
    let mut v = Vec::new();
    for init in ["11", "random"] {
        for caps in [[1, 1], [0, 1]] {
            for expl in ["rl", "rlc_policy"] {
                v.push(Cfg {
                    id: 0,
                    init,
                    caps,
                    expl,
                });
            }
        }
    }
    if reverse {
        v.reverse();
    }
    for (i, c) in v.iter_mut().enumerate() {
        c.id = i;
    }
    v
}

/// The logical index of a configuration (independent of its id).
fn logical(c: &Cfg) -> usize {
    (if c.init == "11" { 0 } else { 4 })
        + if c.caps == [1, 1] { 0 } else { 2 }
        + usize::from(c.expl == "rlc_policy")
}

fn ret(l: usize, t: usize, e: usize) -> f32 {
    ((l * 7 + t * 13 + e * 3) % 17) as f32 - 5.0 + 0.25 * l as f32
}
fn steps(l: usize, t: usize, e: usize) -> u32 {
    ((l + t * 5 + e) % 9 + 1) as u32
}
fn belief(l: usize, t: usize, e: usize, c: usize) -> f32 {
    ((l + t * 3 + e + 4 * c) % 10) as f32 / 10.0
}
fn label(l: usize, t: usize, i: usize, m: usize) -> f32 {
    ((l * 3 + t * i + m) % 5) as f32 / 4.0
}
/// Logical config 1 has trial 3 not done; logical config 2 has episode
/// counts [45, 30, 45, 40] (NaN padding).
fn done(l: usize, t: usize) -> bool {
    !(l == 1 && t == 3)
}
fn episodes(l: usize, t: usize) -> usize {
    if l == 2 {
        [45, 30, 45, 40][t]
    } else {
        E
    }
}

fn meta(c: &Cfg) -> ConfigMeta {
    ConfigMeta {
        id: c.id,
        task: "navigation".into(),
        algorithm: "q".into(),
        init_policy: c.init.into(),
        true_capabilities: c.caps.to_vec(),
        estimator: "policy".into(),
        exploration: c.expl.into(),
        params: Vec::new(),
    }
}

fn header(configs: Vec<ConfigMeta>, n_caps: usize) -> SweepHeader {
    SweepHeader {
        capfarm_version: "0.1.0".into(),
        grid: "fixture".into(),
        grid_hash: "abc123".into(),
        grid_toml: "trials = 4\n".into(),
        capabilities: ["c_fast", "c_open"][..n_caps]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        configs,
        trials: T,
        episodes: E,
        intervals: K,
    }
}

/// The fixture, written through the store (`ResultsStore`): trials not
/// done are not written; shorter trials are the store's padding.
fn write_fixture(path: &Path, reverse: bool, return_offset: f32) {
    let cf = cfgs(reverse);
    let h = header(cf.iter().map(meta).collect(), N);
    let mut store = ResultsStore::open(path, &h, true).unwrap();
    for c in &cf {
        let l = logical(c);
        for t in (0..T).filter(|&t| done(l, t)) {
            let n = episodes(l, t);
            let r: Vec<f32> = (0..n).map(|e| ret(l, t, e) + return_offset).collect();
            let s: Vec<u32> = (0..n).map(|e| steps(l, t, e)).collect();
            let b: Vec<f32> = (0..n * N).map(|x| belief(l, t, x / N, x % N)).collect();
            let m: Vec<Vec<f32>> = (0..4)
                .map(|m| (0..K).map(|i| label(l, t, i, m)).collect())
                .collect();
            store
                .write_unit(&UnitRecord {
                    config: c.id,
                    trial: t,
                    returns: &r,
                    steps: &s,
                    beliefs: &b,
                    accuracy: &m[0],
                    precision: &m[1],
                    recall: &m[2],
                    hamming: &m[3],
                })
                .unwrap();
        }
    }
    store.finish().unwrap();
}

/// Direct computation: per trial, interval means of the raw datasets.
/// `values[config id][metric][trial]` = K means, `None` if not done.
type PerTrial = Vec<Option<Vec<f64>>>;

fn direct(path: &Path) -> Vec<Vec<(String, PerTrial)>> {
    let f = ResultsFile::open(path).unwrap();
    let mut out = Vec::new();
    for id in 0..8 {
        let done = f.done(id).unwrap();
        let eps = f.dataset_u32(id, "episodes").unwrap().values;
        let mut metrics = Vec::new();
        for m in ["accuracy", "precision", "recall", "hamming"] {
            let d = f.dataset_f32(id, m).unwrap();
            assert_eq!(d.shape, [T, K]);
            let v = d.values;
            let rows = (0..T)
                .map(|t| (done[t] == 1).then(|| (0..K).map(|i| v[t * K + i] as f64).collect()))
                .collect();
            metrics.push((m.to_string(), rows));
        }
        let per_episode = |raw: Vec<f64>, cols: usize, col: usize| -> PerTrial {
            (0..T)
                .map(|t| {
                    (done[t] == 1).then(|| {
                        let n = eps[t] as usize;
                        (0..K)
                            .map(|i| {
                                let (a, b) = (i * n / K, (i + 1) * n / K);
                                (a..b).map(|e| raw[(t * E + e) * cols + col]).sum::<f64>()
                                    / (b - a) as f64
                            })
                            .collect()
                    })
                })
                .collect()
        };
        let r = f.dataset_f32(id, "return").unwrap().values;
        metrics.push((
            "return".into(),
            per_episode(r.iter().map(|&x| x as f64).collect(), 1, 0),
        ));
        let s = f.dataset_u32(id, "steps").unwrap().values;
        metrics.push((
            "steps".into(),
            per_episode(s.iter().map(|&x| x as f64).collect(), 1, 0),
        ));
        let b = f.dataset_f32(id, "belief").unwrap().values;
        for (k, c) in ["c_fast", "c_open"].iter().enumerate() {
            metrics.push((
                format!("belief_{c}"),
                per_episode(b.iter().map(|&x| x as f64).collect(), N, k),
            ));
        }
        out.push(metrics);
    }
    out
}

/// mean, ci_low, ci_high by hand (t from statrs).
fn t_ci(xs: &[f64]) -> (usize, f64, Option<(f64, f64)>) {
    let n = xs.len();
    let mean = xs.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (n, mean, None);
    }
    let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    let q = StudentsT::new(0.0, 1.0, (n - 1) as f64)
        .unwrap()
        .inverse_cdf(0.975);
    let h = q * sd / (n as f64).sqrt();
    (n, mean, Some((mean - h, mean + h)))
}

fn run_report(file: &Path, by: Option<&str>, out: &Path) -> Vec<Value> {
    ReportArgs {
        file: file.into(),
        format: ReportFormat::Json,
        by: by.map(str::to_owned),
        bootstrap: 200,
        seed: 7,
        metric: None,
        interval: None,
        details: false,
        out: Some(out.into()),
    }
    .run()
    .unwrap();
    serde_json::from_str::<Value>(&std::fs::read_to_string(out).unwrap())
        .unwrap()
        .as_array()
        .unwrap()
        .clone()
}

fn find<'a>(rows: &'a [Value], config: &str, metric: &str, interval: &Value) -> &'a Value {
    rows.iter()
        .find(|r| {
            r["statistic"] == "mean"
                && r["config"] == config
                && r["metric"] == metric
                && &r["interval"] == interval
        })
        .unwrap_or_else(|| panic!("no row {config} {metric} {interval}"))
}

/// The report's row equals the t interval by hand, clipped to [0, 1] for
/// a bounded metric (labels, beliefs), with `clipped` set where it was.
fn check(row: &Value, n: usize, mean: f64, ci: Option<(f64, f64)>) {
    assert_eq!(row["n"].as_u64().unwrap() as usize, n, "{row}");
    assert!(
        (row["mean"].as_f64().unwrap() - mean).abs() < 1e-9,
        "{row} vs {mean}"
    );
    let m = row["metric"].as_str().unwrap();
    let bounded = m != "return" && m != "steps";
    match ci {
        Some((lo, hi)) => {
            let (l, h) = if bounded {
                (lo.clamp(0.0, 1.0), hi.clamp(0.0, 1.0))
            } else {
                (lo, hi)
            };
            assert!((row["ci_low"].as_f64().unwrap() - l).abs() < 1e-9, "{row}");
            assert!((row["ci_high"].as_f64().unwrap() - h).abs() < 1e-9, "{row}");
            assert_eq!(row["clipped"], Value::from(l != lo || h != hi), "{row}");
        }
        None => assert!(row["ci_low"].is_null() && row["ci_high"].is_null(), "{row}"),
    }
}

fn intervals() -> Vec<(usize, Value)> {
    let mut v: Vec<(usize, Value)> = (0..K).map(|i| (i, Value::from(i))).collect();
    v.push((K - 1, Value::from("final")));
    v
}

fn fixture(name: &str, reverse: bool, offset: f32) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    write_fixture(&p, reverse, offset);
    (dir, p)
}

#[test]
fn per_config_json_equals_direct_computation() {
    let (dir, h5) = fixture("fx.h5", false, 0.0);
    let rows = run_report(&h5, None, &dir.path().join("r.json"));
    let data = direct(&h5);
    let mut checked = 0;
    for (id, metrics) in data.iter().enumerate() {
        for (m, per_trial) in metrics {
            for (i, iv) in intervals() {
                let xs: Vec<f64> = per_trial.iter().flatten().map(|r| r[i]).collect();
                let (n, mean, ci) = t_ci(&xs);
                let row = find(&rows, &format!("{id:04}"), m, &iv);
                check(row, n, mean, ci);
                assert_eq!(row["complete"], Value::from(id != 1));
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 8 * 8 * (K + 1));
    // The fixture's label metrics do reach past [0, 1]: clipping is exercised.
    assert!(rows.iter().any(|r| r["clipped"] == true));
    assert!(rows
        .iter()
        .filter(|r| r["statistic"] == "mean" && r["metric"] == "return")
        .all(|r| r["clipped"] == false));
    // The interrupted configuration reports n = 3 of 4.
    assert_eq!(find(&rows, "0001", "return", &Value::from("final"))["n"], 3);
    // IQM of the final return of config 0: scipy trim_mean(x, 0.25) by hand.
    let mut fin: Vec<f64> = data[0][4].1.iter().flatten().map(|r| r[K - 1]).collect();
    fin.sort_by(f64::total_cmp);
    let want = fin[1..3].iter().sum::<f64>() / 2.0;
    let iqm = rows
        .iter()
        .find(|r| r["statistic"] == "iqm" && r["config"] == "0000" && r["metric"] == "return")
        .unwrap();
    assert!(
        (iqm["value"].as_f64().unwrap() - want).abs() < 1e-9,
        "{iqm}"
    );
    assert!(iqm["ci_low"].as_f64().unwrap() <= want && want <= iqm["ci_high"].as_f64().unwrap());
}

#[test]
fn grouped_json_equals_per_trial_then_across_trials() {
    let (dir, h5) = fixture("fx.h5", false, 0.0);
    let rows = run_report(
        &h5,
        Some("init_policy,exploration"),
        &dir.path().join("g.json"),
    );
    let data = direct(&h5);
    let cf = cfgs(false);
    for init in ["11", "random"] {
        for expl in ["rl", "rlc_policy"] {
            let members: Vec<usize> = cf
                .iter()
                .filter(|c| c.init == init && c.expl == expl)
                .map(|c| c.id)
                .collect();
            assert_eq!(members.len(), 2);
            let key = format!("init_policy={init},exploration={expl}");
            #[allow(clippy::needless_range_loop)]
            for mi in 0..8 {
                for (i, iv) in intervals() {
                    // Per trial: mean over the group's configurations (a
                    // trial counts only where all of them have it).
                    let xs: Vec<f64> = (0..T)
                        .filter_map(|t| {
                            let vals: Option<Vec<f64>> = members
                                .iter()
                                .map(|&c| data[c][mi].1[t].as_ref().map(|r| r[i]))
                                .collect();
                            vals.map(|v| v.iter().sum::<f64>() / v.len() as f64)
                        })
                        .collect();
                    let (n, mean, ci) = t_ci(&xs);
                    check(find(&rows, &key, &data[0][mi].0, &iv), n, mean, ci);
                }
            }
        }
    }
    // The group holding the interrupted configuration 0001 (11, rlc_policy).
    let g = find(
        &rows,
        "init_policy=11,exploration=rlc_policy",
        "return",
        &Value::from(0),
    );
    assert_eq!(
        (
            g["n"].as_u64(),
            g["complete"].as_bool(),
            g["configs"].as_u64()
        ),
        (Some(3), Some(false), Some(2))
    );
    // Probability of improvement of RLC-Policy over RL, per init policy
    // (pairs by true capabilities); no RLC in the grid, so no row for it.
    let poi: Vec<&Value> = rows.iter().filter(|r| r["statistic"] == "poi").collect();
    assert_eq!(poi.len(), 2 * 2);
    assert!(poi.iter().all(|r| r["versus"] == "rl" && r["n"] == 2));
    // POI by hand for init 11, accuracy: strata = caps 11 and 01.
    let fin = |c: usize, m: usize| -> Vec<f64> {
        data[c][m].1.iter().flatten().map(|r| r[K - 1]).collect()
    };
    let mut want = 0.0;
    for caps in [[1, 1], [0, 1]] {
        let x = cf
            .iter()
            .find(|c| c.init == "11" && c.caps == caps && c.expl == "rlc_policy")
            .unwrap()
            .id;
        let y = cf
            .iter()
            .find(|c| c.init == "11" && c.caps == caps && c.expl == "rl")
            .unwrap()
            .id;
        let (xs, ys) = (fin(x, 0), fin(y, 0));
        let s: f64 = xs
            .iter()
            .flat_map(|a| {
                ys.iter().map(move |b| {
                    if a > b {
                        1.0
                    } else if a == b {
                        0.5
                    } else {
                        0.0
                    }
                })
            })
            .sum();
        want += s / (xs.len() * ys.len()) as f64 / 2.0;
    }
    let row = poi
        .iter()
        .find(|r| r["config"] == "init_policy=11" && r["metric"] == "accuracy")
        .unwrap();
    assert!(
        (row["value"].as_f64().unwrap() - want).abs() < 1e-12,
        "{row} vs {want}"
    );
}

#[test]
fn reading_block_size_does_not_change_the_numbers() {
    let (_dir, h5) = fixture("fx.h5", false, 0.0);
    let a = load(&h5).unwrap();
    let b = load_with(&h5, 1).unwrap();
    for (ca, cb) in a.configs.iter().zip(&b.configs) {
        for (ma, mb) in ca.metrics.iter().zip(&cb.metrics) {
            assert_eq!(ma.name, mb.name);
            for (ra, rb) in ma.values.iter().zip(&mb.values) {
                for (x, y) in ra.iter().zip(rb) {
                    assert!(
                        x.to_bits() == y.to_bits() || (x - y).abs() < 1e-12,
                        "{x} {y}"
                    );
                }
            }
        }
    }
}

#[test]
fn markdown_and_csv_render_and_mark_incomplete() {
    let (dir, h5) = fixture("fx.h5", false, 0.0);
    let md = dir.path().join("r.md");
    let run_md_at = |details: bool, interval: Option<&str>| {
        ReportArgs {
            file: h5.clone(),
            format: ReportFormat::Md,
            by: None,
            bootstrap: 100,
            seed: 1,
            metric: None,
            interval: interval.map(str::to_owned),
            details,
            out: Some(md.clone()),
        }
        .run()
        .unwrap();
        std::fs::read_to_string(&md).unwrap()
    };
    let run_md = |details: bool| run_md_at(details, None);
    let short = run_md(false);
    assert!(
        short.contains("## Summary: final interval (x = 6 of 7)"),
        "{short}"
    );
    assert!(short.contains("| accuracy |") && short.contains("| belief_c_open |"));
    assert!(short.contains("Interrupted sweep") && short.contains("0001 (3/4)"));
    assert!(!short.contains("Interquartile mean"));
    // One line per unit in the summary: 8 configurations, short overall.
    assert_eq!(short.lines().filter(|l| l.starts_with("| 000")).count(), 8);
    let text = run_md(true);
    assert!(text.contains("### accuracy") && text.contains("### belief_c_open"));
    assert!(text.contains("Interquartile mean") && text.contains("Probability of improvement"));
    assert!(text.lines().count() > short.lines().count());
    // `--interval` without the final one: the summary shows the latest
    // interval kept, the learning curves exactly the ones kept (before,
    // both tables were empty: they showed only units with a final row).
    let at = run_md_at(true, Some("0,3"));
    assert!(at.contains("## Summary: interval x = 3 of 7"), "{at}");
    assert!(at.contains("| unit | n | x=0 | x=3 |\n"), "{at}");
    assert!(!at.contains("final (x="), "{at}");
    // Unit rows of the summary and the learning curves (the rliable
    // tables after them have rows of units too).
    let unit_rows = |t: &str| {
        t.lines()
            .take_while(|l| !l.starts_with("## Interquartile"))
            .filter(|l| l.starts_with("| 000"))
            .count()
    };
    // 8 configurations, in the summary and in each metric's table.
    let metrics = at.matches("\n### ").count();
    assert!(metrics >= 5, "{at}");
    assert_eq!(unit_rows(&at), 8 * (1 + metrics), "{at}");
    // With it: the summary is the final interval, the curves x = 2 and it.
    let fin = run_md_at(true, Some("2,final"));
    assert!(
        fin.contains("## Summary: final interval (x = 6 of 7)"),
        "{fin}"
    );
    assert!(fin.contains("| unit | n | x=2 | final (x=6) |\n"), "{fin}");
    assert_eq!(unit_rows(&fin), 8 * (1 + metrics), "{fin}");
    let csv = dir.path().join("r.csv");
    ReportArgs {
        file: h5,
        format: ReportFormat::Csv,
        by: Some("exploration".into()),
        bootstrap: 0,
        seed: 1,
        metric: Some("accuracy,return".into()),
        interval: Some("0,final".into()),
        details: false,
        out: Some(csv.clone()),
    }
    .run()
    .unwrap();
    let mut r = csv::Reader::from_path(&csv).unwrap();
    let head: Vec<String> = r.headers().unwrap().iter().map(str::to_owned).collect();
    // The configuration, its factors in report order, then the statistic.
    let want = ["config"].into_iter().chain(FACTORS).chain([
        "metric", "interval", "final", "n", "trials", "mean", "ci_low", "ci_high", "clipped",
    ]);
    assert_eq!(head, want.collect::<Vec<_>>());
    let recs: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    // 2 groups × 2 metrics × intervals {0, K − 1}.
    assert_eq!(recs.len(), 2 * 2 * 2);
    for x in &recs {
        assert!(["rl", "rlc_policy"].contains(&&x[6]), "{x:?}");
        assert!(x[1].is_empty(), "a factor averaged over is empty: {x:?}");
        let i: usize = x[8].parse().unwrap();
        assert_eq!(&x[9], if i == K - 1 { "true" } else { "false" });
    }
}

#[test]
fn compare_matches_configs_by_attributes_and_gives_welch_differences() {
    let (dir, a) = fixture("a.h5", false, 0.0);
    let b = dir.path().join("b.h5");
    write_fixture(&b, true, 1.5);
    let out = dir.path().join("c.json");
    CompareArgs {
        a: a.clone(),
        b: b.clone(),
        format: Format::Json,
        out: Some(out.clone()),
    }
    .run()
    .unwrap();
    let rows: Vec<Value> = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(rows.len(), 8 * 8 * (K + 1));
    let data = direct(&a);
    for r in &rows {
        let (ia, ib) = (r["id_a"].as_str().unwrap(), r["id_b"].as_str().unwrap());
        assert_eq!(
            ia.parse::<usize>().unwrap(),
            7 - ib.parse::<usize>().unwrap(),
            "matched by attributes, not ids"
        );
        let diff = r["diff"].as_f64().unwrap();
        let want = if r["metric"] == "return" { 1.5 } else { 0.0 };
        assert!((diff - want).abs() < 1e-5, "{r}");
    }
    // The CI by hand: equal samples shifted, so ν = 2n − 2 and se = s·√(2/n).
    let r = rows
        .iter()
        .find(|r| r["id_a"] == "0000" && r["metric"] == "return" && r["interval"] == "final")
        .unwrap();
    let xs: Vec<f64> = data[0][4].1.iter().flatten().map(|v| v[K - 1]).collect();
    let (n, mean, _) = t_ci(&xs);
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let q = StudentsT::new(0.0, 1.0, (2 * n - 2) as f64)
        .unwrap()
        .inverse_cdf(0.975);
    let half = q * (2.0 * var / n as f64).sqrt();
    assert!(
        (r["ci_high"].as_f64().unwrap() - (1.5 + half)).abs() < 1e-4,
        "{r}"
    );
    assert!(
        (r["dof"].as_f64().unwrap() - (2 * n - 2) as f64).abs() < 1e-6,
        "{r}"
    );
    // Markdown has the final interval only.
    let md = dir.path().join("c.md");
    CompareArgs {
        a,
        b,
        format: Format::Md,
        out: Some(md.clone()),
    }
    .run()
    .unwrap();
    let text = std::fs::read_to_string(md).unwrap();
    assert_eq!(
        text.lines()
            .filter(|l| l.starts_with("| navigation/q"))
            .count(),
        8 * 8
    );
}

fn one_line_err(r: Result<(), ReportError>) -> String {
    let e = r.unwrap_err().to_string();
    assert!(!e.contains('\n') && !e.is_empty(), "{e:?}");
    e
}

fn report(file: &Path, by: Option<&str>, out: Option<PathBuf>) -> Result<(), ReportError> {
    ReportArgs {
        file: file.into(),
        format: ReportFormat::Md,
        by: by.map(str::to_owned),
        bootstrap: 10,
        seed: 0,
        metric: None,
        interval: None,
        details: false,
        out,
    }
    .run()
}

#[test]
fn bad_input_is_one_clear_line() {
    let (dir, h5) = fixture("fx.h5", false, 0.0);
    let text = dir.path().join("notes.h5");
    std::fs::write(&text, "hello").unwrap();
    assert!(one_line_err(report(&text, None, None)).contains("not an HDF5 file"));
    // Each failure is its own kind: the binary tells bad options (exit 2)
    // from unreadable files (exit 1) by it.
    assert!(matches!(
        report(&text, None, None),
        Err(ReportError::NotHdf5 { .. })
    ));
    assert!(matches!(
        report(&dir.path().join("missing.h5"), None, None),
        Err(ReportError::NoSuchFile { .. })
    ));
    assert!(matches!(
        report(&h5, Some("colour"), None),
        Err(ReportError::Invalid(_))
    ));
    assert!(
        one_line_err(report(&dir.path().join("missing.h5"), None, None)).contains("no such file")
    );
    let foreign = dir.path().join("foreign.h5");
    hdf5::File::create(&foreign)
        .unwrap()
        .create_group("data")
        .unwrap();
    assert!(one_line_err(report(&foreign, None, None)).contains("not a capfarm results file"));
    let e = one_line_err(report(&h5, Some("estimator,colour"), None));
    assert!(
        e.contains("colour")
            && e.contains("init_policy, true_capabilities, estimator, exploration"),
        "{e}"
    );
    let out = dir.path().join("no/such/dir/r.md");
    assert!(one_line_err(report(&h5, None, Some(out))).starts_with("cannot write"));
    // An empty sweep: no configuration, or no trial done.
    let empty = dir.path().join("empty.h5");
    ResultsStore::open(&empty, &header(Vec::new(), 1), false)
        .unwrap()
        .finish()
        .unwrap();
    assert!(one_line_err(report(&empty, None, None)).contains("empty sweep"));
    let none_done = dir.path().join("none.h5");
    let c = &cfgs(false)[0];
    ResultsStore::open(&none_done, &header(vec![meta(c)], N), false)
        .unwrap()
        .finish()
        .unwrap();
    assert!(one_line_err(report(&none_done, None, None)).contains("empty sweep"));
    // compare with no shared configuration (other estimators only).
    let other = dir.path().join("other.h5");
    let mut spec = SynthSpec::navigation(2, 20);
    spec.estimators = vec!["action".into()];
    spec.intervals = K;
    synth::write(&other, &spec).unwrap();
    let e = one_line_err(
        CompareArgs {
            a: h5.clone(),
            b: other.clone(),
            format: Format::Md,
            out: None,
        }
        .run(),
    );
    assert!(e.contains("share no configuration"), "{e}");
    // compare refuses files whose intervals differ.
    spec.estimators = vec!["policy".into()];
    spec.intervals = 20;
    synth::write(&other, &spec).unwrap();
    let e = one_line_err(
        CompareArgs {
            a: h5.clone(),
            b: other,
            format: Format::Md,
            out: None,
        }
        .run(),
    );
    assert!(
        e.contains("7 learning intervals") && e.contains("has 20"),
        "{e}"
    );
    // An HTML page that cannot be written: one line, nothing left.
    let blocker = dir.path().join("a-file");
    std::fs::write(&blocker, "x").unwrap();
    let e = one_line_err(
        ReportArgs {
            file: h5.clone(),
            format: ReportFormat::Html,
            by: None,
            bootstrap: 0,
            seed: 0,
            metric: None,
            interval: None,
            details: false,
            out: Some(blocker.join("report")),
        }
        .run(),
    );
    assert!(
        e.starts_with("cannot create") && e.contains("a-file"),
        "{e}"
    );
    assert_eq!(std::fs::read_to_string(&blocker).unwrap(), "x");
}

#[test]
fn rliable_rows_are_never_over_part_of_a_group() {
    // An interrupted sweep whose first configuration has no trial done: the
    // IQM of its group (`exploration=rl`, by exploration) would drop that
    // configuration's stratum, so it is undefined, like the group's mean;
    // a group without it keeps its value.
    let dir = tempfile::tempdir().unwrap();
    let h5 = dir.path().join("partial.h5");
    let mut spec = SynthSpec::navigation(5, 20);
    spec.undone_in_first = 5;
    synth::write(&h5, &spec).unwrap();
    let rows = run_report(&h5, Some("exploration"), &dir.path().join("r.json"));
    let iqm = |group: &str| {
        rows.iter()
            .find(|r| r["statistic"] == "iqm" && r["config"] == group && r["metric"] == "return")
            .unwrap_or_else(|| panic!("no IQM row of {group}"))
            .clone()
    };
    let rl = iqm("exploration=rl");
    assert!(rl["value"].is_null() && rl["ci_low"].is_null(), "{rl}");
    let rlc = iqm("exploration=rlc");
    assert!(rlc["value"].as_f64().is_some(), "{rlc}");
}

/// `--by` keeps the file's swept extra axes that it does not name apart
/// (one group per value, the axis in the key and the CSV/JSON column), as
/// `capfarm plot` draws one figure per value: the grouped row and the
/// figure's curve of the same unit are the same numbers, computed here
/// from the `return` dataset. Before, `--by estimator,init_policy,
/// exploration` pooled κ = 0.3 and κ = 0.7 (8 configurations a row, the
/// mean of the two variants' returns, 10 apart) while the figures split
/// them (docs/reports.md, "Units").
#[test]
fn grouped_report_keeps_a_swept_axis_apart_as_the_figures_do() {
    let dir = tempfile::tempdir().unwrap();
    let h5 = dir.path().join("axis.h5");
    let mut spec = SynthSpec::navigation(3, 40);
    spec.init_policies.truncate(1);
    spec.estimators.truncate(1);
    spec.axes = vec![("deploy.kappa".into(), vec!["0.3".into(), "0.7".into()])];
    synth::write(&h5, &spec).unwrap();
    let rows = run_report(
        &h5,
        Some("estimator,init_policy,exploration"),
        &dir.path().join("r.json"),
    );
    let sweep = load(&h5).unwrap();
    let file = ResultsFile::open(&h5).unwrap();
    let figures = capfarm_results::plot::figures(&sweep, false).unwrap();
    let (e, k) = (40, 20);
    let last = (k - 1) * e / k..e;
    let mut means = Vec::new();
    for kappa in ["0.3", "0.7"] {
        for expl in ["rl", "rlc", "rlc_policy"] {
            let key =
                format!("estimator=action,init_policy=11,exploration={expl},deploy.kappa={kappa}");
            let row = find(&rows, &key, "return", &Value::from("final"));
            assert_eq!(row["configs"], 4, "{row}");
            // Per trial, the mean over the four true combinations of the
            // final interval's mean return; then the t interval.
            let members: Vec<&ConfigMeta> = sweep
                .configs
                .iter()
                .map(|c| &c.meta)
                .filter(|m| {
                    m.exploration == expl && m.params == [("deploy.kappa".into(), kappa.into())]
                })
                .collect();
            assert_eq!(members.len(), 4);
            let per_trial: Vec<f64> = (0..3)
                .map(|t| {
                    members
                        .iter()
                        .map(|m| {
                            let r = file.series_block(m.id, "return", t..t + 1, 0..e).unwrap();
                            r[last.clone()].iter().map(|&x| x as f64).sum::<f64>()
                                / last.len() as f64
                        })
                        .sum::<f64>()
                        / 4.0
                })
                .collect();
            let (n, mean, ci) = t_ci(&per_trial);
            check(row, n, mean, ci);
            means.push(mean);
            // The figure of this κ draws the same unit: the same numbers.
            let fig = figures
                .iter()
                .find(|f| f.name == format!("return_steps_action_deploy.kappa={kappa}"))
                .unwrap();
            let label = capfarm_results::report::factor::pretty("exploration", expl);
            let s = fig.panels[0]
                .series
                .iter()
                .find(|s| s.label == label)
                .unwrap();
            let p = s.points[k - 1];
            assert!(
                (p.mean.unwrap() - mean).abs() < 1e-9,
                "{key}: {p:?} vs {mean}"
            );
            let (lo, hi) = ci.unwrap();
            assert!(
                (p.ci_low.unwrap() - lo).abs() < 1e-9 && (p.ci_high.unwrap() - hi).abs() < 1e-9
            );
        }
    }
    // κ = 0.7's returns are about 10 above κ = 0.3's (the synthetic
    // variant offset, the noise aside): pooled, every row would be the
    // mean of the two.
    for j in 0..3 {
        let d = means[3 + j] - means[j];
        assert!(d > 5.0 && d < 15.0, "{means:?}");
    }
    // No row over both values.
    assert!(rows
        .iter()
        .filter(|r| r["statistic"] == "mean")
        .all(|r| r["config"].as_str().unwrap().contains(",deploy.kappa=")));
    // The Markdown says what it kept apart; naming the axis needs no note.
    let md = dir.path().join("r.md");
    report(&h5, Some("exploration"), Some(md.clone())).unwrap();
    let text = std::fs::read_to_string(&md).unwrap();
    assert!(
        text.contains("Not averaged over: the swept axis deploy.kappa not named in --by"),
        "{text}"
    );
    assert!(text.contains("exploration=rl,deploy.kappa=0.3"), "{text}");
    report(&h5, Some("deploy.kappa"), Some(md.clone())).unwrap();
    let text = std::fs::read_to_string(&md).unwrap();
    assert!(!text.contains("Not averaged over"), "{text}");
}
