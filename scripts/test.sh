#!/usr/bin/env bash
# The test command: installs what is missing (Debian packages, Python's
# zarr, and pip's torch for the DQN crate: scripts/setup-torch.sh), starts a
# throw-away redis-server on a free loopback port for the plan-cache tests,
# runs every test of the workspace with the DQN feature on, and stops the
# server again.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --test
# slurm-wlm + munge for the cluster tests (apt, only when missing; the tests
# start and stop their own 2-node cluster: scripts/slurm-test-cluster.sh).
bash scripts/slurm-test-cluster.sh install
# libtorch (≈ 8 min and 5.4 GB the first time; docs/dqn.md). One cargo
# command with one feature set, so torch-sys builds once.
# The torch venv's python goes first on PATH; the Zarr-interoperability
# test keeps the python that setup.sh gave zarr-python.
export CAPFARM_PYTHON="${CAPFARM_PYTHON:-$(command -v python3)}"
eval "$(bash scripts/setup-torch.sh --env)"
eval "$(bash scripts/redis-test-server.sh start)"
trap 'bash scripts/redis-test-server.sh stop' EXIT
echo "redis for tests: $CAPFARM_TEST_REDIS_URL" >&2
# The tabular build (`make sweep`: no DQN feature) must compile too; the
# tests below all run with the feature on.
cargo check --all-targets
# The API documentation builds without a warning (a broken or ambiguous
# intra-doc link fails here, not on a reader).
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --quiet
# The test profile is optimised (opt-level 2, no LTO: see Cargo.toml), so
# the long-running end-to-end tests are fast without a release build.
cargo test --workspace --features capfarm/dqn "$@"
