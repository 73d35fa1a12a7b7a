#!/usr/bin/env bash
# Shell game main table: single-frame baseline (T=1) vs StreamPI (T=3, T=5), same data, same budget.
# Run 3 protocol (runs 1-2: git history up to commit 8a59fb2). Every T gets the same stages, data and steps:
#  0) 120 expert demos, 0-1 swaps ("easy"), touch level, front camera, recording seeds 0..119;
#  1) a single-frame model (T=1) from scratch: the motor part (600 steps, shared by all T);
#  2a) from (1): 0-swap episodes only, targets drawn 60x as often in frames 9-14 (cue in view as the
#      cups come down, then the release: the robot state still says nothing), random intervals and
#      temporal masking as in the paper, 300 steps; 2a2) 400 more steps of the same;
#  2ax) 400 steps with a fixed interval 5 and no masking; 2ad) 250 steps on frames 9-14 only, batch 64;
#  2am) 200 steps on all frames of the 0-swap episodes again (2ad forgot the reach), frames 9-14 20x.
#  Stages 2a-2ad draw the flow-matching time from Beta(20, 1) (2am: Beta(4, 1)) instead of pi0.5's Beta(1.5, 1): only
#  near pure noise does the loss depend on the cue (docs/results/shell_game_run3.md).
#  2b) (optional) all 0-1 swap episodes; not run for the committed results.
# CPU only, 1 torch thread per run, the T runs in parallel. Usage: scripts/exp_shell_game.sh [run_dir] [seed] [T...]
set -euo pipefail
RUNS=${1:-/work/runs3}
SEED=${2:-0}
shift $(( $# > 2 ? 2 : $# )) || true
TS=${*:-1 3 5}
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
DS=$RUNS/sg_ds
. "$(dirname "$0")/shell_game_common.sh"  # MODEL (0.75 M parameters), PY
BASE="--preset tiny --dataset $DS --val-episodes 10 --seed $SEED --threads 1 --overrides $MODEL --no-progress --batch-size 32"
ALPHA_A=${ALPHA_A:-20}  # stage 2a: t ~ Beta(20, 1), 88 % of draws above 0.9 (near pure noise)
ALPHA_B=${ALPHA_B:-4}   # stage 2b: Beta(4, 1), 34 % above 0.9; pi0.5's Beta(1.5, 1) has 15 %
FOCUS_A=${FOCUS_A:-9:15:60}  # 0-swap episodes: cue in view (9-11, cups coming down) and the release (12-14)
FOCUS_B=${FOCUS_B:-9:22:30}  # 0-1 swaps: the same plus the 1-swap shuffle and release (12-21)
EXTRA=${EXTRA:-}        # e.g. "--intra-unit causal" or "--interval fixed --delta 1 --mask none" for the ablations:
                        # last on every stage's line after stage 1, so it overrides that stage's own sampling flags
TAG=${TAG:-}

[ -f "$DS/meta/info.json" ] || $PY -m streampi.cli record --task shell_game --episodes 120 --out "$DS" --workers 2 \
    --option swaps=easy --option level=touch --instruction "find the ball"

[ -f "$RUNS/s1_t1$SFX/final/model.safetensors" ] || $PY -m streampi.cli train $BASE --frames 1 --steps 600 --lr 7e-4 \
    --warmup 30 --val-every 200 --save-every 200 --focus 10:60:4 --out "$RUNS/s1_t1$SFX" > "$RUNS/s1_t1$SFX.log" 2>&1

for T in $TS; do
  (
    A="$RUNS/s2a${TAG}_t$T$SFX"; AX="$RUNS/s2a${TAG}x_t$T$SFX"; AD="$RUNS/s2a${TAG}d_t$T$SFX"; B="$RUNS/s2b${TAG}_t$T$SFX"
    ZERO="--where swaps==0 --time-alpha $ALPHA_A"
    # 2a: random intervals + temporal masking (the paper's recipe), 0-swap episodes, cue/release frames oversampled
    [ -f "$A/final/model.safetensors" ] || $PY -m streampi.cli train $BASE $ZERO --frames $T --init "$RUNS/s1_t1$SFX/final" \
        --steps 300 --lr 1e-3 --warmup 20 --val-every 150 --save-every 100 --focus $FOCUS_A $EXTRA --out "$A" > "$A.log" 2>&1
    # 2a2: the same for 400 more steps
    [ -f "${A}2/final/model.safetensors" ] || $PY -m streampi.cli train $BASE $ZERO --frames $T --init "$A/final" \
        --steps 400 --lr 1e-3 --warmup 10 --min-lr-ratio 0.5 --val-every 200 --save-every 100 --focus $FOCUS_A $EXTRA --out "${A}2" > "${A}2.log" 2>&1
    # 2ax: fixed interval 5, no masking, 400 steps
    [ -f "$AX/final/model.safetensors" ] || $PY -m streampi.cli train $BASE $ZERO --frames $T --init "${A}2/final" \
        --steps 400 --lr 1e-3 --warmup 10 --min-lr-ratio 0.5 --val-every 200 --save-every 100 --focus $FOCUS_A \
        --interval fixed --delta 5 --mask none $EXTRA --out "$AX" > "$AX.log" 2>&1
    # 2ad: only the decision frames 9-14, batch 64, constant lr, 250 steps (here the memory gap opened)
    [ -f "$AD/final/model.safetensors" ] || $PY -m streampi.cli train $BASE $ZERO --frames $T --init "$AX/final" \
        --batch-size 64 --steps 250 --lr 1e-3 --warmup 5 --min-lr-ratio 1.0 --val-every 1000 --save-every 50 \
        --focus 9:15:100000 --interval fixed --delta 5 --mask none $EXTRA --out "$AD" > "$AD.log" 2>&1
    # 2am: motor recovery (2ad forgot the reach): all frames of the 0-swap episodes again, frames
    #      9-14 still 20x as often, t ~ Beta(4, 1), 200 steps
    AM="$RUNS/s2a${TAG}m_t$T$SFX"
    [ -f "$AM/final/model.safetensors" ] || $PY -m streampi.cli train $BASE --where swaps==0 --time-alpha $ALPHA_B \
        --frames $T --init "$AD/final" --steps 200 --lr 3e-4 --warmup 10 --val-every 100 --save-every 50 --focus 9:15:20 \
        --interval fixed --delta 5 --mask none $EXTRA --out "$AM" > "$AM.log" 2>&1
    # 2b (optional, STAGE_B=1; not run for the committed results): all 0-1 swap episodes
    if [ "${STAGE_B:-0}" = 1 ] && [ ! -f "$B/final/model.safetensors" ]; then
      $PY -m streampi.cli train $BASE --time-alpha $ALPHA_B --frames $T --init "$AM/final" \
        --steps 500 --lr 3e-4 --warmup 20 --val-every 250 --save-every 100 --focus $FOCUS_B $EXTRA --out "$B" > "$B.log" 2>&1
    fi
  ) &
done
wait
