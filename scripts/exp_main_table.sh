#!/usr/bin/env bash
# One task's main table: single-frame baseline (T=1) vs StreamPI (T=3, T=5), same data, same steps.
# Used for the rolling ball (sim/tasks/rolling_ball.py: a ball rolls at the arms at a random speed and
# heading; one frame shows where it is, not where it goes), rolling_ball_hidden (the same with the ball out
# of the cameras' sight from 0.4 s on) and the precision tasks cup_sleeve and pen_bottle; TASK's simulator
# task, options, prompt and run names are in scripts/main_table_tasks.sh.
#  0) 240 expert episodes (recording seeds from 10000*SEED; episodes whose perturbed expert failed are
#     dropped and replaced), lossless x264, DART-style joint noise $PERTURB rad (default 0.02), at 30 fps;
#  A) a single-frame model (T=1) from scratch, $STEPS_A steps, shared by every T (the paper fine-tunes
#     StreamPI from a single-frame model), checked on the selection seeds 300000.. ($SELECT episodes);
#     STEPS_A2=N trains it N steps more (runs <prefix>a2_t1; with FOCUS_A's focus and the later stages' state
#     dropout) and the stages start from that instead (later runs and cells carry a2: <prefix>...a2b<steps>_t<T>, ...a2_b<steps>_t<T>);
#  B) from A, each T for $STEPS_B steps with the paper's sampling: history gaps delta ~ U{3..7} and temporal
#     masking of the earliest k ~ U{0..T-1} frames (the train defaults);
#  E) evaluation on seeds 100000.. ($EPISODES episodes per cell), policy every 5 frames (sliding cache);
#     the T=5 model also at T=1 and T=3 (cross-stream) and with the tumbling cache;
#  P) (POOL=2) finer image tokens: the single-frame model A trained $STEPS_P more steps with the ViT's patch
#     grid pooled 2x2 instead of 4x4 (36 tokens per view instead of 9; pooling has no weights, so A loads
#     unchanged), then stage B and the cells from it; runs <prefix>ap2_t1 / <prefix>bp2_*, cells p2_*;
#  V) ablations ($VARIANTS): stage B at T=5 with one change each: causal (causal attention inside a unit),
#     d1 (fixed history gap 1, i.e. the last 5 consecutive frames), nm (the shell game's sampling: fixed gap 5, the
#     policy's spacing, and no temporal masking, so every sample holds all 5 frames; also run with one frame, nmx1);
#  D) (DAGGER=K) K DAgger rounds after B, as the shell game had (scripts/exp_shell_game_dart.sh): round k records
#     $DAGGER_EPS episodes (default 120; seeds 5000+1000(k-1) + 10000*SEED) in which the previous stage's T=5 model
#     moves the arms (sliding cache, every 5 frames) and the expert's chunks are the labels (record --driver), adds
#     them to the previous round's data, and fine-tunes every T from its own previous stage for $STEPS_D steps
#     (default $STEPS_B) on it: the same data and steps for every T; runs <prefix>dg<k>_t<T>, cells dg<k>_t<T>
#     and the T=5 model at T=1 (dg<k>_t5x1: does it use its history?); fine-tunes other than 1500 steps add d<steps>
#     to the round's runs, cells and data (dg<k>d<steps>, _dagger<k>d<steps>).
# PERTURB sets the recording's joint noise (default 0.02 rad). KEYPOINTS=1 adds the vision tower's keypoint readout
# (streampi/model/vision.py) to every stage's model: runs <prefix>k..., cells k_...
# ("vision__keypoints" in the overrides), on the same data.
# Runs go to $RUNS/<prefix><run> (the rolling ball's prefix is empty: it came first), cells to
# $RUNS/eval/<tag><seed>_<cell>; scripts/report_main_table.sh TASK collects them.
# CROSS=0 leaves out the T=5 model's cross-stream and tumbling cells.
# CPU only. Usage: scripts/exp_main_table.sh TASK [run_dir] [seed] [T... | none]   (none: only the $VARIANTS)
set -euo pipefail
TASK=$1
RUNS=${2:-/work/runs7}
SEED=${3:-0}
shift $(( $# > 3 ? 3 : $# )) || true
. "$(dirname "$0")/main_table_tasks.sh"  # SIM_TASK, TASK_OPTS, PROMPT, TAG, PRE
TS=${*:-1 3 5}
[ "$TS" = none ] && TS=""
SFX=$([ "$SEED" = 0 ] && echo "" || echo "_s$SEED")
STEPS_A=${STEPS_A:-3000}
STEPS_A2=${STEPS_A2:-0}
STEPS_B=${STEPS_B:-1500}
EPISODES=${EPISODES:-100}
SELECT=${SELECT:-30}
POOL=${POOL:-4}
STEPS_P=${STEPS_P:-1500}
THREADS_A=${THREADS_A:-2}  # torch threads for stage A and A2 (1 beside other runs: two threads thrash on a busy CPU)
mkdir -p "$RUNS/eval"
. "$(dirname "$0")/shell_game_common.sh"  # MODEL (the 0.75 M-parameter tiny variant, front camera), PY, json_get
DS=$RUNS/${TAG}_ds$SFX
KP=""  # KEYPOINTS=1: the vision tower's keypoint readout (vision__keypoints); runs <prefix>ka_t1, <prefix>kb_*, cells k_*
if [ "${KEYPOINTS:-0}" = 1 ]; then MODEL="$MODEL,vision__keypoints=true" KP=k; fi
# STATE_DROPOUT=p: every stage after A (A2, P, B, variants, DAgger) hides each sample's state with probability p
# (train --state-dropout; p=1: the models never see the state and evaluate without it); runs and cells get s<p>
SP="" SD_FLAGS=""
if [ -n "${STATE_DROPOUT:-}" ]; then SP=s$STATE_DROPOUT SD_FLAGS="--state-dropout $STATE_DROPOUT"; fi
# STATE_DROPOUT_A=p: the same for stage A (from scratch); runs and cells get sa<p> (session 15: with the keypoint
# readout, only a model that never saw the state from its first step read its images much)
SA="" SDA_FLAGS=""
if [ -n "${STATE_DROPOUT_A:-}" ]; then SA=sa$STATE_DROPOUT_A SDA_FLAGS="--state-dropout $STATE_DROPOUT_A"; fi
# FOCUS_A=a:b:w: stage A draws targets at frame a..b-1 of their episode w times as often (train --focus); runs and
# cells get f (session 17: the hidden ball is in sight only in frames 0..11, a sixth of each 75-frame episode)
FA="" FA_FLAGS=""
if [ -n "${FOCUS_A:-}" ]; then FA=f FA_FLAGS="--focus $FOCUS_A"; fi
# SCREEN_A="s1 s2 ...": stage A is first trained with each of these training seeds for $SCREEN_STEPS steps (default
# 1000) of its $STEPS_A-step schedule, two at a time on one thread each (runs <A>_i<s>); the candidate whose chunks
# change most when another episode's images are shown (python -m streampi.experiments pick-looking: image sensitivity
# at frames $SCREEN_AT, default 3,9, of training episodes 0..39; no evaluation seed) is copied to A and trained on to
# $STEPS_A; runs and cells get x (session 17: whether a stage A reads the ball is an accident of its initialization).
# SCREEN_STEPS="1000 2000" screens in rounds: after each round but the last, the better half of the candidates
# (rounded up, by that round's ranking in <A>.pick<steps>.json) trains on in place to the next round's step; the
# last round's pick is <A>.pick.json. A candidate already at a round's step is not trained again (train --resume).
# Runs and cells get x<each round's steps in thousands>, e.g. x12 (session 18: at step 1000 the screen ranked a
# stage A that went on to read the ball below two that did not; at step 2000 it stood out)
SCREEN_STEPS=${SCREEN_STEPS:-1000}
SX=""
if [ -n "${SCREEN_A:-}" ]; then
  SX=x
  [ "$SCREEN_STEPS" = 1000 ] || for n in $SCREEN_STEPS; do SX=$SX$((n / 1000)); done
fi
CK=${KP:+k_}${SA:+${SA}_}${FA:+f_}${SX:+${SX}_}  # cell names: k_, sa<p>_, f_, x_ or x12_ (then s<p>_ below)
KP=$KP$SA$FA$SX  # every run name below carries the stage-A markers
BASE="--preset tiny --dataset $DS --val-episodes 10 --seed $SEED --overrides $MODEL --no-progress --batch-size 32 --augment"

# the log's last line is the recorder's summary: a dataset without it did not finish (rerun: it resumes)
grep -q "'wall_s'" "$RUNS/${PRE}record$SFX.log" 2>/dev/null || $PY -m streampi.cli record --task "$SIM_TASK" $TASK_OPTS --episodes 240 \
    --out "$DS" --workers 2 --seed $((10000 * SEED)) --codec libx264 --crf 0 --perturb-std "${PERTURB:-0.02}" --perturb-gripper-std 0.002 \
    --instruction "$PROMPT" --resume > "$RUNS/${PRE}record$SFX.log" 2>&1 \
    || grep -q "'wall_s'" "$RUNS/${PRE}record$SFX.log"  # finished short of 240 (perturbed experts failed): go on with it

A=$RUNS/${PRE}${KP}a_t1$SFX
A_FLAGS="$BASE $SDA_FLAGS $FA_FLAGS --frames 1 --steps $STEPS_A --lr 7e-4 --warmup 30 --val-every 500 --save-every 500 --resume"
if [ -n "$SX" ] && [ ! -f "$A/final/model.safetensors" ]; then
  CANDS=""
  for s in $SCREEN_A; do CANDS="$CANDS ${A}_i$s/last"; done
  for n in $SCREEN_STEPS; do
    for c in $CANDS; do
      run=${c%/last}
      if [ "$(jobs -rp | wc -l)" -ge 2 ]; then wait -n; fi
      # shellcheck disable=SC2086  # $A_FLAGS is a list of flags; a later --seed overrides $BASE's
      $PY -m streampi.cli train $A_FLAGS --seed "${run##*_i}" --threads 1 --stop-at "$n" --out "$run" >> "$run.log" 2>&1 &
    done
    wait
    LAST=$([ "$n" = "${SCREEN_STEPS##* }" ] && echo 1 || echo 0)
    PICK=$A.pick$([ "$LAST" = 1 ] || echo "$n").json
    # shellcheck disable=SC2086  # $CANDS is a list of paths
    [ -s "$PICK" ] || { $PY -m streampi.experiments pick-looking --candidates $CANDS --dataset "$DS" --at "${SCREEN_AT:-3,9}" \
        > "$PICK.partial" && mv "$PICK.partial" "$PICK"; }
    [ "$LAST" = 1 ] && break
    KEEP=$(( ($(wc -w <<< "$CANDS") + 1) / 2 ))  # the better half, rounded up, goes on to the next round
    CANDS=$($PY -c "import json, sys; print(*json.load(open(sys.argv[1]))['ranking'][:int(sys.argv[2])])" "$PICK" "$KEEP")
  done
  [ -d "$A" ] || cp -r "$(dirname "$(json_get "$A.pick.json" chosen)")" "$A"
fi
# a screened A goes on with its candidate's training seed (the sampler's draws depend on it)
SEED_A=$SEED
[ -f "$A/last/config.json" ] && SEED_A=$(json_get "$A/last/config.json" extra train seed)
# shellcheck disable=SC2086  # $A_FLAGS is a list of flags
[ -f "$A/final/model.safetensors" ] || $PY -m streampi.cli train $A_FLAGS --seed "$SEED_A" --threads "$THREADS_A" --out "$A" > "$A.log" 2>&1
EVAL="--task $SIM_TASK $TASK_OPTS --workers 2 --no-progress --interval 5"
# check NAME RUN: the single-frame RUN on the selection seeds into $RUNS/eval/sel_<prefix>NAME<seed> (skipped when done)
check() {
  [ -f "$RUNS/eval/sel_$PRE$1$SFX.json" ] || $PY -m streampi.cli eval --checkpoint "$2/final" --frames 1 $EVAL \
      --episodes "$SELECT" --seed 300000 --out "$RUNS/eval/sel_$PRE$1$SFX"
}
check "${KP}a" "$A"
A2M=""
if [ "$STEPS_A2" != 0 ]; then  # A2: the single-frame model trained longer (one more cosine cycle) before the stages
  A2=$RUNS/${PRE}${KP}${SP}a2_t1$SFX
  # shellcheck disable=SC2086  # $SD_FLAGS and $FA_FLAGS are lists of flags
  [ -f "$A2/final/model.safetensors" ] || $PY -m streampi.cli train $BASE $SD_FLAGS $FA_FLAGS --threads "$THREADS_A" --frames 1 --steps "$STEPS_A2" \
      --lr 5e-4 --warmup 20 --val-every 1000 --save-every 1000 --init "$A/final" --resume --out "$A2" > "$A2.log" 2>&1
  check "${KP}${SP}a2" "$A2"
  A=$A2 A2M=a2  # every later run and cell name carries a2 (before session 22 they did not: the cup and pen tasks)
fi

# STEPS_B other than 1500 names the B runs and cells b<steps> (runs <prefix>b3000_t5, cells ..._b3000_t5; DAgger
# rounds after it b3000dg<k>): a longer stage B is a different model from the same A, not a resumed one
BL=$([ "$STEPS_B" = 1500 ] || echo "$STEPS_B")
RK=$KP$SP$A2M CP=$CK${SP:+${SP}_}${A2M:+${A2M}_}  # every later run's markers, every later cell's prefix
INIT=$A B=${PRE}${RK}b$BL C="$CP${BL:+b${BL}_}" POOL_FLAGS=""
if [ "$POOL" != 4 ]; then
  POOL_FLAGS="--overrides ${MODEL/vision__pool=4/vision__pool=$POOL}"  # argparse keeps the last --overrides
  AP=$RUNS/${PRE}${RK}ap${POOL}_t1$SFX
  # shellcheck disable=SC2086  # $POOL_FLAGS is a list of flags
  [ -f "$AP/final/model.safetensors" ] || $PY -m streampi.cli train $BASE $POOL_FLAGS $SD_FLAGS --threads 2 --frames 1 \
      --steps "$STEPS_P" --lr 5e-4 --warmup 20 --val-every 500 --save-every 500 --init "$A/final" --resume \
      --out "$AP" > "$AP.log" 2>&1
  check "${RK}ap$POOL" "$AP"
  INIT=$AP B=${PRE}${RK}bp$POOL$BL C=${CP}p${POOL}_${BL:+b${BL}_}
fi

# stage OUT FRAMES STEPS [train flags...]: one run from $INIT in the background (skipped when OUT is done;
# a later --dataset or --init flag overrides $BASE's: argparse keeps the last)
stage() {
  local out=$1 frames=$2 steps=$3
  shift 3
  # shellcheck disable=SC2086  # $POOL_FLAGS and $SD_FLAGS are lists of flags
  [ -f "$out/final/model.safetensors" ] || $PY -m streampi.cli train $BASE $POOL_FLAGS $SD_FLAGS --threads 1 --frames "$frames" \
      --init "$INIT/final" --steps "$steps" --lr 3e-4 --warmup 10 --val-every 500 --save-every 250 --resume "$@" \
      --out "$out" > "$out.log" 2>&1 &
}
# cell NAME RUN FRAMES CACHE: evaluate $RUNS/RUN/final into $RUNS/eval/<tag><seed>_NAME (skipped when done)
cell() {
  local out=$RUNS/eval/$TAG${SFX}_$1
  [ -f "$out.json" ] || $PY -m streampi.cli eval --checkpoint "$RUNS/$2/final" --frames "$3" --cache "$4" $EVAL \
      --episodes "$EPISODES" --seed 100000 --out "$out"
}

for T in $TS; do stage "$RUNS/${B}_t$T$SFX" "$T" "$STEPS_B"; done
for v in ${VARIANTS:-}; do
  case $v in
    causal) stage "$RUNS/${B}_causal$SFX" 5 "$STEPS_B" --intra-unit causal ;;
    d1) stage "$RUNS/${B}_d1$SFX" 5 "$STEPS_B" --interval fixed --delta 1 ;;
    nm) stage "$RUNS/${B}_nm$SFX" 5 "$STEPS_B" --interval fixed --delta 5 --mask none ;;
    *) echo "unknown variant $v" >&2; exit 2 ;;
  esac
