# Sourced by exp_main_table.sh and report_main_table.sh: one task's main-table settings, from $TASK:
# PROMPT (the tiny model's 56 prompt slots hold 40 state/format tokens + 16 characters), TAG (names the
# dataset and the evaluation cells) and PRE (the run prefix; the rolling ball's is empty: it came first).
case $TASK in
  rolling_ball) PROMPT="stop the ball" TAG=rball PRE="" ;;
  cup_sleeve) PROMPT="cup into sleeve" TAG=cs PRE=cs_ ;;
  pen_bottle) PROMPT="pen into bottle" TAG=pb PRE=pb_ ;;
  *) echo "no main-table settings for task $TASK" >&2; exit 2 ;;
esac
export PROMPT TAG PRE
