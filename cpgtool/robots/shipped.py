"""Robot models shipped with cpgtool, as pinocchio models built from the URDFs in this folder."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pinocchio as pin

from cpgtool.core.errors import CpgtoolError


def urdf_path(name: str) -> Path:
    path = resources.files("cpgtool.robots") / f"{name}.urdf"
    if not path.is_file():
        raise CpgtoolError(f"unknown robot {name!r}", field="robot")
    return Path(str(path))


def load_model(name: str) -> pin.Model:
    """The pinocchio model of a shipped robot (e.g. ``"iiwa14"``)."""
    return pin.buildModelFromUrdf(str(urdf_path(name)))
