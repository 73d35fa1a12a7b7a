"""ChunkExecutor behaviour: tracking, merging, latency alignment, watchdog, e-stop, refusals, status."""
from __future__ import annotations

import numpy as np
import pytest
from executor_testlib import AMAX, HOME, LOWER, PERIOD, UPPER, VMAX, Recorder, chunk, limit_violations, stream

from robot.executor import ChunkExecutor, ExecutorConfig
from robot.executor.plan import Plan, merge_ensemble

TRACKING_TOLERANCE = 2e-3  # [rad] stated bound for smooth chunks (measured ~0.5 mrad, see below)


def wave(t: float) -> np.ndarray:
    """A smooth two-arm reference: ~1.6 rad/s peak joint speed, gripper opening and closing."""
    q = HOME.copy()
    q[0] += 0.5 * np.sin(np.pi * t)
    q[2] += 0.3 * np.sin(2.1 * t)
    q[6] = 0.035 + 0.02 * np.sin(1.3 * t)
    q[7 + 3] += 0.4 * np.sin(4.0 * t)
    q[7 + 4] += 0.3 * np.sin(3.0 * t + 1)
    return q


def run_stream(merge: str, latency: float = 0.06, every: int = 20, seconds: float = 4.0, **kw):
    """Chunks of `wave` computed from observations `latency` old, one every `every` ticks."""
    ex = ChunkExecutor(ExecutorConfig(merge=merge, check_collisions=False, **kw))
    rec = Recorder(ex)
    rec.tick(0.0, wave(0.0))
    ref = [wave(0.0)]
    for k in range(1, int(seconds / PERIOD)):
        t = k * PERIOD
        if k % every == 0:
            assert ex.submit(stream(wave, t - latency))
        rec.tick(t)
        ref.append(wave(t))
    t, q = rec.arrays()
    return ex, t, q, np.asarray(ref)


@pytest.mark.parametrize("merge", ["latest", "linear", "ensemble"])
def test_smooth_chunks_are_tracked_within_tolerance(merge):
    ex, t, q, ref = run_stream(merge)
    settled = t > 1.0  # the first chunk arrives at t = 0.1 while the reference is already moving
    err = np.abs(q - ref)[settled].max()
    assert err < TRACKING_TOLERANCE, err
    assert limit_violations(t, q) == {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}
    assert ex.counters["safety_brakes"] == 0
    assert ex.status()["mode"] == "tracking"


def test_gripper_steps_do_not_disturb_joint_tracking():
    """The gripper is slow (0.2 m/s): it has its own trajectory, so a policy snapping it shut
    neither stretches nor brakes the joints of the same arm."""

    def ref(t: float) -> np.ndarray:
        q = wave(t)
        q[6] = 0.07 if t % 1.0 < 0.5 else 0.0
        return q

    ex = ChunkExecutor(ExecutorConfig(check_collisions=False))
    rec = Recorder(ex)
    rec.tick(0.0, ref(0.0))
    refs = [ref(0.0)]
    for k in range(1, int(3.0 / PERIOD)):
        t = k * PERIOD
        if k % 20 == 0:
            ex.submit(stream(ref, t - 0.05))
        rec.tick(t)
        refs.append(ref(t))
    t, q = rec.arrays()
    joints = np.arange(14) % 7 < 6
    assert np.abs(q - np.asarray(refs))[t > 1.0][:, joints].max() < TRACKING_TOLERANCE
    assert q[:, 6].min() < 0.005 and q[:, 6].max() > 0.065  # the gripper did open and close
    assert limit_violations(t, q) == {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}


