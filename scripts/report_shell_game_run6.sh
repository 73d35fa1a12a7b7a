#!/usr/bin/env bash
# Collects run 6 (scripts/exp_shell_game_swaps.sh: the first step towards the swap game) into
# docs/results/shell_game_run6.{md,json,png}: the 0-1 swap cells of the run-5 models it starts from (before), of the
# DAgger round sw1 and, with DECIDE=1, of sw1m (every 7 frames, SWAPS=easy SUFFIX=_i7), and the training logs; the text
# above the table is $RUNS/notes_run6.md. With ROUND2=1 it also has sw2's; cells evaluated with the arms held
# (HOLD=1 exp_shell_game_eval.sh, <cell>_i7_hold) where there are any. FROM=STAGE: the swap run started from
# STAGE's models (exp_shell_game_swaps.sh's FROM), whose 0-1 swap cells are the "before"; NAME: the page's name.
# Usage: [FROM=STAGE] [NAME=page] scripts/report_shell_game_run6.sh [run5_dir] [run6_dir] [seed]
#   (session 27: /work/runs13 /work/runs17 2; session 37: FROM=bdg NAME=shell_game_budget_swaps, /work/runs29 /work/runs32 3)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/shell_game_common.sh  # stage_logs
RUNS5=${1:-/work/runs5}
RUNS=${2:-/work/runs17}
SEED=${3:-0}
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
FROM=${FROM:-w7dg}
NAME=${NAME:-shell_game_run6}
EVALS=""
for c in t1 t3 t5s; do
  for f in "$RUNS5/eval/$FROM${SFX}_easy_${c}_i7.json" "$RUNS"/eval/{sw1,sw1m,sw2}"${SFX}_easy_${c}"{_i7,_i7_hold}.json; do
    [ -f "$f" ] && EVALS="$EVALS $f"
  done
done
LOGS=$(stage_logs "$RUNS" "$SFX" sw1 sw1d sw1m sw2)
# shellcheck disable=SC2086  # word splitting of the path lists is intended
${PY:-.venv/bin/python} -m streampi.experiments report --name "$NAME" --eval $EVALS --train-log $LOGS \
    --notes-file "$RUNS/notes_run6.md"
