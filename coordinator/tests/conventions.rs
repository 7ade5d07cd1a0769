//! The command line's conventions, against the real binary: a closed pipe
//! ends every command quietly with status 0, the exit codes are the
//! documented ones, completions and the man page generate, and the pure
//! crates link no I/O.

mod common;

use common::{assert_one_line_error, capfarm, repo, run, scratch};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const NAV: &str = "configs/navigation_q.toml";
/// A sweep of about a second (108 units, short stages).
const TINY: &[&str] = &[
    "--set",
    "trials=1",
    "--set",
    "deploy.episodes=300",
    "--set",
    "pretrain.episodes=3000",
    "--set",
    "sampling.episodes=300",
];

/// One finished results file (and its directory), shared by the tests.
fn results() -> &'static (PathBuf, PathBuf) {
    static R: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    R.get_or_init(|| {
        let dir = scratch("conventions");
        let out = dir.join("tiny.h5");
        let o = run(capfarm()
            .args(["sweep", NAV, "--workers", "2", "--quiet"])
            .args(TINY)
            .arg("--out")
            .arg(&out)
            .arg("--store")
            .arg(dir.join("stages.zarr")));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (out, dir)
    })
}

/// Runs `capfarm args` with its standard output closed before it writes
/// anything (what `| head` does once it has its lines).
fn closed_pipe(args: &[&str], at: &Path) -> (Option<i32>, String) {
    let mut child = capfarm()
        .args(args)
        .current_dir(at)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into())
}

#[test]
fn every_command_ends_quietly_on_a_closed_pipe() {
    let (file, dir) = results();
    let f = file.to_str().unwrap();
    let d = dir.to_str().unwrap();
    let figures = dir.join("figures");
    let store = dir.join("stages.zarr");
    let repo = repo();
    let nav = repo.join(NAV);
    let nav = nav.to_str().unwrap();
    let commands: Vec<Vec<&str>> = vec![
        vec!["--help"],
        vec!["--version"],
        vec!["sweep", "--help"],
        vec!["grid", nav],
        vec!["grid", nav, "--json"],
        vec!["grid", nav, "--count"],
        vec!["config", nav],
        vec![
            "sweep",
            nav,
            "--dry-run",
            "--out",
            "dry.h5",
            "--store",
            store.to_str().unwrap(),
        ],
        vec![
            "trial",
            nav,
            "--config",
            "5",
            "--set",
            "deploy.episodes=200",
            "--store",
            store.to_str().unwrap(),
        ],
        vec!["report", f],
        vec!["report", f, "--format", "json"],
        vec!["report", f, "--format", "csv"],
        vec!["compare", f, f],
        vec!["info", f],
        vec!["ls", d],
        vec!["plot", f, "--out", figures.to_str().unwrap()],
        vec!["completions", "bash"],
        vec!["man"],
        vec![
            "bench",
            "navigation",
            "--grid",
            nav,
            "--episodes",
            "50",
            "--store",
            store.to_str().unwrap(),
            "--set",
            "pretrain.episodes=3000",
            "--set",
            "sampling.episodes=300",
        ],
    ];
    for args in commands {
        let (code, err) = closed_pipe(&args, dir);
        assert_eq!(
            code,
            Some(0),
            "`capfarm {}` on a closed pipe: status {code:?}, stderr: {err}",
            args.join(" ")
        );
        assert!(
            err.is_empty(),
            "`capfarm {}` on a closed pipe said: {err}",
            args.join(" ")
        );
    }
}

/// Progress and warnings go to standard error; a sweep whose standard
/// error is closed (a terminal that went away) still finishes, quietly,
/// with the same results.
#[test]
fn a_sweep_with_its_standard_error_closed_finishes_with_the_same_results() {
    let (want, dir) = results();
    let out = dir.join("closed-stderr.h5");
    let mut child = capfarm()
        .args(["sweep", NAV, "--workers", "1"])
        .args(TINY)
        .arg("--out")
        .arg(&out)
        .arg("--store")
        .arg(dir.join("stages.zarr"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stderr.take());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0), "sweep with a closed stderr");
    common::assert_same_bits(&out, &common::bits(want), "with stderr closed");
}

fn code(c: &mut Command) -> (Option<i32>, String) {
    let o = run(c);
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into())
}