def test_latency_alignment_skips_actions_whose_time_has_passed():
    ex = ChunkExecutor(ExecutorConfig(merge="latest", check_collisions=False))
    ramp = lambda t: HOME + np.append([0.2 * t], np.zeros(13))  # noqa: E731
    rec = Recorder(ex)
    rec.tick(0.0, ramp(0.0))
    for k in range(1, 200):
        t = k * PERIOD
        if k % 20 == 0:
            ex.submit(stream(ramp, t - 0.3))  # 300 ms old observations: first 9 actions are stale
        rec.tick(t)
    # the command follows ramp(now), not the chunk's first action ramp(now - 0.3)
    assert abs(rec.q[-1][0] - ramp(rec.t[-1])[0]) < 1e-3
    st = ex.status()
    # the last chunk came at t = 0.9 from an observation at 0.6; we are at 0.995
    assert st["chunk"]["timestamp"] == pytest.approx(0.6) and st["chunk"]["age"] == pytest.approx(0.395)
    assert st["chunk"]["index"] == 11


def test_switching_between_two_chunks_has_no_velocity_step():
    """An old chunk says "stay", the new one "go 0.4 rad elsewhere now": the command velocity
    must change by no more than the acceleration limit allows per tick, for every merge rule."""
    for merge in ("latest", "linear", "ensemble"):
        ex = ChunkExecutor(ExecutorConfig(merge=merge, check_collisions=False))
        rec = Recorder(ex)
        rec.tick(0.0, HOME)
        moved = HOME + np.where(np.arange(14) % 7 < 6, 0.4, 0.02) * np.sign(UPPER - HOME - 0.5)
        for k in range(1, 120):
            t = k * PERIOD
            if k == 10:
                ex.submit(stream(lambda _: HOME, t - 0.05))
            if k == 40:
                ex.submit(stream(lambda _: moved, t - 0.05))
            rec.tick(t)
        t, q = rec.arrays()
        v = np.diff(q, axis=0) / np.diff(t)[:, None]
        dv = np.abs(np.diff(v, axis=0)).max(axis=0)
        assert np.all(dv <= AMAX * PERIOD * (1 + 1e-6) + 1e-9), (merge, dv)
        assert np.abs(v).max() > 0.5  # it did move
        assert limit_violations(t, q) == {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}


def test_linear_crossfade_blends_over_k_steps():
    ex = ChunkExecutor(ExecutorConfig(merge="linear", crossfade_steps=5, check_collisions=False))
    ex.tick(0.0, HOME)
    a, b = HOME.copy(), HOME.copy()
    b[0] += 0.3
    ex.submit(chunk(np.tile(a, (30, 1)), 0.0), now=0.0)
    ex.submit(chunk(np.tile(b, (30, 1)), 0.0), now=0.0)
    plan = ex.status()["plan"]
    j0 = np.asarray(plan["points"])[:8, 0] - HOME[0]
    np.testing.assert_allclose(j0, 0.3 * np.clip(np.arange(8) / 5, 0, 1), atol=1e-6)


def test_ensemble_weights_follow_act():
    """ACT: w_i = exp(-m i), i = 0 for the oldest prediction of a time step."""
    times = np.arange(5) / 30
    old = Plan(times, np.zeros((5, 14)))
    new = Plan(times, np.ones((5, 14)))
    m = 0.5
    merged = merge_ensemble([old, new], times, m)
    np.testing.assert_allclose(merged.points, np.exp(-m) / (1 + np.exp(-m)))
    # where only the newest chunk predicts, it alone decides
    later = Plan(times + 1.0, np.full((5, 14), 2.0))
    np.testing.assert_allclose(merge_ensemble([old, later], later.times, m).points, 2.0)


