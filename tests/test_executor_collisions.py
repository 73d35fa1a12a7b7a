"""The executor's collision check off the path to the first command: early knots in submit (refusal),
later ones by the ticks just before they are needed (a collision there ends the plan at the last safe knot)."""
from __future__ import annotations

import numpy as np
import pytest
from executor_testlib import HOME, PERIOD, Recorder, chunk

from robot.executor import ChunkExecutor, ExecutorConfig
from robot.executor.kin import TwoArmChecker

DT = 1 / 30
JOINTS = np.tile(np.append(np.ones(6), 0.0), 2)  # (14,) 1 on the joints, 0 on the grippers


@pytest.fixture(scope="module")
def checker() -> TwoArmChecker:
    return TwoArmChecker()


def _inward() -> np.ndarray:
    q = HOME.copy()
    q[0], q[7] = -1.2, 1.2  # both arms swing toward the middle
    return q


def _toward(target: np.ndarray, n: int) -> np.ndarray:
    return HOME + np.linspace(0, 1, n)[:, None] * (target - HOME)


def _first_colliding(checker: TwoArmChecker, actions: np.ndarray) -> int:
    return next(i for i, q in enumerate(actions) if checker.collides(q))


class CountingKin:
    """Collides where joint 0 exceeds ``limit``; remembers every configuration it was asked about."""

    def __init__(self, limit: float = np.inf) -> None:
        self.limit = limit
        self.asked: list[np.ndarray] = []

    def collides(self, q14: np.ndarray) -> bool:
        self.asked.append(np.array(q14))
        return bool(q14[0] > self.limit)


def test_in_collision_agrees_with_the_named_pairs(checker):
    rng = np.random.default_rng(0)
    qs = HOME + rng.normal(0.0, 0.8, (200, 14))
    hits = [checker.collides(q) for q in qs]
    assert hits == [bool(checker.kin.collisions(q)) for q in qs]
    assert 20 < sum(hits) < 180  # both kinds were tried


def test_collision_answers_do_not_depend_on_what_was_checked_before():
    # a fresh checker's answers along a path, vs the same path after 200 random configurations
    # (coal's cached GJK guess made 1 cm finger penetrations pass after such a history)
    path = _toward(_inward(), 60)
    fresh = [TwoArmChecker().collides(q) for q in path[18:30]]
    used = TwoArmChecker()
    for q in HOME + np.random.default_rng(0).normal(0.0, 0.8, (200, 14)):
        used.collides(q)
    assert [used.collides(q) for q in path[18:30]] == fresh and any(fresh) and not all(fresh)


def test_late_colliding_knots_are_never_commanded_the_arm_holds_at_the_last_safe_knot(checker):
    ex = ChunkExecutor(ExecutorConfig(merge="latest"), kinematics=checker)
    rec = Recorder(ex)
    rec.tick(0.0, HOME)
    actions = _toward(_inward(), 60)
    bad = _first_colliding(checker, actions)
    assert bad > 18  # beyond what submit checks, so the chunk is accepted
    assert ex.submit(chunk(actions, 0.0, DT))
    assert ex.counters["collision_knots_checked"] < bad
    for k in range(1, int(2.5 / PERIOD)):
        rec.tick(k * PERIOD)
    t, q = rec.arrays()
    assert ex.counters["collision_truncations"] == 1 and ex.counters["rejected_collision"] == 0
    assert "collision" in ex.status()["last_collision"]
    assert not any(checker.collides(c) for c in q)
    safe = actions[bad - 1]
    # joint 0 moves monotonically toward the collision: it never passes the last safe knot ...
    assert q[:, 0].min() >= safe[0] - 1e-3
    # ... and the arm comes to rest there
    np.testing.assert_allclose(q[-1], np.clip(safe, ex.target_lower, ex.target_upper), atol=1e-3)
    assert np.abs(q[-1] - q[-20]).max() < 1e-4
    assert ex.status()["plan"]["times"][-1] == pytest.approx((bad - 1) * DT)


def test_chunk_whose_first_knot_collides_is_refused_and_the_plan_in_use_stays(checker):
    ex = ChunkExecutor(ExecutorConfig(merge="linear"), kinematics=checker)
    rec = Recorder(ex)
    rec.tick(0.0, HOME)
    safe = _toward(HOME + 0.05, 30)
    assert ex.submit(chunk(safe, 0.0, DT))
    for k in range(1, 10):
        rec.tick(k * PERIOD)
    before = ex.status()["plan"]
    t = 10 * PERIOD
    assert not ex.submit(chunk(np.tile(_inward(), (30, 1)), t, DT), now=t)
    assert ex.counters["rejected_collision"] == 1 and ex.counters["accepted"] == 1
    assert ex.status()["plan"] == before


def test_eager_mode_refuses_a_chunk_for_a_late_collision(checker):
    ex = ChunkExecutor(ExecutorConfig(merge="latest", collision_eager=True), kinematics=checker)
    ex.tick(0.0, HOME)
    assert not ex.submit(chunk(_toward(_inward(), 40), 0.0, DT))
    assert ex.counters["rejected_collision"] == 1


