#!/usr/bin/env bash
# Shell game, run 5: a longer memory window. Run 4's probes (docs/results/shell_game_run4.md) showed the
# closed loop's picks falling from 100 % at frame 25 to 62 % at frame 30, when the cue (frames <= 10) leaves
# the 20-frame window of T=5 frames 5 apart, while the reach lasts until frame ~45. Here the history frames
# are 7 apart (a 28-frame window for T=5) at the same cost per step; the policy is also called every 7 frames.
#  w7)   1000 steps from run 4's dg4 models on dg4's 720 episodes, fixed delta 7 (every T, same data and steps);
#  w7dg) DAgger at the new interval: 120 episodes (seeds 5000..) driven by w7's T=5 model every 7 frames and
#        labelled by the expert, added to the 720; 600 steps from w7.
# A second training seed (seed 1) repeats both stages from the same run-4 models (INIT_SFX="" : seed 0's
# dg4) with its own DAgger recording (seeds 5500..): it measures the spread of these last 1600 steps only.
# Usage: scripts/exp_shell_game_window.sh [run4_dir] [run5_dir] [seed] [T...]
set -euo pipefail
RUNS4=${1:-/work/runs4}
RUNS=${2:-/work/runs5}
SEED=${3:-0}
shift $(( $# > 3 ? 3 : $# )) || true
TS=${*:-1 3 5}
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
DELTA=${DELTA:-7}
STEPS=${STEPS:-1000}
STEPS2=${STEPS2:-600}
DAGGER=${DAGGER:-1}  # 0: stop after w7
INIT_SFX=${INIT_SFX-$SFX}  # which run-4 models to start from ("" = seed 0's)
mkdir -p "$RUNS"
. "$(dirname "$0")/shell_game_common.sh"  # MODEL, PY, finetune() and dagger_round()
W=w$DELTA
for T in $TS; do
  finetune "$RUNS/${W}_t$T$SFX" "$RUNS4/dg4_t$T$INIT_SFX/final" "$RUNS4/sg_dagger4" "$STEPS" 2 9:15:3 10 500 --delta "$DELTA" &
done
wait
[ "$DAGGER" = 1 ] || exit 0
DSK=$RUNS/sg_${W}dg$SFX
dagger_round "$DSK" "$RUNS4/sg_dagger4" "$RUNS/${W}_t5$SFX/final" $((5000 + 500 * SEED)) 120 none "$DELTA" "$RUNS/record_${W}dg$SFX.log"
for T in $TS; do
  finetune "$RUNS/${W}dg_t$T$SFX" "$RUNS/${W}_t$T$SFX/final" "$DSK" "$STEPS2" 2 9:15:3 10 300 --delta "$DELTA" &
done
wait
