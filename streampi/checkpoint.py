"""Checkpoints: a directory with ``model.safetensors``, ``config.json`` and ``norm_stats.json``.

``load`` is strict: any missing, unexpected or wrongly shaped tensor raises CheckpointError
listing them, never a half-loaded model. Tensors are saved as they are (bit-exact round trip).
"""
from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from .model import ModelConfig, StreamPI
from .model.normalize import load_stats, save_stats, validate_stats
from .types import ACTION_DIM, STATE_DIM

FORMAT = "streampi-checkpoint-v1"
WEIGHTS, CONFIG, STATS = "model.safetensors", "config.json", "norm_stats.json"


class CheckpointError(ValueError):
    pass


def save(directory: str | Path, model: StreamPI, norm_stats: dict, extra: dict | None = None) -> Path:
    """Write the three files (creating the directory); ``extra`` goes into config.json as metadata."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    validate_stats(norm_stats, {"state": STATE_DIM, "actions": ACTION_DIM})
    tensors = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    save_file(tensors, str(d / WEIGHTS), metadata={"format": FORMAT})
    (d / CONFIG).write_text(json.dumps({"format": FORMAT, "model": model.config.to_dict(), "extra": extra or {}}, indent=1))
    save_stats(d / STATS, norm_stats)
    return d


def load_config(directory: str | Path) -> ModelConfig:
    path = Path(directory) / CONFIG
    if not path.is_file():
        raise CheckpointError(f"{path} not found (a checkpoint is a directory with {WEIGHTS}, {CONFIG}, {STATS})")
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(raw, dict) or raw.get("format") != FORMAT or "model" not in raw:
        raise CheckpointError(f"{path}: not a {FORMAT} config (format={raw.get('format') if isinstance(raw, dict) else None!r})")
    try:
        return ModelConfig.from_dict(raw["model"])
    except (TypeError, ValueError, KeyError) as e:
        raise CheckpointError(f"{path}: bad model config: {e}") from e


def check_state_dict(model: StreamPI, tensors: dict[str, torch.Tensor], source: str) -> None:
    """Raise CheckpointError unless ``tensors`` has exactly the model's keys with the same shapes."""
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    shapes = sorted(f"{k}: checkpoint {tuple(tensors[k].shape)} vs model {expected[k]}"
                    for k in set(expected) & set(tensors) if tuple(tensors[k].shape) != expected[k])
    if missing or unexpected or shapes:
        def show(items: list[str]) -> str:
            return ", ".join(items[:20]) + (f" ... (+{len(items) - 20} more)" if len(items) > 20 else "")
        parts = [f"{source} does not match the model"]
        if missing:
            parts.append(f"missing {len(missing)} keys: {show(missing)}")
        if unexpected:
            parts.append(f"unexpected {len(unexpected)} keys: {show(unexpected)}")
        if shapes:
            parts.append(f"{len(shapes)} shape mismatches: {show(shapes)}")
        raise CheckpointError("; ".join(parts))


def load(directory: str | Path, device: str | torch.device = "cpu") -> tuple[StreamPI, dict]:
    """(model in eval mode on ``device``, norm_stats)."""
    d = Path(directory)
    config = load_config(d)
    if not (d / WEIGHTS).is_file():
        raise CheckpointError(f"{d / WEIGHTS} not found")
    if not (d / STATS).is_file():
        raise CheckpointError(f"{d / STATS} not found (normalization stats are part of a checkpoint)")
    try:
        stats = load_stats(d / STATS)
        validate_stats(stats, {"state": STATE_DIM, "actions": ACTION_DIM})
    except ValueError as e:
        raise CheckpointError(f"{d / STATS}: {e}") from e
    try:
        tensors = load_file(str(d / WEIGHTS))
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(f"{d / WEIGHTS}: cannot read safetensors ({e})") from e
    with torch.device("meta"):
        model = StreamPI(config)
    check_state_dict(model, tensors, str(d / WEIGHTS))
    model.load_state_dict(tensors, strict=True, assign=True)
    return model.to(device).eval(), stats
