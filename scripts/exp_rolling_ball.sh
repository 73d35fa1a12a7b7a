#!/usr/bin/env bash
# Rolling ball main table (sim/tasks/rolling_ball.py): scripts/exp_main_table.sh for the task rolling_ball,
# which documents every stage. Usage: scripts/exp_rolling_ball.sh [run_dir] [seed] [T... | none]
# (POOL=2 for the finer-token variant, VARIANTS="causal d1" for the ablations).
exec "$(dirname "$0")/exp_main_table.sh" rolling_ball "$@"
