"""Shell game: the hidden ball leaves no trace in frames or state; the expert wins, holding loses."""
import numpy as np
import pytest

import sim
from sim import experts as E
from sim.tasks import shell_game as sg


@pytest.fixture(scope="module")
def env():
    e = sim.make("shell_game", seed=0, image_size=64)
    yield e
    e.close()


def _rollout_hold(env, start, pairs, steps):
    env.reset(options={"start": start, "pairs": pairs})
    frames, states = [], []
    hold = E.ready_q14()
    for _ in range(steps):
        obs = env.step(hold)
        frames.append(obs.images)
        states.append(obs.state)
    return frames, states


def test_patterns_are_the_papers_fifteen():
    assert len(sg.PATTERNS) == 15 and len(set(sg.PATTERNS)) == 15
    for p in sg.PATTERNS:
        start, pairs = sg.parse_pattern(p)
        assert 1 <= len(pairs) <= 2 and all(a != b for a, b in pairs)


@pytest.mark.parametrize("pairs", [[(0, 1)], [(0, 2), (2, 1)]])
def test_decision_frames_identical_whichever_cup_hides_the_ball(env, pairs):
    release_step = int(round(sg.release_time(len(pairs)) * 30))
    runs = [_rollout_hold(env, start, pairs, release_step) for start in range(3)]
    answers = set()
    for start in range(3):
        env.reset(options={"start": start, "pairs": pairs})
        answers.add(env.privileged()["answer"])
    assert len(answers) == 3  # the hidden variable really differs
    cue = sg.CUE_FRAMES // 2
    assert not np.array_equal(runs[0][0][cue]["front"], runs[1][0][cue]["front"])  # the cue is visible
    for k in range(sg.COVERED_FRAME, release_step):  # obs after step k+1 is at frame k+1
        for start in (1, 2):
            for cam in runs[0][0][k]:
                np.testing.assert_array_equal(runs[0][0][k][cam], runs[start][0][k][cam], err_msg=f"step {k} {cam}")
            np.testing.assert_array_equal(runs[0][1][k], runs[start][1][k])


def test_expert_does_not_move_before_the_release(env):
    chunks = []
    for start in range(3):
        env.reset(options={"start": start, "pairs": [(0, 1)]})
        ex = env.expert()
        while env.privileged()["phase"] != "decide":
            chunk = ex.act(env.privileged(), 50)  # even a long chunk must not carry the answer
            np.testing.assert_array_equal(chunk, np.tile(E.ready_q14(), (50, 1)).astype(np.float32))
            env.step(chunk[0])
        chunks.append(ex.act(env.privileged(), 50))
    assert not np.array_equal(chunks[0], chunks[2])  # once decided it goes for different cups


def _run(env, policy):
    env.reset()
    ex = env.expert()
    ok = False
    while not env.done:
        env.advance(policy(ex, env))  # no images needed
        ok = ok or env.success()
    return ok


@pytest.mark.parametrize("level", ["lift", "touch"])
def test_expert_succeeds_and_holding_fails(level):
    env = sim.make("shell_game", seed=0, image_size=32, level=level)
    for seed in range(2):
        env.seed = seed
        assert _run(env, lambda ex, e: ex.act(e.privileged(), 1)[0]), (level, seed)
    assert not _run(env, lambda ex, e: E.ready_q14())
    env.close()


def test_lifting_the_wrong_cup_fails(env):
    env.seed = 1
    def wrong(ex, e):
        priv = e.privileged()
        priv["answer"] = (priv["answer"] + 1) % 3
        return ex.act(priv, 1)[0]
    assert not _run(env, wrong)


def test_privileged_state_is_msgpack_able(env):
    import msgpack

    env.reset()
    env.step(E.ready_q14())
    assert msgpack.unpackb(msgpack.packb(env.privileged()))["task"] == "shell_game"


def test_same_seed_same_episode():
    a = sim.make("shell_game", seed=7, image_size=32)
    b = sim.make("shell_game", seed=7, image_size=32)
    a.reset(), b.reset()
    assert a.pattern == b.pattern
    for _ in range(5):
        oa, ob = a.step(E.ready_q14()), b.step(E.ready_q14())
    np.testing.assert_array_equal(oa.images["front"], ob.images["front"])


@pytest.mark.parametrize("pattern", sg.PATTERNS)
def test_ball_cup_ends_where_the_pattern_says(pattern):
    start, pairs = sg.parse_pattern(pattern)
    final = sg.SLOT_NAMES.index(pattern.split("-")[-1])
    pos, slot_of = sg.cup_positions(sg.release_time(len(pairs)) + 0.01, pairs)
    assert slot_of[start] == final  # cup i starts at slot i; the ball's cup is cup `start`
    assert abs(pos[start, 1] - sg.SLOT_Y[final]) < 1e-9
    assert sorted(np.round(pos[:, 1], 6)) == sorted(np.round(sg.SLOT_Y, 6))  # one cup per slot


def test_cups_never_overlap_during_the_shuffle():
    for pattern in sg.PATTERNS:
        _, pairs = sg.parse_pattern(pattern)
        for t in np.arange(0, sg.release_time(len(pairs)) + 0.05, 0.002):
            pos, _ = sg.cup_positions(t, pairs)
            for i in range(3):
                for j in range(i + 1, 3):
                    assert np.linalg.norm(pos[i, :2] - pos[j, :2]) > 2 * sg.CUP_RADIUS + 0.005, (pattern, t)
