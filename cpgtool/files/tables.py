"""The one way cpgtool writes a CSV table: atomically, numbers with 10 significant digits,
``\\n`` line ends and no index, so that the same data gives byte-identical files."""

from __future__ import annotations

import os
from pathlib import Path

from cpgtool.files.atomic_files import atomic_path

#: printf format of every float in every CSV cpgtool writes.
FLOAT_FORMAT = "%.10g"


def write_table(df, path: str | os.PathLike) -> Path:
    """Write the pandas DataFrame ``df`` to ``path`` (atomically) and return the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")
    return path
