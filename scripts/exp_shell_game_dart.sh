#!/usr/bin/env bash
# Shell game, run 4: the run-3 models (scripts/exp_shell_game.sh, stage 2am) fine-tuned on demonstrations
# recorded with noise injection (record --perturb-std, DART-style), so that the policy's own drift from
# the ready pose before the release is something the data has shown, with the expert's labels pulling the
# arms back. Same data, steps and settings for every T. CPU only, 1 torch thread per run.
#  dt)  400 steps on 90 noisy demos: decision frames 9-14 20x as often, flow time ~ Beta(8, 1) (near pure noise,
#       where the loss depends on the cue);
#  dt2) 1000 steps on 240 noisy demos (the 90 + 150 more seeds): decision frames 5x, Beta(2, 1): the low-noise end
#       of the flow is where the reach gets precise, and dt's probe lost the cup mid-reach (docs/results).
#  dg)  DAgger: 120 episodes in which dt2's T=5 model moves the arms and the expert labels (record --driver),
#       added to the 240; 600 steps from dt2 for every T on the same 360 episodes (the closed loop changed its
#       mind mid-reach, in states the demonstrations never visit);
#  dg2, dg3, ...) DAgger again ($ROUNDS rounds in all): 120 episodes driven by the previous stage's T=5 model
#       (seeds 1000k..), 600 steps from the previous stage.
# Usage: scripts/exp_shell_game_dart.sh [run3_dir] [run4_dir] [seed] [T...]
set -euo pipefail
RUNS3=${1:-/work/runs3}
RUNS=${2:-/work/runs4}
SEED=${3:-0}
shift $(( $# > 3 ? 3 : $# )) || true
TS=${*:-1 3 5}
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
DS=$RUNS/sg_dart
PERTURB=${PERTURB:-0.03}       # [rad] executed joint offset std (the policy drifted ~0.01-0.05 rad in run 3)
INIT=${INIT:-s2a_fm}           # run-3 stage to start from
STEPS=${STEPS:-400}
STEPS2=${STEPS2:-1000}
STEPS3=${STEPS3:-600}
ROUNDS=${ROUNDS:-2}            # DAgger rounds (the committed results: see docs/results/shell_game_run4.md)
EXTRA=${EXTRA:-}               # e.g. "--interval random --mask sample" (the paper's sampling)
TAG=${TAG:-}
mkdir -p "$RUNS"
. "$(dirname "$0")/shell_game_common.sh"  # MODEL, PY, finetune() and dagger_round()
# 90 episodes without shuffles (seeds 0..), lossless x264 so training frames match live renders closely
[ -f "$DS/meta/info.json" ] || $PY -m streampi.cli record --task shell_game --episodes 90 --out "$DS" --workers 2 \
    --option swaps=none --option level=touch --instruction "find the ball" --codec libx264 --crf 0 \
    --perturb-std "$PERTURB" --perturb-gripper-std 0.003 > "$RUNS/record.log" 2>&1
DS2=$RUNS/sg_dart240
if [ ! -f "$DS2/meta/info.json" ] || [ "$(python3 -c "import json;print(json.load(open('$DS2/meta/info.json'))['total_episodes'])")" -lt 240 ]; then
  [ -d "$DS2" ] || cp -r "$DS" "$DS2"
  $PY -m streampi.cli record --task shell_game --episodes 240 --out "$DS2" --workers 2 --resume \
      --option swaps=none --option level=touch --instruction "find the ball" --codec libx264 --crf 0 \
      --perturb-std "$PERTURB" --perturb-gripper-std 0.003 > "$RUNS/record240.log" 2>&1
fi
for T in $TS; do
  (
    finetune "$RUNS/dt${TAG}_t$T$SFX" "$RUNS3/${INIT}_t$T$SFX/final" "$DS" "$STEPS" 8 9:15:20 5 200
    finetune "$RUNS/dt2${TAG}_t$T$SFX" "$RUNS/dt${TAG}_t$T$SFX/final" "$DS2" "$STEPS2" 2 9:15:5 10 250
  ) &
done
wait
# DAgger rounds k = 1..$ROUNDS: 120 episodes (seeds 1000k..) driven by the previous stage's T=5 model and
# labelled by the expert, added to the previous data; 600 steps from the previous stage for every T.
PREV=dt2; PREV_DS=$DS2
for K in $(seq 1 "$ROUNDS"); do
  NAME=$([ "$K" = 1 ] && echo dg || echo "dg$K")
  DSK=$RUNS/$([ "$K" = 1 ] && echo sg_dagger || echo "sg_dagger$K")
  dagger_round "$DSK" "$PREV_DS" "$RUNS/$PREV${TAG}_t5$SFX/final" $((1000 * K)) 120 none 5 "$RUNS/record_$NAME.log"
  for T in $TS; do
    finetune "$RUNS/$NAME${TAG}_t$T$SFX" "$RUNS/$PREV${TAG}_t$T$SFX/final" "$DSK" "$STEPS3" 2 9:15:3 10 300 &
  done
  wait
  PREV=$NAME; PREV_DS=$DSK
done
