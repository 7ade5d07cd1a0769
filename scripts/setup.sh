#!/usr/bin/env bash
# Installs what capfarm needs, only what is missing: Debian's libhdf5-dev
# (HDF5 1.10, for hdf5-metno) and redis-server (the plan cache), plus, for the
# tests, Debian's chromium (the HTML report is loaded in headless Chromium)
# and Python's zarr (the Zarr-interoperability test reads our store).
#   bash scripts/setup.sh          # build and run
#   bash scripts/setup.sh --test   # also what the tests need
set -euo pipefail
need=()
pkgs=(libhdf5-dev pkg-config redis-server)
[[ "${1:-}" == "--test" ]] && pkgs+=(chromium)
for pkg in "${pkgs[@]}"; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if ((${#need[@]})) && [[ "${CAPFARM_NO_INSTALL:-0}" == 1 ]]; then
  echo "capfarm setup: missing Debian packages ${need[*]}; CAPFARM_NO_INSTALL=1, so not installing them (the build or the tests will fail without them)" >&2
  need=()
fi
if ((${#need[@]})); then
  sudo=""; [[ $(id -u) -eq 0 ]] || sudo="sudo"
  echo "capfarm setup: installing ${need[*]} with ${sudo:-root} apt-get (libhdf5-dev, pkg-config: the results file; redis-server: the shared plan cache; chromium: the HTML report test). Set CAPFARM_NO_INSTALL=1 to skip." >&2
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need[@]}" >/dev/null
fi
if [[ "${1:-}" == "--test" ]]; then
  if [[ "${CAPFARM_NO_INSTALL:-0}" != 1 ]] && ! python3 -c 'import zarr, numpy; assert int(zarr.__version__.split(".")[0]) >= 3' 2>/dev/null; then
    echo "capfarm setup: installing Python zarr (v3) for the interoperability test" >&2
    python3 -m pip install -q 'zarr>=3' numpy
  fi
fi
command -v cargo >/dev/null || { echo "capfarm setup: cargo not found; install Rust (rustup)" >&2; exit 1; }
