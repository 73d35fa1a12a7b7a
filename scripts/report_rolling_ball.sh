#!/usr/bin/env bash
# The rolling ball's table (docs/results/rolling_ball.*) from scripts/exp_rolling_ball.sh's runs.
# Usage: scripts/report_rolling_ball.sh [run_dir]
exec "$(dirname "$0")/report_main_table.sh" rolling_ball "$@"
