#!/usr/bin/env python3
"""The table of docs/fidelity.md: every qualitative claim of thesis
§5.2-§5.4, measured on real sweeps with `capfarm report`.

    python3 scripts/fidelity.py [--capfarm target/release/capfarm] \
        [runs/navigation_q.h5 runs/navigation_q_lowprior.h5 runs/manipulation_q.h5] \
        [--scavenger runs/scavenger_q.h5 [--scavenger runs/scavenger_q_long.h5 …]]

The three positional files go together (§5.2-§5.3); each `--scavenger`
file (a sweep of `scavenger_q` or a variant of it) adds the rows of
§5.4.9-§5.4.10.

Prints the Markdown table (claim, section, report command, our number,
holds). Only the Python standard library; every number comes from
`capfarm report --format csv` (interval means, 95 % t intervals).
"""
import argparse
import csv
import io
import subprocess

LAST = 19


class Report:
    """`capfarm report FILE --by BY` as {(config, metric, interval): (mean, lo, hi)}."""

    def __init__(self, capfarm, path):
        self.capfarm, self.path, self.cache = capfarm, path, {}

    def command(self, by):
        return f"capfarm report {self.path} --by {by} --format csv"

    def table(self, by):
        if by not in self.cache:
            out = subprocess.run(
                [self.capfarm, "report", self.path, "--by", by, "--bootstrap", "0", "--format", "csv"],
                check=True, capture_output=True, text=True).stdout
            t = {}
            # The tidy CSV (docs/reports.md): one row per group, metric and
            # interval, the `--by` factors as columns of their own.
            factors = by.split(",")
            for r in csv.DictReader(io.StringIO(out)):
                if r["interval"].isdigit():
                    f = lambda x: float(x) if x not in ("", "NaN") else float("nan")
                    cfg = ",".join(f"{k}={r[k]}" for k in factors)
                    t[(cfg, r["metric"], int(r["interval"]))] = (f(r["mean"]), f(r["ci_low"]), f(r["ci_high"]))
            self.cache[by] = t
        return self.cache[by]

    def get(self, by, metric, interval, **fixed):
        """Every group whose factors match `fixed`: {config: (mean, lo, hi)}."""
        out = {}
        for (cfg, m, i), v in self.table(by).items():
            kv = dict(p.split("=", 1) for p in cfg.split(","))
            if m == metric and i == interval and all(kv.get(k) == v2 for k, v2 in fixed.items()):
                out[cfg] = v
        return out


def key(cfg, factor):
    return dict(p.split("=", 1) for p in cfg.split(","))[factor]


def fmt(v):
    return f"{v:.3f}"


ROWS = []


def above_half(truth, mean):
    """The §5.2-§5.3 rows' side rule: present iff the mean is above 0.5."""
    return (mean > 0.5) == truth


def clear_of_half(truth, mean):
    """The Scavenger rows' side rule: a mean within 1e-6 of 0.5 is on
    neither side (trials sure both ways, beliefs within an f32 rounding of
    1 and of 0, average a hair off 0.5, which is no evidence)."""
    return mean > 0.5 + 1e-6 if truth else mean < 0.5 - 1e-6


def belief_sides(rep, by, caps, label, correct=above_half, **fixed):
    """Every final mean belief of `caps` in the groups of `by` matching
    `fixed`: (count, the wrong ones as "<label(cfg)> <cap> <mean>",
    {true combination: [mean per capability]})."""
    wrong, n, shown = [], 0, {}
    for ci, cap in enumerate(caps):
        for cfg, v in rep.get(by, f"belief_{cap}", LAST, **fixed).items():
            n += 1
            t = key(cfg, "true_capabilities")
            shown.setdefault(t, [None] * len(caps))[ci] = v[0]
            if not correct(t[ci] == "1", v[0]):
                wrong.append(f"{label(cfg)} {cap} {fmt(v[0])}")
    return n, wrong, shown


def counted(n, wrong):
    return f"{n - len(wrong)}/{n} correct" + (f"; wrong: {'; '.join(wrong)}" if wrong else "")


