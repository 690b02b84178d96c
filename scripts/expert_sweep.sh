#!/usr/bin/env bash
# Runs the privileged expert over b2d220 (one seed) route by route and prints the
# Success Rate, the Driving Score and every failing route with its status and infractions.
#   scripts/expert_sweep.sh [--seed N] [--routes "0 1 2"] [--jobs J] [--out DIR] [--agent A]
# Success (Bench2Drive) = status Completed/Perfect and no infraction other than min speed.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${CRITICVLA_BIN:-build/criticvla}
SEED=0; ROUTES=$(seq 0 219); JOBS=1; OUT=""; AGENT=expert
while [[ $# -gt 0 ]]; do
  case "$1" in
    --seed) SEED=$2; shift 2;;
    --routes) ROUTES=$2; shift 2;;
    --jobs) JOBS=$2; shift 2;;
    --out) OUT=$2; shift 2;;
    --agent) AGENT=$2; shift 2;;
    *) echo "unknown option $1" >&2; exit 2;;
  esac
done
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo} OPENBLAS_NUM_THREADS=1
[[ -n "$OUT" ]] || OUT=$(mktemp -d /tmp/expert_sweep.XXXXXX)
mkdir -p "$OUT"
printf '%s\n' $ROUTES | xargs -P "$JOBS" -I{} sh -c \
  "'$BIN' route run --suite b2d220 --route {} --agent '$AGENT' --seed '$SEED' --json > '$OUT/{}.json' 2> '$OUT/{}.err' || true"
jq -s -r '
  def ok: (.status == "Completed" or .status == "Perfect") and
          ([.infractions | to_entries[] | select(.key != "min_speed_infractions") | .value[]] | length == 0);
  map(select(.index != null)) as $r |
  ($r | length) as $n |
  "routes  \($n)",
  "SR      \((100 * ($r | map(select(ok)) | length) / $n * 100 | round) / 100)",
  "DS      \((($r | map(.scores.score_composed) | add) / $n * 100 | round) / 100)",
  "failing \($r | map(select(ok | not)) | length)",
  ($r | sort_by(.index)[] | select(ok | not) |
    "  \(.index) \(.criticvla.scenario_type) [\(.status)] DS=\(.scores.score_composed * 100 | round / 100) " +
    ([.infractions | to_entries[] | select(.key != "min_speed_infractions" and (.value | length) > 0) |
      "\(.key): \(.value | map(.[0:90]) | join(" | "))"] | join("; ")))
' "$OUT"/*.json
missing=$(for r in $ROUTES; do [[ -s "$OUT/$r.json" ]] || echo -n "$r "; done)
[[ -z "$missing" ]] || echo "no result (crashed?): $missing"
echo "results in $OUT"
