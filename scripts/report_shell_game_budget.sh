#!/usr/bin/env bash
# Collects scripts/exp_shell_game_budget.sh's run into docs/results/shell_game_budget.{md,json,png}: the cells of bdg
# (the final stage) and bw (before the DAgger round), with bdg's T=5 model also run at T=3, tumbling and with the
# interval jittered when those cells were evaluated (exp_shell_game_eval.sh t5x3 t5t t5j), and every stage's
# training log (their wall times); the text above
# the table is $RUNS/notes_budget.md (the script's budget_times.txt holds the whole run's laps).
# Usage: scripts/report_shell_game_budget.sh [run_dir] [seed]   (session 28: /work/runs20 0)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/shell_game_common.sh  # stage_logs
RUNS=${1:-/work/runs20}
SEED=${2:-0}
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
EVALS=""
for stage in bdg bw; do
  for c in t1 t3 t5s t5x1 t5x3 t5t t5j; do
    f="$RUNS/eval/${stage}${SFX}_none_${c}_i7.json"
    [ -f "$f" ] && EVALS="$EVALS $f"
  done
done
LOGS=$(stage_logs "$RUNS" "$SFX" b1 b2a b2ax b2ad b2am bw bdg)
# shellcheck disable=SC2086  # word splitting of the path lists is intended
${PY:-.venv/bin/python} -m streampi.experiments report --name shell_game_budget --eval $EVALS --train-log $LOGS \
    --notes-file "$RUNS/notes_budget.md"