def row(claim, section, cmd, number, holds):
    ROWS.append((claim, section, f"`{cmd}`", number, "holds" if holds else "**does not hold**"))


def estimation_claims(rep, task, caps, sec_est, sec_belief):
    by = "estimator"
    p = rep.get(by, "precision", LAST)
    r = rep.get(by, "recall", LAST)
    lo = min(min(v[0] for v in p.values()), min(v[0] for v in r.values()))
    row(f"{task}: Precision and Recall high for every estimator (final interval)", sec_est, rep.command(by),
        ", ".join(f"{key(c, 'estimator')} P {fmt(p[c][0])} R {fmt(r[c][0])}" for c in sorted(p)), lo >= 0.9)
    a0, a1 = rep.get(by, "accuracy", 0), rep.get(by, "accuracy", LAST)
    h0, h1 = rep.get(by, "hamming", 0), rep.get(by, "hamming", LAST)
    ok = all(a1[c][0] > a0[c][0] and h1[c][0] < h0[c][0] for c in a0)
    row(f"{task}: Accuracy rises and Hamming loss falls (interval 0 → 19)", sec_est, rep.command(by),
        ", ".join(f"{key(c, 'estimator')} acc {fmt(a0[c][0])}→{fmt(a1[c][0])}, HL {fmt(h0[c][0])}→{fmt(h1[c][0])}"
                  for c in sorted(a0)), ok)
    by = "estimator,init_policy,exploration"
    acc = rep.get(by, "accuracy", LAST)
    worst = min(acc.items(), key=lambda kv: kv[1][0])
    row(f"{task}: final Accuracy ≥ 0.9 in every estimator × init × exploration group (issue 10)", sec_est,
        rep.command(by), f"min {fmt(worst[1][0])} ({worst[0]}); {sum(v[0] >= 0.9 for v in acc.values())}/{len(acc)} groups ≥ 0.9",
        worst[1][0] >= 0.9)
    by = "estimator,init_policy,exploration,true_capabilities"
    n, wrong, _ = belief_sides(rep, by, caps, lambda c: f"{key(c, 'estimator')}/{key(c, 'true_capabilities')}",
                               init_policy="random", exploration="rlc_policy")
    row(f"{task}: init random + RLC-Policy, final mean belief of every capability on the correct side of 0.5, every true combination and estimator",
        sec_belief, rep.command(by), counted(n, wrong), not wrong)


SCAVENGER_CAPS = ["c_fast", "c_color", "c_sight", "c_sound"]


