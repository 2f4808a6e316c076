"""Commanded gaits online (issue 23): 200 random (L, T) commands of the biped's gait family,
each held for 1-3 of its strides, played by ``OnlineCPG.command_gait`` at 1 kHz in one run.

Prints the walk's balance figures at every sample (both zero moment points, in double support
also with the other foot fixing the frame; the standing foot's slide; the deepest sole; the
lowest mid-swing clearance), how many swing blends it took, and what the calls cost against
the baseline in the same run: ``step`` on one gait with no command.

    python benchmarks/commanded_gaits.py [N_COMMANDS] [SEED]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from cpgtool.core.gains import Gains
from cpgtool.engine.online import OnlineCPG
from cpgtool.library.store import MotionLibrary
from cpgtool.walking.gait_family import GaitFamily
from cpgtool.walking.walks.commanded_walk import balance_figures, random_commands, walk_commands

LIBRARY = Path(__file__).resolve().parents[1] / "libraries" / "biped_family.h5"
GAINS = Gains(B=40.0, K=30.0, D=60.0, gamma=10.0)  # experiments/biped_walk.toml's


def baseline_steps(family: GaitFamily, library: MotionLibrary, n: int = 20000) -> np.ndarray:
    """Seconds per ``step`` on one member with no command."""
    motion = family.gait(0.5, 2.0)
    q0, qd0, _ = (v[0] for v in motion.evaluate([0.0]))
    cpg = OnlineCPG(library.limits, GAINS, motion, y0=q0, ydot0=qd0)
    out = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        cpg.step(1e-3, acceleration=True)
        out[k] = time.perf_counter() - t0
    return out


def main(n: int = 200, seed: int = 0) -> None:
    library = MotionLibrary.load(LIBRARY)
    family = GaitFamily.from_library(library)
    commands = random_commands(family, n, seed=seed)
    print(
        f"{n} commands over L in {family.step_length_range} m, T in "
        f"{tuple(round(v, 3) for v in family.step_time_range)} s, "
        f"{sum(c[2] for c in commands):.0f} s of walking at 1 kHz"
    )
    t0 = time.perf_counter()
    walk = walk_commands(family, library.limits, GAINS, commands)
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    figures = balance_figures(walk)
    check = time.perf_counter() - t0
    print(
        f"walk: {wall:.1f} s wall; balance check {check:.1f} s; "
        f"{len(walk.segments) - 1} swing blends"
    )
    reached = sum(
        1
        for (start, L, T), nxt in zip(
            walk.commands, [c[0] for c in walk.commands[1:]] + [walk.t[-1]], strict=True
        )
        if any(
            abs(r[0] - L) < 1e-12 and abs(r[1] - T) < 1e-12
            for r, s in zip(walk.reached, walk.segments[1:], strict=True)
            if start <= s.start < nxt
        )
    )
    print(f"commands reached before the next one: {reached} of {n}")
    print()
    print("| figure | worst | needs |")
    print("|---|---|---|")
    needs = {
        "zmp_min_margin_m": ">= 0.015",
        "zmp_full_min_margin_m": ">= 0.015",
        "zmp_other_frame_min_margin_m": ">= 0.015",
        "zmp_full_other_frame_min_margin_m": ">= 0.015",
        "double_support_slide_max_m": "<= 0.001",
        "sole_depth_max_m": "<= 0.0005",
        "mid_swing_clearance_min_m": ">= 0.02",
        "distance_m": "",
    }
    for key, need in needs.items():
        print(f"| {key} | {figures[key]:.5f} | {need} |")
    base = baseline_steps(family, library)
    print()
    print("| call | median (us) | 99th pct (us) | worst (us) | count |")
    print("|---|---|---|---|---|")
    for name, v in (
        ("step, one gait, no command (baseline)", base),
        ("step while commanded (no switch)", walk.step_seconds),
        ("step that enters a swing blend (checked in command_gait)", walk.switch_seconds),
        ("command_gait", walk.command_seconds),
    ):
        v = np.asarray(v) * 1e6
        print(
            f"| {name} | {np.median(v):.1f} | {np.percentile(v, 99):.1f} | {v.max():.1f} | "
            f"{v.size} |"
        )


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
