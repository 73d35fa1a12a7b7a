import numpy as np

from robot.piper import params
from streampi import cli
from streampi.types import ActionChunk, STATE_DIM, arm_slice


def test_arm_slices_cover_the_14_dim_vector():
    v = np.arange(STATE_DIM)
    assert list(v[arm_slice("left")]) == list(range(7))
    assert list(v[arm_slice("right")]) == list(range(7, 14))


def test_chunk_times_are_spaced_by_dt():
    chunk = ActionChunk(actions=np.zeros((4, STATE_DIM), np.float32), timestamp=10.0, dt=0.5)
    assert chunk.horizon == 4
    np.testing.assert_allclose(chunk.times(), [10.0, 10.5, 11.0, 11.5])


def test_limits_are_ordered_and_home_is_inside():
    assert np.all(params.state_lower() < params.state_upper())
    assert np.all(params.HOME_QPOS >= params.JOINT_LOWER) and np.all(params.HOME_QPOS <= params.JOINT_UPPER)


def test_cli_lists_commands_and_refuses_unknown(capsys):
    assert cli.main([]) == 0
    assert "launch" in capsys.readouterr().out
    assert cli.main(["no-such-command"]) == 2


def test_every_executor_command_takes_the_same_table_lift_flag():
    """``--table-lift`` comes from one helper (robot.executor.config) in the node, eval and record
    (eval's is exercised in tests/test_eval.py)."""
    import argparse

    from nodes import executor as node
    from robot.executor.config import add_table_lift_arg

    assert node.parse(["--table-lift", "0.02"]).table_lift == 0.02 and node.parse([]).table_lift == 0.0
    ap = argparse.ArgumentParser()
    add_table_lift_arg(ap)
    assert ap.parse_args(["--table-lift", "0.01"]).table_lift == 0.01
