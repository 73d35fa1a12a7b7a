#!/usr/bin/env bash
# Shell game ablations as fine-tunes of run 4's final T=5 model (dg2; scripts/exp_shell_game_dart.sh): 600 more
# steps on the same 480 episodes with the dg settings, changing one thing each. Not the paper's from-scratch
# ablations: each measures what the change does to a model that already remembers.
#   ab_bi:     control, nothing changed (bidirectional inside a unit, fixed delta 5)
#   ab_causal: causal attention inside each unit (--intra-unit causal)
#   ab_d1:     history frames 1 apart (--delta 1) while evaluation still steps every 5 frames
# Usage: scripts/exp_shell_game_ablate.sh [run4_dir]; then evaluate with
#   STAGE=ab_bi SWAPS=none scripts/exp_shell_game_eval.sh /work/runs4 100 2 t5s   (and ab_causal, ab_d1)
set -euo pipefail
RUNS=${1:-/work/runs4}
PY=${PY:-.venv/bin/python}
MODEL="num_views=1,max_prompt_len=56,vision__patch_size=8,vision__width=64,vision__depth=2,vision__mlp_dim=128,vision__heads=2,vision__pool=4,backbone__width=96,backbone__depth=3,backbone__mlp_dim=256,backbone__heads=2,backbone__head_dim=48,expert__width=64,expert__depth=3,expert__mlp_dim=128,expert__heads=2,expert__head_dim=48"
run() {  # run NAME EXTRA...
  local out="$RUNS/$1_t5"; shift
  [ -f "$out/final/model.safetensors" ] || $PY -m streampi.cli train --preset tiny --dataset "$RUNS/sg_dagger2" --val-episodes 10 \
      --seed 0 --threads 1 --overrides "$MODEL" --no-progress --batch-size 32 --augment --time-alpha 2 \
      --steps 600 --lr 3e-4 --warmup 10 --val-every 300 --save-every 100 --focus 9:15:3 \
      --interval fixed --delta 5 --mask none --frames 5 --init "$RUNS/dg2_t5/final" "$@" --out "$out" > "$out.log" 2>&1
}
run ab_bi &
run ab_causal --intra-unit causal &
run ab_d1 --delta 1 &
wait