def test_watchdog_brakes_to_a_hold_within_the_configured_time():
    timeout = 0.2
    ex = ChunkExecutor(ExecutorConfig(merge="linear", watchdog_timeout=timeout, check_collisions=False))
    rec = Recorder(ex)
    rec.tick(0.0, wave(0.0))
    last_chunk = 0.0
    for k in range(1, int(2.5 / PERIOD)):
        t = k * PERIOD
        if k % 20 == 0 and t < 1.0:  # the policy stops sending at t = 1 s
            ex.submit(stream(wave, t - 0.05))
            last_chunk = t
        rec.tick(t)
    t, q = rec.arrays()
    v = np.abs(np.diff(q, axis=0) / np.diff(t)[:, None]).max(axis=1)
    # fastest jerk-limited stop from full speed: v/a + a/j per DoF, at most 0.3 s for the PiPER
    stop_time = float(np.max(VMAX / AMAX + AMAX / np.tile(ex.limits.jerk, 2)))
    held = t[1:] > last_chunk + timeout + stop_time + 2 * PERIOD
    assert v[(t[1:] > 0.5) & (t[1:] < last_chunk + timeout)].max() > 0.5  # it was moving until the trip
    assert v[held].max() < 1e-6
    assert ex.counters["watchdog_trips"] == 1 and ex.status()["mode"] == "watchdog"
    assert limit_violations(t, q) == {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}
    # a fresh chunk resumes tracking smoothly
    now = t[-1]
    assert ex.submit(stream(wave, now - 0.05))
    for _ in range(30):  # 0.15 s, inside the watchdog timeout
        now += PERIOD
        rec.tick(now)
    assert ex.status()["mode"] == "tracking"
    t, q = rec.arrays()
    assert limit_violations(t, q) == {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}


def _follow_wave(ex: ChunkExecutor, rec: Recorder, now: float, ticks: int, accepted: bool | None) -> float:
    """``ticks`` ticks from ``now`` with a chunk of the wave every 20 (0.1 s); each one's fate asserted unless
    ``accepted`` is None. Returns the last tick's time."""
    for k in range(ticks):
        now += PERIOD
        if k % 20 == 0:
            took = ex.submit(stream(wave, now - 0.05))
            assert accepted is None or took == accepted
        rec.tick(now)
    return now


def _moving_along_the_wave() -> tuple[ChunkExecutor, Recorder, float]:
    ex = ChunkExecutor(ExecutorConfig(check_collisions=False))
    rec = Recorder(ex)
    rec.tick(0.0, wave(0.0))
    return ex, rec, _follow_wave(ex, rec, 0.0, 99, None)


def test_estop_latches_survives_new_chunks_until_reset():
    ex, rec, now = _moving_along_the_wave()
    ex.estop("test")
    now = _follow_wave(ex, rec, now, 200, accepted=False)
    t, q = rec.arrays()
    assert np.abs(q[-1] - q[-2]).max() == 0.0  # held still
    assert ex.estopped and ex.status()["mode"] == "estop" and ex.counters["rejected_estop"] == 10
    assert limit_violations(t, q) == {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}
    # reset: re-initialised from the measured state (the arm sagged 0.05 rad meanwhile)
    sagged = q[-1] - np.where(np.arange(14) % 7 == 1, 0.05, 0.0)
    ex.reset_estop()
    now += PERIOD
    cmd = ex.tick(now, sagged)
    np.testing.assert_allclose(cmd, np.clip(sagged, LOWER, UPPER))
    assert ex.counters["initialized"] == 2
    assert ex.submit(stream(wave, now - 0.05))
    for _ in range(40):
        now += PERIOD
        rec.tick(now)
    assert ex.status()["mode"] == "tracking" and ex.counters["estop_resets"] == 1


