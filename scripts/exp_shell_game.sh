#!/usr/bin/env bash
# Shell game, T=1 (single frame) vs StreamPI T=5: same data, same steps, same batch, same seed.
# Runs on the CPU; the two trainings run side by side (T=1: 1 torch thread, T=5: 2).
# Usage: scripts/exp_shell_game.sh [run_dir]   (default /work/runs)
set -euo pipefail
RUNS=${1:-/work/runs}
DS=$RUNS/sg_easy_touch
PY=${PY:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl}
# A model smaller than the tiny preset (0.7 M parameters, front camera only, 9 tokens per view):
# sized for the 2 shared CPU cores (measured load average 10-30 while this ran).
MODEL="num_views=1,max_prompt_len=56,vision__width=64,vision__depth=2,vision__mlp_dim=128,vision__heads=2,vision__pool=2,backbone__width=96,backbone__depth=3,backbone__mlp_dim=256,backbone__heads=2,backbone__head_dim=48,expert__width=64,expert__depth=3,expert__mlp_dim=128,expert__heads=2,expert__head_dim=48"
STEPS=${STEPS:-400}
COMMON="--preset tiny --dataset $DS --steps $STEPS --batch-size 24 --lr 7e-4 --warmup 30 --val-episodes 10 --val-every 100 --save-every 100 --seed 0 --overrides $MODEL --no-progress"

# 1) 160 expert demos: 0-1 swaps ("easy": the curriculum's first stage), touch level, recording seeds 0..
[ -f "$DS/meta/info.json" ] || $PY -m streampi.cli record --task shell_game --episodes 160 --out "$DS" --workers 2 \
    --option swaps=easy --option level=touch --instruction "find the ball"

# 2) train T=1 and T=5 side by side
$PY -m streampi.cli train $COMMON --threads 1 --frames 1 --out "$RUNS/sg_t1" > "$RUNS/sg_t1.log" 2>&1 &
$PY -m streampi.cli train $COMMON --threads 2 --frames 5 --out "$RUNS/sg_t5" > "$RUNS/sg_t5.log" 2>&1 &
wait
