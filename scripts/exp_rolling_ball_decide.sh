#!/usr/bin/env bash
# Rolling ball, the decision-frame stage: the lever that opened the shell game's memory gap (run 3's stage 2ad,
# docs/results/shell_game_run5.md), not tried on the ball before. From the models after three DAgger rounds
# (scripts/exp_main_table.sh with DAGGER=3: dg3_t<T>), each T trains on the same data (rball_dagger3) for
#  1) DECIDE=300 steps on the target frames 6-24 only (0.2-0.8 s: the expert commits to the crossing point at
#     0.2 s, the ball crosses after 0.9-1.7 s), flow time ~ Beta(20, 1), i.e. near pure noise, where the noisy
#     actions cannot give the crossing point away and only the frames can; batch 64, constant lr 1e-3;
#  2) STEPS=1200 steps on all frames with frames 6-24 drawn 5x as often, Beta(2, 1), lr 3e-4 with cosine decay;
# the paper's sampling in both (δ ~ U{3..7}, temporal masking of the earliest k ~ U{0..T-1} frames).
# Runs $RUNS/dec1_t<T><sfx> and dec_t<T><sfx>; cells $RUNS/eval/rball<sfx>_dec_t<T> (seeds 100000.., 100
# episodes, policy every 5 frames, sliding cache) and dec_t5x1 (the T=5 model run with one frame).
# The window comes from the task's timing, not from evaluation results.
# CPU only, one thread per run. Usage: scripts/exp_rolling_ball_decide.sh [run_dir] [seed] [T...]
set -euo pipefail
RUNS=${1:-/work/runs7}
SEED=${2:-0}
shift $(( $# > 2 ? 2 : $# )) || true
TS=${*:-1 5}
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
DECIDE=${DECIDE:-300}
STEPS=${STEPS:-1200}
. "$(dirname "$0")/shell_game_common.sh"  # MODEL (the 0.75 M-parameter tiny variant, front camera), PY
DS=$RUNS/rball_dagger3$SFX
BASE="--preset tiny --dataset $DS --val-episodes 10 --seed $SEED --overrides $MODEL --no-progress --augment --threads 1
      --val-every 300 --save-every 100 --resume"

# train OUT INIT FRAMES [flags...] (skipped when OUT is done)
train() {
  local out=$1 init=$2 frames=$3
  shift 3
  # shellcheck disable=SC2086  # $BASE is a list of flags
  [ -f "$out/final/model.safetensors" ] || $PY -m streampi.cli train $BASE --frames "$frames" --init "$init/final" "$@" \
      --out "$out" > "$out.log" 2>&1
}
for T in $TS; do
  (
    train "$RUNS/dec1_t$T$SFX" "$RUNS/dg3_t$T$SFX" "$T" --steps "$DECIDE" --focus 6:25:100000 --time-alpha 20 \
        --batch-size 64 --lr 1e-3 --warmup 5 --min-lr-ratio 1.0
    train "$RUNS/dec_t$T$SFX" "$RUNS/dec1_t$T$SFX" "$T" --steps "$STEPS" --focus 6:25:5 --time-alpha 2 \
        --batch-size 32 --lr 3e-4 --warmup 10
  ) &
done
wait
mkdir -p "$RUNS/eval"
# cell NAME RUN FRAMES: evaluate $RUNS/RUN/final into $RUNS/eval/rball<sfx>_NAME (skipped when done)
cell() {
  local out=$RUNS/eval/rball${SFX}_$1
  [ -f "$out.json" ] || $PY -m streampi.cli eval --checkpoint "$RUNS/$2/final" --frames "$3" --cache sliding \
      --task rolling_ball --workers 2 --no-progress --interval 5 --episodes 100 --seed 100000 --out "$out"
}
for T in $TS; do cell "dec_t$T" "dec_t$T$SFX" "$T"; done
case " $TS " in *" 5 "*) cell dec_t5x1 "dec_t5$SFX" 1 ;; esac
