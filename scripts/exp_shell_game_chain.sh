#!/usr/bin/env bash
# The shell game's whole shipped chain for one training seed, from scratch, in one run directory: run 3's stages
# (scripts/exp_shell_game.sh with TAG=_f: 120 demonstrations, the single-frame stage 1, stages 2a-2am), run 4's
# (scripts/exp_shell_game_dart.sh: 240 noisy demonstrations, dt, dt2, four DAgger rounds), run 5's
# (scripts/exp_shell_game_window.sh: frames 7 apart, one more DAgger round), then the final stage's cells on the
# evaluation seeds 100000.. (100 episodes, no shuffle, the policy every 7 frames): T=1, T=5 sliding, T=5 run at T=1.
# Seed 0's chain was run stage by stage across runs 3-5 (docs/results/shell_game_run3.md, _run4.md, _run5.md); this
# chains the same commands. Every stage resumes: a stage with a final checkpoint, a cell with its JSON is skipped.
# CPU only, one torch thread per run, the T runs in parallel.
# An ablation trained from scratch on the same data: DATA_FROM=<a chain's run dir> links that chain's recordings
# (demonstrations, noisy demonstrations, every DAgger round: driven by ITS T=5 models) and its stage 1 (the
# single-frame model every T starts from, the stand-in for pi0.5) into run_dir, and EXTRA (train flags) changes every
# later stage, e.g. session 25: DATA_FROM=/work/runs13 EXTRA="--intra-unit causal" ... /work/runs14 2 5
# (session 26: EXTRA="--interval fixed --delta 1 --mask none" ... /work/runs15 2 5, EXTRA="--interval random --mask sample"
# ... /work/runs16 2 5; EXTRA comes last on each stage's line, so it overrides the stage's own sampling flags).
# Usage: [DATA_FROM=dir EXTRA=flags] scripts/exp_shell_game_chain.sh [run_dir] [seed] [T...]   (session 24: /work/runs13 2 5 1)
set -euo pipefail
RUNS=${1:-/work/runs13}
SEED=${2:-2}
shift $(( $# > 2 ? 2 : $# )) || true
TS=${*:-1 3 5}
HERE=$(dirname "$0")
stamp() { echo "$(date -u +%FT%TZ) $*"; }
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
if [ -n "${DATA_FROM:-}" ]; then
  mkdir -p "$RUNS"
  for d in sg_ds sg_dart sg_dart240 sg_dagger sg_dagger2 sg_dagger3 sg_dagger4 "sg_w7dg$SFX" "s1_t1$SFX"; do
    [ -e "$DATA_FROM/$d" ] || { echo "DATA_FROM=$DATA_FROM has no $d" >&2; exit 1; }
    ln -sfn "$(realpath "$DATA_FROM/$d")" "$RUNS/$d"
  done
fi
stamp start run3; TAG=_f "$HERE/exp_shell_game.sh" "$RUNS" "$SEED" $TS; stamp done run3
stamp start run4; INIT=s2a_fm ROUNDS=4 "$HERE/exp_shell_game_dart.sh" "$RUNS" "$RUNS" "$SEED" $TS; stamp done run4
stamp start run5; "$HERE/exp_shell_game_window.sh" "$RUNS" "$RUNS" "$SEED" $TS; stamp done run5
CELLS=""
for T in $TS; do case $T in 1) CELLS="$CELLS t1" ;; 3) CELLS="$CELLS t3" ;; 5) CELLS="$CELLS t5s t5x1" ;; esac; done
stamp start eval
# shellcheck disable=SC2086  # the cell list splits on purpose
STAGE=w7dg SWAPS=none INTERVAL=7 SEED_SFX=$SFX SUFFIX=_i7 "$HERE/exp_shell_game_eval.sh" "$RUNS" 100 2 $CELLS
stamp done eval