done
wait
for T in $TS; do cell "${C}t$T" "${B}_t$T$SFX" "$T" sliding; done
case "${CROSS:-1} $TS " in 1*" 5 "*)  # CROSS=0: only the T cells
  cell "${C}t5x1" "${B}_t5$SFX" 1 sliding; cell "${C}t5x3" "${B}_t5$SFX" 3 sliding; cell "${C}t5t" "${B}_t5$SFX" 5 tumbling ;;
esac
for v in ${VARIANTS:-}; do cell "$C$v" "${B}_$v$SFX" 5 sliding; done
case " ${VARIANTS:-} " in *" nm "*) cell "${C}nmx1" "${B}_nm$SFX" 1 sliding ;; esac

# D: DAgger rounds (DAGGER=K), each from the previous stage: B, then dg1, dg2, ...
PREV=$B PREV_DS=$DS
STEPS_D=${STEPS_D:-$STEPS_B}
DL=$([ "$STEPS_D" = 1500 ] || echo "$STEPS_D")  # as BL: a round of other steps is another model, not a resumed one
for K in $(seq 1 "${DAGGER:-0}"); do
  [ -f "$RUNS/${PREV}_t5$SFX/final/model.safetensors" ] || { echo "DAgger round $K needs the T=5 model ${PREV}_t5$SFX" >&2; exit 1; }
  DGM=dg$K${DL:+d$DL}  # the round's marker
  DG=${PRE}${RK}${BL:+b$BL}$DGM DSK=$RUNS/${TAG}${RK}${BL:+b$BL}_dagger$K${DL:+d$DL}$SFX
  if [ ! -f "$DSK/.done" ]; then
    [ -d "$DSK" ] || { cp -r "$PREV_DS" "$DSK"; rm -f "$DSK/.done"; }
    n=$(( $(json_get "$PREV_DS/meta/info.json" total_episodes) + ${DAGGER_EPS:-120} ))
    $PY -m streampi.cli record --task "$SIM_TASK" $TASK_OPTS --episodes "$n" --out "$DSK" --workers 2 --resume \
        --seed $((5000 + 1000 * (K - 1) + 10000 * SEED)) --codec libx264 --crf 0 --instruction "$PROMPT" \
        --driver "$RUNS/${PREV}_t5$SFX/final" --driver-frames 5 > "$RUNS/${PRE}${RK}${BL:+b$BL}record_$DGM$SFX.log" 2>&1 \
        || { echo "DAgger round $K's recording failed: see $RUNS/${PRE}${RK}${BL:+b$BL}record_$DGM$SFX.log" >&2; exit 1; }
    touch "$DSK/.done"
  fi
  for T in $TS; do
    INIT=$RUNS/${PREV}_t$T$SFX stage "$RUNS/${DG}_t$T$SFX" "$T" "$STEPS_D" --dataset "$DSK"
  done
  wait
  for T in $TS; do cell "${C}${DGM}_t$T" "${DG}_t$T$SFX" "$T" sliding; done
  case " $TS " in *" 5 "*) cell "${C}${DGM}_t5x1" "${DG}_t5$SFX" 1 sliding ;; esac
  PREV=$DG PREV_DS=$DSK
done
