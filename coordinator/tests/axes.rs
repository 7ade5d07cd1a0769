//! Extra axes (docs/grids.md): a grid with a `deploy.kappa` axis swept by
//! real workers into a real HDF5 file, reported `--by deploy.kappa`,
//! plotted, and bit-for-bit equal to the grid without the axis where the
//! values agree; `capfarm config` output read back as the same grid;
//! `capfarm sweep --dry-run` writing nothing; the thesis grids' ids as
//! listed before extra axes existed.

mod common;

use capfarm_results::ResultsFile;
use common::*;
use std::path::Path;

/// Navigation with 8 configurations (init `random`, the four true
/// combinations, EST-Policy, RL and RLC-Policy) on short schedules.
const NAV_SMALL: &[&str] = &[
    "--set",
    "trials=3",
    "--set",
    "deploy.episodes=300",
    "--set",
    "pretrain.episodes=20000",
    "--set",
    "sampling.episodes=2000",
    "--set",
    "expect_configs=8",
    "--set",
    "grid.init_policies=[\"random\"]",
    "--set",
    "grid.estimators=[\"policy\"]",
    "--set",
    "grid.explorations=[\"rl\", \"rlc_policy\"]",
];

const KAPPA: &[&str] = &["--sweep", "deploy.kappa=0.3,0.5,0.7"];

fn ok(o: &std::process::Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Every file under `dir` with its length and modification time.
fn listing(dir: &Path) -> Vec<(String, u64, std::time::SystemTime)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let m = e.metadata().unwrap();
            if m.is_dir() {
                stack.push(e.path());
            }
            out.push((
                e.path().display().to_string(),
                m.len(),
                m.modified().unwrap(),
            ));
        }
    }
    out.sort();
    out
}

