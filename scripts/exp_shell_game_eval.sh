#!/usr/bin/env bash
# Evaluate the shell-game checkpoints of scripts/exp_shell_game.sh / exp_shell_game_dart.sh ($STAGE) in the simulator.
# Evaluation seeds 100000.. by default (recording used 0..119); touch level, swap set $SWAPS; the policy runs every
# 5 frames, the ChunkExecutor at 200 Hz in between.
# A cell that has its result JSON is kept (a finished result is never overwritten by accident): SKIP_DONE=0 reruns it.
# Usage: [SKIP_DONE=0] [HOLD=1] scripts/exp_shell_game_eval.sh [run_dir] [episodes] [workers] [cells...]
#   cells: t1 (T=1 model at T=1), t3 (T=3 model, sliding), t5s / t5t (T=5 model, sliding / tumbling cache),
#          t5x1 / t5x3 / t5x8 / t5x10 (T=5 model run at T=1 / 3 / 8 / 10: cross-stream), t5j (T=5 sliding, interval jitter U{3..7});
#          a cell name may carry a run tag after a colon (t5s:_causal evaluates s2b_causal_t5)
set -euo pipefail
RUNS=${1:-/work/runs3}
N=${2:-50}
W=${3:-2}
shift $(( $# > 3 ? 3 : $# )) || true
CELLS=${*:-t1 t3 t5s t5t t5x1 t5x3}
PY=${PY:-.venv/bin/python}
STAGE=${STAGE:-s2b}   # which checkpoints: $RUNS/${STAGE}<tag>_t<T>/final
SWAPS=${SWAPS:-easy}  # evaluation swap set: none (no shuffle) or easy (0-1 swaps)
INTERVAL=${INTERVAL:-5}  # frames between policy calls = the history spacing in the cache (run 5: 7)
EVAL_SEED=${EVAL_SEED:-100000}  # first episode seed: 100000.. evaluation, 300000.. selection (choosing a stage)
SUFFIX=${SUFFIX:-}  # appended to the result names, e.g. _i7 or _sel
SEED_SFX=${SEED_SFX:-}  # training seed of the checkpoints: _s1 evaluates ${STAGE}_t<T>_s1
SKIP_DONE=${SKIP_DONE:-1}  # a cell whose result JSON is already there is not run again; SKIP_DONE=0 reruns it
HOLD=${HOLD:-0}  # 1: the arms hold their start pose until the release (eval --hold-until-turn), results named <cell>SUFFIX_hold
export MUJOCO_GL=${MUJOCO_GL:-egl}
OPTS="--task shell_game --episodes $N --workers $W --option level=touch --option swaps=$SWAPS --no-progress --interval $INTERVAL --seed $EVAL_SEED"
mkdir -p "$RUNS/eval"
for spec in $CELLS; do
  cell=${spec%%:*}; tag=$([ "$spec" = "$cell" ] && echo "" || echo "${spec#*:}")
  ck() { echo "$RUNS/${STAGE}${tag}_t$1$SEED_SFX/final"; }
  case $cell in
    t1)   args="--checkpoint $(ck 1) --frames 1 --cache tumbling" ;;
    t3)   args="--checkpoint $(ck 3) --frames 3 --cache sliding" ;;
    t5s)  args="--checkpoint $(ck 5) --frames 5 --cache sliding" ;;
    t5t)  args="--checkpoint $(ck 5) --frames 5 --cache tumbling" ;;
    t5x1) args="--checkpoint $(ck 5) --frames 1 --cache tumbling" ;;
    t5x3) args="--checkpoint $(ck 5) --frames 3 --cache sliding" ;;
    t5x8) args="--checkpoint $(ck 5) --frames 8 --cache sliding" ;;
    t5x10) args="--checkpoint $(ck 5) --frames 10 --cache sliding" ;;
    t5j)  args="--checkpoint $(ck 5) --frames 5 --cache sliding --jitter" ;;
    *) echo "unknown cell $cell" >&2; exit 2 ;;
  esac
  out="$RUNS/eval/${STAGE}${tag}${SEED_SFX}_${SWAPS}_${cell}${SUFFIX}"
  if [ "$HOLD" = 1 ]; then out="${out}_hold"; args="$args --hold-until-turn"; fi
  [ "$SKIP_DONE" = 1 ] && [ -f "$out.json" ] && continue
  $PY -m streampi.cli eval $args $OPTS --out "$out"
done
