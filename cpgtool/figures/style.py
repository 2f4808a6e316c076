"""Deterministic matplotlib output: fixed fonts and sizes, no timestamps in PNG or PDF."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib as mpl
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cpgtool.files.atomic_files import atomic_path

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
    """``(figure, axes)`` like ``plt.subplots``, under the project's fixed style, as a bare
    :class:`~matplotlib.figure.Figure` drawn by Agg: no pyplot state and no backend switch,
    whatever backend the user's process has chosen."""
    figsize = kwargs.pop("figsize", None)
    with mpl.rc_context(RC):
        fig = Figure(figsize=figsize)
        FigureCanvasAgg(fig)
        return fig, fig.subplots(*args, **kwargs)


#: set (as the test suite does) to refuse a figure with a layout defect
#: (:func:`cpgtool.figures.layout_check.layout_problems`); ``report``: only print them
FIGURE_CHECK = "CPGTOOL_FIGURE_CHECK"


def save_figure(fig, stem: str | os.PathLike, formats=("png", "pdf")) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf`` atomically, byte-reproducibly; close the figure."""
    paths = []
    check = os.environ.get(FIGURE_CHECK)
    if check:
        from cpgtool.figures.layout_check import layout_problems

        with mpl.rc_context(RC):
            problems = layout_problems(fig)
        if problems and check == "report":
            import sys

            for problem in problems:
                print(f"figure {Path(stem).name}: {problem}", file=sys.stderr)
        elif problems:
            raise AssertionError(f"figure {Path(stem).name}: " + "; ".join(problems))
    with mpl.rc_context(RC):
        for fmt in formats:
            target = Path(f"{stem}.{fmt}")
            metadata = (
                {"Software": None}
                if fmt == "png"
                else {"Creator": None, "Producer": None, "CreationDate": None}
            )
            with atomic_path(target) as tmp:
                fig.savefig(tmp, format=fmt, metadata=metadata)
            paths.append(target)
    return paths


def wrapped(text: str, fig, fontsize: float = 10.0) -> str:
    """``text`` broken into lines that fit the width of ``fig`` at ``fontsize`` (DejaVu
    Sans averages 0.6 em a character; 90 % of the width is used), for a title that would
    otherwise run past the figure's edges."""
    import textwrap

    chars = int(0.9 * fig.get_figwidth() * 72 / (0.6 * fontsize))
    return "\n".join(textwrap.wrap(text, max(chars, 20))) if len(text) > chars else text


def scale_bar(ax, x: float, y: float, length: float = 0.5, unit: str = "m") -> None:
    """A horizontal bar of ``length`` (data units, labelled with ``unit``) starting at (x, y):
    the scale of a picture drawn without axis ticks (equal aspect, so it holds vertically)."""
    ax.plot([x, x + length], [y, y], color="k", lw=1.5, solid_capstyle="butt")
    ax.text(x + 0.5 * length, y + 0.03, f"{length:g} {unit}", ha="center", va="bottom", fontsize=6)