def scavenger_claims(rep):
    """§5.4.9 and §5.4.10 on one sweep of `scavenger_q` (or a variant:
    more trials, longer deployments): EST-Policy, init random."""
    by = "estimator,exploration,true_capabilities"
    n, wrong, shown = belief_sides(rep, by, SCAVENGER_CAPS, lambda c: key(c, "true_capabilities"),
                                   correct=clear_of_half, estimator="policy", exploration="rlc_policy")
    beliefs = "; ".join(f"{t} " + " / ".join(f"{x:.2f}" for x in b) for t, b in sorted(shown.items()))
    row(f"{rep.path}: EST-Policy + RLC-Policy, final mean belief of every capability on the correct side of 0.5, every true combination",
        "§5.4.9 (Fig. 5.48)", rep.command(by),
        f"{n - len(wrong)}/{n} correct (c_fast / c_color / c_sight / c_sound: {beliefs})"
        + (f"; wrong: {'; '.join(wrong)}" if wrong else ""), not wrong)
    # "Higher Return than the normal RL", read off the Fig. 5.49 curves,
    # which span the deployment: the mean over every interval (equal-sized
    # intervals, so the mean over the episodes), per true combination;
    # the final interval is shown beside it (docs/scavenger.md, "Which
    # Return §5.4.10 compares").
    mean, final = {}, {}
    for i in range(LAST + 1):
        for cfg, v in rep.get(by, "return", i, estimator="policy").items():
            k = (key(cfg, "true_capabilities"), key(cfg, "exploration"))
            mean[k] = mean.get(k, 0.0) + v[0] / (LAST + 1)
            if i == LAST:
                final[k] = v[0]
    trues = sorted({t for t, _ in mean})
    above = [t for t in trues if mean[(t, "rlc_policy")] > mean[(t, "rl")]]
    row(f"{rep.path}: RLC-Policy's Return above RL's, every true combination (mean over the deployment)",
        "§5.4.10 (Fig. 5.49)", rep.command(by),
        "; ".join(f"{t} RL {mean[(t, 'rl')]:.1f}, RLC-Policy {mean[(t, 'rlc_policy')]:.1f} (final {final[(t, 'rl')]:.1f} vs {final[(t, 'rlc_policy')]:.1f})"
                  for t in trues), len(above) == len(trues))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--capfarm", default="target/release/capfarm")
    ap.add_argument("navigation", nargs="?")
    ap.add_argument("lowprior", nargs="?")
    ap.add_argument("manipulation", nargs="?")
    ap.add_argument("--scavenger", action="append", default=[], metavar="FILE",
                    help="a sweep of scavenger_q (or a variant): adds the rows of §5.4.9-§5.4.10")
    a = ap.parse_args()
    given = [a.navigation, a.lowprior, a.manipulation]
    if any(given) and not all(given):
        ap.error("the navigation, low-prior and manipulation files go together: give all three or none")
    if not any(given) and not a.scavenger:
        ap.error("nothing to measure: give the three §5.2-§5.3 files, --scavenger FILE, or both")
    if all(given):
        thesis_5_2_and_5_3(*(Report(a.capfarm, p) for p in given))
    for path in a.scavenger:
        scavenger_claims(Report(a.capfarm, path))

    print("| claim | thesis | command | ours | verdict |")
    print("|---|---|---|---|---|")
    for r in ROWS:
        print("| " + " | ".join(r) + " |")


