#!/usr/bin/env bash
# Quick-start command 2: installs the dependencies, builds, and runs every test under ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
bash scripts/build.sh
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
# Networks compiled by the tests go to a private cache, so a run never depends on an old one.
export CRITICVLA_CACHE=${CRITICVLA_CACHE:-$(mktemp -d /tmp/criticvla-test-cache.XXXXXX)}
ctest --test-dir "${BUILD_DIR:-build}" --output-on-failure -j "$(nproc)"
