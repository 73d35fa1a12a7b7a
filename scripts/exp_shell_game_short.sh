#!/usr/bin/env bash
# Shell game, a short recipe (towards the issue's 60-minute budget): is the long chain of runs 3-5 needed once
# the data exist? Every T starts from run 3's single-frame motor model (s1_t1: 600 steps on 120 demonstrations,
# the stand-in for a pretrained pi0.5) and trains ONE stage on run 5's 840 episodes (noisy demonstrations +
# DAgger rounds; sg_w7dg), history frames 7 apart. The data were recorded with the long chain's models as
# DAgger drivers, so this measures the training budget only, not the cost of making the data.
# DECIDE=N (variant "short2"): first N steps on the decision frames 9-14 only (batch 64, constant lr; run 3's
# stage 2ad, where the memory appeared), then the same one stage from there.
# Usage: [DECIDE=250] scripts/exp_shell_game_short.sh [run3_dir] [run5_dir] [seed] [T...]
set -euo pipefail
RUNS3=${1:-/work/runs3}
RUNS=${2:-/work/runs5}
SEED=${3:-0}
shift $(( $# > 3 ? 3 : $# )) || true
TS=${*:-1 3 5}
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
STEPS=${STEPS:-1500}
DECIDE=${DECIDE:-0}
NAME=$([ "$DECIDE" = 0 ] && echo short || echo short2)
. "$(dirname "$0")/shell_game_common.sh"  # MODEL, PY and finetune()
for T in $TS; do
  (
    INIT=$RUNS3/s1_t1/final
    if [ "$DECIDE" != 0 ]; then
      finetune "$RUNS/${NAME}d_t$T$SFX" "$INIT" "$RUNS/sg_w7dg" "$DECIDE" 20 9:15:100000 10 1000 \
          --delta 7 --lr 1e-3 --warmup 5 --min-lr-ratio 1.0 --batch-size 64
      INIT=$RUNS/${NAME}d_t$T$SFX/final
    fi
    finetune "$RUNS/${NAME}_t$T$SFX" "$INIT" "$RUNS/sg_w7dg" "$STEPS" 2 9:15:5 10 500 --delta 7 --lr 1e-3 --warmup 30
  ) &
done
wait
