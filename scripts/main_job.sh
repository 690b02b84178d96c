#!/usr/bin/env bash
# Quick-start command 1: installs the dependencies, builds, and runs the main job: the campaign
# campaigns/core44_main.toml (the 44-route core set, seed 0, with the shipped default model
# models/default.ckpt: Stage-1 only vs CriticVLA with one refinement step) on local worker
# processes, one per core, into the results store out/main.db, then writes the HTML report. It
# prints progress and a per-variant summary (DS / SR mean ± std over seeds). Running it again
# finishes an interrupted run (--resume: only jobs without a result run) or, once complete, prints
# the summary again. Extra `campaign run` flags go after the script name (e.g. --workers 1).
# A store planned with other weights (models/default.ckpt has changed since) is refused, naming
# agent.model_digest: move out/main.db away to run the new model.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
bash scripts/build.sh
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
build/criticvla campaign run campaigns/core44_main.toml --db out/main.db --resume "$@"
# The static HTML report of everything in the database (open out/report/index.html).
build/criticvla report --db out/main.db --out out/report
echo "report: out/report/index.html"