def test_hold_brakes_sets_chunks_aside_quietly_and_the_release_follows_the_next_chunk_from_rest(caplog):
    ex, rec, now = _moving_along_the_wave()  # moving when the hold comes
    ex.hold("the game master is shuffling")
    caplog.clear()
    now = _follow_wave(ex, rec, now, 200, accepted=False)
    t, q = rec.arrays()
    assert np.abs(q[-1] - q[-2]).max() == 0.0  # braked to rest and still
    st = ex.status()
    assert st["mode"] == "hold" and st["hold"] and "shuffling" in st["hold_reason"] and st["chunk"] is None
    assert ex.counters["held_chunks"] == 10 and ex.counters["holds"] == 1 and not ex.estopped
    assert not [k for k in ex.counters if k.startswith("rejected_")] and st["last_reject"] == ""  # no refusals
    assert not [r for r in caplog.records if r.levelname == "WARNING"]  # holding is no fault
    assert limit_violations(t, q) == {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}
    # released: no re-initialisation (the trajectory state is continuous), the next chunk is followed
    ex.release_hold()
    rest = q[-1].copy()
    now = _follow_wave(ex, rec, now, 200, accepted=True)
    t, q = rec.arrays()
    assert ex.counters["initialized"] == 1 and ex.status()["mode"] == "tracking"
    assert np.abs(q[-1] - rest).max() > 0.01  # moving again...
    np.testing.assert_allclose(q[-1], np.clip(wave(now + ex.cfg.lookahead), LOWER, UPPER), atol=0.02)  # ...on the wave
    assert limit_violations(t, q) == {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}


def test_a_hold_does_not_release_an_estop_nor_an_estop_reset_a_hold():
    ex = ChunkExecutor(ExecutorConfig(check_collisions=False))
    ex.tick(0.0, HOME)
    ex.hold("pause")
    ex.estop("test")
    ex.release_hold()
    ex.tick(PERIOD / 2, HOME)
    assert ex.estopped and ex.status()["mode"] == "estop" and not ex.submit(stream(wave, 0.0))
    ex.hold("pause")
    ex.reset_estop()
    ex.tick(PERIOD, HOME)
    assert not ex.estopped and ex.status()["mode"] == "hold" and not ex.submit(stream(wave, PERIOD))
    assert ex.counters["rejected_estop"] == 1 and ex.counters["held_chunks"] == 1


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda c: setattr(c, "actions", c.actions[:, :13]), "shape"),
        (lambda c: setattr(c, "actions", np.zeros((0, 14), np.float32)), "shape"),
        (lambda c: c.actions.__setitem__((3, 2), np.nan), "nonfinite"),
        (lambda c: c.actions.__setitem__((0, 9), np.inf), "nonfinite"),
        (lambda c: c.actions.__setitem__((5, 0), 3.5), "range"),
        (lambda c: c.actions.__setitem__((5, 6), 0.2), "range"),
        (lambda c: setattr(c, "dt", 0.0), "timing"),
        (lambda c: setattr(c, "timestamp", float("nan")), "timing"),
        (lambda c: setattr(c, "timestamp", 100.0), "timing"),
        (lambda c: setattr(c, "timestamp", -100.0), "stale"),
    ],
)
def test_bad_chunks_are_refused_counted_and_change_nothing(mutate, reason, caplog):
    ex = ChunkExecutor(ExecutorConfig(check_collisions=False))
    ex.tick(0.0, HOME)
    good = stream(lambda _: HOME + 0.01, 0.0)
    assert ex.submit(good)
    plan_before = ex.status()["plan"]
    bad = stream(lambda _: HOME, 0.0)
    mutate(bad)
    with caplog.at_level("WARNING", logger="robot.executor"):
        assert not ex.submit(bad)
    assert ex.counters[f"rejected_{reason}"] == 1 and ex.counters["accepted"] == 1
    assert ex.status()["plan"] == plan_before
    assert reason in caplog.text and reason in ex.status()["last_reject"]


def test_values_just_outside_the_limits_are_clamped_not_refused():
    ex = ChunkExecutor(ExecutorConfig(check_collisions=False))
    ex.tick(0.0, HOME)
    a = np.tile(HOME, (10, 1))
    a[:, 2] = UPPER[2] + 0.03  # j3 slightly above 0
    assert ex.submit(chunk(a, 0.0))
    assert np.asarray(ex.status()["plan"]["points"])[:, 2].max() <= UPPER[2] - ex.cfg.position_margin + 1e-12


