"""Fig. 16: |e1| and the joint-torque norm against time, AS against AOS."""

from __future__ import annotations

import numpy as np

from cpgtool.figures.layout_check import CAPPED
from cpgtool.figures.style import new_figure, save_figure
from cpgtool.runs.comparison import Comparison, e1_norm


def as_aos_figure(comp: Comparison, stem):
    fig, axes = new_figure(1, 2, figsize=(10, 3.8))
    colors = {"AOS": "tab:green", "AS": "tab:blue"}
    table = comp.table().set_index("mode")
    for name, r in comp.runs.items():
        row = table.loc[name]
        label = (
            f"{name}: gamma = {row.gamma:g}, B = {row.B:.3g}, converged "
            f"{row.convergence_time_s:.2f} s"
        )
        axes[0].semilogy(r.t, np.maximum(e1_norm(r), 1e-12), color=colors[name], label=label)
        axes[1].plot(
            r.t,
            comp.torque[name],
            color=colors[name],
            lw=0.8,
            label=f"{name}: RMS {row.rms_torque_norm_Nm:.1f} N m",
        )
    axes[0].axhline(
        comp.settings.convergence_tolerance, color="0.5", ls=":", label="convergence tolerance"
    )
    axes[0].set_xlabel("t (s)")
    axes[0].set_ylabel("|e1| = |s1 - g_p|")
    axes[1].set_xlabel("t (s)")
    axes[1].set_ylabel("|tau| (N m)")
    cap = float(np.percentile(np.concatenate(list(comp.torque.values())), 99.5) * 1.2)
    axes[1].set_ylim(0, cap)
    peaks = {name: float(np.max(tau)) for name, tau in comp.torque.items()}
    if max(peaks.values()) > cap:  # the start's peaks would flatten the rest: say so
        note = f"axis capped at {cap:.0f} N m; peaks " + ", ".join(
            f"{name} {value:.0f}" for name, value in peaks.items()
        )
        axes[1].text(
            0.99, 0.97, note, transform=axes[1].transAxes, ha="right", va="top", fontsize=7
        )
        setattr(axes[1], CAPPED, note)
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2, frameon=False)
    fig.suptitle("Fig. 16: AS against AOS from standing to walk_L50_T2, alike RMS effort")
    fig.tight_layout()
    return save_figure(fig, stem)
