//! The early-belief figures (thesis Figs. 5.20, 5.21) on a synthetic file.

use capfarm_results::plot::lowprior::figures;
use capfarm_results::report::load;
use capfarm_results::report::synth::{write, SynthSpec};

#[test]
fn one_row_per_truth_first_50_then_the_rest_means_of_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let h5 = dir.path().join("lp.h5");
    write(&h5, &SynthSpec::navigation(4, 120)).unwrap();
    let sweep = load(&h5).unwrap();
    let figs = figures(&sweep).unwrap();
    assert_eq!(figs.len(), 1);
    let f = &figs[0];
    assert_eq!(f.name, "beliefs_early_policy_random");
    // 4 true combinations × (episodes 1–50, 51–120).
    assert_eq!(f.panels.len(), 8);
    assert_eq!(f.panels[0].series[0].x.len(), 50);
    assert_eq!(f.panels[1].series[0].x.len(), 70);
    assert_eq!(f.panels[1].series[0].x[0], 51.0);
    // Point = mean over the trials of the file's belief at that episode.
    let cfg = sweep
        .configs
        .iter()
        .find(|c| {
            c.meta.factor("estimator") == "policy"
                && c.meta.factor("init_policy") == "random"
                && c.meta.factor("exploration") == "rlc_policy"
        })
        .unwrap();
    let b: Vec<f32> = hdf5::File::open(&h5)
        .unwrap()
        .dataset(&format!("/configs/{}/belief", cfg.key()))
        .unwrap()
        .read_raw()
        .unwrap();
    let (e, c) = (7, 1);
    let want = (0..4).map(|t| b[(t * 120 + e) * 2 + c] as f64).sum::<f64>() / 4.0;
    let got = f.panels[0].series[c].points[e].mean.unwrap();
    assert!((got - want).abs() < 1e-9, "{got} vs {want}");
    assert!(f.panels[0].title.contains("c_fast=") && f.panels[0].title.contains("1–50"));
}

#[test]
fn no_such_configurations_no_figure() {
    let dir = tempfile::tempdir().unwrap();
    let h5 = dir.path().join("x.h5");
    let mut spec = SynthSpec::navigation(2, 60);
    spec.estimators = vec!["action".into()];
    write(&h5, &spec).unwrap();
    assert!(figures(&load(&h5).unwrap()).unwrap().is_empty());
}

#[test]
fn belief_bands_stay_in_zero_one_as_the_reports_clip_them() {
    use capfarm_results::report::table::bounded;
    use capfarm_results::stats::{mean_ci, LEVEL};
    let dir = tempfile::tempdir().unwrap();
    let h5 = dir.path().join("band.h5");
    // Beliefs that settle at 0 or 1 with noise (clamped there), over 4
    // trials: their t interval reaches past [0, 1].
    let trials = 4;
    write(&h5, &SynthSpec::navigation(trials, 120)).unwrap();
    let sweep = load(&h5).unwrap();
    let f = &figures(&sweep).unwrap()[0];
    let b: Vec<f32> = {
        let file = capfarm_results::ResultsFile::open(&h5).unwrap();
        let cfgs: Vec<_> = sweep
            .configs
            .iter()
            .filter(|c| {
                c.meta.factor("estimator") == "policy"
                    && c.meta.factor("init_policy") == "random"
                    && c.meta.factor("exploration") == "rlc_policy"
            })
            .collect();
        assert_eq!(cfgs.len() * 2, f.panels.len());
        cfgs.iter()
            .flat_map(|c| {
                file.series_block(c.meta.id, "belief", 0..trials, 0..120)
                    .unwrap()
            })
            .collect()
    };
    let n_caps = sweep.capabilities.len();
    let per_cfg = trials * 120 * n_caps;
    let mut past = 0;
    for (p, panel) in f.panels.iter().enumerate() {
        let lo = if p % 2 == 0 { 0 } else { 50 };
        for (c, s) in panel.series.iter().enumerate() {
            for (j, got) in s.points.iter().enumerate() {
                let e = lo + j;
                let xs: Vec<f64> = (0..trials)
                    .map(|t| b[(p / 2) * per_cfg + (t * 120 + e) * n_caps + c] as f64)
                    .collect();
                let raw = mean_ci(&xs, LEVEL);
                if raw.ci_low.is_some_and(|v| v < 0.0) || raw.ci_high.is_some_and(|v| v > 1.0) {
                    past += 1;
                }
                let name = format!("belief_{}", sweep.capabilities[c]);
                assert_eq!(*got, bounded(&name, raw).0, "panel {p} cap {c} episode {e}");
                for v in [got.ci_low, got.ci_high].into_iter().flatten() {
                    assert!((0.0..=1.0).contains(&v), "band end {v} outside [0, 1]");
                }
            }
        }
    }
    assert!(
        past > 0,
        "no raw interval left [0, 1]: the test tests nothing"
    );
}
