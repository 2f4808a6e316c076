"""The robustness figure: per perturbation case, the fraction of samples with the centre of
pressure inside (walkers) or the largest flange error (arms), held cases in green, failed in
orange, falls in red with their time; and the push ladder's largest push survived per gait
and direction."""

from __future__ import annotations

import numpy as np

from cpgtool.figures.style import new_figure, save_figure


def robustness_figure(cases, pushes, out, min_cop_inside: float = 0.99):
    panels = 2 if pushes is not None and len(pushes) else 1
    fig, axes = new_figure(1, panels, figsize=(15 if panels == 2 else 9, 0.3 * len(cases) + 1.6))
    axes = np.atleast_1d(axes)
    ax = axes[0]
    walker = "cop_inside_fraction" in cases
    value = (
        100 * cases["cop_inside_fraction"].to_numpy(float)
        if walker
        else cases["max_flange_error_mm"].to_numpy(float)
    )
    colour = np.where(cases["holds"], "tab:green", np.where(cases["fell"], "tab:red", "tab:orange"))
    y = np.arange(len(cases))[::-1]
    ax.barh(y, value, color=colour)
    ax.set_yticks(y, list(cases["case"]), fontsize=6)
    for yi, (_, r) in zip(y, cases.iterrows(), strict=True):
        if r["fell"]:
            ax.text(0.5, yi, f"falls at {r['failure_time_s']:.1f} s", va="center", fontsize=6)
    if walker:
        ax.axvline(100 * min_cop_inside, color="k", lw=0.8, ls="--")
        ax.set_xlim(90 if np.nanmin(value) > 90 else 0, 100)
        ax.set_xlabel("centre of pressure inside the feet (% of samples)")
    else:
        ax.set_xlabel("largest flange error (mm)")
    ax.set_title("Perturbations: holds (green), falls short (orange), falls (red)")
    if panels == 2:
        ax2 = axes[1]
        labels = [
            f"{g} at {t:g} s, {d}"
            for g, t, d in zip(
                pushes["gait"], pushes["push_time_s"], pushes["direction"], strict=True
            )
        ]
        yy = np.arange(len(pushes))[::-1]
        ax2.barh(yy, pushes["largest_survived_N_s"], color="tab:blue")
        ax2.set_yticks(yy, labels, fontsize=7)
        ax2.set_xlabel("largest push survived (N s, 0.1 s on the torso at mid single support)")
        ax2.set_title("Push ladder")
    fig.tight_layout()
    if panels == 2:  # room for both panels' case names
        fig.subplots_adjust(left=0.27, right=0.98, wspace=0.55)
    return save_figure(fig, out / "fig_robustness")
