#!/usr/bin/env bash
# Shell game within the issue's budget: from nothing (no recordings, no models) to the cells in one command, timed.
# The shipped chain (exp_shell_game_chain.sh) trains 7 550 steps per T on data made in 8 recording passes, about
# 2.5 h for T=5 on this CPU; this is the same ingredients cut to about a third, in the order that the chain found them:
#  0) 240 noisy demonstrations (run 4's DART recording, seeds 0..; no shuffle, touch level);
#  1) b1: the single-frame motor model from scratch, 600 steps (run 3's stage 1, on the noisy demonstrations);
#  2) every T from b1, on the same 240 episodes:
#     b2a  300 steps with the paper's sampling (random δ ~ U{3..7}, temporal masking), cue and release frames 9-14
#          60x, flow time ~ Beta(20, 1) (run 3's 2a; its second 400 steps, 2a2, are cut);
#     b2ax 400 steps at a fixed δ = 5, no masking (run 3's 2ax);
#     b2ad 250 steps on frames 9-14 only, batch 64, constant lr (run 3's 2ad, where the memory appeared);
#     b2am 200 steps on every frame again, frames 9-14 20x, Beta(4, 1) (run 3's 2am);
#     bw   600 steps with the history frames 7 apart, frames 9-14 5x, Beta(2, 1) (run 4's dt2 at run 5's spacing);
#  3) bdg: one DAgger round, 120 episodes driven by bw's T=5 model every 7 frames (seeds 7000 + 500 * seed ..),
#     labelled by the expert and added to the 240; 600 steps from bw for every T (run 5's w7dg);
#  3b) bdg2, bdg3, ..: another round (session 30) while the last round's driver completed fewer than ROUND2_BELOW %
#     (80) of the episodes it drove, up to MAX_ROUNDS (2) rounds in all (ROUNDS=auto; ROUNDS=N runs exactly N).
#     Training seed 1's bw completed 64 % and its bdg T=5 scored 72 %, below the target; seeds 0 and 2: 87 and 82 %,
#     bdg 93 and 87 %. Round k: 120 more episodes driven by the last round's T=5 model (seeds
#     7000 + 120 * (k - 1) + 500 * seed ..), added to a copy of the last round's data; 600 steps from it for every T.
#     A third round (session 32, MAX_ROUNDS=3: seed 1's second driver completed 72 %) left its T=5 at 78 % (79 after
#     two; paired 6 : 7), so the default stops at two;
#  4) the cells: 100 episodes (seeds 100000..), no shuffle, the policy every 7 frames: T=1, T=3, T=5 sliding, T=5 run
#     at T=1, for the final stage (the last round's) and, for the learning curve, every round before it and bw.
# Every stage after b1 trains 2 600 batch-32 steps per T (b2ad's batch 64 counted twice). The T runs train in two
# lanes, one per core (lanes()): the largest T alone, the other T one after another, largest first, one torch thread
# each; once the second lane has finished, the largest T takes both cores (two threads), from the next step of the
# stage it is in (train --widen-when). Session 28 ran every T in parallel: three processes on two cores, T=5 on about
# 1.3 s a step, and the second core idle once T=1 and T=3 were done, for the last half of T=5's run; four threads on
# two cores made T=5 3x slower still.
# Resumes: a stage with a final checkpoint, a cell with its JSON and a finished recording are skipped. The laps
# (seconds since the call started) go to $RUNS/budget_times.txt. Result: docs/results/shell_game_budget.md.
# FREEZE_FROM=STAGE (b2a, b2ax, b2ad, b2am, bw or bdg, which stands for every DAgger round): that stage and every
# later one keep the vision tower they start from (train --freeze-vision; about 0.6x the time of a T=5 step);
# CACHE_VISION=1 also computes each frame's tower output once and trains those stages without the colour augmentation
# (--cache-vision --no-augment). Session 34: frozen from b2a, i.e. b1's tower, which never needed to see the ball, the
# first DAgger round's driver (bw's T=5 model) completed 40 % of its episodes (unfrozen 80 %). Session 36: frozen from
# b2am (after the memory stage) with the compact prompt, seeds 0 / 3: T=5 95 / 97 % (docs/results/shell_game_budget_frozen.md).
# HOLD=1 (session 37): the DAgger drivers move the arms only from the release on (record --hold-until-turn) and the
# cells hold them too (eval --hold-until-turn, results <cell>_i7_hold): free, a policy that sees the ball drifts the
# arms per cup and a single-frame model learns to read the answer off that pose. Use its own run directory: the
# stages' names do not say it. Held, bw's T=5 model is at chance (26-41 %, seeds 0-3), so the first round's driver
# completes 28-45 % and its round is mostly spent. Session 41 tried MAX_ROUNDS=3 (after seeing seed 0's two-round
# T=5 68 %): seed 0's third round gave 81 % (paired with two 16 : 3), then seed 4, run from nothing to test it, went
# from 82 % after two rounds to 74 % after three. So the default stays at two (docs/results/shell_game_budget_held.md).
# Usage: [ROUNDS=auto|N] [MAX_ROUNDS=2] [FREEZE_FROM=STAGE [CACHE_VISION=1]] [HOLD=1] scripts/exp_shell_game_budget.sh [run_dir] [seed] [T...]
#   (session 28: /work/runs20 0 1 3 5; 29: /work/runs21 1 1 3 5; 30: /work/runs23 3 1 3 5; 31: /work/runs24 4 1 3 5)
set -euo pipefail
RUNS=${1:-/work/runs20}
SEED=${2:-0}
shift $(( $# > 2 ? 2 : $# )) || true
TS=${*:-1 3 5}
HERE=$(dirname "$0")
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
DS=$RUNS/sg_b240
ROUNDS=${ROUNDS:-auto}  # DAgger rounds: a number, or auto (another one while the last one's driver was weak; see 3b)
ROUND2_BELOW=${ROUND2_BELOW:-80}  # auto's threshold: the last driver's success rate in %, the issue's T=5 target
MAX_ROUNDS=${MAX_ROUNDS:-2}  # auto's most rounds (a third held round helped seed 0 and hurt seed 4: see HOLD=1 below)
FREEZE_ORDER="b2a b2ax b2ad b2am bw bdg"  # the fine-tuning stages in the order they run
# stage_rank STAGE: STAGE's place in FREEZE_ORDER (bdg2, bdg3, ..: bdg's)
stage_rank() {
  local i=0 s
  for s in $FREEZE_ORDER; do
    if [ "$s" = "$(echo "$1" | sed 's/[0-9]*$//')" ]; then echo $i; return 0; fi
    i=$((i + 1))
  done
  echo "unknown stage '$1': FREEZE_FROM takes one of $FREEZE_ORDER" >&2
  return 2
}
[ -z "${FREEZE_FROM:-}" ] || stage_rank "$FREEZE_FROM" > /dev/null || exit 2
# frozen_flags STAGE: the train flags that keep STAGE's vision tower as it starts (FREEZE_FROM), or none
frozen_flags() {
  [ -n "${FREEZE_FROM:-}" ] && [ "$(stage_rank "$1")" -ge "$(stage_rank "$FREEZE_FROM")" ] || return 0
  if [ "${CACHE_VISION:-0}" = 1 ]; then echo "--freeze-vision --cache-vision --no-augment"; else echo "--freeze-vision"; fi
}
mkdir -p "$RUNS"
. "$HERE/shell_game_common.sh"  # MODEL, PY, json_get, finetune() and dagger_round()
TIMES=$RUNS/budget_times.txt
T0=$(date +%s)
lap() { echo "$1 $(( $(date +%s) - T0 )) s" | tee -a "$TIMES"; }  # seconds since this call started
echo "# $(date -u +%FT%TZ) exp_shell_game_budget.sh $RUNS $SEED $TS" >> "$TIMES"

if [ ! -f "$DS/.done" ]; then
  $PY -m streampi.cli record --task shell_game --episodes 240 --out "$DS" --workers 2 --resume --option swaps=none \
      --option level=touch --instruction "find the ball" --codec libx264 --crf 0 --perturb-std 0.03 \
      --perturb-gripper-std 0.003 > "$RUNS/record_b240.log" 2>&1 \
      || { echo "recording the demonstrations failed: see $RUNS/record_b240.log" >&2; exit 1; }
  touch "$DS/.done"
fi
lap recorded
B1=$RUNS/b1_t1$SFX
[ -f "$B1/final/model.safetensors" ] || $PY -m streampi.cli train --preset tiny --dataset "$DS" --val-episodes 10 \
    --seed "$SEED" --threads 2 --overrides "$MODEL" --no-progress --batch-size 32 --frames 1 --steps 600 --lr 7e-4 \
    --warmup 30 --val-every 200 --save-every 200 --focus 10:60:4 --out "$B1" > "$B1.log" 2>&1
lap b1

TOP=$(printf '%s\n' $TS | sort -n | tail -1)  # the largest T: the lane that gets both cores at the end
REST=$(for T in $TS; do if [ "$T" != "$TOP" ]; then echo "$T"; fi; done | sort -rn)
LANE_DONE=$RUNS/.rest_lane_done$SFX  # the other lane has finished this phase
# thread_flags T: torch threads for T's next stage. The largest T gets both cores once the other lane is done, from
# that very step on (train --widen-when), the others one.
thread_flags() {
  if [ "$1" != "$TOP" ]; then echo "--threads 1"
  elif [ -f "$LANE_DONE" ]; then echo "--threads 2"
  else echo "--threads 1 --widen-when $LANE_DONE --widen-threads 2"; fi
}
# lanes PHASE FN [ARG...]: FN ARG... T for every T, in the two lanes; a lap per T when its FN returns
lanes() {
  local phase=$1 fn=$2
  shift 2
  if [ -n "$REST" ]; then rm -f "$LANE_DONE"; else touch "$LANE_DONE"; fi  # no second lane: both cores from the start
  # shellcheck disable=SC2086  # REST splits on purpose
  ( for T in $REST; do "$fn" "$@" "$T"; lap "${phase}_t$T"; done; touch "$LANE_DONE" ) &
  ( "$fn" "$@" "$TOP"; lap "${phase}_t$TOP" ) &
  wait
  rm -f "$LANE_DONE"
}
# finished STAGE: every T of this call has STAGE's final model (a failed stage stops only its lane, in the background)
finished() {
  for T in $TS; do
    [ -f "$RUNS/$1_t$T$SFX/final/model.safetensors" ] || { echo "stage $1 did not finish for T=$T: see $RUNS/*_t$T$SFX.log" >&2; exit 1; }
  done
}
# before_dagger T: b2a .. bw for one T, each stage on threads() decided when it starts
before_dagger() {
  local T=$1
  finetune "$RUNS/b2a_t$T$SFX" "$B1/final" "$DS" 300 20 9:15:60 10 150 --interval random --mask sample --lr 1e-3 \
      --warmup 20 $(thread_flags "$T") $(frozen_flags b2a)
  finetune "$RUNS/b2ax_t$T$SFX" "$RUNS/b2a_t$T$SFX/final" "$DS" 400 20 9:15:60 10 200 --lr 1e-3 --min-lr-ratio 0.5 \
      $(thread_flags "$T") $(frozen_flags b2ax)
  finetune "$RUNS/b2ad_t$T$SFX" "$RUNS/b2ax_t$T$SFX/final" "$DS" 250 20 9:15:100000 10 1000 --batch-size 64 --lr 1e-3 \
      --warmup 5 --min-lr-ratio 1.0 $(thread_flags "$T") $(frozen_flags b2ad)
  finetune "$RUNS/b2am_t$T$SFX" "$RUNS/b2ad_t$T$SFX/final" "$DS" 200 4 9:15:20 10 100 $(thread_flags "$T") \
      $(frozen_flags b2am)
  finetune "$RUNS/bw_t$T$SFX" "$RUNS/b2am_t$T$SFX/final" "$DS" 600 $BW_ALPHA $BW_FOCUS 10 300 --delta $BW_DELTA \
      $(thread_flags "$T") $(frozen_flags bw)
}
after_dagger() {  # STAGE FROM DATA T: a DAgger stage for one T, 600 steps from FROM's model on DATA
  local stage=$1 from=$2 data=$3 T=$4
  finetune "$RUNS/${stage}_t$T$SFX" "$RUNS/${from}_t$T$SFX/final" "$data" 600 2 9:15:3 10 300 --delta 7 $(thread_flags "$T") \
      $(frozen_flags "$stage")
}
# dagger_phase STAGE FROM FROM_DATA FIRST_SEED LAP_SFX: one DAgger round, 120 episodes driven by FROM's T=5 model
# (seeds FIRST_SEED..) added to a copy of FROM_DATA as sg_STAGE, then STAGE for every T from FROM; laps
# recorded_dagger<LAP_SFX> and trained<LAP_SFX>
dagger_phase() {
  local stage=$1 from=$2 from_data=$3 first=$4 n=$5
  dagger_round "$RUNS/sg_$stage$SFX" "$from_data" "$RUNS/${from}_t5$SFX/final" "$first" 120 none 7 \
      "$RUNS/record_$stage$SFX.log"
  lap "recorded_dagger$n"
  lanes "$stage" after_dagger "$stage" "$from" "$RUNS/sg_$stage$SFX"
  finished "$stage"
  lap "trained$n"
}
lanes bw before_dagger
finished bw
lap bw

dagger_phase bdg bw "$DS" $((7000 + 500 * SEED)) ""

FINAL=bdg DRIVER=bw STAGES=bdg
for (( k = 2; ; k++ )); do
  LAST=$($PY -m streampi.experiments driver-success --dataset "$RUNS/sg_$FINAL$SFX" --driver "$RUNS/${DRIVER}_t5$SFX/final" |
         json_get - percent)
  case $ROUNDS in
    auto) MORE=$(awk -v a="$LAST" -v b="$ROUND2_BELOW" -v k="$k" -v m="$MAX_ROUNDS" 'BEGIN { print (a < b && k <= m) ? 1 : 0 }') ;;
    *[!0-9]* | "") echo "ROUNDS is a number or auto, not '$ROUNDS'" >&2; exit 2 ;;
    *) MORE=$(( k <= ROUNDS )) ;;
  esac
  echo "round $((k - 1))'s driver completed $LAST % of its episodes; ROUNDS=$ROUNDS, threshold $ROUND2_BELOW %," \
       "at most $MAX_ROUNDS: round $k $MORE" | tee -a "$TIMES"
  [ "$MORE" = 1 ] || break
  STAGE=bdg$k  # its data: sg_bdg$k
  dagger_phase "$STAGE" "$FINAL" "$RUNS/sg_$FINAL$SFX" $((7000 + 120 * (k - 1) + 500 * SEED)) "$k"
  DRIVER=$FINAL FINAL=$STAGE STAGES="$STAGE $STAGES"
done

CELLS=""
for T in $TS; do case $T in 1) CELLS="$CELLS t1" ;; 3) CELLS="$CELLS t3" ;; 5) CELLS="$CELLS t5s t5x1" ;; esac; done
for stage in $STAGES bw; do  # the last round first
  # shellcheck disable=SC2086  # the cell list splits on purpose
  STAGE=$stage SWAPS=none INTERVAL=7 SEED_SFX=$SFX SUFFIX=_i7 "$HERE/exp_shell_game_eval.sh" "$RUNS" 100 2 $CELLS
done
lap evaluated
