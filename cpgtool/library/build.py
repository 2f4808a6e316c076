"""``cpgtool build-library``: a recipe (TOML) in, a motion library (HDF5) out."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cpgtool.core.fields import Fields
from cpgtool.core.input_files import read_toml
from cpgtool.core.output_paths import check_output_file, output_lock
from cpgtool.library.store import MotionLibrary


def _builders() -> dict[str, Callable]:
    from cpgtool.library.arm_paths import build_arm_path_library
    from cpgtool.library.biped_gait_library import build_biped_gait_library
    return {"arm_paths": build_arm_path_library, "arm_circles": build_arm_path_library,
            "biped_gaits": build_biped_gait_library}


def build_library(recipe_path: str | Path, progress: Callable[[str], None] = print
                  ) -> MotionLibrary:
    """Compute the library a recipe describes (no file written)."""
    table, text = read_toml(recipe_path)
    recipe = Fields(table, recipe_path)
    builder = recipe.subtable("library").string("builder")
    builders = _builders()
    if builder not in builders:
        raise recipe.error(f"unknown builder {builder!r} (known: {', '.join(builders)})",
                           "library.builder")
    return builders[builder](recipe, text, progress)


def build_library_file(recipe_path: str | Path, out: str | Path,
                       progress: Callable[[str], None] = print) -> MotionLibrary:
    """Build and save atomically (the output path is checked before the build starts)."""
    check_output_file(out)
    lib = build_library(recipe_path, progress)
    with output_lock(out):          # one writer; removes what a killed save left
        lib.save(out)
    return lib
