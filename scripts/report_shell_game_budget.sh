#!/usr/bin/env bash
# Collects scripts/exp_shell_game_budget.sh's run into docs/results/shell_game_budget.{md,json,png}: the cells of bdg3
# and bdg2 (the third and second DAgger rounds, where they ran), bdg (the first) and bw (before the DAgger rounds), with bdg's T=5 model also run at T=3, tumbling and with the
# interval jittered when those cells were evaluated (exp_shell_game_eval.sh t5x3 t5t t5j), the cells evaluated with
# the arms held until the release where they were (eval --hold-until-turn, named <cell>_i7_hold), and every stage's
# training log (their wall times), for every (run_dir, seed) pair given; the text above the table is the first run
# directory's notes_budget.md (the script's budget_times.txt holds the whole run's laps). KEEP=1: the committed page's
# cells and training entries that are not given again stay on it (run directories that are gone, session 40).
# Usage: [NAME=page] [KEEP=1] scripts/report_shell_game_budget.sh [run_dir seed]...   (default page shell_game_budget; session 31: /work/runs20 0 /work/runs21 1 /work/runs22 2 /work/runs23 3 /work/runs24 4)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/shell_game_common.sh  # stage_logs
[ $# -gt 0 ] || set -- /work/runs20 0
[ $(( $# % 2 )) = 0 ] || { echo "usage: $0 [run_dir seed]..." >&2; exit 2; }
NOTES=$1/notes_budget.md
EVALS=""
LOGS=""
while [ $# -gt 0 ]; do
  RUNS=$1 SEED=$2
  shift 2
  SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
  for stage in bdg3 bdg2 bdg bw; do
    for c in t1 t3 t5s t5x1 t5x3 t5t t5j; do
      for f in "$RUNS/eval/${stage}${SFX}_none_${c}_i7.json" "$RUNS/eval/${stage}${SFX}_none_${c}_i7_hold.json"; do
        if [ -f "$f" ]; then EVALS="$EVALS $f"; fi
      done
    done
  done
  LOGS="$LOGS $(stage_logs "$RUNS" "$SFX" b1 b2a b2ax b2ad b2am bw bdg bdg2 bdg3)"
done
# shellcheck disable=SC2086  # word splitting of the path lists is intended
${PY:-.venv/bin/python} -m streampi.experiments report --name "${NAME:-shell_game_budget}" --eval $EVALS --train-log $LOGS \
    --notes-file "$NOTES" ${KEEP:+--keep "docs/results/${NAME:-shell_game_budget}.json"}
