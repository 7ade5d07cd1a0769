//! A real sweep → `capfarm report --format html --out DIR` → the page is
//! loaded in headless Chromium (Debian's, installed by
//! `scripts/setup.sh --test`): it loads with no console message, the
//! browser lays out every figure, the provenance (grid file, map) is in
//! it, and a screenshot is saved as `target/report-html/screenshot.png`.
//! The sweep runs from a copy of the grid's files, removed before the
//! report: the results file carries its own provenance (`capfarm info`,
//! the page and `capfarm resume` from another directory use it).

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The Chromium binary: `$CAPFARM_CHROMIUM`, else `chromium` on PATH.
fn chromium() -> PathBuf {
    if let Some(p) = std::env::var_os("CAPFARM_CHROMIUM") {
        return p.into();
    }
    for dir in std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()) {
        for name in ["chromium", "chromium-browser"] {
            let p = dir.join(name);
            if p.is_file() {
                return p;
            }
        }
    }
    panic!("chromium not found: run `bash scripts/setup.sh --test` (installs Debian's chromium)");
}

/// Runs headless Chromium on `page` with `args`; (stdout, stderr).
fn browse(profile: &Path, page: &Path, args: &[&str]) -> (String, String) {
    let o = run(Command::new("timeout")
        .arg("180")
        .arg(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--hide-scrollbars",
            "--enable-logging=stderr",
            "--v=0",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(format!("file://{}", page.display())));
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "chromium failed: {err}");
    (String::from_utf8_lossy(&o.stdout).into_owned(), err)
}

/// The value of attribute `name` of the first `<body` tag of `html`.
fn body_attr(html: &str, name: &str) -> Option<String> {
    let body = html.split("<body").nth(1)?.split('>').next()?;
    let v = body.split(&format!("{name}=\"")).nth(1)?;
    Some(v.split('"').next()?.to_string())
}

#[test]
fn html_report_loads_in_headless_chromium_with_every_figure_and_provenance() {
    let dir = scratch("report-html");
    let (out, store) = (dir.join("nav.h5"), dir.join("policies.zarr"));
    let cfg = dir.join("cfg");
    for f in [
        "navigation_q.toml",
        "base/navigation.toml",
        "maps/navigation.toml",
    ] {
        std::fs::create_dir_all(cfg.join(f).parent().unwrap()).unwrap();
        std::fs::copy(repo().join("configs").join(f), cfg.join(f)).unwrap();
    }
    let grid = cfg.join("navigation_q.toml");
    let mut sweep = sweep_command(grid, 2, &["--set", "trials=3"], &out, &store);
    let o = run(sweep.args(SHORT_SCHEDULES));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let map_text = std::fs::read_to_string(cfg.join("maps/navigation.toml")).unwrap();
    let grid_text = std::fs::read_to_string(cfg.join("navigation_q.toml")).unwrap();
    std::fs::remove_dir_all(&cfg).unwrap();

    // The file says where it came from, with the configs gone.
    let o = run(capfarm().arg("info").arg(&out));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let info = String::from_utf8_lossy(&o.stdout);
    let sources = info
        .lines()
        .find(|l| l.starts_with("sources:"))
        .unwrap_or_else(|| panic!("no sources line: {info}"));
    assert!(
        sources.contains("navigation_q.toml (")
            && sources.contains("include ")
            && sources.contains("base/navigation.toml")
            && sources.contains("map maps/navigation.toml"),
        "{sources}"
    );
    assert!(info.contains("overrides:     --set trials=3"), "{info}");
    // `resume` from a directory without configs rebuilds the grid from
    // the stored map (the hash check would refuse another map).
    let elsewhere = dir.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let o = run(capfarm()
        .current_dir(&elsewhere)
        .arg("resume")
        .arg(&out)
        .args(["--quiet", "--workers", "1", "--store"])
        .arg(&store));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let site = dir.join("report");
    let o = run(capfarm()
        .arg("report")
        .arg(&out)
        .args(["--format", "html", "--out"])
        .arg(&site));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = site.join("nav.html");
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        page.display().to_string(),
        "prints the page it wrote"
    );
    let html = std::fs::read_to_string(&page).unwrap();
    // Self-contained: nothing is fetched from elsewhere.
    for needle in ["src=\"http", "href=\"http", "<link", "src=\"/"] {
        assert!(!html.contains(needle), "the page refers out: {needle}");
    }
    // The provenance: the grid file and the map as the sweep read them.
    let escaped = |t: &str| {
        t.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
            .replace('"', "&quot;")
            .replace('\'', "&#39;")
    };
    assert!(
        html.contains(&escaped(&grid_text)),
        "the grid file is in the page"
    );
    assert!(html.contains(&escaped(&map_text)), "the map is in the page");
    for id in ["summary", "figures", "provenance", "grid"] {
        assert!(html.contains(&format!("id=\"{id}\"")), "section {id}");
        assert!(html.contains(&format!("href=\"#{id}\"")), "a link to {id}");
    }
    let n_figures: usize = body_attr(&html, "data-figures").unwrap().parse().unwrap();
    // 3 estimators × 6 families + the early beliefs (Figs. 5.20, 5.21).
    assert_eq!(n_figures, 3 * 6 + 1);
    assert_eq!(
        html.matches("<svg").count(),
        n_figures,
        "every figure inline"
    );

    let profile = dir.join("chromium-profile");
    let (dom, log) = browse(&profile, &page, &["--dump-dom"]);
    let console: Vec<&str> = log.lines().filter(|l| l.contains(":CONSOLE")).collect();
    assert!(console.is_empty(), "console messages: {console:?}");
    assert_eq!(
        body_attr(&dom, "data-figures-shown").as_deref(),
        Some(n_figures.to_string().as_str()),
        "every figure laid out with a size (the page's script ran)"
    );
    assert!(dom.contains(&format!("{n_figures} of {n_figures} figures shown.")));

    let shots = repo().join("target").join("report-html");
    std::fs::create_dir_all(&shots).unwrap();
    let shot = shots.join("screenshot.png");
    let _ = std::fs::remove_file(&shot);
    browse(
        &profile,
        &page,
        &[
            &format!("--screenshot={}", shot.display()),
            "--window-size=1366,3000",
        ],
    );
    let png = std::fs::read(&shot).expect("the screenshot is written");
    assert!(png.starts_with(b"\x89PNG"), "a PNG");
    assert!(
        png.len() > 50_000,
        "a screenshot with content: {} bytes",
        png.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
