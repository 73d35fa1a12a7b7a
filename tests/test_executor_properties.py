"""Property tests: whatever chunks arrive, whenever, the commands stay inside the limits.

Over the three tests below hypothesis generates 10 500 cases (5 500 + 4 000 + 1 000). Each case
runs a fresh executor in a closed loop with an ideal arm (measured = last command) on a jittered
200 Hz clock, and checks every command: position within the joint limits, velocity and
acceleration (divided differences) within the PiPER limits. Zero violations are allowed.
(Negative control, run by hand: with the stop-safety check in otg.py disabled, the last test
fails in about one case in six.)
"""
from __future__ import annotations

import numpy as np
from executor_testlib import HOME, LOWER, PERIOD, UPPER, VMAX, Recorder, chunk, limit_violations
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robot.executor import ChunkExecutor, ExecutorConfig
from streampi.types import ActionChunk

SETTINGS = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
MERGES = st.sampled_from(["latest", "linear", "ensemble"])


def _config(merge: str, **kw) -> ExecutorConfig:
    return ExecutorConfig(merge=merge, check_collisions=False, **kw)


def _assert_within_limits(rec: Recorder) -> None:
    t, q = rec.arrays()
    bad = limit_violations(t, q, rec.reinit)
    assert bad == {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}, bad


def _start_state(rng: np.random.Generator, spread: float) -> np.ndarray:
    """A measured start somewhere in (or, by up to 0.02, outside) the limits."""
    u = rng.uniform(-spread, 1 + spread, size=14)
    return LOWER + u * (UPPER - LOWER)


@st.composite
def arbitrary_chunks(draw) -> tuple[object, int]:
    """(chunk-like object, seed): well-formed, wild, malformed or not a chunk at all."""
    kind = draw(st.sampled_from(["smooth", "wild", "nan", "inf", "shape", "range", "timing", "tiny", "list"]))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    h = draw(st.integers(1, 60))
    ts = draw(st.floats(-1.0, 0.6))
    dt = draw(st.sampled_from([1 / 30, 1 / 15, 0.01, 0.1]))
    if kind == "smooth":
        a = HOME + np.cumsum(rng.normal(0, 0.02, size=(h, 14)), axis=0)
    elif kind == "wild":  # legal values, any jumps: the executor must still move within its limits
        a = LOWER + rng.uniform(0, 1, size=(h, 14)) * (UPPER - LOWER)
    elif kind in ("nan", "inf", "range"):
        a = np.tile(HOME, (h, 1))
        bad = {"nan": np.nan, "inf": rng.choice([np.inf, -np.inf]), "range": rng.choice([-1, 1]) * rng.uniform(3.2, 1e6)}[kind]
        a[rng.integers(h), rng.integers(14)] = bad
    elif kind == "shape":
        a = rng.normal(size=draw(st.sampled_from([(h,), (h, 13), (h, 15), (0, 14), (h, 14, 1), (2000, 14)])))
    elif kind == "timing":
        a = np.tile(HOME, (h, 1))
        ts, dt = draw(st.sampled_from([(np.nan, dt), (ts, 0.0), (ts, -0.03), (ts, np.inf), (1e9, dt), (-1e9, dt)]))
    elif kind == "tiny":  # one action, or barely inside the tolerance band around the limits
        a = np.clip(LOWER - 0.04 + rng.uniform(0, 1, size=(h, 14)) * (UPPER - LOWER + 0.08), LOWER - 0.04, UPPER + 0.04)
        a[:, 6::7] = np.clip(a[:, 6::7], -0.005, 0.075)
    else:  # a plain list / a non-chunk object
        return draw(st.sampled_from([None, "chunk", [1, 2, 3], ActionChunk(actions="xx", timestamp=0.0)])), seed
    return chunk(a, ts, dt), seed


