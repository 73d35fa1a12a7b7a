#!/usr/bin/env bash
# Rolling ball main table: single-frame baseline (T=1) vs StreamPI (T=3, T=5), same data, same steps.
# A ball rolls at the arms at a random speed and heading; one frame shows where it is, not where it goes
# (sim/tasks/rolling_ball.py). Success: a gripper meets it before it passes the arms.
#  0) 240 expert episodes (recording seeds from 10000*SEED; episodes whose perturbed expert failed are
#     dropped and replaced), lossless x264, DART-style joint noise 0.02 rad, 2.5 s at 30 fps;
#  A) a single-frame model (T=1) from scratch, $STEPS_A steps, shared by every T (the paper fine-tunes
#     StreamPI from a single-frame model), checked on the selection seeds 300000.. ($SELECT episodes);
#  B) from A, each T for $STEPS_B steps with the paper's sampling: history gaps delta ~ U{3..7} and temporal
#     masking of the earliest k ~ U{0..T-1} frames (the train defaults);
#  E) evaluation on seeds 100000.. ($EPISODES episodes per cell), policy every 5 frames (sliding cache);
#     the T=5 model also at T=1 (cross-stream) and with the tumbling cache;
#  V) ablations ($VARIANTS): stage B at T=5 with one change each: causal (causal attention inside a unit),
#     d1 (fixed history gap 1, i.e. the last 5 consecutive frames).
# CPU only. Usage: scripts/exp_rolling_ball.sh [run_dir] [seed] [T... | none]   (none: only the $VARIANTS)
set -euo pipefail
RUNS=${1:-/work/runs7}
SEED=${2:-0}
shift $(( $# > 2 ? 2 : $# )) || true
TS=${*:-1 3 5}
[ "$TS" = none ] && TS=""
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
STEPS_A=${STEPS_A:-3000}
STEPS_B=${STEPS_B:-1500}
EPISODES=${EPISODES:-100}
SELECT=${SELECT:-30}
mkdir -p "$RUNS/eval"
. "$(dirname "$0")/shell_game_common.sh"  # MODEL (the 0.75 M-parameter tiny variant, front camera), PY
DS=$RUNS/rball_ds$SFX
BASE="--preset tiny --dataset $DS --val-episodes 10 --seed $SEED --overrides $MODEL --no-progress --batch-size 32 --augment"

[ -f "$DS/meta/info.json" ] || $PY -m streampi.cli record --task rolling_ball --episodes 240 --out "$DS" --workers 2 \
    --seed $((10000 * SEED)) --codec libx264 --crf 0 --perturb-std 0.02 --perturb-gripper-std 0.002 \
    --instruction "stop the ball" > "$RUNS/record$SFX.log" 2>&1

A=$RUNS/a_t1$SFX
[ -f "$A/final/model.safetensors" ] || $PY -m streampi.cli train $BASE --threads 2 --frames 1 --steps "$STEPS_A" \
    --lr 7e-4 --warmup 30 --val-every 500 --save-every 500 --resume --out "$A" > "$A.log" 2>&1
EVAL="--task rolling_ball --workers 2 --no-progress --interval 5"
[ -f "$RUNS/eval/sel_a$SFX.json" ] || $PY -m streampi.cli eval --checkpoint "$A/final" --frames 1 $EVAL \
    --episodes "$SELECT" --seed 300000 --out "$RUNS/eval/sel_a$SFX"

# stage OUT FRAMES STEPS [train flags...]: one run from A in the background (skipped when OUT is done)
stage() {
  local out=$1 frames=$2 steps=$3
  shift 3
  [ -f "$out/final/model.safetensors" ] || $PY -m streampi.cli train $BASE --threads 1 --frames "$frames" --init "$A/final" \
      --steps "$steps" --lr 3e-4 --warmup 10 --val-every 500 --save-every 250 --resume "$@" --out "$out" > "$out.log" 2>&1 &
}
# cell NAME RUN FRAMES CACHE: evaluate $RUNS/RUN/final into $RUNS/eval/rball<seed>_NAME (skipped when done)
cell() {
  local out=$RUNS/eval/rball${SFX}_$1
  [ -f "$out.json" ] || $PY -m streampi.cli eval --checkpoint "$RUNS/$2/final" --frames "$3" --cache "$4" $EVAL \
      --episodes "$EPISODES" --seed 100000 --out "$out"
}

for T in $TS; do stage "$RUNS/b_t$T$SFX" "$T" "$STEPS_B"; done
for v in ${VARIANTS:-}; do
  case $v in
    causal) stage "$RUNS/b_causal$SFX" 5 "$STEPS_B" --intra-unit causal ;;
    d1) stage "$RUNS/b_d1$SFX" 5 "$STEPS_B" --interval fixed --delta 1 ;;
    *) echo "unknown variant $v" >&2; exit 2 ;;
  esac
done
wait
for T in $TS; do cell "t$T" "b_t$T$SFX" "$T" sliding; done
case " $TS " in *" 5 "*) cell t5x1 "b_t5$SFX" 1 sliding; cell t5x3 "b_t5$SFX" 3 sliding; cell t5t "b_t5$SFX" 5 tumbling ;; esac
for v in ${VARIANTS:-}; do cell "$v" "b_$v$SFX" 5 sliding; done
