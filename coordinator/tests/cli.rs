//! The command line: listings, one trial, and bad input (one clear line,
//! exit ≠ 0, no panic).

mod common;

use common::*;

#[test]
fn grid_lists_108_configurations() {
    let o = run(capfarm().args(["grid", "configs/navigation_q.toml", "--count"]));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "108");
    // Thesis §5.2.5: EST-Policy only, 3 × 4 × 1 × 3.
    let o = run(capfarm().args(["grid", "configs/navigation_q_lowprior.toml", "--count"]));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "36");
    let o = run(capfarm().args(["grid", "configs/navigation_q.toml", "--json"]));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let all = v.as_array().unwrap();
    assert_eq!(all.len(), 108);
    assert_eq!(all[0]["init_policy"], "11");
    assert_eq!(all[0]["true_capabilities"]["c_fast"], 1);
    assert_eq!(all[0]["estimator"], "action");
    assert_eq!(all[107]["init_policy"], "random");
    assert_eq!(all[107]["true_capabilities"]["c_open"], 0);
    assert_eq!(all[107]["exploration"], "rlc_policy");
    let distinct: std::collections::HashSet<String> = all
        .iter()
        .map(|c| {
            format!(
                "{}{}{}{}",
                c["init_policy"], c["true_capabilities"], c["estimator"], c["exploration"]
            )
        })
        .collect();
    assert_eq!(distinct.len(), 108);
}

#[test]
fn a_key_the_file_leaves_at_its_default_can_be_set_and_swept() {
    // `navigation_q.toml` does not name `pretrain.actions` (default "all").
    let o = run(capfarm().args([
        "config",
        "configs/navigation_q.toml",
        "--set",
        "pretrain.actions=enabled",
    ]));
    let resolved: toml::Table = String::from_utf8_lossy(&o.stdout).parse().unwrap();
    assert_eq!(resolved["pretrain"]["actions"].as_str(), Some("enabled"));
    let o = run(capfarm().args([
        "grid",
        "configs/navigation_q.toml",
        "--sweep",
        "pretrain.iterate_average=0,0.5",
        "--count",
    ]));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "216");
    // Misspelt, or out of range: the table's own check, one line.
    for (args, needle) in [
        (
            ["--sweep", "pretrain.actons=all,enabled"],
            "--sweep pretrain.actons: unknown key; nearest valid keys: pretrain.actions",
        ),
        (
            ["--set", "pretrain.iterate_average=2"],
            "--set pretrain.iterate_average = 2: must be in [0, 1]",
        ),
    ] {
        let o = run(capfarm()
            .args(["grid", "configs/navigation_q.toml"])
            .args(args));
        assert_one_line_error(&o, needle);
    }
}

#[test]
fn scavenger_grids_list_6_6_and_144_configurations_and_a_trial_has_4_beliefs() {
    let o = run(capfarm().args(["grid", "configs/scavenger_q.toml", "--count"]));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "6");
    let o = run(capfarm().args(["grid", "configs/scavenger_q_wide.toml", "--count"]));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "144");
    let o = run(capfarm().args(["grid", "configs/scavenger_q.toml", "--json"]));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // scavenger_q_long: the same 6 configurations, 100 deployment episodes.
    let long = run(capfarm().args(["grid", "configs/scavenger_q_long.toml", "--json"]));
    let long: serde_json::Value = serde_json::from_slice(&long.stdout).unwrap();
    assert_eq!(long, v);
    let o = run(capfarm().args(["config", "configs/scavenger_q_long.toml"]));
    let config: toml::Table = String::from_utf8_lossy(&o.stdout).parse().unwrap();
    assert_eq!(config["deploy"]["episodes"].as_integer(), Some(100));
    // {c_color, c_sound}: bits in the order c_fast, c_color, c_sight, c_sound.
    let caps = &v[0]["true_capabilities"];
    assert_eq!(
        (caps["c_fast"].as_u64(), caps["c_color"].as_u64()),
        (Some(0), Some(1))
    );
    assert_eq!(
        (caps["c_sight"].as_u64(), caps["c_sound"].as_u64()),
        (Some(0), Some(1))
    );
    let o = run(capfarm().args([
        "trial",
        "configs/scavenger_q.toml",
        "--config",
        "1",
        "--trial",
        "0",
        "--json",
        "--set",
        "pretrain.episodes=3000",
    ]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["episodes"], 20);
    let beliefs = v["final_beliefs"].as_object().unwrap();
    assert_eq!(beliefs.len(), 4, "{beliefs:?}");
    assert!(beliefs
        .values()
        .all(|b| (0.0..=1.0).contains(&b.as_f64().unwrap())));
}