#[test]
fn axis_grid_runs_end_to_end() {
    let dir = scratch("axes-e2e");
    let (out, store) = (dir.join("kappa.h5"), dir.join("policies.zarr"));
    let sweep = |extra: &[&str], out: &Path| {
        let mut c = capfarm();
        c.args(["sweep", "configs/navigation_q.toml", "--workers", "2"])
            .args(NAV_SMALL)
            .args(extra)
            .arg("--out")
            .arg(out)
            .arg("--store")
            .arg(&store);
        c
    };
    // `expect_configs` (8) is multiplied by the axis's 3 values.
    let kappa_args = KAPPA;

    // The dry run before anything exists: the plan, and no file at all.
    let text = ok(&run(sweep(kappa_args, &out).arg("--dry-run")));
    assert!(
        text.contains("units: 24 configurations × 3 trials = 72"),
        "{text}"
    );
    assert!(
        text.contains("extra axis deploy.kappa: 0.3, 0.5, 0.7"),
        "{text}"
    );
    assert!(
        text.contains("results file") && text.contains(": new"),
        "{text}"
    );
    assert!(text.contains("pre-training to compute"), "{text}");
    assert!(text.contains("estimated time: "), "{text}");
    // deploy.kappa differs between configurations: a column.
    assert!(
        text.lines()
            .any(|l| l.contains("deploy.kappa") && l.contains("seed")),
        "{text}"
    );
    assert_eq!(
        listing(&dir),
        Vec::new(),
        "a dry run writes nothing: {text}"
    );

    // The sweep: one table block for every κ (the stages are shared).
    let o = run(&mut sweep(kappa_args, &out));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    let stage_lines: Vec<&str> = err.lines().filter(|l| l.starts_with("stages")).collect();
    assert_eq!(
        stage_lines.len(),
        1,
        "one pool for a deploy-only axis: {err}"
    );
    assert!(stage_lines[0].contains("pre-training computed"), "{err}");

    let f = ResultsFile::open(&out).unwrap();
    assert_eq!(f.header().configs.len(), 24);
    for (id, kappa) in [(0, "0.3"), (8, "0.5"), (23, "0.7")] {
        assert_eq!(
            f.header().configs[id].params,
            vec![("deploy.kappa".to_string(), kappa.to_string())],
            "config {id}"
        );
    }
    drop(f);

    // The dry run after the sweep: stages cached, every unit done, and
    // the files untouched.
    let before = listing(&dir);
    let text = ok(&run(sweep(kappa_args, &out).arg("--dry-run")));
    assert!(text.contains("72 of 72 units done"), "{text}");
    assert!(text.contains("to run: 0 units"), "{text}");
    assert!(text.contains("pre-training cached"), "{text}");
    assert!(text.contains("sampling cached"), "{text}");
    assert_eq!(listing(&dir), before, "a dry run writes nothing");

    // report --by deploy.kappa: one row per value, each of 8 configurations.
    let o =
        run(capfarm()
            .arg("report")
            .arg(&out)
            .args(["--by", "deploy.kappa", "--format", "json"]));
    let rows: Vec<serde_json::Value> = serde_json::from_str(&ok(&o)).unwrap();
    for kappa in ["0.3", "0.5", "0.7"] {
        let key = format!("deploy.kappa={kappa}");
        let r = rows
            .iter()
            .find(|r| {
                r["statistic"] == "mean"
                    && r["config"] == key.as_str()
                    && r["metric"] == "accuracy"
                    && r["interval"] == "final"
            })
            .unwrap_or_else(|| panic!("no row for {key}"));
        assert_eq!(r["configs"], 8, "{r}");
        assert_eq!(r["trials"], 3, "{r}");
    }
    assert!(!rows.iter().any(|r| r["config"]
        .as_str()
        .is_some_and(|c| !c.starts_with("deploy.kappa="))));
    // The CSV has a deploy.kappa column, its values in the rows.
    let csv = ok(&run(capfarm()
        .arg("report")
        .arg(&out)
        .args(["--format", "csv"])));
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = head
        .iter()
        .position(|h| *h == "deploy.kappa")
        .unwrap_or_else(|| panic!("no deploy.kappa column: {head:?}"));
    let mut values: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap())
        .collect();
    values.sort();
    values.dedup();
    assert_eq!(values, ["0.3", "0.5", "0.7"]);
    // An unknown factor names the file's factors, the axis among them.
    let o = run(capfarm().arg("report").arg(&out).args(["--by", "kappa"]));
    assert_one_line_error(&o, "deploy.kappa");

    // The figures: each family once per κ, the value in name and title.
    let figs = dir.join("figures");
    let o = run(capfarm()
        .arg("plot")
        .arg(&out)
        .arg("--out")
        .arg(&figs)
        .args(["--format", "svg"]));
    ok(&o);
    for kappa in ["0.3", "0.5", "0.7"] {
        let name = format!("return_steps_policy_deploy.kappa={kappa}.svg");
        let svg =
            std::fs::read_to_string(figs.join(&name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(svg.contains(&format!("deploy.kappa={kappa}")), "{name}");
    }
    assert!(!figs.join("return_steps_policy.svg").exists());

    // Determinism: the grid without the axis (the file's κ = 0.5) gives
    // the same bits as the axis grid's κ = 0.5 configurations (ids 8..16).
    let plain = dir.join("plain.h5");
    let o = run(&mut sweep(&["--set", "deploy.kappa=0.5"], &plain));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("pre-training cached"),
        "the plain grid reuses the axis grid's stages"
    );
    let (a, b) = (
        ResultsFile::open(&out).unwrap(),
        ResultsFile::open(&plain).unwrap(),
    );
    assert_eq!(b.header().configs.len(), 8);
    let mut differs = false;
    for i in 0..8 {
        for ds in ["return", "belief", "accuracy", "hamming"] {
            let x = a.dataset_f32(8 + i, ds).unwrap().values;
            let y = b.dataset_f32(i, ds).unwrap().values;
            let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&x), bits(&y), "config {i} `{ds}`");
            let z = a.dataset_f32(i, ds).unwrap().values;
            differs |= bits(&z) != bits(&x);
        }
    }
    assert!(
        differs,
        "κ = 0.3 and κ = 0.5 gave the same numbers: the axis did nothing"
    );
    // `compare` matches the plain file (κ fixed at 0.5) with the axis
    // file's κ = 0.5 configurations: every difference is 0 (before, it
    // found no shared configuration).
    let o = run(capfarm()
        .arg("compare")
        .arg(&plain)
        .arg(&out)
        .args(["--format", "json"]));
    let rows: Vec<serde_json::Value> = serde_json::from_str(&ok(&o)).unwrap();
    assert!(!rows.is_empty());
    let mut matched = std::collections::BTreeSet::new();
    for r in &rows {
        let id: usize = r["id_b"].as_str().unwrap().parse().unwrap();
        assert!((8..16).contains(&id), "matched κ ≠ 0.5: {r}");
        matched.insert(id);
        assert!(
            r["diff"].is_null() || r["diff"].as_f64() == Some(0.0),
            "{r}"
        );
    }
    assert_eq!(matched.len(), 8, "{matched:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn config_output_is_the_same_grid() {
    let dir = scratch("axes-config");
    // The map is read relative to the grid file.
    std::fs::create_dir_all(dir.join("maps")).unwrap();
    for e in std::fs::read_dir(repo().join("configs/maps"))
        .unwrap()
        .flatten()
    {
        std::fs::copy(e.path(), dir.join("maps").join(e.file_name())).unwrap();
    }
    let hash = |text: &str| {
        let first = text.lines().next().unwrap();
        first
            .split("grid hash ")
            .nth(1)
            .unwrap_or_else(|| panic!("no hash in `{first}`"))
            .trim()
            .to_string()
    };
    for (grid, extra) in [
        ("configs/navigation_q.toml", &["--set", "trials=3"][..]),
        ("configs/navigation_q.toml", KAPPA),
        (
            "configs/manipulation_q.toml",
            &[
                "--sweep",
                "pretrain.episodes=1000,2000",
                "--sweep",
                "deploy.belief=stochastic",
            ][..],
        ),
    ] {
        let first = ok(&run(capfarm().args(["config", grid]).args(extra)));
        let saved = dir.join("resolved.toml");
        std::fs::write(&saved, &first).unwrap();
        let again = ok(&run(capfarm().arg("config").arg(&saved)));
        assert_eq!(hash(&again), hash(&first), "{grid} {extra:?}");
        let body = |t: &str| {
            t.lines()
                .filter(|l| !l.starts_with('#'))
                .collect::<Vec<_>>()
                .join("\n")
        };
        assert_eq!(body(&again), body(&first), "{grid} {extra:?}");
        assert!(
            !first.lines().any(|l| l.starts_with("include")),
            "includes are resolved"
        );
        let listed = |src: &[&str]| ok(&run(capfarm().arg("grid").args(src).arg("--json")));
        let mut orig: Vec<&str> = vec![grid];
        orig.extend(extra);
        assert_eq!(
            listed(&[saved.to_str().unwrap()]),
            listed(&orig),
            "the same configurations"
        );
    }
    // A grid without extra axes keeps the hash a sweep stores: the one of
    // `capfarm config` on the file itself.
    let a = ok(&run(capfarm().args(["config", "configs/navigation_q.toml"])));
    let b = ok(&run(capfarm()
        .args(["config", "configs/navigation_q.toml"])
        .args(KAPPA)));
    assert_ne!(hash(&a), hash(&b), "an axis changes the grid's identity");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn thesis_grids_keep_their_ids() {
    // `capfarm grid --json` of each thesis grid, one configuration a line,
    // as listed before extra axes existed.
    let fixture = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/thesis_grid_ids.txt"),
    )
    .unwrap();
    let mut grids: Vec<&str> = fixture
        .lines()
        .map(|l| l.split_whitespace().next().unwrap())
        .collect();
    grids.dedup();
    assert!(grids.len() >= 6, "{grids:?}");
    // Without the `dqn` feature the DQN grids do not load.
    grids.retain(|g| cfg!(feature = "dqn") || !g.contains("dqn"));
    let mut checked = 0;
    for grid in grids {
        let listed = ok(&run(capfarm().args(["grid", grid, "--json"])));
        let now: Vec<serde_json::Value> = serde_json::from_str(&listed).unwrap();
        let then: Vec<serde_json::Value> = fixture
            .lines()
            .filter_map(|l| l.split_once(' '))
            .filter(|(g, _)| *g == grid)
            .map(|(_, json)| serde_json::from_str(json).unwrap())
            .collect();
        assert_eq!(now.len(), then.len(), "{grid}: count");
        for (n, t) in now.iter().zip(&then) {
            assert_eq!(n, t, "{grid}");
        }
        checked += 1;
    }
    assert!(checked >= 5, "{checked} grids checked");
}

