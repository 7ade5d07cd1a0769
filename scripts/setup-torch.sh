#!/usr/bin/env bash
# libtorch for the optional DQN crate (`capfarm-dqn`, cargo feature `dqn`).
#
# tch 0.27 links libtorch 2.15.0; we take it from pip's torch (PyPI serves
# 2.15.0+cu132, ≈ 8 min and 5.4 GB the first time) in a virtual environment:
#   $CAPFARM_TORCH_VENV   (default /opt/capfarm-torch)
# Only what is missing is installed. The tabular quick start (`make sweep`)
# never runs this script.
#
#   bash scripts/setup-torch.sh          # install when missing
#   eval "$(bash scripts/setup-torch.sh --env)"
#                                        # install when missing, then print the
#                                        # exports a `--features dqn` build needs
#
# The exports: LIBTORCH_USE_PYTORCH=1 (torch-sys finds libtorch through the
# venv's python, first on PATH). No LD_LIBRARY_PATH: dqn/build.rs writes the
# library directory into the binaries' rpath.
set -euo pipefail
venv="${CAPFARM_TORCH_VENV:-/opt/capfarm-torch}"
version="2.15.0"
py="$venv/bin/python"
if [[ "${CAPFARM_NO_INSTALL:-0}" == 1 ]] && ! "$py" -c "import torch" 2>/dev/null; then
  echo "capfarm setup-torch: no torch $version in $venv; CAPFARM_NO_INSTALL=1, so not installing it (the DQN crate will not build)" >&2
elif ! "$py" -c "import torch, sys; sys.exit(torch.__version__.split('+')[0] != '$version')" 2>/dev/null; then
  if [[ ! -x "$py" ]]; then
    command -v python3 >/dev/null || { echo "capfarm setup-torch: python3 not found; install Debian's python3 and python3-venv" >&2; exit 1; }
    if ! python3 -c 'import ensurepip' 2>/dev/null; then
      sudo=""; [[ $(id -u) -eq 0 ]] || sudo="sudo"
      echo "capfarm setup-torch: installing python3-venv with ${sudo:-root} apt-get (for the torch venv). Set CAPFARM_NO_INSTALL=1 to skip." >&2
      $sudo apt-get update -qq
      DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq python3-venv >/dev/null
    fi
    echo "capfarm setup-torch: creating $venv" >&2
    python3 -m venv "$venv"
  fi
  echo "capfarm setup-torch: installing torch==$version into $venv (≈ 8 min, 5.4 GB)" >&2
  "$py" -m pip install -q "torch==$version"
fi
if [[ "${1:-}" == "--env" ]]; then
  printf 'export LIBTORCH_USE_PYTORCH=1\n'
  printf 'export PATH=%q:"$PATH"\n' "$venv/bin"
fi
