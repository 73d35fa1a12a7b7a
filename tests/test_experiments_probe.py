"""Experiment probes: the shell-game memory probe's scoring, outcome splits, image sensitivity and open-loop aim."""
import numpy as np
import pytest

from streampi.experiments import nearest_reference_hits


def test_probe_scores_perfect_copying_fully_and_a_constant_guess_at_chance():
    rng = np.random.default_rng(0)
    refs = rng.standard_normal((3, 8, 2))  # three final slots' expert chunks (H=8, A=2)
    slot = np.array([0, 1, 2] * 4)
    keys = [(0, 3)] * 6 + [(1, 1)] * 6
    target = refs[slot] + 0.01 * rng.standard_normal((12, 8, 2))
    hits = nearest_reference_hits(target, target, keys, slot)
    assert all(all(h) for h in hits.values()) and sum(len(h) for h in hits.values()) == 12
    guess = np.repeat(refs[:1], 12, axis=0)  # always goes for slot 0
    hits = nearest_reference_hits(guess, target, keys, slot)
    assert np.mean([h for v in hits.values() for h in v]) == 1 / 3


def test_probe_never_picks_a_slot_without_reference():
    slot = np.array([0, 1])
    target = np.stack([np.zeros((4, 1)), np.ones((4, 1))])
    pred = np.full((2, 4, 1), 5.0)  # far from both; slot 2 has no reference
    hits = nearest_reference_hits(pred, target, [(0, 0), (0, 0)], slot)
    assert hits[(0, 0)] == [False, True]


class _ExpertPolicy:
    """Stands in for a StreamPolicy: the privileged expert, told that ``cup`` (or the true cup) is the answer."""

    def __init__(self, env_ref: list, cup: int | None):
        self.env_ref, self.cup, self.expert = env_ref, cup, None

    def reset(self):
        self.expert = None

    def step(self, obs):
        from streampi.types import ActionChunk

        env = self.env_ref[0]
        self.expert = self.expert or env.expert()
        priv = env.privileged()
        cup = env.answer if self.cup is None else self.cup
        return ActionChunk(actions=self.expert.act({**priv, "answer": cup}, 30), timestamp=obs.timestamp)


def test_shadow_probe_scores_the_expert_fully_and_a_fixed_cup_by_its_share(monkeypatch):
    import sim
    from streampi import experiments

    made = []
    real_make = sim.make
    monkeypatch.setattr(sim, "make", lambda *a, **kw: made.append(real_make(*a, **kw)) or made[-1])
    seeds = range(200000, 200004)
    full = experiments.shadow_accuracy(_ExpertPolicy(made, None), seeds, max_frames=25)
    assert set(full["accuracy_by_frame"]) == {"15", "20"}  # requests after the release (frame 12)
    assert all(a == 1.0 for a in full["accuracy_by_frame"].values())
    made.clear()
    fixed = experiments.shadow_accuracy(_ExpertPolicy(made, 0), seeds, max_frames=25)
    share = np.mean([e["answer"] == 0 for e in fixed["episodes"]])
    assert all(a == share for a in fixed["accuracy_by_frame"].values())
    made.clear()
    closed = experiments.shadow_accuracy(_ExpertPolicy(made, None), seeds, max_frames=25, drive="policy")
    assert closed["drive"] == "policy" and closed["perturb_std"] == 0.0
    assert all(a == 1.0 for a in closed["accuracy_by_frame"].values())
    made.clear()
    every7 = experiments.shadow_accuracy(_ExpertPolicy(made, None), seeds, max_frames=25, interval=7)
    assert set(every7["accuracy_by_frame"]) == {"14", "21"} and every7["interval"] == 7  # calls at 0, 7, 14, 21


def test_touch_split_separates_no_touch_from_wrong_cup():
    from streampi.experiments import touch_split

    eps = [{"answer": 0, "touched": [True, False, False], "success": True},    # right
           {"answer": 1, "touched": [False, False, True], "success": False},   # wrong cup
           {"answer": 2, "touched": [False, True, True], "success": False},    # a wrong one first, then the right one
           {"answer": 2, "touched": [False, False, False], "success": False}]  # reached none
    assert touch_split({"episodes_detail": eps}) == (3, 1, 1)
    assert touch_split({"episodes_detail": [{"success": True}]}) is None


