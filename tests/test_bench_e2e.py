"""`streampi bench e2e`: the latency bookkeeping on synthetic messages, the executor's chunk label on
the wire, and a smoke run of the real stack (JSON fields only, no timing assertions)."""
import json

import numpy as np
import pytest

from nodes import messages as M
from streampi.bench import e2e
from streampi.types import ActionChunk

Q = np.zeros(7, np.float32)


def _chunk(seq, stamp, sent, total):
    c = ActionChunk(np.zeros((4, 14), np.float32), stamp, timings={"total_s": total, "denoise_s": total / 2})
    return M.Chunk.from_chunk(c, seq, sent=sent)


def test_analyse_splits_reaction_latency_and_command_age():
    chunks = [(1.06, _chunk(0, 1.0, 1.05, 0.03)), (1.26, _chunk(1, 1.2, 1.25, 0.03))]
    # the executor ticks every 10 ms; the first command labelled with a chunk comes after its arrival
    commands = [M.JointCommand("left", t, Q, i, chunk_seq=None if t < 1.07 else (0 if t < 1.27 else 1),
                               chunk_stamp=None if t < 1.07 else (1.0 if t < 1.27 else 1.2))
                for i, t in enumerate(np.arange(1.0, 2.0, 0.01).round(3))]
    frames = [M.Image.from_array("front", np.zeros((2, 2, 3), np.uint8), t, i) for i, t in enumerate([1.0, 1.01, 1.2])]
    r = e2e.analyse(chunks, commands, frames, t0=0.0, t1=2.0)
    assert r["chunks"] == 2 and r["chunks_without_command"] == 0
    assert r["reaction_ms"]["median"] == pytest.approx(70.0)  # 1.07 - 1.00 and 1.27 - 1.20
    assert r["capture_to_step_start_ms"]["median"] == pytest.approx(20.0)  # sent - total - stamp
    assert r["step_ms"]["median"] == pytest.approx(30.0)
    assert r["publish_to_first_command_ms"]["median"] == pytest.approx(20.0)
    assert r["chunk_interval_ms"]["median"] == pytest.approx(200.0)
    assert r["stages_ms"]["denoise"]["median"] == pytest.approx(15.0)
    assert r["newer_frames_at_step_start"]["max"] == 1  # the 1.01 frame existed when chunk 0's step began
    ages = [c.timestamp - c.chunk_stamp for c in commands if c.chunk_seq is not None]
    assert r["commands"] == len(ages) and r["command_obs_age_ms"]["max"] == pytest.approx(max(ages) * 1e3)


def test_executor_loop_gathers_period_errors_and_counter_deltas_inside_the_window():
    def status(t, errors, accepted, knots):
        counters = {"accepted": accepted, "collision_knots_checked": knots, "rejected_stale": 1}
        loop = {"period_error_ms": errors, "arrival_ticks": accepted}
        return M.Status("executor", t, "tracking", counters, {"loop": loop, "loop_overruns": 2})

    sts = [status(0.9, [50.0], 0, 0), status(1.0, [0.1, 0.2], 10, 130), status(1.1, [0.3, 3.0], 12, 160),
           status(2.5, [9.0], 20, 300)]
    lp = e2e.executor_loop(sts, t0=0.95, t1=2.0)
    assert lp["scheduled_ticks"] == 4 and lp["period_error_ms"]["max"] == pytest.approx(3.0)
    assert lp["period_error_ms"]["median"] == pytest.approx(0.25)
    assert lp["chunks_accepted"] == 2 and lp["collision_knots_per_chunk"] == pytest.approx(15.0)
    assert lp["arrival_ticks"] == 2 and lp["chunks_refused"] == 0 and lp["overruns"] == 0


def test_chunk_label_round_trips_and_is_optional():
    msg = M.JointCommand("right", 2.0, Q, 7, chunk_seq=3, chunk_stamp=1.9)
    back = M.decode(msg.encode(), "joint_command")
    assert (back.chunk_seq, back.chunk_stamp) == (3, 1.9)
    plain = M.decode(M.JointCommand("right", 2.0, Q).encode(), "joint_command")
    assert plain.chunk_seq is None and plain.chunk_stamp is None


def test_random_checkpoint_makes_safe_chunks(tmp_path):
    from robot.piper.params import HOME_QPOS
    from streampi.policy import StreamPolicy
    from streampi.types import CAMERAS, Observation

    need = e2e.prompt_len_for("shell_game", "tiny")
    path = e2e.random_checkpoint(tmp_path / "ck", "tiny", **({"max_prompt_len": need} if need else {}))
    policy = StreamPolicy.from_checkpoint(path, frames=2)
    img = np.zeros((96, 96, 3), np.uint8)
    chunk = policy.step(Observation({c: img for c in CAMERAS}, np.zeros(14, np.float32),
                                    "Pick up the cup that contains the hidden object after the shuffles.", 0.0))
    home = np.concatenate([HOME_QPOS, [0.035]] * 2)
    assert np.abs(chunk.actions - home).max() < 0.2


@pytest.mark.stack
def test_e2e_smoke_run_writes_every_field(tmp_path):
    rc = e2e.main(["--deltas", "3", "--duration", "3", "--settle", "0.5", "--out", str(tmp_path),
                   "--workdir", str(tmp_path / "work")])
    assert rc == 0
    doc = json.loads((tmp_path / "e2e.json").read_text())
    for key in ("benchmark", "command", "machine", "table", "frames", "cache", "mode", "policy_threads", "deltas",
                "loadavg_start", "loadavg_end", "runs", "target", "executor_collision_check", "executor_arrival_tick", "executor_realtime", "executor_lookahead_s"):
        assert key in doc, key
    (run,) = doc["runs"]
    for key in ("reaction_ms", "capture_to_step_start_ms", "step_ms", "publish_to_first_command_ms",
                "command_obs_age_ms", "chunk_interval_ms", "newer_frames_at_step_start", "chunks", "commands",
                "delta", "startup_s", "node_cpu_percent", "probe_cpu_percent", "sim_status", "policy_status", "executor_status", "sim_real_time_factor",
                "stages_ms"):
        assert key in run, key
    assert set(e2e.STAGES.values()) <= set(run["stages_ms"])
    loop = run["executor_loop"]
    for key in ("period_error_ms", "scheduled_ticks", "overruns", "arrival_ticks", "chunks_accepted",
                "collision_knots_per_chunk", "collision_truncations", "chunks_refused"):
        assert key in loop, key
    assert loop["scheduled_ticks"] > 0 and {"median", "p99", "max"} <= set(loop["period_error_ms"])
    assert loop["chunks_accepted"] > 0 and loop["collision_knots_per_chunk"] > 0  # the check ran
    assert doc["executor_collision_check"] == "lazy" and doc["executor_arrival_tick"] is True
    assert doc["executor_lookahead_s"] == 0.1  # as launch/sim.toml runs it
    assert run["delta"] == 3 and run["commands"] > 0
    assert {"reaction_p50_ms", "best_p50_ms", "met"} <= set(doc["target"])
