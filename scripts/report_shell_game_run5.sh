#!/usr/bin/env bash
# Collects run 5's evaluations (scripts/exp_shell_game_window.sh, exp_shell_game_ablate.sh, exp_shell_game_eval.sh
# with INTERVAL=7 SUFFIX=_i7) into docs/results/shell_game_run5.{md,json,png}; the text above the table is
# $RUNS/notes_run5.md. Cells that were not evaluated are left out, unless KEEP=1: then the cells and training
# entries of the committed page that are not found again stay on it (the run directories are scratch space).
# Training seed 2 ran the whole chain from scratch (scripts/exp_shell_game.sh, _dart.sh, _window.sh with seed 2,
# all stages in one directory): its cells and every stage's training log are collected from the same $RUNS.
# The ablations of seed 2's chain trained from scratch on its data (exp_shell_game_chain.sh with DATA_FROM and EXTRA,
# each its own run directory, the same run names; the report's labels tell them apart): the arguments after the
# first, their cells and stage logs are collected the same way.
# Usage: [KEEP=1] scripts/report_shell_game_run5.sh [run5_dir] [ablation_dir...]
#   (session 26: /work/runs13 /work/runs14 /work/runs15 /work/runs16: causal inside a unit, δ=1, random intervals)
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-/work/runs5}
SEED2_DIRS=("$RUNS" "${@:2}")  # where seed 2's chain and its ablations (same run names) live
E=$RUNS/eval
EVALS=""
add() { [ -f "$1" ] && EVALS="$EVALS $1" || true; }
for stage in w7dg w7; do for c in t1 t3 t5s; do add "$E/${stage}_none_${c}_i7.json"; done; done
for c in t5x1 t5x3 t5x8 t5t t5j; do add "$E/w7dg_none_${c}_i7.json"; done          # cross-stream and cache
for c in t1 t3 t5s; do add "$E/w7dg_s1_none_${c}_i7.json"; done                       # training seed 1
for dir in "${SEED2_DIRS[@]}"; do  # training seed 2, from scratch (and its ablations)
  for c in t1 t3 t5s t5x1 t5j; do add "$dir/eval/w7dg_s2_none_${c}_i7.json"; done
  for c in t3 t5s; do add "$dir/eval/w7dg_s2_none_${c}_i1.json"; done  # the δ=1 ablation at its own spacing (SUFFIX=_i1 INTERVAL=1)
done
for c in t1 t5s; do add "$E/dg4_s2_none_${c}.json"; done  # seed 2 at run 4's end (every 5 frames; /work/runs13/dg4_cells.sh)
for s in short short2; do for c in t1 t3 t5s; do add "$E/${s}_none_${c}_i7.json"; done; done  # exp_shell_game_short.sh
for a in ab_bi ab_causal ab_d1 ab_rand; do for c in t3 t5s t5j; do add "$E/${a}_none_${c}_i7.json"; done; done
LOGS=""
add_log() { local dir=${2:-$RUNS}; [ -f "$dir/$1/final/model.safetensors" ] && LOGS="$LOGS $dir/$1/train_log.jsonl" || true; }
for d in w7_t1 w7_t3 w7_t5 w7dg_t1 w7dg_t3 w7dg_t5 w7_t1_s1 w7_t3_s1 w7_t5_s1 w7dg_t1_s1 w7dg_t3_s1 w7dg_t5_s1 \
         ab_bi_t3 ab_causal_t3 ab_bi_t5 ab_causal_t5 ab_d1_t5 ab_rand_t5 short_t1 short_t3 short_t5 short2_t1 short2_t5; do
  add_log "$d"
done
# seed 2's chain in order: stage 1, the one single-frame model every T starts from, then each stage per T
# (@ = T; exp_shell_game.sh names stage 2a2 "<2a's run>2")
add_log s1_t1_s2
for run in s2a_f_t@_s2 s2a_f_t@_s22 s2a_fx_t@_s2 s2a_fd_t@_s2 s2a_fm_t@_s2 dt_t@_s2 dt2_t@_s2 \
           dg_t@_s2 dg2_t@_s2 dg3_t@_s2 dg4_t@_s2 w7_t@_s2 w7dg_t@_s2; do
  for T in 1 3 5; do for dir in "${SEED2_DIRS[@]}"; do add_log "${run//@/$T}" "$dir"; done; done
done
# shellcheck disable=SC2086  # word splitting of the path lists is intended
${PY:-.venv/bin/python} -m streampi.experiments report --name shell_game_run5 --eval $EVALS --train-log $LOGS \
    --notes-file "$RUNS/notes_run5.md" ${KEEP:+--keep docs/results/shell_game_run5.json}
