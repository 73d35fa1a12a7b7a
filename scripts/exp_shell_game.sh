#!/usr/bin/env bash
# Shell game main table: single-frame baseline (T=1) vs StreamPI (T=3, T=5), same data, same budget.
# Run 3 protocol (the runs 1-2 protocol is in git history, commit 8a59fb2 and before):
#  0) 120 expert demos, 0-1 swaps ("easy"), touch level, front camera, recording seeds 0..119;
#  1) a single-frame model (T=1) from scratch: the motor part (600 steps);
#  2a) curriculum stage A, from (1), per T: 0-swap episodes only, targets drawn 60x as often in frames
#      9-14 (cue in view, then the first frames after the release: the robot state still says nothing);
#  2a2) stage A continued from (2a) for 400 more steps (lr 1e-3 -> 5e-4);
#  2b) stage B, from (2a2), per T: all 0-1 swap episodes, frames 9-21 drawn 30x as often.
#  Stages 2a/2b draw the flow-matching time from Beta(20, 1) / Beta(4, 1) instead of pi0.5's Beta(1.5, 1)
#  (see docs/results/shell_game_main.md: only near pure noise does the loss depend on the cue).
# CPU only, 1 torch thread per run, the T runs in parallel. Usage: scripts/exp_shell_game.sh [run_dir] [seed] [T...]
set -euo pipefail
RUNS=${1:-/work/runs3}
SEED=${2:-0}
shift $(( $# > 2 ? 2 : $# )) || true
TS=${*:-1 3 5}
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
DS=$RUNS/sg_ds
PY=${PY:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl}
# 0.75 M parameters: front camera only, patch 8 pooled 4x4 to 9 tokens per view, 56 prompt slots.
MODEL="num_views=1,max_prompt_len=56,vision__patch_size=8,vision__width=64,vision__depth=2,vision__mlp_dim=128,vision__heads=2,vision__pool=4,backbone__width=96,backbone__depth=3,backbone__mlp_dim=256,backbone__heads=2,backbone__head_dim=48,expert__width=64,expert__depth=3,expert__mlp_dim=128,expert__heads=2,expert__head_dim=48"
BASE="--preset tiny --dataset $DS --val-episodes 10 --seed $SEED --threads 1 --overrides $MODEL --no-progress --batch-size 32"
ALPHA_A=${ALPHA_A:-20}  # stage 2a: t ~ Beta(20, 1), 88 % of draws above 0.9 (near pure noise)
ALPHA_B=${ALPHA_B:-4}   # stage 2b: Beta(4, 1), 34 % above 0.9; pi0.5's Beta(1.5, 1) has 15 %
FOCUS_A=${FOCUS_A:-9:15:60}  # 0-swap episodes: cue in view (9-11, cups coming down) and the release (12-14)
FOCUS_B=${FOCUS_B:-9:22:30}  # 0-1 swaps: the same plus the 1-swap shuffle and release (12-21)
EXTRA=${EXTRA:-}        # e.g. "--intra-unit causal" or "--interval fixed --delta 1" for the ablations
TAG=${TAG:-}

[ -f "$DS/meta/info.json" ] || $PY -m streampi.cli record --task shell_game --episodes 120 --out "$DS" --workers 2 \
    --option swaps=easy --option level=touch --instruction "find the ball"

[ -f "$RUNS/s1_t1$SFX/final/model.safetensors" ] || $PY -m streampi.cli train $BASE --frames 1 --steps 600 --lr 7e-4 \
    --warmup 30 --val-every 200 --save-every 200 --focus 10:60:4 --out "$RUNS/s1_t1$SFX" > "$RUNS/s1_t1$SFX.log" 2>&1

for T in $TS; do
  (
    A="$RUNS/s2a${TAG}_t$T$SFX"; B="$RUNS/s2b${TAG}_t$T$SFX"
    [ -f "$A/final/model.safetensors" ] || $PY -m streampi.cli train $BASE $EXTRA --time-alpha $ALPHA_A --frames $T --init "$RUNS/s1_t1$SFX/final" \
        --steps 300 --lr 1e-3 --warmup 20 --val-every 150 --save-every 100 --where "swaps==0" --focus $FOCUS_A --out "$A" > "$A.log" 2>&1
    # stage A continued (the memory gap opens suddenly after ~10 k samples of the decision frames)
    [ -f "${A}2/final/model.safetensors" ] || $PY -m streampi.cli train $BASE $EXTRA --time-alpha $ALPHA_A --frames $T --init "$A/final" \
        --steps 400 --lr 1e-3 --warmup 10 --min-lr-ratio 0.5 --val-every 200 --save-every 100 --where "swaps==0" --focus $FOCUS_A --out "${A}2" > "${A}2.log" 2>&1
    [ -f "$B/final/model.safetensors" ] || $PY -m streampi.cli train $BASE $EXTRA --time-alpha $ALPHA_B --frames $T --init "${A}2/final" \
        --steps 500 --lr 3e-4 --warmup 20 --val-every 250 --save-every 100 --focus $FOCUS_B --out "$B" > "$B.log" 2>&1
  ) &
done
wait
