#!/usr/bin/env bash
# The test command: installs what is missing, starts a throw-away
# redis-server on a free loopback port for the plan-cache tests, runs every
# test of the workspace, and stops the server again.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --test
eval "$(bash scripts/redis-test-server.sh start)"
trap 'bash scripts/redis-test-server.sh stop' EXIT
echo "redis for tests: $CAPFARM_TEST_REDIS_URL" >&2
# The test profile is optimised (opt-level 2, no LTO: see Cargo.toml), so
# the long-running end-to-end tests are fast without a release build.
cargo test --workspace "$@"
# DQN (cargo feature `dqn`, libtorch from pip's torch): the farm's DQN tests
# (grids, stages, determinism, resume, navigation_dqn_small's convergence).
eval "$(bash scripts/setup-torch.sh --env)"
cargo test -p capfarm --features dqn --test dqn_farm --test dqn_small "$@"
