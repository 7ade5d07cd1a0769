#!/usr/bin/env bash
# The main job: the thesis's navigation experiment (108 configurations × 30
# trials), every stage included, into runs/navigation_q.h5. Re-running it
# resumes an interrupted sweep. Extra arguments go to `capfarm sweep`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release --bin capfarm
exec ./target/release/capfarm sweep configs/navigation_q.toml "$@"
