"""Policy node stepping rules, in one process over a real Zenoh router: a step every δ frames of
the clock camera, δ drawn from U{a..b}, skipped and reported when a camera is stale, instruction
precedence, cache reset. The runner here only records what the node hands it (the StreamPolicy
and expert runners are exercised by the stack tests)."""
import argparse
import time

import numpy as np
import pytest

from nodes import messages as M
from nodes.node import Node
from nodes.policy import MANIFEST, PolicyNode, Runner, parse, parse_delta
from nodes.probe import Probe
from streampi.types import CAMERAS, ActionChunk


class Recorder(Runner):
    label = "recorder"

    def __init__(self):
        self.observations, self.resets, self.operator = [], 0, []

    def step(self, obs, world):
        self.observations.append(obs)
        return ActionChunk(np.zeros((4, 14), np.float32), obs.timestamp)

    def reset(self):
        self.resets += 1

    def set_instruction(self, operator):
        self.operator.append(operator)

    def cache_status(self):
        return {"policy": self.label, "frames": 1, "capacity": 1, "entries": []}


@pytest.fixture
def setup(router):
    node = Node(MANIFEST, robot="poltest", connect=[router], heartbeat=False)
    yield node, router
    node.close()


def _args(*extra):
    return parse(["--stale", "0.5", *extra])


def _frame(pn, seq, cams=CAMERAS, stamp=None):
    img = np.full((8, 8, 3), seq % 255, np.uint8)
    for c in cams:
        pn.on_image(M.Image.from_array(c, img, time.monotonic() if stamp is None else stamp, seq))


def _state(pn):
    for arm in ("left", "right"):
        pn.on_state(M.JointState(arm, 0.0, np.zeros(7, np.float32)))


def test_delta_parsing():
    assert parse_delta("5") == (5, 5) and parse_delta("3-7") == (3, 7)
    for bad in ("0", "7-3", "x"):
        with pytest.raises((argparse.ArgumentTypeError, ValueError)):
            parse_delta(bad)


def test_steps_every_delta_frames_and_publishes_chunks(setup):
    node, ep = setup
    rec = Recorder()
    pn = PolicyNode(node, rec, _args("--delta", "3"))
    with Probe("poltest", ep) as p:
        p.watch("chunk")
        p.watch("cache_status")
        time.sleep(0.5)
        _state(pn)
        for seq in range(9):
            _frame(pn, seq)
            if pn._wake.is_set():
                pn._wake.clear()
                assert pn.step_once()
        assert len(rec.observations) == 3
        assert [o.images["front"][0, 0, 0] for o in rec.observations] == [2, 5, 8]  # the newest frame
        assert p.wait_for(lambda: p.count("chunk") == 3 and p.count("cache_status") >= 3, 10)
        assert [m.seq for m in p.messages("chunk")] == [0, 1, 2]


def test_a_frame_counts_once_every_view_of_the_render_is_in(setup):
    """--wake views (default): the front view alone wakes nothing; the step after the last view
    sees one render (one stamp). --wake clock: the clock camera's frame counts on its own."""
    node, _ = setup
    pn = PolicyNode(node, Recorder(), _args("--delta", "1"))
    _state(pn)
    _frame(pn, 0)
    pn._wake.clear()
    _frame(pn, 1, cams=("front",), stamp=1.0)
    assert not pn._wake.is_set()
    _frame(pn, 1, cams=("left_wrist", "right_wrist"), stamp=1.0)
    assert pn._wake.is_set()
    obs, _, why = pn._observation()
    assert why == "" and obs.timestamp == 1.0
    clock = PolicyNode(node, Recorder(), _args("--delta", "1", "--wake", "clock"))
    _frame(clock, 0, cams=("front",))
    assert clock._wake.is_set()


def test_random_delta_stays_in_range(setup):
    node, _ = setup
    pn = PolicyNode(node, Recorder(), _args("--delta", "3-7"))
    draws = {pn._draw_delta() for _ in range(300)}
    assert draws == {3, 4, 5, 6, 7}


def test_stale_or_missing_camera_skips_and_reports(setup):
    node, _ = setup
    rec = Recorder()
    pn = PolicyNode(node, rec, _args("--delta", "1"))
    _state(pn)
    _frame(pn, 0, cams=("front", "left_wrist"))  # right_wrist never sent
    assert not pn.step_once() and "right_wrist" in pn.last_skip and pn.node.state.startswith("waiting")
    _frame(pn, 1)
    pn.images["left_wrist"] = (pn.images["left_wrist"][0], time.monotonic() - 2.0)  # arrived 2 s ago
    assert not pn.step_once() and "left_wrist stale" in pn.last_skip
    assert node.counters()["skipped_steps"] == 2 and not rec.observations
    _frame(pn, 2)
    assert pn.step_once() and pn.node.state == "ok" and pn.last_skip == ""


def test_observation_uses_oldest_stamp_and_instruction_precedence(setup):
    node, _ = setup
    rec = Recorder()
    pn = PolicyNode(node, rec, _args("--delta", "1", "--instruction", "default text"))
    _state(pn)
    t = time.monotonic()
    for i, c in enumerate(CAMERAS):
        pn.on_image(M.Image.from_array(c, np.zeros((8, 8, 3), np.uint8), t - 0.01 * i, 0))
    assert pn.step_once() and rec.observations[-1].instruction == "default text"
    assert rec.observations[-1].timestamp == pytest.approx(t - 0.02)
    pn.on_instruction(M.Instruction("task text", 0.0, "sim"))
    pn.step_once()
    assert rec.observations[-1].instruction == "task text"
    pn.on_instruction(M.Instruction("operator text", 0.0))
    pn.on_instruction(M.Instruction("task text", 0.0, "sim"))  # the sim's republish does not override
    pn.step_once()
    assert rec.observations[-1].instruction == "operator text"
    pn.on_instruction(M.Instruction("", 0.0))
    pn.step_once()
    assert rec.observations[-1].instruction == "task text"
    assert rec.operator == ["operator text", ""]  # the runner heard of each operator change once


def test_cache_reset_reaches_the_runner_before_the_next_step(setup):
    node, _ = setup
    rec = Recorder()
    pn = PolicyNode(node, rec, _args("--delta", "1"))
    _state(pn)
    _frame(pn, 0)
    pn.on_cache_reset(M.CacheReset(0.0, "test"))
    assert rec.resets == 0
    pn.step_once()
    assert rec.resets == 1 and len(rec.observations) == 1


class Refusing(Recorder):
    def step(self, obs, world):
        raise ValueError("prompt too long")


def test_a_refused_observation_is_reported_not_fatal(setup):
    node, _ = setup
    pn = PolicyNode(node, Refusing(), _args("--delta", "1"))
    _state(pn)
    _frame(pn, 0)
    assert not pn.step_once() and not pn.step_once()
    assert node.counters()["step_errors"] == 2 and pn.node.state.startswith("error: prompt too long")


def test_pin_thread_keeps_the_calling_thread_on_one_cpu():
    import os
    import threading

    from nodes.policy import pin_thread

    log = __import__("logging").getLogger("test")
    assert not pin_thread(-1, log)
    cpu = min(os.sched_getaffinity(0))
    seen = {}

    def worker():
        seen["pinned"] = pin_thread(cpu, log)
        seen["mask"] = os.sched_getaffinity(0)

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert seen == {"pinned": True, "mask": {cpu}}
    assert _args("--cpu", "1").cpu == 1 and _args().cpu == -1
