#!/usr/bin/env bash
# Quick-start command 1: installs the dependencies, builds, and runs the main job.
# Until the CriticVLA engine and the campaign coordinator land, the main job is the smoke suite
# driven by the `cruise` baseline on local worker processes, one per core; results go to
# out/main/ (records/, b2d/, summary.txt). Pass extra `suite run` flags after the script name.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
bash scripts/build.sh
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
exec build/criticvla suite run --suite smoke --agent cruise --seeds 0,1,2 --out out/main "$@"