/// `capfarm grid`, `config` and `sweep --dry-run` of navigation_q with `args`.
fn refusals(args: &[&str]) -> Vec<std::process::Output> {
    ["grid", "config", "sweep"]
        .into_iter()
        .map(|cmd| {
            run(capfarm()
                .args([cmd, "configs/navigation_q.toml"])
                .args(args)
                .args(if cmd == "sweep" {
                    &["--dry-run"][..]
                } else {
                    &[]
                }))
        })
        .collect()
}

#[test]
fn bad_axes_are_one_line_errors() {
    for (args, needle) in [
        (
            &["--sweep", "deploy.kappa=0.3,1.5"][..],
            "deploy.kappa = 1.5",
        ),
        (
            &["--sweep", "deploy.episodes=100,200"][..],
            "cannot be an axis",
        ),
        (&["--sweep", "deploy.kapa=0.3"][..], "deploy.kappa"),
        (&["--sweep", "deploy.kappa=0.3,0.3"][..], "appears twice"),
        (
            &["--sweep", "deploy.batch_len=two"][..],
            "expected values of type integer",
        ),
        (&["--sweep", "deploy.kappa"][..], "expected key=value"),
        (
            &[
                "--set",
                "expect_configs=100",
                "--sweep",
                "deploy.kappa=0.3,0.7",
            ][..],
            "expands to 216",
        ),
    ] {
        for o in refusals(args) {
            assert_one_line_error(&o, needle);
        }
    }
}

