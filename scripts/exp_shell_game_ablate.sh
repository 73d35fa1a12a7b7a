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
. "$(dirname "$0")/shell_game_common.sh"  # MODEL, PY and finetune()
run() {  # run NAME EXTRA...: 600 steps from dg2's T=5 model on dg2's 480 episodes, dg settings
  T=5 finetune "$RUNS/$1_t5" "$RUNS/dg2_t5/final" "$RUNS/sg_dagger2" 600 2 9:15:3 10 300 "${@:2}"
}
run ab_bi &
run ab_causal --intra-unit causal &
run ab_d1 --delta 1 &
wait
