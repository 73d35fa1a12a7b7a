#!/usr/bin/env bash
# Collects one task's evaluations of scripts/exp_main_table.sh (both training seeds, POOL=2 cells, the
# ablation variants and the DAgger rounds where run) into docs/results/<task>.{md,json,png}; the text above the table is
# $RUNS/notes_<tag>.md. Cells that were not evaluated are left out, unless KEEP=1: then the cells and training
# entries of the committed docs/results/<task>.json that are not found again stay (a lost run directory's numbers).
# OUT_DIR=dir writes the page there instead (a trial look). Usage: [KEEP=1] [OUT_DIR=dir] scripts/report_main_table.sh TASK [run_dir]
set -euo pipefail
cd "$(dirname "$0")/.."
TASK=$1
RUNS=${2:-/work/runs7}
. scripts/main_table_tasks.sh  # TAG, PRE
export MUJOCO_GL=${MUJOCO_GL:-egl}  # cells recorded before an outcome field existed get it from the simulator
EVALS=""
LOGS=""
for sfx in "" _s1; do
  for p in "" p2_ k_ k_s1_ s1_ k_sa1_ k_sa1_s1_ k_sa1_f_s1_ k_sa1_x_s1_ k_sa1_f_x12_s1_ k_sa1_f_x12_s1_b3000_ \
           k_sa1_f_x12_s1_a2_b3000_; do  # 9 tokens per view; POOL=2: 36; KEYPOINTS=1 (k_), STATE_DROPOUT=1 (s1_), FOCUS_A (f_), SCREEN_A (x_; in two rounds: x12_), STEPS_A2 (a2_), STEPS_B=3000 (b3000_)
    # *_more: more episodes of a cell, later seeds; dec_*: the rolling ball's decision-frame stage;
    # t5x10: the T=5 model run with 10 frames; t5j: with test-time interval jitter (delta ~ U{3..7}); bl_t1: stage B's T=1 model trained longer; a_t1 / wa_t1: stage A
    # and the hidden ball's stage A with every width doubled (run hw_a_t1); nm(x1): the variant
    # without temporal masking (and run with one frame); _rs / _fx / _ns0 / _ns05: stage B's T=1 and T=5 cells
    # again with seeded noise / one noise draw per episode / noise scale 0 / 0.5 (the hidden ball's sampling checks;
    # session 23's noise-scale-0 cells of the A2 recipe, chosen on the selection seeds: *_ns0_more, t3_ns0, t5x1_ns0; t10(_more): a T=10 stage B)
    for c in a_t1 a2_t1 wa_t1 t1 t3 t5 t5x1 t5x3 t5x10 t5t t5j causal d1 nm nmx1 t1_more t5_more dec_t1 dec_t5 dec_t5x1 bl_t1 \
             t1_rs t5_rs t1_fx t5_fx t1_ns0 t5_ns0 t1_ns05 t5_ns05 t1_ns0_more t5_ns0_more t3_ns0 t5x1_ns0 t10 t10_more; do
      [ -f "$RUNS/eval/$TAG${sfx}_$p$c.json" ] && EVALS="$EVALS $RUNS/eval/$TAG${sfx}_$p$c.json"
    done
  done
  DG_RUNS=""
  for k in 1 2 3 4; do  # DAgger rounds (k_sa1_f_x12_s1_b3000_: the hidden ball's session-21 rounds)
    for p in "" k_sa1_f_x12_s1_b3000_; do
      # dg<k>own_t1: T=1 fine-tuned on a round driven by T=1 itself (the fairness check)
      for c in _t1 _t3 _t5 _t5x1 own_t1 _t1_more _t5_more; do  # *_more: later seeds
        [ -f "$RUNS/eval/$TAG${sfx}_${p}dg$k$c.json" ] && EVALS="$EVALS $RUNS/eval/$TAG${sfx}_${p}dg$k$c.json"
      done
    done
    DG_RUNS="$DG_RUNS dg${k}_t1 dg${k}_t3 dg${k}_t5 dg${k}own_t1"
    DG_RUNS="$DG_RUNS ksa1fx12s1b3000dg${k}_t1 ksa1fx12s1b3000dg${k}_t5 ksa1fx12s1b3000dg${k}own_t1"
  done
  for d in a_t1 a2_t1 b_t1 b_t3 b_t5 b_causal b_d1 b_nm ap2_t1 bp2_t1 bp2_t3 bp2_t5 bp2_causal bp2_d1 $DG_RUNS \
           dec1_t1 dec1_t5 dec_t1 dec_t5 bl_t1 ka_t1 ks1a2_t1 ks1b_t1 ks1b_t3 ks1b_t5 s1a2_t1 ksa1a_t1 ksa1s1b_t1 ksa1s1b_t3 ksa1s1b_t5 \
           ksa1fa_t1 ksa1fs1b_t1 ksa1fs1b_t3 ksa1fs1b_t5 ksa1xa_t1 ksa1xs1b_t1 ksa1xs1b_t3 ksa1xs1b_t5 \
           ksa1fx12a_t1 ksa1fx12s1b_t1 ksa1fx12s1b_t3 ksa1fx12s1b_t5 ksa1fx12s1b3000_t1 ksa1fx12s1b3000_t5 \
           ksa1fx12s1a2_t1 ksa1fx12s1a2b3000_t1 ksa1fx12s1a2b3000_t3 ksa1fx12s1a2b3000_t5 ksa1fx12s1a2b3000_t10; do
    [ -f "$RUNS/$PRE$d$sfx/final/model.safetensors" ] && LOGS="$LOGS $RUNS/$PRE$d$sfx/train_log.jsonl"
  done
  # the hidden ball's wide stage A (session 14: every width doubled, /work/runs9/wide_chain.sh)
  [ -f "$RUNS/hw_a_t1$sfx/final/model.safetensors" ] && LOGS="$LOGS $RUNS/hw_a_t1$sfx/train_log.jsonl"
done
# shellcheck disable=SC2086  # word splitting of the path lists is intended
${PY:-.venv/bin/python} -m streampi.experiments report --name "$TASK" --eval $EVALS --train-log $LOGS ${OUT_DIR:+--out-dir "$OUT_DIR"} \
    --notes-file "$RUNS/notes_$TAG.md" ${KEEP:+--keep "docs/results/$TASK.json"}
