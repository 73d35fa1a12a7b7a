#!/usr/bin/env bash
# Shell game, run 6: the first step towards the swap game. Every model so far saw only the no-shuffle game (swap set
# none); here one DAgger round on the 0-1 swap set ("easy": 3 patterns without a swap, 6 with one, each 1/9):
#  sw1) 240 episodes with 0-1 swaps (seeds 8000 + 500 * seed ..) driven by the run-5 T=5 model (w7dg) every 7 frames
#       and labelled by the expert, added to run 5's 840 episodes (no shuffle); every T fine-tuned 600 steps from its
#       own w7dg model on them, frames 7 apart, the targets of frames 9-25 (the no-swap and the one-swap release and
#       the reach after it) drawn 3 times as often.
#  DECIDE=1 then run 3's recipe for a new memory (stages 2ad, 2am) on the swap, from sw1:
#  sw1d) 250 steps on frames 20-25 of the one-swap episodes only (after the release at 19; at 7 frames apart each
#        such window holds an in-between frame of the swap, 19 and 26 do not), batch 64, constant lr 1e-3, flow
#        time ~ Beta(20, 1) (the decision is made near pure noise);
#  sw1m) 200 steps on every frame of every episode again (the decision stage forgets the reach), frames 9-25 20x,
#        flow time ~ Beta(4, 1).
#  ROUND2=1 (after DECIDE=1) one more DAgger round, as run 4's:
#  sw2)  240 more 0-1 swap episodes (seeds 8250 + 500 * seed ..) driven by sw1m's T=5 model, added to sw1's data;
#        every T 600 steps from its sw1m model, as sw1.
# A swap takes frames 12-19; history frames 7 apart hold one of its in-between frames 13-18 unless the target is
# frame 19 or 26 (the policy, called every 7 frames from frame 0, decides at 21: window 21, 14, 7, 0, 0), and a T=5
# window (28 frames) still reaches the cue (frames <= 10) there.
# FROM=STAGE (default w7dg, run 5's last stage) starts from another run's models STAGE_t<T> and its data sg_STAGE
# instead, e.g. FROM=bdg for a budget run (exp_shell_game_budget.sh: its first DAgger round's models and 360 episodes;
# session 37 on /work/runs29, training seed 3, the vision tower frozen from b2am there; here nothing is frozen).
# MODEL_EXTRA must be the one that run trained with (its prompt's tokenizer).
# Usage: [FROM=STAGE] [DECIDE=1 [ROUND2=1]] scripts/exp_shell_game_swaps.sh [run5_dir] [run6_dir] [seed] [T...]
#   (session 27: /work/runs13 /work/runs17 2 1 5; session 37: FROM=bdg, /work/runs29 /work/runs32 3 1 5)
set -euo pipefail
RUNS5=${1:-/work/runs5}
RUNS=${2:-/work/runs17}
SEED=${3:-0}
shift $(( $# > 3 ? 3 : $# )) || true
TS=${*:-1 3 5}
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
EPISODES=${EPISODES:-240}
STEPS=${STEPS:-600}
mkdir -p "$RUNS"
. "$(dirname "$0")/shell_game_common.sh"  # MODEL, PY, finetune() and dagger_round()
FROM=${FROM:-w7dg}
DS=$RUNS/sg_sw1$SFX
dagger_round "$DS" "$RUNS5/sg_$FROM$SFX" "$RUNS5/${FROM}_t5$SFX/final" $((8000 + 500 * SEED)) "$EPISODES" easy 7 "$RUNS/record_sw1$SFX.log"
for T in $TS; do
  finetune "$RUNS/sw1_t$T$SFX" "$RUNS5/${FROM}_t$T$SFX/final" "$DS" "$STEPS" 2 9:26:3 10 300 --delta 7 &
done
wait
[ "${DECIDE:-0}" = 1 ] || exit 0
for T in $TS; do
  (
    finetune "$RUNS/sw1d_t$T$SFX" "$RUNS/sw1_t$T$SFX/final" "$DS" 250 20 20:26:100000 10 1000 --delta 7 --where swaps==1 \
        --lr 1e-3 --warmup 5 --min-lr-ratio 1.0 --batch-size 64
    finetune "$RUNS/sw1m_t$T$SFX" "$RUNS/sw1d_t$T$SFX/final" "$DS" 200 4 9:26:20 10 200 --delta 7
  ) &
done
wait
[ "${ROUND2:-0}" = 1 ] || exit 0
dagger_round "$RUNS/sg_sw2$SFX" "$DS" "$RUNS/sw1m_t5$SFX/final" $((8250 + 500 * SEED)) "$EPISODES" easy 7 "$RUNS/record_sw2$SFX.log"
for T in $TS; do
  finetune "$RUNS/sw2_t$T$SFX" "$RUNS/sw1m_t$T$SFX/final" "$RUNS/sg_sw2$SFX" "$STEPS" 2 9:26:3 10 300 --delta 7 &
done
wait
