#!/usr/bin/env bash
# Quick-start command 1: installs the dependencies, builds, and runs the main job: the campaign
# campaigns/smoke.toml (the smoke suite x seeds 0, 1, 2 x agent.speed 6 | 8, cruise baseline) on
# local worker processes, one per core, into the results store out/main.db. It prints a line per
# route and a per-variant summary (DS / SR mean ± std over seeds). Running it again finishes an
# interrupted run (--resume: only jobs without a result run) or, once complete, prints the summary
# again. Extra `campaign run` flags go after the script name (e.g. --workers 1).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
bash scripts/build.sh
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
build/criticvla campaign run campaigns/smoke.toml --db out/main.db --resume "$@"
# The static HTML report of everything in the database (open out/report/index.html).
build/criticvla report --db out/main.db --out out/report
echo "report: out/report/index.html"
