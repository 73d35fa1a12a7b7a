"""Every task: deterministic per seed, bad actions handled, expert succeeds, holding does not.

The 100-seed expert check is a command (its result is committed in docs/results/):
``streampi sim --task <name> --check 100``. Here a few seeds per task keep ``make test`` fast.
"""
import msgpack
import numpy as np
import pytest

import sim
from sim import experts as E
from sim.cli import run_episode
from sim.tasks.cup_sleeve import CUP_RADIUS

IMPLEMENTED = list(sim.TASKS)
SEEDS = 3


def _importable(name):
    try:
        sim.task_class(name)
        return True
    except ImportError:
        return False


TASKS = [t for t in IMPLEMENTED if _importable(t)]


@pytest.fixture(scope="module", params=TASKS)
def env(request):
    e = sim.make(request.param, seed=0, image_size=32)
    yield e
    e.close()


def test_registry():
    assert sim.TASKS == ("shell_game", "rolling_bottle", "rolling_ball", "cup_sleeve", "pen_bottle")
    with pytest.raises(ValueError):
        sim.make("no_such_task")


def test_observation_contract(env):
    obs = env.reset()
    assert set(obs.images) == {"front", "left_wrist", "right_wrist"}
    assert obs.images["front"].shape == (32, 32, 3) and obs.state.shape == (14,) and obs.state.dtype == np.float32
    assert obs.instruction == env.instruction and obs.instruction
    priv = msgpack.unpackb(msgpack.packb(env.privileged()))
    assert priv["task"] == env.name and priv["time"] == 0.0
    chunk = env.expert().act(env.privileged(), 10)
    assert chunk.shape == (10, 14) and chunk.dtype == np.float32


def test_deterministic_per_seed_and_seeds_differ(env):
    def run(seed):
        env.reset(seed=seed)
        ex = env.expert()
        for _ in range(20):
            obs = env.step(ex.act(env.privileged(), 1)[0])
        return obs.images["front"], env.privileged()

    a, pa = run(4)
    b, pb = run(4)
    np.testing.assert_array_equal(a, b)
    assert pa == pb
    others = [run(s)[0] for s in (5, 6, 7)]  # (two seeds may draw the same shell-game pattern)
    assert any(not np.array_equal(a, c) for c in others)


def test_bad_actions(env):
    env.reset()
    steps = env.steps
    for bad in (np.zeros(7), np.full(14, np.nan), "x"):
        with pytest.raises(ValueError):
            env.step(bad)
    assert env.steps == steps  # nothing was applied
    q = np.array(E.ready_q14())
    q[0] = 99.0
    env.step(q)
    assert env.sim.last_clamped and env.sim.command()[0] < 3.0


def test_expert_succeeds_and_hold_fails(env):
    for seed in range(SEEDS):
        env.seed = seed
        assert run_episode(env, "expert"), (env.name, seed)
    env.seed = 0
    assert not run_episode(env, "hold")


def test_expert_succeeds_when_replanned_every_5_frames(env):
    """As a policy node runs it: a 50-step chunk every 5 frames, only the first 5 executed."""
    env.reset(seed=1)
    ex = env.expert()
    ok = False
    while not env.done:
        if env.steps % 5 == 0:
            chunk, k = ex.act(env.privileged(), 50), 0
        env.advance(chunk[k])
        k += 1
        ok = ok or env.success()
    assert ok, env.name


def test_outcome_tells_how_far_a_failed_episode_got(env):
    """``outcome()`` is JSON-able and restarts with each episode; for the rolling bottle it separates a
    lift from a miss (the expert touches and lifts; holding never comes near)."""
    import json

    env.seed = 0
    assert run_episode(env, "expert")
    after_expert = env.outcome()
    json.dumps(after_expert)
    assert not run_episode(env, "hold")
    after_hold = env.outcome()
    if env.name == "rolling_bottle":
        assert after_expert["touched_bottle"] and after_expert["max_rise_cm"] > 5 and after_expert["closest_cm"] < 3
        assert not after_hold["touched_bottle"] and after_hold["max_rise_cm"] < 0.5 and after_hold["closest_cm"] > 5
    if env.name == "shell_game":
        assert any(after_expert["touched"]) and not any(after_hold["touched"])
    if env.name == "pen_bottle":
        assert after_expert == {"touched_pen": True, "pen_out": True, "closest_cm": pytest.approx(0.0, abs=0.3),
                                "inserted": True, "released_in": True, "left_after_release": False}
        assert not any(v for k, v in after_hold.items() if k != "closest_cm") and after_hold["closest_cm"] > 5
    if env.name == "cup_sleeve":
        assert after_expert["touched_cup"] and after_expert["entered"] and after_expert["upright_at_end"]
        assert after_expert["raised_cm"] > 4 and after_expert["closest_cm"] < 1.5  # carried over the sleeve, set in it
        assert not after_hold["touched_cup"] and not after_hold["entered"] and after_hold["raised_cm"] < 0.5
        assert after_hold["position"] == after_expert["position"] in ("center", "left-far", "right-far", "left-near", "right-near")
        env.reset()  # a cup knocked onto its side is not a lifted one
        env.set_free_pose("cup", [0.22, 0.0, CUP_RADIUS], quat=(np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0))
        for _ in range(10):
            env.advance(E.ready_q14())
        assert env.outcome()["raised_cm"] <= 0.0
