#!/usr/bin/env bash
# Shell game: single-frame (T=1) baseline vs StreamPI T=5, the paper's protocol in miniature.
#  stage 1: train a single-frame model (T=1) from scratch: 400 steps;
#  stage 2: from that checkpoint, fine-tune (a) as StreamPI with T=5 units and (b) as T=1 for the
#           same number of steps, same batch, same seed: the two cells differ only in T.
# Runs on the CPU (1 torch thread per run; the 2 cores were shared with other jobs at load 10-30).
# Usage: scripts/exp_shell_game.sh [run_dir] [seed]  (default /work/runs 0); then scripts/exp_shell_game_eval.sh
# Seed 0 writes sg_t1, sg_ft_t5, sg_ft_t1; seed s > 0 writes the same names with suffix _s<s>.
set -euo pipefail
RUNS=${1:-/work/runs}
SEED=${2:-0}
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
DS=$RUNS/sg_easy_touch
PY=${PY:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl}
# A model smaller than the tiny preset (0.7 M parameters, front camera only, 9 tokens per view).
MODEL="num_views=1,max_prompt_len=56,vision__width=64,vision__depth=2,vision__mlp_dim=128,vision__heads=2,vision__pool=2,backbone__width=96,backbone__depth=3,backbone__mlp_dim=256,backbone__heads=2,backbone__head_dim=48,expert__width=64,expert__depth=3,expert__mlp_dim=128,expert__heads=2,expert__head_dim=48"
BASE="--preset tiny --dataset $DS --val-episodes 10 --seed $SEED --threads 1 --overrides $MODEL --no-progress"

# 0) 160 expert demos: 0-1 swaps ("easy": the curriculum's first stage), touch level, recording seeds 0..159
[ -f "$DS/meta/info.json" ] || $PY -m streampi.cli record --task shell_game --episodes 160 --out "$DS" --workers 2 \
    --option swaps=easy --option level=touch --instruction "find the ball"

# 1) single-frame model from scratch
[ -f "$RUNS/sg_t1$SFX/final/model.safetensors" ] || $PY -m streampi.cli train $BASE --frames 1 --steps 400 --batch-size 24 \
    --lr 7e-4 --warmup 30 --val-every 100 --save-every 100 --out "$RUNS/sg_t1$SFX" > "$RUNS/sg_t1$SFX.log" 2>&1

# 2) fine-tune from it: T=5 (StreamPI) and T=1 (baseline), side by side
FT_STEPS=${FT_STEPS:-150}
TAG=$([ "$FT_STEPS" = 150 ] && echo ft || echo "ft$FT_STEPS")  # sg_ft_t5 (150 steps), sg_ft600_t5, ...
FT="$BASE --init $RUNS/sg_t1$SFX/final --steps $FT_STEPS --batch-size 16 --lr 3e-4 --warmup 10 --val-every 50 --save-every 100"
$PY -m streampi.cli train $FT --frames 5 --out "$RUNS/sg_${TAG}_t5$SFX" > "$RUNS/sg_${TAG}_t5$SFX.log" 2>&1 &
$PY -m streampi.cli train $FT --frames 1 --out "$RUNS/sg_${TAG}_t1$SFX" > "$RUNS/sg_${TAG}_t1$SFX.log" 2>&1 &
wait

# 3) optional (FOCUS=1): continue both 600-step fine-tunes for 250 steps with the decision frames
#    (frame 10..35: the game master lets go at frame 12 / 19) drawn 8x as often
if [ "${FOCUS:-0}" = 1 ]; then
  FC="$BASE --steps 250 --batch-size 16 --lr 2e-4 --warmup 10 --val-every 50 --save-every 100 --focus 10:36:8"
  $PY -m streampi.cli train $FC --frames 5 --init "$RUNS/sg_ft600_t5$SFX/final" --out "$RUNS/sg_focus_t5$SFX" > "$RUNS/sg_focus_t5$SFX.log" 2>&1 &
  $PY -m streampi.cli train $FC --frames 1 --init "$RUNS/sg_ft600_t1$SFX/final" --out "$RUNS/sg_focus_t1$SFX" > "$RUNS/sg_focus_t1$SFX.log" 2>&1 &
  wait
fi
