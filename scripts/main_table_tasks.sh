# Sourced by exp_main_table.sh and report_main_table.sh: one task's main-table settings, from $TASK:
# SIM_TASK and TASK_OPTS (the simulator task and its --option flags: a table task may be a sim task with options),
# PROMPT (the tiny model's 56 prompt slots hold 40 state/format tokens + 16 characters), TAG (names the
# dataset and the evaluation cells) and PRE (the run prefix; the rolling ball's is empty: it came first).
SIM_TASK=$TASK TASK_OPTS=""
case $TASK in
  rolling_ball) PROMPT="stop the ball" TAG=rball PRE="" ;;
  # the ball out of the cameras' sight from 0.4 s on (sim/tasks/rolling_ball.py): no chasing where it is now
  rolling_ball_hidden) SIM_TASK=rolling_ball TASK_OPTS="--option hide_after=0.4" PROMPT="stop the ball" TAG=rbh PRE=h_ ;;
  cup_sleeve) PROMPT="cup into sleeve" TAG=cs PRE=cs_ ;;
  pen_bottle) PROMPT="pen into bottle" TAG=pb PRE=pb_ ;;
  *) echo "no main-table settings for task $TASK" >&2; exit 2 ;;
esac
export SIM_TASK TASK_OPTS PROMPT TAG PRE