def test_first_tick_needs_a_valid_measured_state():
    ex = ChunkExecutor(ExecutorConfig(check_collisions=False))
    with pytest.raises(ValueError):
        ex.tick(0.0, np.full(14, np.nan))
    with pytest.raises(ValueError):
        ex.tick(0.0, np.zeros(13))
    q = ex.tick(0.0, HOME)
    np.testing.assert_allclose(q, HOME)
    q2 = ex.tick(PERIOD, np.full(14, np.nan))  # later, bad feedback is only ignored
    np.testing.assert_allclose(q2, HOME)


def test_reset_without_valid_feedback_keeps_holding_instead_of_raising():
    ex = ChunkExecutor(ExecutorConfig(check_collisions=False))
    q0 = ex.tick(0.0, HOME)
    ex.estop()
    ex.reset_estop()
    q1 = ex.tick(PERIOD, None)  # feedback missing at the moment of the reset
    np.testing.assert_array_equal(q0, q1)
    assert ex.counters["initialized"] == 1
    ex.tick(2 * PERIOD, HOME + 0.01)
    assert ex.counters["initialized"] == 2


def test_clock_going_backwards_or_stalling_never_jumps():
    ex = ChunkExecutor(ExecutorConfig(check_collisions=False))
    rec = Recorder(ex)
    rec.tick(0.0, HOME)
    far = HOME.copy()
    far[0] += 1.0
    ex.submit(chunk(np.tile(far, (60, 1)), 0.0))
    q1 = rec.tick(0.1)
    q2 = rec.tick(0.05)  # backwards: no motion
    np.testing.assert_array_equal(q1, q2)
    before = rec.q[-1].copy()
    q3 = rec.tick(1.0)  # a 0.95 s stall: the trajectory advances at most max_step
    assert np.abs(q3 - before).max() <= VMAX.max() * ex.cfg.max_step + 1e-9
    assert ex.counters["clock_backwards"] == 1 and ex.counters["overruns"] >= 1


def test_status_exposes_plan_chunk_counters_and_tracking_error():
    ex, t, q, ref = run_stream("linear", seconds=1.0)
    ex.tick(t[-1] + PERIOD, q[-1] + 0.01)
    st = ex.status()
    assert st["mode"] == "tracking" and st["merge"] == "linear" and not st["estop"]
    assert len(st["command"]) == 14 and len(st["target"]) == 14
    assert abs(st["tracking_error"]["max"] - 0.01) < 0.01
    assert st["chunk"]["source"] == "test" and st["chunk"]["horizon"] == 50 and st["chunk"]["seq"] >= 1
    times = np.asarray(st["plan"]["times"])
    assert times[0] <= st["time"] < times[-1] and np.all(np.diff(times) > 0)
    assert np.asarray(st["plan"]["points"]).shape == (len(times), 14)
    assert st["counters"]["accepted"] >= 1 and st["counters"]["ticks"] == len(t) + 1
    import msgpack

    msgpack.packb(st)  # the dashboard ships it as is


def test_tracking_error_limit_latches_the_estop():
    ex = ChunkExecutor(ExecutorConfig(check_collisions=False, max_tracking_error=0.1))
    ex.tick(0.0, HOME)
    ex.tick(PERIOD, HOME + 0.05)
    assert not ex.estopped
    ex.tick(2 * PERIOD, HOME + 0.2)
    assert ex.estopped and "tracking error" in ex.status()["estop_reason"]


def test_config_is_validated():
    with pytest.raises(ValueError):
        ExecutorConfig(merge="average")
    with pytest.raises(ValueError):
        ExecutorConfig(limit_scale=1.5)


def test_sleep_until_never_returns_before_the_deadline():
    import time

    from robot.executor.timing import sleep_until

    for spin in (0.0, 0.001):
        deadline = time.monotonic() + 0.003
        assert sleep_until(deadline, spin) >= deadline
        assert time.monotonic() >= deadline