@pytest.mark.parametrize("lookahead", [0.0, 0.1])
@pytest.mark.parametrize("merge", ["latest", "linear", "ensemble"])
def test_ticks_only_sample_checked_knots_and_replaced_knots_are_never_checked(merge, lookahead):
    kin = CountingKin()
    cfg = ExecutorConfig(merge=merge, lookahead=lookahead)
    ex = ChunkExecutor(cfg, kinematics=kin)
    ex.tick(0.0, HOME)
    horizon, chunks = 50, 0
    for k in range(1, 400):
        now = k * PERIOD
        if k % 20 == 0:  # a 10 Hz policy, 50 ms latency
            acts = HOME + 0.1 * np.sin(np.arange(horizon) * DT + now)[:, None] * JOINTS
            assert ex.submit(chunk(acts, now - 0.05, DT), now=now)
            chunks += 1
        ex.tick(now, HOME)
        st = ex.status()
        if not chunks:
            continue
        # the next tick samples at most max_step + blend + lookahead ahead: that is checked already
        assert st["plan"]["checked_until"] >= now + cfg.max_step + cfg.blend + lookahead
    # every knot a tick could reach was checked, but far fewer than all knots of every chunk
    assert ex.counters["collision_knots_checked"] == len(kin.asked)
    assert len(kin.asked) < 0.5 * chunks * horizon


def test_a_knot_found_colliding_by_a_tick_is_where_the_plan_ends():
    kin = CountingKin(limit=HOME[0] + 0.3)
    ex = ChunkExecutor(ExecutorConfig(merge="latest"), kinematics=kin)
    rec = Recorder(ex)
    rec.tick(0.0, HOME)
    acts = HOME + np.linspace(0, 0.6, 30)[:, None] * np.eye(14)[0]  # joint 0 up by 0.6 rad in 1 s
    assert ex.submit(chunk(acts, 0.0, DT))
    for k in range(1, 300):
        rec.tick(k * PERIOD)
    _, q = rec.arrays()
    assert ex.counters["collision_truncations"] == 1
    assert q[:, 0].max() <= kin.limit + 1e-9
    last_safe = acts[acts[:, 0] <= kin.limit][-1]
    assert q[-1, 0] == pytest.approx(last_safe[0], abs=1e-4)


def test_collision_lead_is_validated():
    with pytest.raises(ValueError):
        ExecutorConfig(collision_lead=-0.1)


def _right_gripper_at(z: float) -> np.ndarray:
    """(14,) HOME with the right arm's grasp point at height ``z`` [m] above the table top (z = 0),
    fingers down and open across a bottle lying along x (the rolling bottle's grasp)."""
    from sim.experts import across_grasp

    q = HOME.copy()
    q[7:13] = across_grasp("right", np.array([0.32, -0.12, z]), [0.0, 1.0], HOME[7:13])
    q[13] = 0.07
    return q


def test_table_lift_raises_a_gripper_knot_out_of_the_table_instead_of_refusing(checker):
    pressed = _right_gripper_at(0.012)  # 2.2 cm pads: the fingertips 1 cm below the table top
    pairs = checker.kin.collisions(pressed)
    assert pairs and all("table" in p and "right_finger" in " ".join(p) for p in pairs)
    acts = np.stack([HOME + (pressed - HOME) * s for s in np.linspace(0, 1, 20)] + [pressed] * 10)

    strict = ChunkExecutor(ExecutorConfig(merge="latest", collision_eager=True), kinematics=checker)
    strict.tick(0.0, HOME)
    assert not strict.submit(chunk(acts, 0.0, DT)) and strict.counters["rejected_collision"] == 1

    ex = ChunkExecutor(ExecutorConfig(merge="latest", collision_eager=True, table_lift=0.02, watchdog_timeout=5.0), kinematics=checker)
    rec = Recorder(ex)
    rec.tick(0.0, HOME)
    assert ex.submit(chunk(acts, 0.0, DT))
    assert ex.counters["table_lifts"] >= 10 and not ex.counters["rejected_collision"]
    for k in range(1, 400):
        rec.tick(k * PERIOD)
    _, q = rec.arrays()
    assert not any(checker.collides(row) for row in q[::10])
    end = checker.kin.fk("right", q[-1, 7:13], "grasp")
    want = checker.kin.fk("right", pressed[7:13], "grasp")
    lift = end[2, 3] - want[2, 3]
    assert 0.0 < lift <= 0.02 + 1e-6  # raised by the least step that clears, not more than the cap
    np.testing.assert_allclose(end[:2, 3], want[:2, 3], atol=2e-3)  # straight up
    np.testing.assert_allclose(end[:3, :3], want[:3, :3], atol=2e-2)  # orientation kept

    # what the lift may not fix is still refused: too deep for the cap, or another pair colliding
    assert checker.lift_off_table(_right_gripper_at(-0.01), max_lift=0.01, step=0.005) is None
    deep = ChunkExecutor(ExecutorConfig(merge="latest", collision_eager=True, table_lift=0.005), kinematics=checker)
    deep.tick(0.0, HOME)
    assert not deep.submit(chunk(acts, 0.0, DT)) and deep.counters["rejected_collision"] == 1