def test_ball_split_separates_straight_from_angled_rolls():
    from streampi.experiments import STRAIGHT_CM, ball_split, outcome_text

    eps = [{"success": True, "touched_ball": True, "closest_cm": 2.0, "drift_cm": 1.0},
           {"success": False, "touched_ball": True, "closest_cm": 6.0, "drift_cm": STRAIGHT_CM},  # angled
           {"success": True, "touched_ball": False, "closest_cm": 4.5, "drift_cm": 9.0},
           {"success": False, "touched_ball": False, "closest_cm": 12.0, "drift_cm": 2.0}]
    split = ball_split({"episodes_detail": eps})
    assert split == {"touched": 2, "median_closest_cm": 6.0, "straight": [1, 2], "angled": [1, 2]}
    text, fields = outcome_text({"episodes": 4, "episodes_detail": eps})
    assert fields == split and "touched 2/4" in text and "1/2" in text
    assert ball_split({"episodes_detail": [{"success": True}]}) is None

    # with the gripper's placement, fitted per arm the expert would send (left for crossing y > 3 cm)
    ys, heights = (-10.0, -2.0, 4.0, 12.0, -6.0, 8.0), (1.0, 5.0, 2.0, 7.0, 1.0, 1.0)
    placed = [{"success": k < 2, "touched_ball": False, "closest_cm": 6.0, "drift_cm": 1.0, "cross_y_cm": y, "arm_height_cm": h,
               "arm_y_cm": 2 * y + 1.0 if y <= 3 else 10.0}  # the right arm follows the crossing point, the left stays
              for k, (y, h) in enumerate(zip(ys, heights))]
    p = ball_split({"episodes_detail": placed})["placement"]
    assert p["slope_right"] == 2.0 and p["corr_right"] == 1.0
    assert p["slope_left"] is None and p["corr_left"] is None  # a gripper that never moves: nothing to fit
    # offsets 9, 1, 6, 2, 5, 2 cm; the misses (episodes 2-5) 6, 2, 5, 2 cm off and 2, 7, 1, 1 cm high: upper medians
    assert p["median_sideways_cm"] == 5.0 and p["miss_median_sideways_cm"] == 5.0 and p["miss_median_height_cm"] == 2.0
    assert "slope None / 2.0" in outcome_text({"episodes": 6, "episodes_detail": placed})[0]


def test_ball_split_of_the_hidden_ball_separates_drifts_after_it_vanished():
    """With ``hide_after``, success also splits on the sideways drift after the ball vanished, read from the
    episodes or, for results recorded before they stored it, from the simulator (deterministic per seed)."""
    import sim
    from streampi.experiments import UNSEEN_CM, ball_split, outcome_text

    base = {"touched_ball": True, "closest_cm": 3.0, "drift_cm": 6.0}
    eps = [{"seed": 1, "success": True, "unseen_drift_cm": UNSEEN_CM + 0.1, **base},
           {"seed": 2, "success": False, "unseen_drift_cm": UNSEEN_CM + 3, **base},
           {"seed": 3, "success": True, "unseen_drift_cm": UNSEEN_CM, **base}]
    result = {"episodes": 3, "episodes_detail": eps, "config": {"options": {"hide_after": "0.4"}}}
    split = ball_split(result)
    assert split["unseen_far"] == [1, 2] and split["unseen_near"] == [1, 1]
    assert f"after it vanished > {UNSEEN_CM:.0f} cm 1/2, less 1/1" in outcome_text(result)[0]
    assert "unseen_far" not in ball_split({"episodes_detail": eps, "config": {"options": {}}})

    seeds = [100000, 100001, 100002, 100003]
    env = sim.make("rolling_ball", seed=seeds[0], image_size=16, hide_after="0.4")
    try:
        drifts = []
        for s in seeds:
            env.reset(seed=s)
            drifts.append(env.outcome()["unseen_drift_cm"])
    finally:
        env.close()
    old = [{"seed": s, "success": d > UNSEEN_CM, **base} for s, d in zip(seeds, drifts)]  # no unseen_drift_cm stored
    split = ball_split({"episodes_detail": old, "config": {"options": {"hide_after": "0.4"}}})
    far = sum(d > UNSEEN_CM for d in drifts)
    assert split["unseen_far"] == [far, far] and split["unseen_near"] == [0, len(seeds) - far]


