//! What a grid of few trials can show (docs/scavenger.md, "What the
//! thesis's four trials can show"): from a results file with many trials,
//! the fraction of trials whose final belief is on the wrong side of 0.5,
//! and the probability that `k` trials put *every* mean belief of the
//! chosen configurations on the correct side.
//!
//! ```text
//! cargo run --release -p capfarm-results --example four_trials -- \
//!     runs/scavenger_q_40.h5 [k=4] [draws=20000] [estimator=policy] [exploration=rlc_policy] \
//!     [at=5,10,20]
//! ```
//!
//! With `at=E1,E2,…` it also prints, per capability, the fraction of
//! trials whose belief after episode `E` is on the wrong side of 0.5 (or
//! at it): how the trials cross over.
//!
//! A trial's final belief is its belief after its last episode. Each draw
//! takes `k` trials of every chosen configuration, with replacement,
//! independently per configuration (seeded: the same file gives the same
//! figures); a mean within 1e-6 of 0.5 is on neither side, as in the
//! thesis checks of docs/fidelity.md (`scripts/fidelity.py`).

use capfarm_results::ResultsFile;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::BTreeMap;
use std::path::Path;

/// How close to 0.5 a mean belief is on neither side.
const TIE: f64 = 1e-6;

fn main() {
    let mut argv = std::env::args().skip(1);
    let usage = "usage: four_trials FILE.h5 [k=4] [draws=20000] [estimator=policy] [exploration=rlc_policy] [at=5,10,20]";
    let path = argv.next().expect(usage);
    let opts: BTreeMap<String, String> = argv
        .map(|a| {
            let (k, v) = a.split_once('=').expect(usage);
            (k.to_string(), v.to_string())
        })
        .collect();
    let get = |k: &str, d: &str| opts.get(k).cloned().unwrap_or_else(|| d.to_string());
    let k: usize = get("k", "4").parse().expect("k: a number");
    let draws: usize = get("draws", "20000").parse().expect("draws: a number");
    let (estimator, exploration) = (get("estimator", "policy"), get("exploration", "rlc_policy"));
    let at: Vec<usize> = opts
        .get("at")
        .map(|v| {
            v.split(',')
                .map(|e| e.parse().expect("at: episode numbers from 1"))
                .collect()
        })
        .unwrap_or_default();

    let file = ResultsFile::open(Path::new(&path)).unwrap_or_else(|e| panic!("{path}: {e}"));
    let h = file.header();
    let caps = h.capabilities.len();
    // Per chosen configuration: its truth and every trial's beliefs after
    // each of its episodes (`[episodes][caps]`; the last row is final).
    let mut chosen: Vec<(String, Vec<bool>, Vec<Vec<f32>>)> = Vec::new();
    for c in &h.configs {
        if c.estimator != estimator || c.exploration != exploration {
            continue;
        }
        let episodes = file.episodes(c.id).expect("episode counts");
        let mut trials = Vec::new();
        for (t, &e) in episodes.iter().enumerate() {
            if e == 0 {
                continue; // not done
            }
            let b = file
                .series_block(c.id, "belief", t..t + 1, 0..e)
                .expect("beliefs");
            trials.push(b);
        }
        let truth = c.true_capabilities.iter().map(|&x| x == 1).collect();
        chosen.push((c.caps_bits(), truth, trials));
    }
    assert!(
        !chosen.is_empty(),
        "no configuration with estimator {estimator}, exploration {exploration}"
    );

    // A mean within 1e-6 of 0.5 is on neither side: trials that are sure
    // both ways (beliefs within an f32 rounding of 1 and of 0) average
    // a hair off 0.5 to one side or the other, which is no evidence.
    let last = |b: &[f32], i: usize| b[b.len() - caps + i] as f64;
    let right = |truth: bool, mean: f64| {
        if truth {
            mean > 0.5 + TIE
        } else {
            mean < 0.5 - TIE
        }
    };
    println!("{path}: EST-{estimator} + {exploration}, final beliefs");
    println!("| true | trials | {} |", h.capabilities.join(" | "));
    println!("|---|---|{}", "---|".repeat(caps));
    for (name, truth, trials) in &chosen {
        let cells: Vec<String> = (0..caps)
            .map(|i| {
                let n = trials.len() as f64;
                let mean = trials.iter().map(|b| last(b, i)).sum::<f64>() / n;
                let wrong = trials
                    .iter()
                    .filter(|b| !right(truth[i], last(b, i)))
                    .count();
                format!("mean {mean:.2}, wrong in {:.0} %", 100.0 * wrong as f64 / n)
            })
            .collect();
        println!("| {name} | {} | {} |", trials.len(), cells.join(" | "));
    }

    if !at.is_empty() {
        let heads: Vec<String> = at.iter().map(|e| format!("e = {e}")).collect();
        println!("\nfraction of trials on the wrong side of 0.5 (or at it) after episode e");
        println!("| true | capability | {} |", heads.join(" | "));
        println!("|---|---|{}", "---|".repeat(at.len()));
        for (name, truth, trials) in &chosen {
            for (i, cap) in h.capabilities.iter().enumerate() {
                let cells: Vec<String> = at
                    .iter()
                    .map(|&e| {
                        let seen: Vec<f64> = trials
                            .iter()
                            .filter(|b| e >= 1 && b.len() >= e * caps)
                            .map(|b| b[(e - 1) * caps + i] as f64)
                            .collect();
                        if seen.is_empty() {
                            return "".to_string();
                        }
                        let wrong = seen.iter().filter(|&&x| !right(truth[i], x)).count();
                        format!("{:.2}", wrong as f64 / seen.len() as f64)
                    })
                    .collect();
                println!("| {name} | {cap} | {} |", cells.join(" | "));
            }
        }
        println!();
    }

    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
    let mut all_right = 0usize;
    for _ in 0..draws {
        let ok = chosen.iter().all(|(_, truth, trials)| {
            let mut sum = vec![0f64; caps];
            for _ in 0..k {
                let b = &trials[rng.random_range(0..trials.len())];
                for (i, s) in sum.iter_mut().enumerate() {
                    *s += last(b, i);
                }
            }
            (0..caps).all(|i| right(truth[i], sum[i] / k as f64))
        });
        all_right += ok as usize;
    }
    println!(
        "P(every mean belief on the correct side with {k} trials) = {:.3} ({draws} draws)",
        all_right as f64 / draws as f64
    );
}
