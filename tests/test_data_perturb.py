"""Noise injection while recording: the arms execute a perturbed chunk, the labels stay the expert's."""
import numpy as np

from sim.experts import ready_q14
from streampi.data.record import RecordJob, record_one
from streampi.data.rollout import RolloutConfig, perturbation_scale

SHELL = (("level", "touch"), ("swaps", "none"))


def _hold(perturb_std: float):
    # frames 0-11: the ball is being covered, the expert holds the ready pose
    rollout = RolloutConfig(max_frames=12, stop_on_success=False, perturb_std=perturb_std, table_lift=0.02 if perturb_std else 0.0)
    job = RecordJob("shell_game", 3, 64, SHELL, rollout, keep_failed=True)
    _, ep, _ = record_one(job)
    return ep


def test_perturbed_hold_keeps_clean_labels():
    q0 = ready_q14()
    clean, noisy = _hold(0.0), _hold(0.03)
    assert np.abs(clean.state - q0).max() < 1e-3  # the expert's hold is exact without noise
    assert np.abs(clean.action - q0).max() < 1e-6
    assert np.abs(noisy.state[6:] - q0).max() > 0.01  # the arms were pushed off the pose ...
    assert np.abs(noisy.action - q0).max() < 1e-6  # ... and the labels still say "hold the ready pose"
    assert noisy.extra["perturb_std"] == 0.03
    assert (noisy.extra["table_lift"], clean.extra["table_lift"]) == (0.02, 0.0)  # what the executor was allowed
    assert noisy.extra["table_lifts"] == 0  # a hold in the air touches no table


def test_perturbation_scale_separates_grippers():
    scale = perturbation_scale(RolloutConfig(perturb_std=0.03, perturb_gripper_std=0.002))
    assert scale.shape == (14,)
    assert scale[6] == scale[13] == 0.002
    assert np.all(np.delete(scale, [6, 13]) == 0.03)


def test_driver_moves_the_arms_and_the_expert_labels():
    import sim
    from streampi.data.record import expert_source
    from streampi.data.rollout import run_episode
    from streampi.types import ActionChunk

    q0 = ready_q14()
    env = sim.make("shell_game", seed=3, image_size=32, level="touch", swaps="none")
    try:
        def hold(obs):  # a "policy" that never reaches
            return ActionChunk(actions=np.tile(q0, (30, 1)).astype(np.float32), timestamp=obs.timestamp)

        res = run_episode(env, expert_source(env, 30), RolloutConfig(max_frames=40, stop_on_success=False), record=True, driver=hold)
        states, labels = np.stack(res.states), np.stack(res.actions)
        assert np.abs(states - q0).max() < 1e-3  # the driver held the arms ...
        assert np.abs(labels[-1] - q0).max() > 0.1  # ... while the expert's labels reach for the cup
        assert not res.success
    finally:
        env.close()


def test_hold_until_turn_keeps_the_arms_still_until_the_game_master_lets_go():
    """hold_until_turn: a source that moves the arms at once is held at the start pose until the shell game's release
    (frame 12 without swaps), then moves them; without it the arms move from the first frames. The source is called
    every interval either way."""
    import sim
    from streampi.data.rollout import run_episode
    from streampi.types import ActionChunk

    q0 = ready_q14()
    away = q0.copy()
    away[1] += 0.3  # the left shoulder, well clear of every cup
    env = sim.make("shell_game", seed=3, image_size=32, level="touch", swaps="none")
    try:
        calls = []

        def reach(obs):
            calls.append(round(obs.timestamp * 30))
            return ActionChunk(actions=np.tile(away, (30, 1)).astype(np.float32), timestamp=obs.timestamp)

        held = run_episode(env, reach, RolloutConfig(max_frames=24, interval=7, stop_on_success=False, hold_until_turn=True),
                           record=True)
        assert calls == [0, 7, 14, 21]
        states = np.stack(held.states)
        assert np.abs(states[:15] - q0).max() < 1e-3  # held through the chunks asked for at frames 0 and 7
        assert np.abs(states[-1] - q0).max() > 0.05  # the chunk asked for at frame 14, after the release, moves them
        free = np.stack(run_episode(env, reach, RolloutConfig(max_frames=12, interval=7, stop_on_success=False),
                                    record=True).states)
        assert np.abs(free[-1] - q0).max() > 0.05
    finally:
        env.close()