/// A pre-training axis needs its own tables: one pool per value, one
/// after the other, into one complete results file; a κ axis beside it
/// shares each pre-training's pool.
#[test]
fn a_pretrain_axis_runs_a_pool_per_value() {
    let dir = scratch("axes-pretrain");
    let out = dir.join("pre.h5");
    // NAV_SMALL less its `--set pretrain.episodes`: a swept key is not set.
    let small: Vec<&str> = NAV_SMALL
        .chunks(2)
        .filter(|kv| !kv[1].starts_with("pretrain.episodes="))
        .flatten()
        .copied()
        .collect();
    let o = run(capfarm()
        .args(["sweep", "configs/navigation_q.toml", "--workers", "2"])
        .args(&small)
        .args(["--set", "grid.true_capabilities=[\"11\"]"])
        .args(["--set", "expect_configs=2"])
        .args(["--sweep", "pretrain.episodes=20000,24000"])
        .args(["--sweep", "deploy.kappa=0.3,0.7"])
        .arg("--out")
        .arg(&out)
        .arg("--store")
        .arg(dir.join("policies.zarr")));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    let stages: Vec<&str> = err.lines().filter(|l| l.starts_with("stages")).collect();
    assert_eq!(stages.len(), 2, "{err}");
    for (line, episodes) in stages.iter().zip(["20000", "24000"]) {
        assert!(
            line.contains(&format!(
                "for pretrain.episodes={episodes} (4 configurations)"
            )) && line.contains("pre-training computed"),
            "{line}"
        );
    }
    let f = ResultsFile::open(&out).unwrap();
    assert_eq!(f.header().configs.len(), 8);
    for c in 0..8 {
        assert_eq!(f.done(c).unwrap(), vec![1, 1, 1], "config {c}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A `task.map` axis: both maps are stored in the results file, so an
/// interrupted sweep resumes after its configs are gone, bit for bit.
#[test]
fn a_map_axis_resumes_without_its_configs() {
    let dir = scratch("axes-map");
    let configs = dir.join("configs");
    for sub in ["base", "maps"] {
        std::fs::create_dir_all(configs.join(sub)).unwrap();
    }
    let src = repo().join("configs");
    for f in [
        "navigation_q.toml",
        "base/navigation.toml",
        "maps/navigation.toml",
    ] {
        std::fs::copy(src.join(f), configs.join(f)).unwrap();
    }
    std::fs::copy(
        src.join("maps/navigation.toml"),
        configs.join("maps/other.toml"),
    )
    .unwrap();
    let grid = configs.join("navigation_q.toml");
    let mut sets: Vec<&str> = NAV_SMALL.to_vec();
    sets.extend(["--set", "deploy.episodes=3000"]);
    sets.extend(["--sweep", "task.map=maps/navigation.toml,maps/other.toml"]);
    let store = dir.join("policies.zarr");
    let reference = dir.join("ref.h5");
    ok(&run(&mut sweep_command(
        &grid, 2, &sets, &reference, &store,
    )));
    let out = dir.join("s.h5");
    let mut child = sweep_command(&grid, 2, &sets, &out, &store)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    wait_for_units(&mut child, &out);
    std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "the sweep was interrupted");
    std::fs::remove_dir_all(&configs).unwrap();
    resume_to(&out, &store, &bits(&reference));
}

/// Options that would drop one another are refused, naming the key: a
/// `--set` of a swept key, a key swept twice, an empty value of a sweep.
#[test]
fn conflicting_sets_and_sweeps_are_refused() {
    for (args, needle) in [
        (
            &[
                "--sweep",
                "deploy.kappa=0.3,0.5",
                "--set",
                "deploy.kappa=0.1",
            ][..],
            "--set deploy.kappa and --sweep deploy.kappa name the same key",
        ),
        (
            &[
                "--set",
                "deploy.kappa=0.1",
                "--sweep",
                "deploy.kappa=0.3,0.5",
            ][..],
            "--set deploy.kappa and --sweep deploy.kappa name the same key",
        ),
        (
            &[
                "--sweep",
                "deploy.kappa=0.3,0.5",
                "--sweep",
                "deploy.kappa=0.7",
            ][..],
            "--sweep deploy.kappa is given twice",
        ),
        (
            &["--sweep", "deploy.kappa=0.3,,0.5"][..],
            "--sweep deploy.kappa: value 2 of `0.3,,0.5` is empty",
        ),
        (
            &["--sweep", "deploy.kappa=0.3,0.5,"][..],
            "--sweep deploy.kappa: value 3 of `0.3,0.5,` is empty",
        ),
    ] {
        for o in refusals(args) {
            assert_one_line_error(&o, needle);
            assert_eq!(o.status.code(), Some(2));
        }
    }
    // A key the file itself sweeps.
    let dir = scratch("axes-set-of-file-axis");
    std::fs::create_dir_all(dir.join("maps")).unwrap();
    std::fs::copy(
        repo().join("configs/maps/navigation.toml"),
        dir.join("maps/navigation.toml"),
    )
    .unwrap();
    let grid = dir.join("g.toml");
    std::fs::write(
        &grid,
        format!(
            "include = \"{}\"\nexpect_configs = 216\n[grid]\n\"deploy.kappa\" = [0.3, 0.5]\n",
            repo().join("configs/navigation_q.toml").display()
        ),
    )
    .unwrap();
    ok(&run(capfarm().arg("grid").arg(&grid)));
    let o = run(capfarm()
        .arg("grid")
        .arg(&grid)
        .args(["--set", "deploy.kappa=0.1"]));
    assert_one_line_error(
        &o,
        "--set deploy.kappa: the grid file sweeps `deploy.kappa`",
    );
}

/// A value listed twice on a thesis axis is refused as on an extra axis,
/// before the configuration count is compared with `expect_configs`.
#[test]
fn thesis_axes_refuse_duplicate_values() {
    for (set, count, needle) in [
        (
            r#"grid.init_policies=["11","11"]"#,
            72,
            "--set grid.init_policies: the value \"11\" appears twice",
        ),
        (
            r#"grid.true_capabilities=["10","01","10"]"#,
            81,
            "--set grid.true_capabilities: the value \"10\" appears twice",
        ),
        (
            r#"grid.estimators=["action","action"]"#,
            72,
            "--set grid.estimators: the value \"action\" appears twice",
        ),
        (
            r#"grid.explorations=["rl","rlc","rl"]"#,
            108,
            "--set grid.explorations: the value \"rl\" appears twice",
        ),
    ] {
        let expect = format!("expect_configs={count}");
        for extra in [&[][..], &["--set", &expect][..]] {
            let o = run(capfarm()
                .args(["grid", "configs/navigation_q.toml", "--set", set])
                .args(extra));
            assert_one_line_error(&o, needle);
            assert_eq!(o.status.code(), Some(2));
        }
    }
}
