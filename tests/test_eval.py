"""Record (real shell game + expert) -> train -> checkpoint -> eval, end to end, tiny sizes."""
from __future__ import annotations

import json

import numpy as np
import pytest

from streampi.data.lerobot import LeRobotDataset, check_format
from streampi.data.record import record
from streampi.data.rollout import RolloutConfig
from streampi.evaluate import EvalConfig, evaluate, main as eval_main, wilson
from streampi.train import main as train_main
from test_train import MICRO


def test_wilson_interval():
    lo, hi = wilson(40, 50)
    assert lo == pytest.approx(0.6696, abs=1e-3) and hi == pytest.approx(0.8876, abs=1e-3)
    assert wilson(0, 50)[0] == 0.0 and wilson(50, 50)[1] == 1.0
    for n in range(1, 301):  # all or nothing: rounding never puts a bound inside the rate (6/6 once gave 0.9999999999999999)
        assert wilson(n, n)[1] == 1.0 and wilson(0, n)[0] == 0.0
    lo, hi = wilson(0, 10)
    assert hi == pytest.approx(0.2775, abs=1e-3)


def test_record_drops_an_episode_whose_expert_cannot_plan(tmp_path, monkeypatch):
    """A perturbed expert that finds no motion (sim.experts.PlanningError) is a failed demonstration:
    the episode is dropped and replaced, the reason is in the summary, and the recording goes on."""
    from sim.experts import PlanningError
    from streampi.data import record as rec

    real_source = rec.expert_source

    def source(env, horizon):
        if env.seed == 1:
            def unplannable(obs):
                raise PlanningError("cannot move right by [-0.177 -0.078 0.]")
            return unplannable
        return real_source(env, horizon)

    monkeypatch.setattr(rec, "expert_source", source)
    summary = record("shell_game", 2, str(tmp_path / "ds"), workers=1, image_size=32, options={"level": "touch"},
                     rollout=RolloutConfig(max_frames=6, stop_on_success=False), progress=False, keep_failed=True)
    assert summary["episodes"] == 2 and summary["failed_seeds"] == [1]
    assert summary["planning_errors"] == {1: "cannot move right by [-0.177 -0.078 0.]"}
    assert [e["extra/seed"] for e in LeRobotDataset(tmp_path / "ds").episodes] == [0, 2]


def test_record_train_eval_round_trip(tmp_path):
    ds_dir = tmp_path / "ds"
    rollout = RolloutConfig(max_frames=10, stop_on_success=False)  # too short for the expert to finish: keep them anyway
    summary = record("shell_game", 2, str(ds_dir), workers=1, image_size=32, options={"level": "touch"}, rollout=rollout,
                     instruction="find the ball", progress=False, keep_failed=True)
    assert summary["episodes"] == 2 and check_format(ds_dir) == []
    ds = LeRobotDataset(ds_dir)
    assert ds.num_frames == 20 and ds.tasks == ["find the ball"]
    assert {"pattern", "swaps", "answer", "seed"} <= {k[6:] for k in ds.episodes[0] if k.startswith("extra/")}
    again = record("shell_game", 2, str(ds_dir), workers=1, image_size=32, options={"level": "touch"}, rollout=rollout,
                   instruction="find the ball", progress=False, keep_failed=True, resume=True)
    assert again["episodes"] == 2 and LeRobotDataset(ds_dir).num_frames == 20  # resuming a complete dataset adds nothing

    out = tmp_path / "run"
    overrides = MICRO + ",num_views=1"
    assert train_main(["--dataset", str(ds_dir), "--out", str(out), "--steps", "2", "--batch-size", "4", "--frames", "3",
                       "--warmup", "1", "--threads", "1", "--overrides", overrides, "--no-progress"]) == 0
    ckpt = out / "final"
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["extra"]["train"]["tasks"] == ["find the ball"]

    # DAgger: the trained model drives two more episodes in this process, the expert labels them; the caller's
    # torch threads are given back afterwards
    import torch

    from streampi.data.record import DriverSpec

    torch.set_num_threads(2)
    driven = record("shell_game", 4, str(ds_dir), workers=1, image_size=32, options={"level": "touch"}, rollout=rollout,
                    instruction="find the ball", progress=False, keep_failed=True, resume=True, seed=10,
                    driver=DriverSpec(str(ckpt), 3, "sliding"))
    assert driven["episodes"] == 4 and driven["driver"] == str(ckpt) and torch.get_num_threads() == 2
    assert [e["extra/seed"] for e in LeRobotDataset(ds_dir).episodes] == [0, 1, 10, 11] and check_format(ds_dir) == []
    from streampi.experiments import driver_success  # what decides the budget recipe's second DAgger round

    rate = driver_success(str(ds_dir), str(ckpt))
    completed = sum(bool(e["extra/success"]) for e in LeRobotDataset(ds_dir).episodes[2:])
    assert (rate["driven"], rate["succeeded"], rate["percent"]) == (2, completed, 50.0 * completed)
    with pytest.raises(SystemExit, match="no episode"):
        driver_success(str(ds_dir), str(tmp_path / "another_model"))

    prefix = tmp_path / "eval" / "sg_ns0.5"  # a dot in the prefix: the files still get the whole name
    rc = eval_main(["--checkpoint", str(ckpt), "--task", "shell_game", "--episodes", "2", "--frames", "3", "--interval", "3",
                    "--cache", "tumbling", "--option", "level=touch", "--out", str(prefix), "--no-progress", "--videos", "1", "--table-lift", "0.02",
                    "--noise-scale", "0.5"])
    assert rc == 0
    result = json.loads((tmp_path / "eval" / "sg_ns0.5.json").read_text())
    assert result["episodes"] == 2 and 0.0 <= result["success_rate"] <= 1.0
    assert result["episodes_detail"][0]["frames"] == 135  # a full shell-game episode (4.5 s)
    assert (tmp_path / "eval" / "sg_ns0.5_videos" / "episode_100000.mp4").exists()
    assert "Wilson" in (tmp_path / "eval" / "sg_ns0.5.md").read_text() and "table lift 0.02 m" in (tmp_path / "eval" / "sg_ns0.5.md").read_text()
    assert result["config"]["noise_scale"] == 0.5 and "noise scale 0.5" in (tmp_path / "eval" / "sg_ns0.5.md").read_text()
    assert result["config"]["table_lift"] == 0.02 and all(e["table_lifts"] >= 0 for e in result["episodes_detail"])

    # sliding cache + test-time jitter, short episodes
    res = evaluate(EvalConfig(str(ckpt), "shell_game", episodes=1, frames=3, cache="sliding", jitter=True,
                              options=(("level", "touch"),), max_frames=15), progress=False)
    assert res["episodes"] == 1 and res["episodes_detail"][0]["frames"] == 15
