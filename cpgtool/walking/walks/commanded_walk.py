"""Walking on command: a gait family played online by :class:`cpgtool.engine.online.OnlineCPG`
through a list of (L, T) commands, recorded sample by sample, and the walk's balance figures
(both zero moment points in the support polygon, in double support also with the other foot
fixing the frame; the standing foot's slide; the deepest sole; mid-swing clearance).

    family = GaitFamily.from_library(library)
    walk = walk_commands(family, library.limits, gains, random_commands(family, 200, seed=0))
    print(balance_figures(walk))
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from cpgtool.core.gains import Gains
from cpgtool.core.limits import JointLimits
from cpgtool.core.reference_timeline import Segment
from cpgtool.engine.online import OnlineCPG
from cpgtool.walking.gait_family import GaitFamily
from cpgtool.walking.model import biped_model
from cpgtool.walking.walks.walking_view import view_of


@dataclass
class CommandedWalk:
    """The samples of an online walk (t, y, ydot, yddot, phi, the segment of each sample), its
    segments (one per switch) and what the calls cost (seconds)."""

    t: np.ndarray
    y: np.ndarray
    ydot: np.ndarray
    yddot: np.ndarray
    phi: np.ndarray
    segment: np.ndarray
    segments: list[Segment]
    commands: list[tuple[float, float, float]]  # (time, L, T)
    step_seconds: np.ndarray  # per step without a switch
    switch_seconds: np.ndarray  # per step that entered a swing blend
    command_seconds: np.ndarray  # per command_gait call
    reached: list[tuple[float, float]] = field(default_factory=list)  # (L, T) per switch


def random_commands(
    family: GaitFamily, n: int, seed: int = 0, strides: tuple[float, float] = (1.0, 3.0)
) -> list[tuple[float, float, float]]:
    """n commands (L, T, how long it is held in s) drawn uniformly over the family's range
    (a draw outside the cells that walk is drawn again), each held for a uniform number of
    the commanded gait's strides in ``strides``."""
    rng = np.random.default_rng(seed)
    (l0, l1), (t0, t1) = family.step_length_range, family.step_time_range
    out: list[tuple[float, float, float]] = []
    while len(out) < n:
        L, T = rng.uniform(l0, l1), rng.uniform(t0, t1)
        if family.walks(L, T):
            out.append((float(L), float(T), float(rng.uniform(*strides) * 2 * T)))
    return out


def walk_commands(
    family: GaitFamily,
    limits: JointLimits,
    gains: Gains,
    commands: list[tuple[float, float, float]],
    *,
    start: tuple[float, float] = (0.5, 2.0),
    dt: float = 1e-3,
    progress=None,
) -> CommandedWalk:
    """Walk the member ``start`` from its phase 0 on its orbit, then each command in turn for
    its hold time, at the step ``dt``; every call timed."""
    motion = family.gait(*start)
    q0, qd0, qdd0 = (v[0] for v in motion.evaluate([0.0]))
    cpg = OnlineCPG(limits, gains, motion, y0=q0, ydot0=qd0)
    # the stepper runs on the oscillator state, so start exactly on the orbit
    n = int(round(sum(c[2] for c in commands) / dt))
    t = np.empty(n + 1)
    y, yd, ydd = (np.empty((n + 1, limits.n)) for _ in range(3))
    phi = np.empty(n + 1)
    seg = np.empty(n + 1, dtype=int)
    assert cpg.segment is not None
    segments: list[Segment] = [cpg.segment]
    t[0], y[0], yd[0], ydd[0], phi[0], seg[0] = 0.0, q0, qd0, qdd0, cpg.phi, 0
    step_s, switch_s, command_s, reached = [], [], [], []
    ends = np.cumsum([round(c[2] / dt) for c in commands])
    k, c = 0, 0
    while k < n:
        if c < len(commands) and (k == 0 or k >= ends[c - 1]):
            L, T, _ = commands[c]
            t0 = time.perf_counter()
            cpg.command_gait(family, L, T)
            command_s.append(time.perf_counter() - t0)
            c += 1
            if progress is not None:
                progress(c, len(commands))
        t0 = time.perf_counter()
        out = cpg.step(dt, acceleration=True)
        elapsed = time.perf_counter() - t0
        k += 1
        if cpg.segment is not segments[-1] and cpg.segment is not None:
            segments.append(cpg.segment)
            switch_s.append(elapsed)
            d = cpg.motion.metadata["design"]
            reached.append((float(d["step_length"]), float(d["step_time"])))
        else:
            step_s.append(elapsed)
        t[k] = cpg.t
        y[k], yd[k], ydd[k] = out
        phi[k], seg[k] = cpg.phi, len(segments) - 1
    return CommandedWalk(
        t,
        y,
        yd,
        ydd,
        phi,
        seg,
        segments,
        [(float(sum(cc[2] for cc in commands[:i])), cc[0], cc[1]) for i, cc in enumerate(commands)],
        np.asarray(step_s),
        np.asarray(switch_s),
        np.asarray(command_s),
        reached,
    )


def balance_figures(walk: CommandedWalk, chunk: int = 200_000) -> dict[str, float]:
    """The walk's worst balance figures at every sample (m): zero moment point margins (eq. 21
    and full inertia; in double support also computed with the other foot as the fixed one),
    the slide of a standing foot within a double support, the deepest sole point, the lowest
    mid-swing clearance."""
    view = view_of(walk.t, walk.y, walk.ydot, walk.yddot, walk.phi, walk.segment, walk.segments)
    bm = biped_model()
    ds = view.double_support
    other = np.full(walk.t.size, np.inf)
    other_full = np.full(walk.t.size, np.inf)
    for s in (1, 2):
        rows = np.flatnonzero(ds & (view.stance == s))
        for a in range(0, rows.size, chunk):
            r = rows[a : a + chunk]
            x_other = view.frames[f"ankle{3 - s}"][r, 0]
            pm, full = bm.zmps(walk.y[r], walk.ydot[r], walk.yddot[r], 3 - s, x_other)
            other[r] = np.minimum(pm - view.rear[r], view.front[r] - pm)
            other_full[r] = np.minimum(full - view.rear[r], view.front[r] - full)
    # mid-swing: the middle 4 % of each single support, the swing foot's lowest sole point
    clear = np.inf
    single = ~ds
    edges = np.flatnonzero(np.diff(np.r_[0, single.astype(int), 0]))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if b - a < 10 or a == 0 or b == walk.t.size:
            continue  # a swing cut by the start or the end of the record
        mid = slice(a + int(0.48 * (b - a)), a + int(0.52 * (b - a)) + 1)
        swing = 3 - int(view.stance[a])
        lowest = np.minimum(view.frames[f"heel{swing}"][mid, 1], view.frames[f"toe{swing}"][mid, 1])
        clear = min(clear, float(lowest.min()))
    rows = np.arange(walk.t.size)
    return {
        "zmp_min_margin_m": float(np.nanmin(view.margin)),
        "zmp_full_min_margin_m": float(np.nanmin(view.full_margin)),
        "zmp_other_frame_min_margin_m": float(np.min(other)),
        "zmp_full_other_frame_min_margin_m": float(np.min(other_full)),
        "double_support_slide_max_m": view.other_foot_slide(rows),
        "sole_depth_max_m": float(max(0.0, -view.lowest_sole_point().min())),
        "mid_swing_clearance_min_m": clear,
        "distance_m": float(view.stance_x[-1] - view.stance_x[0]),
    }
