#!/usr/bin/env bash
# Rolling bottle main table: single-frame baseline (T=1) vs StreamPI (T=3, T=5), same data, same steps.
# The bottle rolls for up to ~1.8 s at a random speed and heading; one frame shows where it is, not where it goes.
#  0) 240 expert episodes (recording seeds from 10000*SEED; episodes whose perturbed expert failed are
#     dropped and replaced), lossless x264, DART-style joint noise 0.02 rad;
#  A) a single-frame model (T=1) from scratch, $STEPS_A steps at lr 7e-4, then A2: $STEPS_A2 more at lr 5e-4,
#     shared by every T (the paper fine-tunes StreamPI from a single-frame model). A alone reached no bottle
#     (0 of 20 selection episodes, closest approach 5-21 cm), so A2 was added;
#  B) from A, each T for $STEPS_B steps with the paper's sampling: history gaps delta ~ U{3..7} and temporal
#     masking of the earliest k ~ U{0..T-1} frames (the train defaults);
#  E) evaluation on seeds 100000.. ($EPISODES episodes per cell), policy every 5 frames (sliding cache);
#     the T=5 model also at T=1 and with the tumbling cache;
#  B2) (STEPS_B2 > 0, the T list given) $STEPS_B2 more steps of B for each T: does a gap open with training?
#     Evaluated as cells <T>_b2;
#  W) (VIEWS=3) the two wrist cameras join the front one. The weights take any number of views (each goes
#     through the same ViT), so AW trains the single-frame model $STEPS_W more steps from A2 with 3 views,
#     evaluates it on the selection seeds 300000.. ($SELECT episodes), and stages B, B2 and V start from AW
#     instead of A2 with 3 views; their runs are named bw_*, their cells w_*;
#  L) (LIFT=<m>, e.g. 0.02) every evaluation with the executor's table lift: a knot that puts only a gripper
#     into the table is raised up to LIFT metres instead of the chunk being refused (the grasp across a lying
#     bottle leaves the fingertips 8 mm above the table). Cells get the suffix _lift;
#  V) ablations ($VARIANTS, seed 0): stage B at T=5 with one change each: causal (causal attention inside a
#     unit), d1 (fixed history gap 1, i.e. the last 5 consecutive frames), fixed (fixed gap 5, no masking).
# CPU only. Usage: scripts/exp_rolling_bottle.sh [run_dir] [seed] [T... | none]   (none: only the $VARIANTS)
set -euo pipefail
RUNS=${1:-/work/runs6}
SEED=${2:-0}
shift $(( $# > 2 ? 2 : $# )) || true
TS=${*:-1 3 5}
[ "$TS" = none ] && TS=""
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
STEPS_A=${STEPS_A:-1500}
STEPS_A2=${STEPS_A2:-4000}
STEPS_B=${STEPS_B:-1500}
STEPS_B2=${STEPS_B2:-0}
EPISODES=${EPISODES:-100}
VIEWS=${VIEWS:-1}
STEPS_W=${STEPS_W:-2000}
SELECT=${SELECT:-30}
LIFT=${LIFT:-0}
LIFT_FLAGS="" LSFX=""
[ "$LIFT" != 0 ] && LIFT_FLAGS="--table-lift $LIFT" LSFX=_lift
mkdir -p "$RUNS/eval"
. "$(dirname "$0")/shell_game_common.sh"  # MODEL (the 0.75 M-parameter tiny variant), PY
DS=$RUNS/rb_ds$SFX
BASE="--preset tiny --dataset $DS --val-episodes 10 --seed $SEED --overrides $MODEL --no-progress --batch-size 32 --augment"

# "pick up bottle": the tiny model's 56 prompt slots hold 40 state/format tokens + 16 characters
[ -f "$DS/meta/info.json" ] || $PY -m streampi.cli record --task rolling_bottle --episodes 240 --out "$DS" --workers 2 \
    --seed $((10000 * SEED)) --codec libx264 --crf 0 --perturb-std 0.02 --perturb-gripper-std 0.002 \
    --instruction "pick up bottle" > "$RUNS/record$SFX.log" 2>&1

A=$RUNS/a_t1$SFX
[ -f "$A/final/model.safetensors" ] || $PY -m streampi.cli train $BASE --threads 1 --frames 1 --steps "$STEPS_A" \
    --lr 7e-4 --warmup 30 --val-every 250 --save-every 250 --out "$A" > "$A.log" 2>&1
A2=$RUNS/a2_t1$SFX
[ -f "$A2/final/model.safetensors" ] || $PY -m streampi.cli train $BASE --threads 1 --frames 1 --steps "$STEPS_A2" \
    --lr 5e-4 --warmup 20 --val-every 500 --save-every 500 --init "$A/final" --resume --out "$A2" > "$A2.log" 2>&1

INIT=$A2 B=b W="" VIEW_FLAGS=""
if [ "$VIEWS" = 3 ]; then
  VIEW_FLAGS="--overrides ${MODEL/num_views=1/num_views=3}"  # argparse keeps the last --overrides
  AW=$RUNS/aw_t1$SFX
  # shellcheck disable=SC2086  # $VIEW_FLAGS is a list of flags
  [ -f "$AW/final/model.safetensors" ] || $PY -m streampi.cli train $BASE $VIEW_FLAGS --threads 1 --frames 1 \
      --steps "$STEPS_W" --lr 5e-4 --warmup 20 --val-every 500 --save-every 500 --init "$A2/final" --resume \
      --out "$AW" > "$AW.log" 2>&1
  # shellcheck disable=SC2086  # $LIFT_FLAGS is a list of flags
  [ -f "$RUNS/eval/sel_aw$SFX$LSFX.json" ] || $PY -m streampi.cli eval --checkpoint "$AW/final" --frames 1 --task rolling_bottle \
      --episodes "$SELECT" --workers 2 --no-progress --interval 5 --seed 300000 $LIFT_FLAGS --out "$RUNS/eval/sel_aw$SFX$LSFX"
  INIT=$AW B=bw W=w_
elif [ "$VIEWS" != 1 ]; then
  echo "VIEWS is 1 (front camera) or 3 (front + wrists), not $VIEWS" >&2; exit 2
fi

# stage OUT FRAMES INIT STEPS [train flags...]: one run in the background from INIT (skipped when OUT is done)
stage() {
  local out=$1 frames=$2 init=$3 steps=$4
  shift 4
  [ -f "$out/final/model.safetensors" ] || $PY -m streampi.cli train $BASE --threads 1 --frames "$frames" --init "$init" \
      --steps "$steps" --lr 3e-4 --warmup 10 --val-every 500 --save-every 250 $VIEW_FLAGS "$@" --out "$out" > "$out.log" 2>&1 &
}
OPTS="--task rolling_bottle --episodes $EPISODES --workers 2 --no-progress --interval 5 --seed 100000"
OPTS="$OPTS $LIFT_FLAGS"
# cell NAME RUN FRAMES CACHE [eval flags...]: evaluate $RUNS/RUN/final into $RUNS/eval/rb<seed>_NAME<lift> (skipped when done)
cell() {
  local out=$RUNS/eval/rb${SFX}_$1$LSFX
  [ -f "$out.json" ] || $PY -m streampi.cli eval --checkpoint "$RUNS/$2/final" --frames "$3" --cache "$4" "${@:5}" \
      $OPTS --out "$out"
}

for T in $TS; do stage "$RUNS/${B}_t$T$SFX" "$T" "$INIT/final" "$STEPS_B"; done
wait
for T in $TS; do cell "${W}t$T" "${B}_t$T$SFX" "$T" sliding; done
case " $TS " in *" 5 "*) cell "${W}t5x1" "${B}_t5$SFX" 1 tumbling; cell "${W}t5t" "${B}_t5$SFX" 5 tumbling ;; esac

if [ "$STEPS_B2" -gt 0 ]; then
  for T in $TS; do stage "$RUNS/${B}2_t$T$SFX" "$T" "$RUNS/${B}_t$T$SFX/final" "$STEPS_B2"; done
  wait
  for T in $TS; do cell "${W}t${T}_b2" "${B}2_t$T$SFX" "$T" sliding; done
fi

for v in ${VARIANTS:-}; do
  case $v in
    causal) flags="--intra-unit causal" ;;
    d1) flags="--interval fixed --delta 1" ;;
    fixed) flags="--interval fixed --delta 5 --mask none" ;;
    *) echo "unknown variant $v" >&2; exit 2 ;;
  esac
  # shellcheck disable=SC2086  # $flags is a list of flags
  stage "$RUNS/${B}_$v$SFX" 5 "$INIT/final" "$STEPS_B" $flags
done
wait
for v in ${VARIANTS:-}; do cell "$W$v" "${B}_$v$SFX" 5 sliding; done
