"""``cpgtool build-library``: a recipe (TOML) in, a motion library (HDF5) out."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from cpgtool.core.errors import CpgtoolError
from cpgtool.files.fields import Fields
from cpgtool.files.input_files import read_toml
from cpgtool.files.output_paths import check_output_file, output_lock
from cpgtool.library.store import BUILDER_KINDS, MotionLibrary


def _builders() -> dict[str, Callable]:
    """The builder of each kind of library (:data:`~cpgtool.library.store.BUILDER_KINDS`)."""
    from cpgtool.library.arm_paths import build_arm_path_library
    from cpgtool.library.biped_gait_library import build_biped_gait_library

    return {"arm": build_arm_path_library, "biped": build_biped_gait_library}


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
    if builder not in BUILDER_KINDS:
        raise recipe.error(
            f"unknown builder {builder!r} (known: {', '.join(BUILDER_KINDS)})", "library.builder"
        )
    kind = BUILDER_KINDS[builder]
    if limits is not None:
        if kind != "arm":
            raise CpgtoolError(f"a {builder} recipe takes no joint limits file", field="--limits")
        joints = table.setdefault("joints", {})
        if not isinstance(joints, dict):
            raise recipe.error("expected a table", "joints")
        joints["limits_file"] = os.path.abspath(limits)
    return _builders()[kind](recipe, text, progress)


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