#[test]
fn trial_json_reports_beliefs_and_is_deterministic() {
    let args = [
        "trial",
        "configs/navigation_q.toml",
        "--config",
        "80",
        "--trial",
        "3",
        "--json",
        "--set",
        "pretrain.episodes=20000",
        "--set",
        "sampling.episodes=2000",
        "--set",
        "deploy.episodes=400",
    ];
    let a = run(capfarm().args(args));
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let b = run(capfarm().args(args));
    assert_eq!(a.stdout, b.stdout, "same unit, same numbers");
    let v: serde_json::Value = serde_json::from_slice(&a.stdout).unwrap();
    assert_eq!(v["episodes"], 400);
    assert_eq!(v["accuracy"].as_array().unwrap().len(), 20);
    assert!(v["final_beliefs"]["c_fast"].as_f64().unwrap() >= 0.0);
    assert!(v["mean_return_last_interval"].as_f64().is_some());
    let mut other = args;
    other[5] = "4";
    let c = run(capfarm().args(other));
    assert_ne!(a.stdout, c.stdout, "another trial, another seed");
}

#[test]
fn bad_input_gets_one_clear_line() {
    let dir = scratch("cli");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["grid".into(), "configs/nope.toml".into()],
            "cannot read grid file",
        ),
        (
            vec![
                "grid".into(),
                "configs/navigation_q.toml".into(),
                "--set".into(),
                "deploy.episode=5".into(),
            ],
            "--set deploy.episode: unknown key; nearest valid keys: deploy.episodes",
        ),
        (
            vec![
                "grid".into(),
                "configs/navigation_q.toml".into(),
                "--set".into(),
                "deplo.episodes=5".into(),
            ],
            "nearest valid keys: deploy.episodes",
        ),
        (
            vec![
                "grid".into(),
                "configs/navigation_q.toml".into(),
                "--set".into(),
                "pretrain.actions=some".into(),
            ],
            "--set pretrain.actions",
        ),
        (
            vec![
                "grid".into(),
                "configs/navigation_q.toml".into(),
                "--set".into(),
                "grid.estimators=[\"bayes\"]".into(),
            ],
            "valid: action, state_policy, policy",
        ),
        (
            vec![
                "grid".into(),
                "configs/navigation_q.toml".into(),
                "--set".into(),
                "grid.explorations=[\"greedy\"]".into(),
            ],
            "valid: rl, rlc, rlc_policy",
        ),
        (
            vec![
                "grid".into(),
                "configs/navigation_q.toml".into(),
                "--set".into(),
                "expect_configs=100".into(),
            ],
            "expands to 108",
        ),
        (
            vec![
                "grid".into(),
                "configs/navigation_q.toml".into(),
                "--set".into(),
                "task.name=cooking".into(),
            ],
            "valid: navigation",
        ),
        (
            vec![
                "trial".into(),
                "configs/navigation_q.toml".into(),
                "--config".into(),
                "108".into(),
            ],
            "0..=107",
        ),
        (
            vec![
                "sweep".into(),
                "configs/navigation_q.toml".into(),
                "--workers".into(),
                "0".into(),
            ],
            "--workers 0",
        ),
    ];
    for (args, needle) in cases {
        let o = run(capfarm().args(&args));
        assert_one_line_error(&o, needle);
    }
    // Malformed TOML names file, line and column.
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\ntrials = = 3\n").unwrap();
    let o = run(capfarm().arg("grid").arg(&bad));
    assert_one_line_error(&o, "bad.toml:2:");
    // A map with an unreachable goal.
    let map = std::fs::read_to_string(repo().join("configs/maps/navigation.toml")).unwrap();
    let broken: String = map
        .lines()
        .filter(|l| {
            !l.contains("[\"16\", \"17\"")
                && !l.contains("[\"D2\", \"21\"")
                && !l.contains("[\"D2\", \"20\"")
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::create_dir_all(dir.join("maps")).unwrap();
    std::fs::write(dir.join("maps/navigation.toml"), broken).unwrap();
    std::fs::write(
        dir.join("grid.toml"),
        format!(
            "include = \"{}\"\n",
            repo().join("configs/navigation_q.toml").display()
        ),
    )
    .unwrap();
    let o = run(capfarm().arg("grid").arg(dir.join("grid.toml")));
    assert_one_line_error(&o, "cannot be reached");
    // A results file that is not HDF5 is refused and left as it was.
    let not_h5 = dir.join("notes.h5");
    std::fs::write(&not_h5, "my notes").unwrap();
    let o = run(capfarm()
        .args(["sweep", "configs/navigation_q.toml", "--quiet", "--out"])
        .arg(&not_h5));
    assert!(!o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
    assert_eq!(std::fs::read_to_string(&not_h5).unwrap(), "my notes");
    // An unwritable --out.
    let o = run(capfarm().args([
        "sweep",
        "configs/navigation_q.toml",
        "--quiet",
        "--out",
        "/proc/capfarm/x.h5",
    ]));
    assert!(!o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
    // Reports of a file that is not capfarm's.
    let o = run(capfarm().arg("report").arg(&not_h5));
    assert_one_line_error(&o, "notes.h5");
}

/// Runs `capfarm ARGS`, which must fail as bad input (exit 2) in one line
/// naming `needle`.
fn bad_input(args: &[&str], needle: &str) {
    let o = run(capfarm().args(args));
    assert_one_line_error(&o, needle);
    assert_eq!(o.status.code(), Some(2), "{args:?}");
}

/// The grid name is the default results file `runs/<name>.h5`: a path, an
/// empty or a hidden name is refused at load, naming `name`, the value and
/// the valid characters.
#[test]
fn a_grid_name_is_one_plain_file_name() {
    for name in ["../../escape", "", ".hidden", "a/b", "x y", "ü"] {
        let set = format!("name={}", toml::Value::String(name.into()));
        for cmd in ["grid", "sweep"] {
            let mut args = vec![cmd, "configs/navigation_q.toml", "--set", &set];
            if cmd == "sweep" {
                args.push("--dry-run");
            }
            bad_input(
                &args,
                &format!("name = {}", toml::Value::String(name.into())),
            );
            bad_input(&args, "ASCII letters, digits, `_`, `-` and `.`");
        }
    }
    ok(capfarm().args([
        "grid",
        "configs/navigation_q.toml",
        "--set",
        "name=nav-2.b_c",
    ]));
}

/// A value of the wrong type names its full key path and the valid type,
/// a negative count the range of the key's own check (or, where every
/// count is valid, "non-negative"); a key of an included file is named as
/// its full path too.
#[test]
fn type_errors_name_the_full_key() {
    for (set, needle) in [
        (
            "deploy.episodes=-5",
            "--set deploy.episodes = -5: must be an integer in 1..=100000000",
        ),
        (
            "trials=-1",
            "--set trials = -1: must be an integer in 1..=1000000",
        ),
        (
            "deploy.intervals=-1",
            "--set deploy.intervals = -1: must be an integer in 1..=15000 (deploy.episodes)",
        ),
        (
            "sampling.episodes=-1",
            "--set sampling.episodes = -1: must be an integer in 0..=10000000000",
        ),
        ("seed=-1", "--set seed = -1: must be a non-negative integer"),
        (
            r#"deploy.thresholds=["a","b"]"#,
            "--set deploy.thresholds[0]: invalid type: string \"a\", expected a number",
        ),
        (
            "task.max_steps=-3",
            "--set task.max_steps = -3: must be an integer in 1..=1000000",
        ),
        // A key that takes one of a few names lists them (serde said
        // "invalid type: unit variant, expected string only").
        (
            "pretrain.actions=1",
            "--set pretrain.actions: expected `all` or `enabled`",
        ),
        (
            "deploy.kappa_decay={kind=3}",
            "deploy.kappa_decay.kind: expected one of `none`, `linear`, `exponential`",
        ),
    ] {
        bad_input(&["grid", "configs/navigation_q.toml", "--set", set], needle);
    }
    // In an included file (as base/navigation.toml is for navigation_q).
    let dir = scratch("cli-included-key");
    std::fs::write(
        dir.join("base.toml"),
        format!(
            "include = \"{}\"\n[task.rewards]\ngoal = \"fifty\"\n",
            repo().join("configs/navigation_q.toml").display()
        ),
    )
    .unwrap();
    std::fs::write(dir.join("u6.toml"), "include = \"base.toml\"\n").unwrap();
    let grid = dir.join("u6.toml");
    bad_input(
        &["grid", grid.to_str().unwrap()],
        &format!(
            "{}: task.rewards.goal: invalid type: string \"fifty\", expected a number (included by {})",
            dir.join("base.toml").display(),
            grid.display()
        ),
    );
    // A value the grid file itself holds is the grid file's
    // (task.max_steps is base/navigation.toml's otherwise); one that
    // --set gives is the option's.
    std::fs::write(
        &grid,
        format!(
            "include = \"{}\"\n[task]\nmax_steps = 0\n",
            repo().join("configs/navigation_q.toml").display()
        ),
    )
    .unwrap();
    let o = run(capfarm().arg("grid").arg(&grid));
    assert_one_line_error(&o, &format!("{}: task.max_steps = 0", grid.display()));
    std::fs::write(
        &grid,
        format!(
            "include = \"{}\"\n",
            repo().join("configs/navigation_q.toml").display()
        ),
    )
    .unwrap();
    bad_input(
        &["grid", grid.to_str().unwrap(), "--set", "task.max_steps=0"],
        "error: --set task.max_steps = 0: must be an integer in 1..=1000000",
    );
}

/// A value that `--set` or `--sweep` gives is named by the option, not by
/// the grid file, which holds another value; a value of the file that
/// conflicts with one an option gives is the file's.
#[test]
fn an_error_in_a_value_an_option_gives_names_the_option() {
    for (args, needle) in [
        (
            &["--set", "deploy.alpha=2"][..],
            "error: --set deploy.alpha = 2: must be in (0, 1]",
        ),
        (
            &["--sweep", "deploy.alpha=0.1,2"][..],
            "error: --sweep deploy.alpha = 2: must be in (0, 1]",
        ),
        (
            &["--set", "deploy.thresholds=[1.5,0.5]"][..],
            "error: --set deploy.thresholds[0] = 1.5: must be in [0, 1]",
        ),
        (
            &["--set", r#"pretrain.prior={"11"=-1,"10"=1,"01"=1,"00"=1}"#][..],
            "error: --set pretrain.prior: pretrain.prior.\"11\" = -1: a prior weight must be positive and finite",
        ),
        (
            &["--set", "pretrain.disabled_gap=nan"][..],
            "error: --set pretrain.disabled_gap = nan: must be in (0, 1000000]",
        ),
        (
            &["--set", "task.name=cooking"][..],
            "error: --set task.name = \"cooking\": unknown task (valid: navigation, manipulation, scavenger)",
        ),
        (
            &["--set", "algorithm=ppo"][..],
            "error: --set algorithm = \"ppo\": unknown algorithm (valid: q, dqn)",
        ),
        // A key of the file that takes one of a few names: its names.
        (
            &["--set", "deploy.belief=3"][..],
            "error: --set deploy.belief: expected `deterministic` or `stochastic`",
        ),
        (
            &["--set", "grid.true_capabilities=[]"][..],
            "error: --set grid.true_capabilities: the axis is empty",
        ),
        (
            &["--set", "deploy.episodes=10"][..],
            "error: configs/navigation_q.toml: deploy.intervals = 20: must be an integer in 1..=10 (deploy.episodes)",
        ),
    ] {
        let mut all = vec!["grid", "configs/navigation_q.toml"];
        all.extend_from_slice(args);
        bad_input(&all, needle);
    }
}

/// Every kind of `deploy.kappa_decay` refuses a key it does not have,
/// `none` included (serde lets a unit variant of a tagged enum take any).
#[test]
fn kappa_decay_none_refuses_unknown_keys() {
    for (grid, set, needle) in [
        (
            "configs/navigation_q.toml",
            r#"deploy.kappa_decay={kind="none",bogus=0.5}"#,
            "deploy.kappa_decay: unknown field `bogus`, this kind has no other key",
        ),
        (
            "configs/scavenger_q.toml",
            r#"deploy.kappa_decay={kind="none",rate=0.9}"#,
            "deploy.kappa_decay: unknown field `rate`",
        ),
        (
            "configs/navigation_q.toml",
            r#"deploy.kappa_decay={kind="linear",end=0.0,rate=0.9}"#,
            "unknown field `rate`",
        ),
    ] {
        for cmd in ["grid", "config"] {
            bad_input(&[cmd, grid, "--set", set], needle);
        }
    }
    ok(capfarm().args([
        "grid",
        "configs/navigation_q.toml",
        "--set",
        r#"deploy.kappa_decay={kind="none"}"#,
    ]));
}

/// `f32` parameters are echoed as written (not as their `f64` widening),
/// and a `--set` number as typed (`1e-400` reads as 0).
#[test]
fn values_are_echoed_as_written() {
    for (set, needle) in [
        (
            "pretrain.gamma=1.01",
            "pretrain.gamma = 1.01: must be in [0, 1]",
        ),
        (
            "deploy.gamma=-0.1",
            "deploy.gamma = -0.1: must be in [0, 1]",
        ),
        (
            "deploy.alpha=1e-400",
            "deploy.alpha = 1e-400: must be in (0, 1]",
        ),
        (
            "deploy.alpha=5e-324",
            "deploy.alpha = 5e-324: must be in (0, 1]",
        ),
        (
            "task.rewards.goal=1e7",
            "task.rewards.goal = 1e7: must be in",
        ),
    ] {
        bad_input(&["grid", "configs/navigation_q.toml", "--set", set], needle);
    }
    // A file's value, without --set.
    let dir = scratch("cli-f32-echo");
    std::fs::create_dir_all(dir.join("maps")).unwrap();
    std::fs::copy(
        repo().join("configs/maps/navigation.toml"),
        dir.join("maps/navigation.toml"),
    )
    .unwrap();
    std::fs::write(
        dir.join("g.toml"),
        format!(
            "include = \"{}\"\n[deploy]\ngamma = 1.01\n",
            repo().join("configs/navigation_q.toml").display()
        ),
    )
    .unwrap();
    let grid = dir.join("g.toml");
    bad_input(
        &["grid", grid.to_str().unwrap()],
        "deploy.gamma = 1.01: must be in [0, 1]",
    );
}

/// An empty grid file says what it lacks, with or without `--set`.
#[test]
fn an_empty_grid_file_is_missing_its_name() {
    let dir = scratch("cli-empty-grid");
    let grid = dir.join("empty.toml");
    std::fs::write(&grid, "").unwrap();
    let g = grid.to_str().unwrap();
    bad_input(&["grid", g], "missing `name`");
    bad_input(&["grid", g, "--set", "trials=2"], "missing `name`");
    bad_input(
        &["sweep", g, "--set", "trials=2", "--dry-run"],
        "missing `name`",
    );
}

/// A placement list of the wrong length is the one named (not the first
/// of the others), with the number of rooms.
#[test]
fn a_placement_list_of_the_wrong_length_is_named() {
    bad_input(
        &[
            "grid",
            "configs/scavenger_q.toml",
            "--set",
            "task.placement.red_ball=[1,1,1]",
        ],
        "task.placement.red_ball: 3 weights, but the rooms are 6 (as the other lists have): each list must have 6",
    );
}
