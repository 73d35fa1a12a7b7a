#!/usr/bin/env bash
# Step cost of the shell-game budget recipe's bw stage (δ = 7, no masking, batch 32), alone on the machine, for T = 5,
# 3, 1 on one and two torch threads: 70 steps each from a budget run's b1 model, timed over steps 20-70 (the first
# steps fill the frame cache). Prints one JSON line per setting, then a markdown table. Run it with nothing else on the
# cores. Usage: scripts/bench_budget_step_cost.sh RUN_DIR SEED   (session 29: /work/runs21 1)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/shell_game_common.sh  # PY, finetune() and the bw stage's BW_ALPHA, BW_FOCUS, BW_DELTA
RUNS=${1:?usage: $0 RUN_DIR SEED}
SEED=${2:-0}
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
for T in 5 3 1; do
  for threads in 1 2; do  # the recipe's bw stage (exp_shell_game_budget.sh) cut to 70 steps, validated never
    finetune "$OUT/t${T}_th$threads" "$RUNS/b1_t1$SFX/final" "$RUNS/sg_b240" 70 $BW_ALPHA $BW_FOCUS 10 1000 \
        --delta $BW_DELTA --threads "$threads" --seed 0
  done
done
# shellcheck disable=SC2016  # python code, not shell
$PY -c '
import json, sys
from pathlib import Path
out, rows = Path(sys.argv[1]), {}
for T in (5, 3, 1):
    for threads in (1, 2):
        log = [json.loads(l) for l in (out / f"t{T}_th{threads}" / "train_log.jsonl").read_text().splitlines()]
        steps = {r["step"]: r["elapsed_s"] for r in log if "elapsed_s" in r}
        rows[T, threads] = round((steps[70] - steps[20]) / 50, 3)
        print(json.dumps({"frames": T, "threads": threads, "s_per_step": rows[T, threads]}))
print("\n| torch threads | T=1 | T=3 | T=5 |\n|---|---|---|---|")
for threads in (1, 2):
    print(f"| {threads} | " + " | ".join(f"{rows[T, threads]:.2f}" for T in (1, 3, 5)) + " |")
' "$OUT"