def test_outcome_counts_summarise_any_task():
    """Tasks without their own split (pen_bottle, cup_sleeve) get counts of their outcome flags, medians of
    their numbers and success per label."""
    from streampi.experiments import outcome_text

    eps = [{"seed": 0, "success": True, "frames": 240, "pattern": "M-F", "inserted": True, "closest_cm": 0.2},
           {"seed": 1, "success": False, "frames": 240, "pattern": "M-F", "inserted": True, "closest_cm": 0.4},
           {"seed": 2, "success": False, "frames": 240, "pattern": "F-M", "inserted": False, "closest_cm": 9.0}]
    text, fields = outcome_text({"episodes": 3, "episodes_detail": eps})
    assert fields == {"success_by_pattern": {"F-M": [0, 1], "M-F": [1, 2]}, "inserted": 2, "median_closest_cm": 0.4}
    assert text == "success by pattern: F-M 0/1, M-F 1/2; inserted 2/3; closest_cm 0.4 (median)"
    assert outcome_text({"episodes": 0, "episodes_detail": []}) == ("–", {})


def test_image_sensitivity_is_zero_for_a_policy_that_cannot_see_and_positive_for_one_that_can(tmp_path):
    import torch

    from model_testlib import micro_config, random_model
    from streampi.data.batches import BatchBuilder
    from streampi.data.framecache import FrameCache
    from streampi.data.lerobot import LeRobotDataset, LeRobotWriter
    from streampi.probes import image_sensitivity
    from test_data_lerobot import SIZE, synthetic_episode

    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    for i in range(4):
        w.add_episode(synthetic_episode(12, i))
    ds = LeRobotDataset(tmp_path / "ds")
    cfg = micro_config()
    sees = random_model(cfg)
    blind = random_model(cfg)
    with torch.no_grad():  # image tokens that are the same whatever the images: a policy that cannot see
        blind.vision_proj.weight.zero_()
    builder = BatchBuilder(ds, FrameCache.build(ds), cfg)
    b = ds.bounds
    at = b[:, 0] + np.array([3, 5, 7, 9])  # the synthetic images depend on the frame index only
    res = {name: image_sensitivity(m, builder, at, b[:, 0], b[:, 1], frames=2, draws=2)
           for name, m in (("sees", sees), ("blind", blind))}
    assert res["blind"]["chunk_change"] == 0.0 and res["blind"]["ratio"] == 0.0
    # a random model reads its images only weakly (~1e-3 of the experts' differences), but it does
    assert res["sees"]["chunk_change"] > 1e-5 and res["sees"]["ratio"] > 1e-4 and res["sees"]["expert_difference"] > 0


class _FixedChunks:
    """A stand-in policy whose sampled chunk is given: ``chunks`` (B, H, A) whatever the inputs."""

    def __init__(self, config, chunks):
        self.config, self.chunks = config, chunks

    def eval(self):
        return self

    def sample_actions(self, images, *inputs, noise=None):
        return self.chunks + 0 * noise


