#!/usr/bin/env bash
# Which T=5 shell-game model to ship: each candidate checkpoint on the selection seeds 300000.. (never the evaluation
# seeds 100000.. of the result pages), no shuffle, touch level, sliding cache, the policy every 7 frames, then the
# page docs/results/shell_game_checkpoint_selection.{md,json,png} with $OUT/notes.md above its table. A candidate
# whose JSON is already in $OUT is not run again. The names of the JSONs are the candidates' run directories
# (bdg_t5_s1/final -> bdg_t5_s1), so two candidates must not share one.
# Usage: scripts/exp_shell_game_pick_checkpoint.sh OUT EPISODES CHECKPOINT...
#   (session 30: /work/sel30 100 /work/sel30/w7dg_t5/final /work/runs20/bdg_t5/final /work/runs21/bdg_t5_s1/final
#    /work/runs22/bdg_t5_s2/final)
set -euo pipefail
OUT=$1
N=$2
shift 2
PY=${PY:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl}
mkdir -p "$OUT"
EVALS=""
for ck in "$@"; do
  name=$(basename "$(dirname "$ck")")
  [ -f "$OUT/$name.json" ] || $PY -m streampi.cli eval --checkpoint "$ck" --task shell_game --episodes "$N" --workers 2 \
      --option level=touch --option swaps=none --no-progress --interval 7 --seed 300000 --frames 5 --cache sliding \
      --out "$OUT/$name"
  EVALS="$EVALS $OUT/$name.json"
done
# shellcheck disable=SC2086  # the list splits on purpose
$PY -m streampi.experiments report --name shell_game_checkpoint_selection --eval $EVALS --notes-file "$OUT/notes.md"
