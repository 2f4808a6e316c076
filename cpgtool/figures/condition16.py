"""Fig. 3: the acceptable region of condition (16), |f'|/dv <= 1 - ((f - y_avg)/dy)^2, in
normalised coordinates, with a library's motions drawn in at their played periods."""

from __future__ import annotations

import numpy as np

from cpgtool.figures.style import new_figure, save_figure, wrapped
from cpgtool.library.store import MotionLibrary


def condition16_figure(library: MotionLibrary, stem, periods: dict[str, set] | None = None):
    motions = list(library)
    cols = min(3, len(motions))
    rows = int(np.ceil(len(motions) / cols))
    fig, axes = new_figure(rows, cols, figsize=(4.2 * cols, 3.6 * rows), squeeze=False)
    r = np.linspace(-1, 1, 401)
    lim = library.limits
    for ax, m in zip(axes.ravel(), motions, strict=False):
        ax.fill_between(r, -(1 - r**2), 1 - r**2, color="0.9", label="condition (16) holds")
        ax.plot(r, 1 - r**2, color="0.4", lw=0.8)
        ax.plot(r, -(1 - r**2), color="0.4", lw=0.8)
        for T in sorted(
            ((periods or {}).get(m.name) or {m.nominal_period}),
            key=lambda v: -1 if v is None else v,
        ):
            phi = m.phase_grid(600, T)
            f, df, _ = m.evaluate(phi, T)
            rr = (f - lim.center) / lim.half_range
            vv = df / lim.velocity
            for j in range(lim.n):
                ax.plot(
                    rr[:, j],
                    vv[:, j],
                    lw=1.0,
                    marker="o" if m.is_constant else None,
                    ms=3,
                    label=f"{lim.names[j]}" if T == m.period(None) or m.is_constant else None,
                )
        title = (
            m.name
            if m.is_constant
            else f"{m.name} (T = "
            + ", ".join(f"{t:g}" for t in sorted((periods or {}).get(m.name) or {m.nominal_period}))
            + " s)"
        )
        ax.set_title(title, fontsize=8)
        ax.set_xlim(-1.05, 1.05)
        ax.set_ylim(-1.05, 1.05)
        ax.set_xlabel("(f - y_avg) / dy")
        ax.set_ylabel("f' / dv")
    for ax in axes.ravel()[len(motions) :]:
        ax.set_visible(False)
    # one legend for every panel (the joints' colours are the same in each), under the
    # title and over no data
    height = fig.get_figheight()
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        fontsize=7,
        loc="upper center",
        ncol=min(len(labels), 8),
        bbox_to_anchor=(0.5, 1 - 0.4 / height),
        frameon=False,
    )
    fig.suptitle(
        wrapped(f"Condition (16): acceptable region and the motions of {library.name}", fig, 12),
        y=1 - 0.08 / height,
        va="top",
    )
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.75 / height))  # room for the title and the legend
    return save_figure(fig, stem)
