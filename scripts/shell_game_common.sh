# Shared by the shell-game experiment scripts and exp_main_table.sh (source it; it defines variables and functions).
# MODEL: the 0.75 M-parameter tiny variant of every run since run 3: front camera only, patch 8 pooled 4x4
# to 9 tokens per view, 56 prompt slots.
MODEL="num_views=1,max_prompt_len=56,vision__patch_size=8,vision__width=64,vision__depth=2,vision__mlp_dim=128,vision__heads=2,vision__pool=4,backbone__width=96,backbone__depth=3,backbone__mlp_dim=256,backbone__heads=2,backbone__head_dim=48,expert__width=64,expert__depth=3,expert__mlp_dim=128,expert__heads=2,expert__head_dim=48"
# MODEL_EXTRA: overrides appended (a later key wins), e.g. the compact prompt of session 33:
# MODEL_EXTRA=tokenizer=bytes_compact,vocab_size=518,max_prompt_len=32 (units of 41 tokens instead of 65)
MODEL="$MODEL${MODEL_EXTRA:+,$MODEL_EXTRA}"
PY=${PY:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl}

# json_get FILE KEY...: one field of a JSON file (nested keys in turn); FILE - reads standard input
json_get() {
  $PY -c "import functools, json, sys; f = sys.stdin if sys.argv[1] == '-' else open(sys.argv[1]); \
print(functools.reduce(lambda d, k: d[k], sys.argv[2:], json.load(f)))" "$@"
}

# The budget recipe's bw stage (exp_shell_game_budget.sh), also timed alone by bench_budget_step_cost.sh: flow-time
# Beta alpha, focus (frames 9-14 5x) and the fixed gap between history frames
BW_ALPHA=2
BW_FOCUS=9:15:5
BW_DELTA=7

# finetune OUT INIT DATASET STEPS TIME_ALPHA FOCUS VAL_EPISODES VAL_EVERY [extra train flags...]:
# one fine-tuning stage for one T ($T, training seed $SEED) with the settings every run-4/5 stage shares;
# skipped when OUT already holds a final checkpoint. Extra flags override the defaults (argparse keeps the last
# value), e.g. --delta 7, and $EXTRA (an ablation's flags) comes after them, so it overrides even those.
finetune() {
  local out=$1 init=$2 ds=$3 steps=$4 alpha=$5 focus=$6 val_eps=$7 val_every=$8
  shift 8
  [ -f "$out/final/model.safetensors" ] || $PY -m streampi.cli train --preset tiny --dataset "$ds" --val-episodes "$val_eps" \
      --seed "${SEED:-0}" --threads 1 --overrides "$MODEL" --no-progress --batch-size 32 --augment --time-alpha "$alpha" \
      --steps "$steps" --lr 3e-4 --warmup 10 --val-every "$val_every" --save-every 100 --focus "$focus" \
      --interval fixed --delta 5 --mask none --frames "$T" --init "$init" "$@" ${EXTRA:-} --out "$out" > "$out.log" 2>&1
}

# stage_logs RUNS SFX STAGE...: the train_log.jsonl of every STAGE_t<T>SFX (T = 1, 3, 5) under RUNS that finished,
# space-separated (what a report script hands to `experiments report --train-log`)
stage_logs() {
  local runs=$1 sfx=$2 stage T
  shift 2
  for stage in "$@"; do
    for T in 1 3 5; do
      [ -f "$runs/${stage}_t$T$sfx/final/model.safetensors" ] && printf ' %s' "$runs/${stage}_t$T$sfx/train_log.jsonl"
    done
  done
  return 0
}

# dagger_round OUT FROM DRIVER FIRST_SEED EPISODES SWAPS INTERVAL LOG: one DAgger recording. FROM (a dataset) is copied
# to OUT and EPISODES more episodes of swap set SWAPS (seeds FIRST_SEED..) are appended, driven by the T=5 checkpoint
# DRIVER every INTERVAL frames and labelled by the expert; the recorder's output goes to LOG. OUT/.done marks a finished
# round, which is skipped; a marker copied from FROM is dropped, so an interrupted round resumes instead. HOLD=1: the
# driver moves the arms only from the release on (record --hold-until-turn), so the driven episodes never show the
# answer-dependent poses a policy that sees the ball drifts into (session 37, rollout.py's module doc).
dagger_round() {
  local out=$1 from=$2 driver=$3 seed=$4 added=$5 swaps=$6 interval=$7 log=$8
  [ -f "$out/.done" ] && return 0
  [ -f "$driver/model.safetensors" ] || { echo "the DAgger round $out needs the T=5 model $driver" >&2; exit 1; }
  # -L: FROM may be a symlink to another run's dataset (a run that shares its first stages, session 36's runs30);
  # cp -r would copy the link, and this round would append its episodes to that run's data
  [ -d "$out" ] || { cp -rL "$from" "$out"; rm -f "$out/.done"; }
  local total=$(( $(json_get "$from/meta/info.json" total_episodes) + added ))
  $PY -m streampi.cli record --task shell_game --episodes "$total" --out "$out" --workers 2 --seed "$seed" --resume \
      --option swaps="$swaps" --option level=touch --instruction "find the ball" --codec libx264 --crf 0 \
      --interval "$interval" --driver "$driver" --driver-frames 5 $([ "${HOLD:-0}" = 1 ] && echo --hold-until-turn) \
      > "$log" 2>&1 && touch "$out/.done"
}

