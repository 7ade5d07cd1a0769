#!/usr/bin/env bash
# `capfarm bench dqn --threads 1` beside the plain-PyTorch reference
# (scripts/bench_pytorch_dqn.py), interleaved: N pairs, each the two
# programs one right after the other, then the median of each figure and the
# median of the per-pair ratios, per wall second and per CPU second of the
# measuring thread (docs/dqn.md, "Speed").
#
#   scripts/bench_dqn_vs_pytorch.sh [PAIRS=5] [CAPFARM=target/release/capfarm]
#
# Needs the torch venv (scripts/setup-torch.sh) and a capfarm built with the
# feature `dqn`.
set -euo pipefail
cd "$(dirname "$0")/.."
pairs=${1:-5}
capfarm=${2:-target/release/capfarm}
eval "$(bash scripts/setup-torch.sh --env)"
python=${CAPFARM_TORCH_VENV:-/opt/capfarm-torch}/bin/python
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for i in $(seq 1 "$pairs"); do
  "$capfarm" bench dqn --threads 1 --seconds 6 --compare-updates 2 \
    --nav-steps 500 --manip-steps 120 --json >"$out/capfarm.$i.json"
  "$python" scripts/bench_pytorch_dqn.py --threads 1 --seconds 6 --json >"$out/pytorch.$i.json"
  echo "pair $i/$pairs done (load $(cut -d' ' -f1 /proc/loadavg))" >&2
done
"$python" - "$out" "$pairs" <<'EOF'
import json, statistics, sys
d, n = sys.argv[1], int(sys.argv[2])
rows = []
for i in range(1, n + 1):
    c = json.load(open(f"{d}/capfarm.{i}.json"))
    p = json.load(open(f"{d}/pytorch.{i}.json"))
    for net in ["navigation", "manipulation"]:
        for prec, ck, pk in [
            ("fp32", "updates_per_sec", "fp32"),
            ("bf16", "updates_per_sec_bf16", "bf16"),
            ("fp32/cpu-s", "updates_per_cpu_sec", "fp32_per_cpu_sec"),
            ("bf16/cpu-s", "updates_per_cpu_sec_bf16", "bf16_per_cpu_sec"),
        ]:
            rows.append((net, prec, c[ck][net], p[pk][net]))
print(f"{'net':<13} {'prec':<10} {'capfarm (median)':>17} {'pytorch (median)':>17} {'ratio median':>12}  ratios")
for net in ["navigation", "manipulation"]:
    for prec in ["fp32", "bf16", "fp32/cpu-s", "bf16/cpu-s"]:
        r = [x for x in rows if x[0] == net and x[1] == prec]
        ratios = [c / p for _, _, c, p in r]
        print(f"{net:<13} {prec:<10} {statistics.median(c for *_, c, _ in r):>17.2f} "
              f"{statistics.median(p for *_, p in r):>17.2f} {statistics.median(ratios):>12.3f}  "
              + " ".join(f"{x:.3f}" for x in ratios))
EOF
