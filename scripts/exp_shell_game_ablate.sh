#!/usr/bin/env bash
# Shell game ablations as fine-tunes of a final model (T=5, or each T in $TS): 600 more steps on that model's
# own data and settings, changing one thing each. Not the paper's from-scratch ablations: each measures what the change
# does to a model that already remembers.
#   ab_bi:     control, nothing changed (bidirectional inside a unit, fixed delta)
#   ab_causal: causal attention inside each unit (--intra-unit causal)
#   ab_d1:     history frames 1 apart (--delta 1) while evaluation still steps every $DELTA frames
#   ab_rand:   the paper's sampling: delta ~ U{3..7} per gap and temporal masking of the earliest k frames
# Run 4 (defaults): from dg2 on its 480 episodes, delta 5, variants bi causal d1:
#   scripts/exp_shell_game_ablate.sh /work/runs4
# Run 5: FROM=w7dg DATA=sg_w7dg DELTA=7 VARIANTS="bi causal d1 rand" scripts/exp_shell_game_ablate.sh /work/runs5
# Run 5 at T=3 (session 9): TS=3 FROM=w7dg DATA=sg_w7dg DELTA=7 VARIANTS="bi causal" scripts/exp_shell_game_ablate.sh /work/runs5
# Then evaluate, e.g. STAGE=ab_bi SWAPS=none INTERVAL=$DELTA scripts/exp_shell_game_eval.sh <run_dir> 100 2 t5s
set -euo pipefail
RUNS=${1:-/work/runs4}
FROM=${FROM:-dg2}
DATA=${DATA:-sg_dagger2}
DELTA=${DELTA:-5}
VARIANTS=${VARIANTS:-bi causal d1}
TS=${TS:-5}  # the T of the models ablated
. "$(dirname "$0")/shell_game_common.sh"  # MODEL, PY and finetune()
run() {  # run NAME EXTRA...: for each T in $TS, 600 steps from $FROM's model on $DATA, the stage's settings, then EXTRA
  local T
  for T in $TS; do
    finetune "$RUNS/$1_t$T" "$RUNS/${FROM}_t$T/final" "$RUNS/$DATA" 600 2 9:15:3 10 300 --delta "$DELTA" "${@:2}" &
  done
}
for v in $VARIANTS; do
  case $v in
    bi)     run ab_bi ;;
    causal) run ab_causal --intra-unit causal ;;
    d1)     run ab_d1 --delta 1 ;;
    rand)   run ab_rand --interval random --delta-min 3 --delta-max 7 --mask sample ;;
    *) echo "unknown variant $v" >&2; exit 2 ;;
  esac
done
wait
