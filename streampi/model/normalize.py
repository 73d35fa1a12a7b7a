"""Quantile normalization (pi0.5): x -> (x - q01) / (q99 - q01 + 1e-6) * 2 - 1, and back.

Stats are a plain dict ``{"state": {"q01": [...], "q99": [...], "mean": [...], "std": [...]},
"actions": {...}}``, saved as ``norm_stats.json`` next to the checkpoint.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

EPS = 1e-6
KEYS = ("state", "actions")
# A dimension the data barely moves (a joint held still, IK round-off of 1e-4 rad) must not be
# stretched to [-1, 1]: its noise would become full-scale targets and state tokens. Training stats
# get a quantile range of at least this much (rad for joints, m for the gripper), centred on the data.
MIN_RANGE = 1e-2


def compute_stats(x: np.ndarray) -> dict[str, list[float]]:
    """Stats of samples x (N, D) (flatten time first)."""
    x = np.asarray(x, dtype=np.float64).reshape(-1, np.shape(x)[-1])
    if len(x) == 0:
        raise ValueError("cannot compute normalization stats from zero samples")
    return {
        "q01": np.quantile(x, 0.01, axis=0).tolist(),
        "q99": np.quantile(x, 0.99, axis=0).tolist(),
        "mean": x.mean(0).tolist(),
        "std": x.std(0).tolist(),
    }


def with_min_range(stats: dict[str, list[float]], min_range: float = MIN_RANGE) -> dict[str, list[float]]:
    """Stats whose [q01, q99] is widened, symmetrically, to at least ``min_range`` per dimension."""
    q01, q99 = np.asarray(stats["q01"], np.float64), np.asarray(stats["q99"], np.float64)
    mid, half = (q01 + q99) / 2, np.maximum((q99 - q01) / 2, min_range / 2)
    return {**stats, "q01": (mid - half).tolist(), "q99": (mid + half).tolist()}


def normalize(x: np.ndarray, stats: dict[str, list[float]]) -> np.ndarray:
    q01, q99 = np.asarray(stats["q01"], np.float32), np.asarray(stats["q99"], np.float32)
    return ((np.asarray(x, np.float32) - q01) / (q99 - q01 + EPS) * 2.0 - 1.0).astype(np.float32)


def unnormalize(y: np.ndarray, stats: dict[str, list[float]]) -> np.ndarray:
    q01, q99 = np.asarray(stats["q01"], np.float32), np.asarray(stats["q99"], np.float32)
    return ((np.asarray(y, np.float32) + 1.0) / 2.0 * (q99 - q01 + EPS) + q01).astype(np.float32)


def identity_stats(dim: int) -> dict[str, list[float]]:
    """Stats that map [-1, 1] to itself (up to the 1e-6 epsilon): for untrained models and tests."""
    return {"q01": [-1.0] * dim, "q99": [1.0] * dim, "mean": [0.0] * dim, "std": [1.0] * dim}


def validate_stats(stats: dict, dims: dict[str, int]) -> None:
    """Raise ValueError unless stats has q01/q99 of the right length for every key in dims."""
    for key, dim in dims.items():
        if key not in stats:
            raise ValueError(f"normalization stats lack {key!r} (have {sorted(stats)})")
        for q in ("q01", "q99"):
            v = stats[key].get(q)
            if v is None or len(v) != dim or not np.all(np.isfinite(v)):
                raise ValueError(f"normalization stats {key}.{q} must be {dim} finite numbers, got {v!r}")


def save_stats(path: str | Path, stats: dict) -> None:
    Path(path).write_text(json.dumps(stats, indent=1))


def load_stats(path: str | Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from e
