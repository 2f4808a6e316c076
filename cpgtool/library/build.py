"""``cpgtool build-library``: a recipe (TOML) in, a motion library (HDF5) out."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from cpgtool.core.errors import CpgtoolError
from cpgtool.files.fields import Fields
from cpgtool.files.input_files import read_toml
from cpgtool.files.output_paths import check_output_file, output_lock
from cpgtool.library.robot_kinds import ARM_BUILDERS, builder_function, registered_builders
from cpgtool.library.store import MotionLibrary


def _builder(builder: str) -> Callable:
    """The function that builds ``builder``'s libraries: the arm's here, any other from the
    robot kind that registers it (:mod:`cpgtool.library.robot_kinds`)."""
    if builder in ARM_BUILDERS:
        from cpgtool.library.arm_paths import build_arm_path_library

        return build_arm_path_library
    return builder_function(builder)


def build_library(
    recipe_path: str | Path,
    progress: Callable[[str], None] = print,
    *,
    limits: str | Path | None = None,
) -> MotionLibrary:
    """Compute the library a recipe describes (no file written). ``limits``: a ros2_control
    joint_limits.yaml used as the recipe's ``[joints] limits_file`` (arm recipes)."""
    table, text = read_toml(recipe_path)
    recipe = Fields(table, recipe_path)
    builder = recipe.subtable("library").string("builder")
    known = (*ARM_BUILDERS, *registered_builders())
    if builder not in known:
        raise recipe.error(
            f"unknown builder {builder!r} (known: {', '.join(known)})", "library.builder"
        )
    if limits is not None:
        if builder not in ARM_BUILDERS:
            raise CpgtoolError(f"a {builder} recipe takes no joint limits file", field="--limits")
        joints = table.setdefault("joints", {})
        if not isinstance(joints, dict):
            raise recipe.error("expected a table", "joints")
        joints["limits_file"] = os.path.abspath(limits)
    return _builder(builder)(recipe, text, progress)


def build_library_file(
    recipe_path: str | Path,
    out: str | Path,
    progress: Callable[[str], None] = print,
    *,
    limits: str | Path | None = None,
) -> MotionLibrary:
    """Build and save atomically (the output path is checked before the build starts)."""
    check_output_file(out)
    lib = build_library(recipe_path, progress, limits=limits)
    with output_lock(out):  # one writer; removes what a killed save left
        lib.save(out)
    return lib