@settings(max_examples=5500, **SETTINGS)
@given(arbitrary_chunks(), MERGES, st.floats(0.5, 1.5))
def test_any_single_chunk_keeps_commands_within_limits(case, merge, jitter):
    c, seed = case
    rng = np.random.default_rng(seed)
    ex = ChunkExecutor(_config(merge))
    rec = Recorder(ex)
    now = 0.0
    rec.tick(now, _start_state(rng, 0.01))
    for _ in range(2):
        now += PERIOD
        rec.tick(now)
    ex.submit(c)
    for _ in range(12):
        now += PERIOD * rng.uniform(1.0 - 0.5 * (jitter - 0.5), 1.0 + 0.5 * (jitter - 0.5))
        rec.tick(now)
    _assert_within_limits(rec)
    s = ex.status()["counters"]
    assert s.get("accepted", 0) + sum(v for k, v in s.items() if k.startswith("rejected_")) == 1


@st.composite
def event_sequences(draw):
    """A run of 30 ticks with chunks (latency, horizon, spread), e-stops and resets at random ticks."""
    n = draw(st.integers(1, 4))
    events = []
    for _ in range(n):
        tick = draw(st.integers(0, 28))
        what = draw(st.sampled_from(["chunk", "chunk", "chunk", "estop", "reset"]))
        events.append((tick, what, draw(st.floats(0.0, 0.5)), draw(st.integers(1, 50)), draw(st.floats(0.0, 1.0))))
    return sorted(events, key=lambda e: e[0])


@settings(max_examples=4000, **SETTINGS)
@given(event_sequences(), MERGES, st.integers(0, 2**31 - 1), st.floats(0.02, 0.2))
def test_chunk_sequences_with_estops_keep_commands_within_limits(events, merge, seed, watchdog):
    rng = np.random.default_rng(seed)
    ex = ChunkExecutor(_config(merge, watchdog_timeout=watchdog))
    rec = Recorder(ex)
    now = 0.0
    rec.tick(now, _start_state(rng, 0.0))
    ev = list(events)
    for k in range(30):
        while ev and ev[0][0] == k:
            _, what, latency, h, spread = ev.pop(0)
            if what == "estop":
                ex.estop("test")
            elif what == "reset":
                ex.reset_estop()
            else:
                center = LOWER + rng.uniform(0, 1, 14) * (UPPER - LOWER)
                a = center + spread * rng.normal(0, 0.3, size=(h, 14)) * (UPPER - LOWER)
                ex.submit(chunk(np.clip(a, LOWER, UPPER), now - latency, 1 / 30))
        now += PERIOD * rng.uniform(0.5, 1.5)
        # feedback lags the command a little, as a real arm's would
        rec.tick(now, rec.q[-1] + rng.normal(0, 1e-3, 14))
    _assert_within_limits(rec)


@settings(max_examples=1000, **SETTINGS)
@given(st.integers(0, 2**31 - 1), st.integers(0, 13), st.sampled_from([-1.0, 1.0]), MERGES)
def test_driving_into_a_limit_at_full_speed_stops_inside_it(seed, dof, direction, merge):
    """The hardest case for the position guarantee: a chunk ramping a joint into its limit at up
    to full speed. The plan flattens at the limit; the arm must brake in time and stop inside."""
    rng = np.random.default_rng(seed)
    ex = ChunkExecutor(_config(merge))
    rec = Recorder(ex)
    span = UPPER[dof] - LOWER[dof]
    dist = rng.uniform(0.02, 0.12) * span
    start = HOME.copy()
    start[dof] = UPPER[dof] - dist if direction > 0 else LOWER[dof] + dist
    speed = rng.uniform(0.5, 1.0) * VMAX[dof] * direction
    now = 0.0
    rec.tick(now, start)
    t = np.arange(40) / 30
    ramp = np.tile(start, (40, 1))
    ramp[:, dof] = start[dof] + speed * (t - 0.1)
    tol = 0.04 if dof % 7 != 6 else 0.009
    ramp[:, dof] = np.clip(ramp[:, dof], LOWER[dof] - tol, UPPER[dof] + tol)
    assert ex.submit(chunk(ramp, now))
    for _ in range(int(min(dist / abs(speed) + 0.3, 0.5) / PERIOD)):
        now += PERIOD * rng.uniform(0.7, 1.3)
        rec.tick(now)
    _assert_within_limits(rec)
