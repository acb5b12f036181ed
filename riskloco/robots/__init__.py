"""Robots: one folder per robot (``riskloco/robots/<name>/``: its MJCF, the sources of its
figures and a module whose ``SPEC`` is its :class:`~riskloco.robots.spec.RobotSpec`).

:func:`get_robot` finds a robot by its folder's name, so adding a robot is adding a folder.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path
from typing import Any

__all__ = ["get_robot", "robot_names"]

_DIR = Path(__file__).resolve().parent


def robot_names() -> tuple[str, ...]:
    """The robots shipped: every subpackage of riskloco.robots, sorted."""
    return tuple(sorted(m.name for m in pkgutil.iter_modules([str(_DIR)]) if m.ispkg))


def get_robot(name: str) -> Any:
    """The :class:`~riskloco.robots.spec.RobotSpec` of robot ``name`` (``"go2"``); a
    ValueError naming the robots there are for any other name."""
    if name not in robot_names():
        raise ValueError(f"unknown robot {name!r}; known: {', '.join(robot_names())}")
    return importlib.import_module(f"riskloco.robots.{name}").SPEC
