#!/usr/bin/env bash
# The reproduction study (issue 8): every study campaign under campaigns/ run in turn through
# `criticvla campaign run --resume` into ONE results store (default out/study.db), then the report
# (its "Reproduction" page: out/study_report/reproduction.html). Each campaign's wall time is
# appended to <db>.times.tsv. Interrupt it at any time: running it again runs only the jobs that
# have no result yet, campaign by campaign. Extra `campaign run` flags go after the script name.
#   bash scripts/study.sh [--workers N]      (STUDY_DB=path, STUDY_CAMPAIGNS="a b" to choose)
# CRITICVLA_BIN=path runs a frozen copy of the binary instead of building build/criticvla: a study
# that spans sessions then resumes with the very build it started with, whatever the tree becomes.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
bin=${CRITICVLA_BIN:-build/criticvla}
if [[ -z "${CRITICVLA_BIN:-}" ]]; then bash scripts/build.sh; fi
[[ -x "$bin" ]] || { echo "study: CRITICVLA_BIN=$bin is not an executable" >&2; exit 2; }
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
db=${STUDY_DB:-out/study.db}
# The main table first (it is also Table 2's Stage-1 / Full rows and the per-scenario gains), then
# the critic ablation's other rows and the core-set ablations.
campaigns=${STUDY_CAMPAIGNS:-"b2d220_main b2d220_critic_ablation core44_steps core44_noise core44_epochs"}
mkdir -p "$(dirname "$db")"
for c in $campaigns; do
  start=$(date +%s)
  "$bin" campaign run "campaigns/$c.toml" --db "$db" --resume --progress lines "$@"
  printf '%s\t%s\t%s\n' "$c" "$(($(date +%s) - start))" "$(date -u +%FT%TZ)" >> "$db.times.tsv"
done
"$bin" report --db "$db" --out "${db%.db}_report"
echo "report: ${db%.db}_report/index.html"