def test_open_loop_aim_slope_is_one_for_the_experts_chunks_and_zero_for_a_fixed_one(tmp_path):
    import torch

    from model_testlib import micro_config
    from robot.kinematics import TwoArmKinematics
    from streampi.data.batches import BatchBuilder
    from streampi.data.framecache import FrameCache
    from streampi.data.lerobot import LeRobotDataset, LeRobotWriter
    from streampi.probes import fixed_interval_batch, open_loop_aim
    from test_data_lerobot import SIZE, synthetic_episode

    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    for i in range(8):
        ep = synthetic_episode(14, i)
        ep.action[:] = 0.3 * ep.action  # joint angles within reach, so the grasp points spread sideways
        w.add_episode(ep)
    ds = LeRobotDataset(tmp_path / "ds")
    cfg = micro_config()
    builder = BatchBuilder(ds, FrameCache.build(ds), cfg)
    b = ds.bounds
    at = b[:, 0] + 4
    arms = ["left", "right"] * 4
    kin = TwoArmKinematics()
    expert = fixed_interval_batch(_FixedChunks(cfg, None), builder, at, b[:, 0], b[:, 1], 2, 3, hide_state=False)["actions"]
    copy = open_loop_aim(_FixedChunks(cfg, expert), builder, at, b[:, 0], b[:, 1], arms, kin, frames=2, delta=3)
    assert set(copy) == {"left", "right"}
    for arm in ("left", "right"):
        assert copy[arm]["samples"] == 4
        assert copy[arm]["slope"] == pytest.approx(1.0, abs=1e-4) and copy[arm]["corr"] == pytest.approx(1.0, abs=1e-4)
        assert copy[arm]["median_error_cm"] < 1e-3 and copy[arm]["noise_spread_cm"] < 1e-3
    fixed = open_loop_aim(_FixedChunks(cfg, torch.zeros_like(expert)), builder, at, b[:, 0], b[:, 1], arms, kin, frames=2, delta=3)
    for arm in ("left", "right"):
        assert fixed[arm]["slope"] == pytest.approx(0.0, abs=1e-6) and np.isnan(fixed[arm]["corr"])
        assert fixed[arm]["median_error_cm"] > 0.5


def test_serving_arms_replays_each_episodes_launch(tmp_path):
    """The arm comes from the episode's seed: the simulator's own outcome says where that ball crosses."""
    import sim
    from streampi.data.lerobot import LeRobotDataset, LeRobotWriter
    from streampi.experiments import serving_arms
    from test_data_lerobot import SIZE, synthetic_episode

    seeds = [100000, 100001, 100002, 100003]
    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    for s in reversed(seeds):  # episode i holds seed seeds[3 - i]: the order must come from the data
        w.add_episode(synthetic_episode(6, s))
    arms = serving_arms(LeRobotDataset(tmp_path / "ds"), range(4))
    env = sim.make("rolling_ball", seed=seeds[0], image_size=16)
    try:
        for s, arm in zip(reversed(seeds), arms):
            env.reset(seed=s)
            cross_y_m = env.outcome()["cross_y_cm"] / 100
            assert arm == ("left" if cross_y_m > 0.03 else "right"), (s, cross_y_m, arm)  # the left arm serves y > 3 cm
    finally:
        env.close()


def test_pick_looking_chooses_the_candidate_that_reads_its_images(tmp_path, capsys):
    import json

    import torch

    from model_testlib import micro_config, random_model
    from streampi import checkpoint, experiments
    from streampi.data.batches import BatchBuilder
    from streampi.data.framecache import FrameCache
    from streampi.data.lerobot import LeRobotDataset, LeRobotWriter
    from test_data_lerobot import SIZE, synthetic_episode

    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    for i in range(4):
        ep = synthetic_episode(12, i)
        for cam in ep.images:  # the probe compares episodes at the same frame: make their images differ
            ep.images[cam] = np.roll(ep.images[cam], 7 * i, axis=2)
        w.add_episode(ep)
    ds = LeRobotDataset(tmp_path / "ds")
    cfg = micro_config()
    stats = BatchBuilder(ds, FrameCache.build(ds), cfg).norm_stats
    sees, blind = random_model(cfg), random_model(cfg)
    with torch.no_grad():
        blind.vision_proj.weight.zero_()
    paths = [str(checkpoint.save(tmp_path / name, m, stats)) for name, m in (("blind", blind), ("sees", sees))]
    assert experiments.main(["pick-looking", "--candidates", *paths, "--dataset", str(tmp_path / "ds"), "--at", "3,5",
                             "--episodes", "0:4", "--frames", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [c["checkpoint"] for c in out["candidates"]] == paths and out["chosen"] == paths[1]
    assert out["ranking"] == [paths[1], paths[0]]
    blind_row, sees_row = out["candidates"]
    assert blind_row["frame 3"] == blind_row["frame 5"] == blind_row["mean_ratio"] == 0.0
    assert sees_row["mean_ratio"] > 0
    assert sees_row["mean_ratio"] == pytest.approx((sees_row["frame 3"] + sees_row["frame 5"]) / 2, rel=1e-3)
