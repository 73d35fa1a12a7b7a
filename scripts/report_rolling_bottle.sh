#!/usr/bin/env bash
# Collects the rolling-bottle evaluations of scripts/exp_rolling_bottle.sh (both training seeds, the ablation
# variants if run) into docs/results/rolling_bottle.{md,json,png}; the text above the table is $RUNS/notes_rb.md.
# Cells that were not evaluated are left out. Usage: scripts/report_rolling_bottle.sh [run_dir]
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-/work/runs6}
export MUJOCO_GL=${MUJOCO_GL:-egl}  # the report rebuilds old episodes' roll lengths in the simulator
EVALS=""
LOGS=""
for sfx in "" _s1; do
  for w in "" w_; do  # front camera only; with the wrist cameras (VIEWS=3)
    for c in t1 t3 t5 t5x1 t5x3 t5t t5j t1_b2 t3_b2 t5_b2; do
      for l in "" _lift; do  # strict executor; with the table lift (LIFT=...)
        [ -f "$RUNS/eval/rb${sfx}_$w$c$l.json" ] && EVALS="$EVALS $RUNS/eval/rb${sfx}_$w$c$l.json"
      done
    done
  done
  for d in a_t1 a2_t1 b_t1 b_t3 b_t5 b2_t1 b2_t3 b2_t5 aw_t1 bw_t1 bw_t3 bw_t5 bw2_t1 bw2_t3 bw2_t5; do
    [ -f "$RUNS/$d$sfx/final/model.safetensors" ] && LOGS="$LOGS $RUNS/$d$sfx/train_log.jsonl"
  done
done
for v in causal d1 fixed; do  # VARIANTS of exp_rolling_bottle.sh (seed 0), front camera / with wrists
  for w in "" w_; do
    for l in "" _lift; do [ -f "$RUNS/eval/rb_$w$v$l.json" ] && EVALS="$EVALS $RUNS/eval/rb_$w$v$l.json"; done
  done
  for b in b bw; do [ -f "$RUNS/${b}_$v/final/model.safetensors" ] && LOGS="$LOGS $RUNS/${b}_$v/train_log.jsonl"; done
done
# shellcheck disable=SC2086  # word splitting of the path lists is intended
${PY:-.venv/bin/python} -m streampi.experiments report --name rolling_bottle --eval $EVALS --train-log $LOGS \
    --notes-file "$RUNS/notes_rb.md"
