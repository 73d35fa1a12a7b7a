#!/usr/bin/env bash
# Evaluate the shell-game checkpoints of scripts/exp_shell_game.sh and collect the results.
# Evaluation seeds 100000.. (recording used 0..159); 50 episodes per cell; touch level, 0-1 swaps.
# Usage: scripts/exp_shell_game_eval.sh [run_dir] [episodes] [workers] [cells...]
#   cells: t1 (T=1 model), t5s (T=5 sliding), t5t (T=5 tumbling), t5x1 / t5x3 (T=5 model at T=1 / 3),
#          t5j (T=5 sliding, interval jitter U{3..7}); default: t1 t5s t5t
set -euo pipefail
RUNS=${1:-/work/runs}
N=${2:-50}
W=${3:-2}
shift $(( $# > 3 ? 3 : $# )) || true
CELLS=${*:-t1 t5s t5t}
PY=${PY:-.venv/bin/python}
CK=${CK:-ft}  # which fine-tuned pair: ft (150 steps) or ft600 (600 steps), see exp_shell_game.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
OPTS="--task shell_game --episodes $N --workers $W --option level=touch --option swaps=easy --no-progress"
for cell in $CELLS; do
  case $cell in
    t1)   $PY -m streampi.cli eval --checkpoint "$RUNS/sg_${CK}_t1/final" $OPTS --frames 1 --cache tumbling --out "$RUNS/eval/${CK}_t1_T1" ;;
    t5s)  $PY -m streampi.cli eval --checkpoint "$RUNS/sg_${CK}_t5/final" $OPTS --frames 5 --cache sliding --out "$RUNS/eval/${CK}_t5_T5_sliding" ;;
    t5t)  $PY -m streampi.cli eval --checkpoint "$RUNS/sg_${CK}_t5/final" $OPTS --frames 5 --cache tumbling --out "$RUNS/eval/${CK}_t5_T5_tumbling" ;;
    t5x1) $PY -m streampi.cli eval --checkpoint "$RUNS/sg_${CK}_t5/final" $OPTS --frames 1 --cache tumbling --out "$RUNS/eval/${CK}_t5_T1" ;;
    t5x3) $PY -m streampi.cli eval --checkpoint "$RUNS/sg_${CK}_t5/final" $OPTS --frames 3 --cache sliding --out "$RUNS/eval/${CK}_t5_T3_sliding" ;;
    t5j)  $PY -m streampi.cli eval --checkpoint "$RUNS/sg_${CK}_t5/final" $OPTS --frames 5 --cache sliding --jitter --out "$RUNS/eval/${CK}_t5_T5_sliding_jitter" ;;
    *) echo "unknown cell $cell" >&2; exit 2 ;;
  esac
done
