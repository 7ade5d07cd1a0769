//! Benchmark (ignored; run with
//! `cargo test -p capfarm-results --release --test report_bench -- --ignored --nocapture`):
//! report + plot of a synthetic full-scale navigation_q file, 108
//! configurations × 30 trials × 15,000 episodes, 2 capabilities, written
//! with the store's chunking and compression. Prints the times; asserts
//! only what the run produced, never a time.

use capfarm_results::plot::{plot_all, ImageFormat};
use capfarm_results::report::format::{render, Format};
use capfarm_results::report::synth::{write, SynthSpec};
use capfarm_results::report::{build, load, Options};
use std::time::Instant;

#[test]
#[ignore]
fn full_scale_report_and_plot() {
    let dir = match std::env::var_os("CAPFARM_BENCH_DIR") {
        Some(d) => std::path::PathBuf::from(d),
        None => std::env::temp_dir().join("capfarm-report-bench"),
    };
    std::fs::create_dir_all(&dir).unwrap();
    let h5 = dir.join("navigation_q_synthetic.h5");
    if !h5.exists() {
        let t = Instant::now();
        write(&h5, &SynthSpec::navigation(30, 15_000)).unwrap();
        println!(
            "write synthetic file: {:.1} s, {} MB",
            t.elapsed().as_secs_f64(),
            std::fs::metadata(&h5).unwrap().len() >> 20
        );
    }
    let t = Instant::now();
    let sweep = load(&h5).unwrap();
    let t_load = t.elapsed().as_secs_f64();
    assert_eq!(sweep.configs.len(), 108);
    let t = Instant::now();
    let per_config = build(&sweep, &Options::default());
    let md = render(&per_config, Format::Md);
    let json = render(&per_config, Format::Json);
    let t_config = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let grouped = build(
        &sweep,
        &Options {
            by: Some(vec![
                "estimator".into(),
                "init_policy".into(),
                "exploration".into(),
            ]),
            ..Options::default()
        },
    );
    let _ = render(&grouped, Format::Md);
    let t_group = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let figs = plot_all(
        &sweep,
        &dir.join("figures"),
        &[ImageFormat::Png, ImageFormat::Svg],
        false,
    )
    .unwrap();
    let t_plot = t.elapsed().as_secs_f64();
    println!(
        "load (reduce 108×30×15000 to 20 intervals): {t_load:.2} s; per-config report (bootstrap 2000) + md + json: {t_config:.2} s; \
         grouped report: {t_group:.2} s; {} figures: {t_plot:.2} s; total {:.2} s",
        figs.len(),
        t_load + t_config + t_group + t_plot
    );
    assert_eq!(figs.len(), 36);
    assert!(md.len() > 10_000 && json.len() > 100_000);
}
