"""What does a trained policy use? Two probes on recorded dataset frames, without the simulator's closed loop.

- ``image_sensitivity``: does the chunk change when another episode's images are shown (same state,
  prompt and noise)? About 1 for a policy that follows its images, 0 for a blind one.
- ``open_loop_aim``: does the chunk's end go where the expert's recorded chunk goes? The slope of the
  policy's grasp point on the expert's, per arm: 1 aims like the expert, 0 goes to the same place whatever
  the expert does.

Both sample at dataset frames ``targets`` with history every ``delta`` frames (clipped at the episode's
start ``starts``), every unit visible: the policy's view at its fixed spacing, not the training sampler's.
``python -m streampi.experiments image-sensitivity | open-loop-aim`` run them on a checkpoint.
"""
from __future__ import annotations

import numpy as np
import torch

from streampi.data.sampler import SampleIndices, action_indices, history_indices


def fixed_interval_indices(targets: np.ndarray, starts: np.ndarray, ends: np.ndarray, frames: int, delta: int,
                           horizon: int) -> SampleIndices:
    """Samples at ``targets``: ``frames`` units ``delta`` frames apart (clipped at ``starts``), every unit
    visible, ``horizon`` actions padded past ``ends``."""
    n = len(targets)
    hist = history_indices(targets, starts, np.full((n, frames - 1), delta, np.int64))
    return SampleIndices(hist, np.ones((n, frames), bool), *action_indices(targets, ends, horizon), np.zeros(n, np.int64))


def fixed_interval_batch(model, builder, targets: np.ndarray, starts: np.ndarray, ends: np.ndarray, frames: int, delta: int,
                         hide_state: bool, seed: int = 0) -> dict[str, torch.Tensor]:
    """The batch at ``targets`` (``fixed_interval_indices``), the state hidden in every sample or none."""
    idx = fixed_interval_indices(targets, starts, ends, frames, delta, model.config.action_horizon)
    return builder.build(idx, np.random.default_rng(seed), state_dropout=float(hide_state))


def _inputs(batch: dict) -> tuple:
    return batch["image_valid"], batch["tokens"], batch["token_valid"], batch["unit_valid"]


def _noise(batch: dict, seed: int, draw: int) -> torch.Tensor:
    """The flow's starting noise of one draw, the same for every probe and comparison at that seed."""
    return torch.randn(batch["actions"].shape, generator=torch.Generator().manual_seed(seed * 1000 + draw))


def image_sensitivity(model, builder, targets: np.ndarray, starts: np.ndarray, ends: np.ndarray, frames: int = 1, delta: int = 5,
                      shift: int = 1, draws: int = 4, hide_state: bool = False, seed: int = 0) -> dict:
    """Chunks sampled once with each sample's own images and once with those of the sample ``shift``
    places on, with the same state, prompt and noise. ``ratio`` = mean |change of the chunk| /
    mean |difference of the two samples' expert chunks| (normalized actions)."""
    batch = fixed_interval_batch(model, builder, targets, starts, ends, frames, delta, hide_state, seed)
    n = len(targets)
    other = torch.roll(torch.arange(n), -shift)
    model.eval()
    moved, own_spread = [], []
    with torch.no_grad():
        for d in range(draws):
            noise = _noise(batch, seed, d)
            own = model.sample_actions(batch["images"], *_inputs(batch), noise=noise)
            swapped = model.sample_actions(batch["images"][other], *_inputs(batch), noise=noise)
            moved.append(float((own - swapped).abs().mean()))
            own_spread.append(float((own - own[other]).abs().mean()))
    target_diff = float((batch["actions"] - batch["actions"][other]).abs().mean())
    return {"samples": n, "draws": draws, "chunk_change": float(np.mean(moved)), "expert_difference": target_diff,
            "ratio": float(np.mean(moved)) / max(target_diff, 1e-12), "chunk_spread_same_noise": float(np.mean(own_spread))}


def _fit(expert_y: np.ndarray, policy_y: np.ndarray) -> dict:
    """Slope and correlation of the policy's lateral positions on the expert's, and the median error (cm)."""
    slope = float(np.polyfit(expert_y, policy_y, 1)[0]) if len(expert_y) > 2 and np.ptp(expert_y) > 0 else float("nan")
    corr = float(np.corrcoef(expert_y, policy_y)[0, 1]) if len(expert_y) > 2 and np.ptp(policy_y) > 0 else float("nan")
    return {"samples": int(len(expert_y)), "slope": slope, "corr": corr,
            "median_error_cm": 100 * float(np.median(np.abs(policy_y - expert_y))) if len(expert_y) else float("nan")}


def open_loop_aim(model, builder, targets: np.ndarray, starts: np.ndarray, ends: np.ndarray, arms: list[str], kinematics,
                  frames: int = 1, delta: int = 5, draws: int = 2, hide_state: bool = False, seed: int = 0) -> dict:
    """The grasp point's lateral (world y) position at the last valid action of the sampled chunk, averaged
    over ``draws`` noise draws, against the expert's recorded chunk there, for the arm ``arms[i]`` that
    serves sample i (``kinematics``: a ``robot.kinematics.TwoArmKinematics``). Per arm: ``_fit``'s slope,
    corr and median error, and ``noise_spread_cm``, the median over samples of the draws' standard deviation.
    On the hidden rolling ball, a policy that aims from what it saw has a slope above 0 at the frames where
    the ball is hidden; one that waits for the state to move does not."""
    from streampi.model.normalize import unnormalize
    from streampi.types import arm_slice

    batch = fixed_interval_batch(model, builder, targets, starts, ends, frames, delta, hide_state, seed)
    last = batch["action_valid"].numpy().cumsum(1).argmax(1)  # (B,) index of the last valid action
    rows = np.arange(len(targets))
    stats = builder.norm_stats["actions"]
    dim = len(stats["q01"])

    def grasp_y(actions: np.ndarray) -> np.ndarray:  # (B, action_dim) normalized -> (B,) world y of the serving arm
        q = unnormalize(actions[:, :dim], stats)
        return np.array([kinematics.fk(arm, q[i, arm_slice(arm)][:6])[1, 3] for i, arm in enumerate(arms)])

    model.eval()
    drawn = []
    with torch.no_grad():
        for d in range(draws):
            chunk = model.sample_actions(batch["images"], *_inputs(batch), noise=_noise(batch, seed, d)).numpy()
            drawn.append(grasp_y(chunk[rows, last]))
    policy_y = np.mean(drawn, 0)
    spread = np.std(drawn, 0)
    expert_y = grasp_y(batch["actions"].numpy()[rows, last])
    out = {}
    for arm in sorted(set(arms)):
        sel = np.array([a == arm for a in arms])
        out[arm] = {**_fit(expert_y[sel], policy_y[sel]), "noise_spread_cm": 100 * float(np.median(spread[sel]))}
    return out
