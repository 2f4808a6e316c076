"""Summary figures of a sweep: convergence time against gamma (AS at gamma = 0, AOS above),
and the count of violations (bounds, speed, non-finite output: expected none)."""

from __future__ import annotations

import numpy as np

from cpgtool.figures.style import new_figure, save_figure


def sweep_figures(table, out):
    conv_cols = sorted(
        (c for c in table.columns if c.startswith("converge_time_s_")),
        key=lambda c: int(c.rsplit("_", 1)[1]),
    )
    fig, axes = new_figure(1, 2, figsize=(10, 3.8))
    ax = axes[0]
    gam = table["gamma"].to_numpy()
    for i, col in enumerate(conv_cols[:3]):
        v = table[col].to_numpy(dtype=float)
        jitter = (i - 1) * 0.08 * max(np.ptp(gam), 1.0) / max(len(np.unique(gam)), 1)
        ax.plot(gam + jitter, v, "o", ms=3, alpha=0.7, label=f"segment {i}")
    ax.set_xlabel("gamma (0 = AS, > 0 = AOS)")
    ax.set_ylabel("time to converge (s)")
    ax.set_title("Convergence time against gamma")
    ax.legend(fontsize=7)
    counts = {
        "bound reached": int((table["closest_bound_distance_rad"] <= 0).sum()),
        "speed over limit": int((table["speed_margin_rad_s"] <= 0).sum()),
        "non-finite": int((~table["finite"].astype(bool)).sum()),
        "not converged": int(table[conv_cols].isna().any(axis=1).sum()) if conv_cols else 0,
    }
    bars = axes[1].bar(list(counts), list(counts.values()), color=["tab:red"] * 3 + ["tab:gray"])
    # the count on every bar, so that an all-zero panel reads "0", not an empty axis
    axes[1].bar_label(bars, labels=[f"{v} of {len(table)}" for v in counts.values()], fontsize=7)
    axes[1].set_ylim(0, max(len(table), 1) * 1.12)
    axes[1].set_ylabel("runs")
    axes[1].set_title("Violations (red, expected: none)\nand runs not converged")
    axes[1].tick_params(axis="x", labelsize=7)
    fig.tight_layout()
    return save_figure(fig, out / "sweep_summary")
