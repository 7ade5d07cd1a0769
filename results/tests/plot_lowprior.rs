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
