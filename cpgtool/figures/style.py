"""Deterministic matplotlib output: fixed fonts and sizes, no timestamps in PNG or PDF."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..atomic_files import atomic_path  # noqa: E402

RC = {
    "font.family": "DejaVu Sans",
    "font.size": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "figure.dpi": 100,
    "savefig.dpi": 150,
    "lines.linewidth": 1.2,
    "svg.hashsalt": "cpgtool",
    "pdf.fonttype": 42,
    "path.simplify": False,
}


def new_figure(*args, **kwargs):
    """plt.subplots under the project's fixed style."""
    with plt.rc_context(RC):
        return plt.subplots(*args, **kwargs)


def save_figure(fig, stem: str | os.PathLike, formats=("png", "pdf")) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf`` atomically, byte-reproducibly; close the figure."""
    paths = []
    with plt.rc_context(RC):
        for fmt in formats:
            target = Path(f"{stem}.{fmt}")
            metadata = {"Software": None} if fmt == "png" else {"Creator": None,
                                                                "Producer": None,
                                                                "CreationDate": None}
            with atomic_path(target) as tmp:
                fig.savefig(tmp, format=fmt, metadata=metadata)
            paths.append(target)
    plt.close(fig)
    return paths