#[test]
fn exit_codes_are_the_documented_ones() {
    let help = run(capfarm().arg("--help"));
    let help = String::from_utf8_lossy(&help.stdout);
    for line in ["Exit status", "  1 ", "  2 ", "  130 "] {
        assert!(help.contains(line), "`{line}` not in --help: {help}");
    }
    // 2: the command line, a grid file, a parameter, a refusal.
    let bad_input: Vec<Vec<&str>> = vec![
        vec!["sweep", NAV, "--no-such-flag"],
        vec!["grid", "configs/no-such-grid.toml"],
        vec!["grid", NAV, "--set", "deploy.kappa=7"],
        vec!["sweep", NAV, "--workers", "0"],
        vec!["sweep", NAV, "--dry-run", "--workers", "0"],
        vec!["report", "configs/navigation_q.toml"],
        vec!["resume", "runs/no-such-file.h5"],
        vec!["trial", NAV, "--config", "999"],
        vec!["trial", NAV, "--config", "0", "--trial", "99"],
        // Usage errors are one line too (clap's several are joined).
        vec!["sweep", NAV, "--workers", "-1"],
        vec!["sweep"],
        vec!["no-such-command"],
        vec!["report", NAV, "--format", "xml"],
        vec!["completions", "tcsh"],
        vec!["sweep", NAV, "--plan-cache", "redis://"],
        vec!["sweep", NAV, "--queue", "not-a-url"],
        vec!["worker", "--queue", "redis://:secret@"],
    ];
    for args in bad_input {
        let (c, err) = code(capfarm().args(&args));
        assert_eq!(c, Some(2), "`capfarm {}`: {err}", args.join(" "));
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(
            err.lines().count(),
            1,
            "`capfarm {}`: {err}",
            args.join(" ")
        );
        assert!(!err.contains("secret"), "a password in the message: {err}");
    }
    // A full disk behind standard output is named as such (exit 1).
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    for args in [vec!["grid", NAV], vec!["man"]] {
        let (c, err) = code(capfarm().args(&args).stdout(full.try_clone().unwrap()));
        assert_eq!(c, Some(1), "{err}");
        assert!(err.contains("cannot write to standard output"), "{err}");
    }
    // 2 too: an option that does not fit the results file.
    let (file, dir) = results();
    let f = file.to_str().unwrap();
    for args in [
        vec!["report", f, "--by", "no_such_factor"],
        vec!["report", f, "--metric", "no_such_metric"],
        vec!["report", f, "--interval", "999"],
    ] {
        let (c, err) = code(capfarm().args(&args));
        assert_eq!(c, Some(2), "`capfarm {}`: {err}", args.join(" "));
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    // 1: the input was fine, the run failed (here: the figures cannot be
    // written under a regular file).
    let blocker = dir.join("not-a-directory");
    std::fs::write(&blocker, b"x").unwrap();
    let (c, err) = code(
        capfarm()
            .arg("plot")
            .arg(file)
            .arg("--out")
            .arg(blocker.join("figures")),
    );
    assert_eq!(c, Some(1), "{err}");
    // 130: interrupted; what is finished is kept.
    let out = dir.join("interrupted.h5");
    let child = capfarm()
        .args(["sweep", NAV, "--workers", "2", "--quiet"])
        .args([
            "--set",
            "trials=4",
            "--set",
            "deploy.episodes=40000",
            "--set",
            "pretrain.episodes=3000",
            "--set",
            "sampling.episodes=300",
        ])
        .arg("--out")
        .arg(&out)
        .arg("--store")
        .arg(dir.join("stages.zarr"))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let journal = dir.join("interrupted.h5.journal");
    let t = Instant::now();
    while !std::fs::metadata(&journal).is_ok_and(|m| m.len() > 24) {
        assert!(t.elapsed() < Duration::from_secs(120), "no unit written");
        std::thread::sleep(Duration::from_millis(10));
    }
    Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(err.contains("capfarm resume"), "{err}");
}

#[test]
fn completions_and_the_man_page_generate() {
    for shell in ["bash", "zsh", "fish", "elvish", "powershell"] {
        let o = run(capfarm().args(["completions", shell]));
        assert!(o.status.success(), "{shell}");
        let text = String::from_utf8_lossy(&o.stdout);
        for word in ["capfarm", "sweep", "resume", "report", "workers"] {
            assert!(text.contains(word), "{shell} completions lack `{word}`");
        }
    }
    // The bash script is valid bash.
    let dir = scratch("completions");
    let script = dir.join("capfarm.bash");
    std::fs::write(&script, run(capfarm().args(["completions", "bash"])).stdout).unwrap();
    let syntax = Command::new("bash")
        .arg("-n")
        .arg(&script)
        .output()
        .unwrap();
    assert!(
        syntax.status.success(),
        "{}",
        String::from_utf8_lossy(&syntax.stderr)
    );
    let man = run(capfarm().arg("man"));
    let man = String::from_utf8_lossy(&man.stdout);
    assert!(
        man.starts_with(".ie") || man.contains(".TH capfarm"),
        "{man}"
    );
    for section in [".SH NAME", ".SH SYNOPSIS", "sweep", "EXIT STATUS"] {
        assert!(man.contains(section), "man page lacks `{section}`");
    }
    assert!(man.is_ascii(), "roff is ASCII");
    // The commands' pages the main page lists (capfarm-sweep(1), …).
    let sweep = run(capfarm().args(["man", "sweep"]));
    let sweep = String::from_utf8_lossy(&sweep.stdout);
    for word in [
        ".TH capfarm-sweep",
        r"\-\-workers",
        r"\-\-queue",
        "EXIT STATUS",
    ] {
        assert!(sweep.contains(word), "capfarm man sweep lacks `{word}`");
    }
    let o = run(capfarm().args(["man", "no-such-command"]));
    assert_one_line_error(&o, "one of grid, config");
}

#[test]
fn the_method_and_the_tasks_link_no_io() {
    for krate in ["capfarm-method", "capfarm-tasks", "capfarm-planner"] {
        let o = Command::new(env!("CARGO"))
            .args([
                "tree",
                "--offline",
                "-e",
                "normal",
                "--prefix",
                "none",
                "-p",
                krate,
            ])
            .current_dir(repo())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let tree = String::from_utf8_lossy(&o.stdout);
        assert!(tree.contains(krate), "not a tree of {krate}: {tree}");
        for io in ["redis ", "hdf5", "iceoryx2", "zarrs", "tch "] {
            assert!(
                !tree.lines().any(|l| l.starts_with(io)),
                "{krate} links `{}`:\n{tree}",
                io.trim()
            );
        }
    }
}
