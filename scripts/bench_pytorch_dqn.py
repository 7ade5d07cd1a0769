#!/usr/bin/env python3
"""The plain-PyTorch reference of `capfarm bench dqn`: one DQN update of
Stable-Baselines3's `DQN.train` (online forward, target forward, TD target,
smooth-L1 loss, backward, clip_grad_norm_, Adam step) at batch 2048, on the
thesis's two networks, with SB3's input preprocessing of a MultiDiscrete
observation (one one-hot per state value, as dense floats: navigation's
node, distance status and two doors, 25 + 3 + 2 + 2 = 32 inputs;
manipulation's six slots of four values, 24 inputs; docs/dqn.md).

    /opt/capfarm-torch/bin/python scripts/bench_pytorch_dqn.py [--threads 1] [--json]

Prints updates/s for fp32 and for bf16 autocast (torch.autocast("cpu")),
per wall second and per CPU second of the measuring thread.
"""
import argparse
import json
import time
import warnings

# torch 2.15 warns once that it has no NumPy; the script does not use it.
warnings.filterwarnings("ignore", message="Failed to initialize NumPy")

import torch
import torch.nn as nn
import torch.nn.functional as F


def mlp(inputs, hidden, outputs):
    layers, last = [], inputs
    for h in hidden:
        layers += [nn.Linear(last, h), nn.ReLU()]
        last = h
    layers.append(nn.Linear(last, outputs))
    return nn.Sequential(*layers)


def encode(states, radices):
    """SB3's preprocess_obs of a MultiDiscrete observation: one one-hot per
    component (the state index in mixed radix, lowest component first)."""
    parts = []
    for r in radices:
        parts.append(F.one_hot(states % r, r).float())
        states = states // r
    return torch.cat(parts, dim=1)


def bench(name, radices, hidden, actions, gamma, batch, seconds, bf16):
    torch.manual_seed(0)
    inputs = sum(radices)
    q, q_target = mlp(inputs, hidden, actions), mlp(inputs, hidden, actions)
    q_target.load_state_dict(q.state_dict())
    opt = torch.optim.Adam(q.parameters(), lr=1e-3)
    n_states = 1
    for r in radices:
        n_states *= r
    g = torch.Generator().manual_seed(0)
    size = 100_000
    obs = torch.randint(0, n_states, (size,), generator=g)
    nxt = torch.randint(0, n_states, (size,), generator=g)
    act = torch.randint(0, actions, (size,), generator=g)
    rew = torch.randn(size, generator=g)
    done = (torch.rand(size, generator=g) < 0.01).float()

    def update():
        i = torch.randint(0, size, (batch,), generator=g)
        o = encode(obs[i], radices)
        n = encode(nxt[i], radices)
        a, r, d = act[i], rew[i], done[i]
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            with torch.no_grad():
                next_q = q_target(n).float().max(dim=1).values
                target = r + (1 - d) * gamma * next_q
            current = q(o).float().gather(1, a.unsqueeze(1)).squeeze(1)
            loss = F.smooth_l1_loss(current, target)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(q.parameters(), 10.0)
        opt.step()

    for _ in range(3):
        update()
    # Best of three windows, per wall second and per CPU second of this
    # thread (with 1 thread torch runs every op in the caller), as
    # `capfarm bench dqn` measures.
    best, best_cpu = 0.0, 0.0
    for _ in range(3):
        t, c, k = time.perf_counter(), time.thread_time(), 0
        while time.perf_counter() - t < seconds / 3:
            update()
            k += 1
        best = max(best, k / (time.perf_counter() - t))
        best_cpu = max(best_cpu, k / (time.thread_time() - c))
    return best, best_cpu


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=2048)
    ap.add_argument("--seconds", type=float, default=6.0, help="per net and precision")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    nets = {
        # (radices of the state values, hidden, actions, gamma)
        "navigation": ([2, 2, 3, 25], [64, 64, 64], 9, 0.99),
        "manipulation": ([4] * 6, [1024, 1024], 9, 0.7),
    }
    out = {"torch": torch.__version__, "threads": a.threads, "batch": a.batch}
    for precision in ["fp32", "bf16"]:
        out[precision], out[precision + "_per_cpu_sec"] = {}, {}
        for name, spec in nets.items():
            wall, cpu = bench(name, *spec, a.batch, a.seconds, precision == "bf16")
            out[precision][name] = wall
            out[precision + "_per_cpu_sec"][name] = cpu
    if a.json:
        print(json.dumps(out))
    else:
        for precision in ["fp32", "bf16"]:
            for name, v in out[precision].items():
                cpu = out[precision + "_per_cpu_sec"][name]
                print(f"pytorch {precision} {name:<13} {v:8.1f} updates/s, {cpu:8.1f} per CPU second ({a.threads} thread(s))")


if __name__ == "__main__":
    main()