def thesis_5_2_and_5_3(nav, lp, man):
    """The rows of §5.2-§5.3 (navigation, its low prior, manipulation)."""
    # ---- navigation, §5.2.3
    estimation_claims(nav, "navigation", ["c_fast", "c_open"], "§5.2.3", "§5.2.3 (Figs. 5.10–5.12)")
    by = "estimator,init_policy"
    r0 = nav.get(by, "recall", 0)
    act00 = r0["estimator=action,init_policy=00"][0]
    others = min(v[0] for c, v in r0.items() if c != "estimator=action,init_policy=00")
    row("navigation: EST-Action with init {0,0} has a slightly lower Recall in the beginning (interval 0)",
        "§5.2.3", nav.command(by), f"{fmt(act00)} vs ≥ {fmt(others)} elsewhere", act00 < others)
    by = "estimator,init_policy,exploration"
    # "The initial stage of the learning process" (§5.2.3) is not given in
    # intervals; read as intervals 0-4 (the first 25 %, x = 0..4 of Figs.
    # 5.4-5.6). Holds iff RLC-Policy's mean is at least RLC's at every one
    # of them and its 95 % interval lies above RLC's at one or more
    # (docs/fidelity.md, "initial stage").
    early = range(5)
    for est, metric in (("policy", "recall"), ("action", "recall"), ("policy", "accuracy"), ("action", "accuracy")):
        v = {i: {key(c, "exploration"): x for c, x in nav.get(by, metric, i, estimator=est, init_policy="random").items()}
             for i in early}
        ge = all(v[i]["rlc_policy"][0] >= v[i]["rlc"][0] for i in early)
        sig = [i for i in early if v[i]["rlc_policy"][1] > v[i]["rlc"][2]]
        row(f"navigation: initial stage, RLC-Policy significantly better than RLC (EST-{est}, init random, {metric}, intervals 0–4)",
            "§5.2.3", nav.command(by),
            "RLC " + " ".join(fmt(v[i]["rlc"][0]) for i in early) + "; RLC-Policy "
            + " ".join(fmt(v[i]["rlc_policy"][0]) for i in early)
            + f"; RLC-Policy significantly above at {sig if sig else 'none'}, below in mean at "
            + f"{[i for i in early if v[i]['rlc_policy'][0] < v[i]['rlc'][0]] or 'none'}",
            ge and bool(sig))
    by = "estimator,init_policy,exploration"
    w = {}
    for est in ("action", "state_policy", "policy"):
        widths = [v[2] - v[1] for cap in ("c_fast", "c_open") for i in range(20)
                  for v in nav.get(by, f"belief_{cap}", i, estimator=est, init_policy="random", exploration="rlc_policy").values()]
        w[est] = sum(widths) / len(widths)
    row("navigation: EST-State-Policy and EST-Policy converge more stably than EST-Action (init random, RLC-Policy: mean width of the belief 95 % CI over the 20 intervals)",
        "§5.2.3 (Figs. 5.10–5.12)", nav.command(by), ", ".join(f"{e} {fmt(x)}" for e, x in sorted(w.items())),
        w["action"] > max(w["policy"], w["state_policy"]))
    # ---- navigation, §5.2.4
    by = "exploration"
    ret = {i: {key(c, "exploration"): v for c, v in nav.get(by, "return", i).items()} for i in range(20)}
    st = {i: {key(c, "exploration"): v for c, v in nav.get(by, "steps", i).items()} for i in range(20)}
    e = ret[0]
    row("navigation: early on, RLC and RLC-Policy above RL in Return (interval 0)", "§5.2.4", nav.command(by),
        f"RL {fmt(e['rl'][0])}, RLC {fmt(e['rlc'][0])}, RLC-Policy {fmt(e['rlc_policy'][0])}",
        min(e["rlc"][0], e["rlc_policy"][0]) > e["rl"][0])
    n_ok = sum(ret[i]["rlc_policy"][0] >= ret[i]["rlc"][0] and st[i]["rlc_policy"][0] <= st[i]["rlc"][0] for i in range(20))
    row("navigation: RLC-Policy higher Return and fewer steps than RLC (every interval)", "§5.2.4", nav.command(by),
        f"{n_ok}/20 intervals", n_ok == 20)
    f = ret[LAST]
    spread = max(v[0] for v in f.values()) - min(v[0] for v in f.values())
    row("navigation: as learning progresses all agents achieve similar results (final Return within 1)", "§5.2.4",
        nav.command(by), f"RL {fmt(f['rl'][0])}, RLC {fmt(f['rlc'][0])}, RLC-Policy {fmt(f['rlc_policy'][0])}", spread <= 1.0)
    by = "init_policy"
    r = {key(c, "init_policy"): v for c, v in nav.get(by, "return", 0).items()}
    row("navigation: init {1,1} lowest Return early (interval 0)", "§5.2.4", nav.command(by),
        ", ".join(f"{k} {fmt(v[0])}" for k, v in sorted(r.items())), min(r, key=lambda k: r[k][0]) == "11")
    by = "estimator"
    r = {key(c, "estimator"): v for c, v in nav.get(by, "return", LAST).items()}
    sp = max(v[0] for v in r.values()) - min(v[0] for v in r.values())
    row("navigation: the estimator has minimal impact on RL performance (final Return within 1)", "§5.2.4",
        nav.command(by), ", ".join(f"{k} {fmt(v[0])}" for k, v in sorted(r.items())), sp <= 1.0)
    # ---- navigation low prior, §5.2.5
    by = "init_policy,exploration,true_capabilities"
    n, wrong, _ = belief_sides(lp, by, ["c_fast", "c_open"], lambda c: key(c, "true_capabilities"),
                               init_policy="random", exploration="rlc_policy")
    row("navigation, low prior: beliefs converge to the correct side (EST-Policy, init random, RLC-Policy, final)",
        "§5.2.5 (Figs. 5.20, 5.21)", lp.command(by), counted(n, wrong), not wrong)
    by = "exploration"
    m = {x: sum(lp.get(by, "return", i)[f"exploration={x}"][0] for i in range(20)) / 20 for x in ("rl", "rlc", "rlc_policy")}
    row("navigation, low prior: RLC and RLC-Policy still better than RL, RLC-Policy better than RLC (Return averaged over the 20 intervals)",
        "§5.2.5 (Fig. 5.22)", lp.command(by), ", ".join(f"{k} {fmt(v)}" for k, v in m.items()),
        m["rlc_policy"] > m["rlc"] > m["rl"])

    # ---- manipulation, §5.3.7
    estimation_claims(man, "manipulation", ["c_green", "c_swap"], "§5.3.7", "§5.3.7 (Figs. 5.34–5.36)")
    by = "exploration"
    acc = {key(c, "exploration"): v for c, v in man.get(by, "accuracy", LAST).items()}
    d = abs(acc["rlc"][0] - acc["rlc_policy"][0])
    row("manipulation: no considerable difference between RLC and RLC-Policy in estimation (final Accuracy within 0.05)",
        "§5.3.7", man.command(by), f"RLC {fmt(acc['rlc'][0])}, RLC-Policy {fmt(acc['rlc_policy'][0])}", d <= 0.05)
    # ---- manipulation, §5.3.8
    by = "estimator,init_policy,exploration"
    for init in ("11", "random"):
        r = {key(c, "exploration"): v for c, v in man.get(by, "return", LAST, estimator="policy", init_policy=init).items()}
        s = {key(c, "exploration"): v for c, v in man.get(by, "steps", LAST, estimator="policy", init_policy=init).items()}
        row(f"manipulation: Return RLC-Policy ≥ RLC ≥ RL, RLC-Policy fewer steps than RL (EST-Policy, init {init}, final)",
            "§5.3.8 (Fig. 5.41)", man.command(by),
            f"Return RL {fmt(r['rl'][0])}, RLC {fmt(r['rlc'][0])}, RLC-Policy {fmt(r['rlc_policy'][0])}; steps RL {fmt(s['rl'][0])}, RLC-Policy {fmt(s['rlc_policy'][0])}",
            r["rlc_policy"][0] >= r["rlc"][0] >= r["rl"][0] and s["rlc_policy"][0] < s["rl"][0])
    by = "exploration"
    r = {i: {key(c, "exploration"): v for c, v in man.get(by, "return", i).items()} for i in range(20)}
    s = {i: {key(c, "exploration"): v for c, v in man.get(by, "steps", i).items()} for i in range(20)}
    n_ok = sum(r[i]["rlc_policy"][0] > max(r[i]["rlc"][0], r[i]["rl"][0]) and s[i]["rlc_policy"][0] < min(s[i]["rlc"][0], s[i]["rl"][0]) for i in range(20))
    row("manipulation: RLC-Policy consistently higher Return and fewer steps than RLC and RL (every interval)",
        "§5.3.8", man.command(by), f"{n_ok}/20 intervals", n_ok == 20)
    n_ok = sum(r[i]["rlc"][0] >= r[i]["rl"][0] for i in range(20))
    row("manipulation: RLC marginally ahead of RL in Return", "§5.3.8", man.command(by), f"{n_ok}/20 intervals", n_ok >= 15)
    by = "init_policy"
    r = {key(c, "init_policy"): v for c, v in man.get(by, "return", LAST).items()}
    row("manipulation: the initial policy makes no substantial difference to RL performance (final Return within 1)",
        "§5.3.8", man.command(by), ", ".join(f"{k} {fmt(v[0])}" for k, v in sorted(r.items())),
        abs(r["11"][0] - r["random"][0]) <= 1.0)
    by = "estimator"
    r = {key(c, "estimator"): v for c, v in man.get(by, "return", LAST).items()}
    sp = max(v[0] for v in r.values()) - min(v[0] for v in r.values())
    row("manipulation: the estimator has minimal impact on RL performance (final Return within 1)", "§5.3.8",
        man.command(by), ", ".join(f"{k} {fmt(v[0])}" for k, v in sorted(r.items())), sp <= 1.0)


if __name__ == "__main__":
    main()
