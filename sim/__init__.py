"""Simulated PiPER two-arm rig (MuJoCo) and its tasks.

``sim.make(name, seed=..., image_size=96, **options)`` builds a task environment
(``sim.tasks.base.TaskEnv``); ``sim.TASKS`` lists the task names. The low-level simulator is
``sim.scene.TwoArmSim`` (``env.sim``).
"""
from __future__ import annotations

import argparse
import importlib

TASKS: tuple[str, ...] = ("shell_game", "rolling_bottle", "rolling_ball", "cup_sleeve", "pen_bottle")
_CLASSES = {"shell_game": "ShellGame", "rolling_bottle": "RollingBottle", "rolling_ball": "RollingBall", "cup_sleeve": "CupSleeve",
            "pen_bottle": "PenBottle"}


def task_class(name: str):
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; tasks: {', '.join(TASKS)}")
    return getattr(importlib.import_module(f"sim.tasks.{name}"), _CLASSES[name])


def make(name: str, seed: int = 0, image_size: int = 96, **options):
    """A ready-to-``reset()`` environment of task ``name``; ``options`` go to the task (e.g. ``level``)."""
    return task_class(name)(seed=seed, image_size=image_size, **options)


def option_arg(text: str) -> tuple[str, str]:
    """argparse ``type=`` of ``--option KEY=VALUE``, a task option for ``make`` (e.g. ``swaps=none``)."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"wants KEY=VALUE, got {text!r}")
    return key, value
