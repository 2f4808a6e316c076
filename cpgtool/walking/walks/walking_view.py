"""The biped seen walking: which foot stands, where, and the zero moment point against the
support polygon, along any joint trajectory (the CPG output, or a library gait).

Stance rule (documented in the README): while a gait of played stride period P is active, the
phase phi of the oscillator says where in the stride the robot is: foot 1 stands for
(phi mod P) < P/2, foot 2 otherwise, and the first fraction d of each step (d = the gait's
double-support fraction) is double support. While a posture is active, the last stance foot
keeps standing and both feet are taken as down (double support). The stance foot is flat on
the ground; when the stance passes to the other foot, that foot's ankle x (seen from the old
stance foot) becomes the new stance position. Support polygon: the stance foot [x - b1, x + b2]
in single support; from the rear heel to the front toe in double support.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cpgtool.runs.simulation import SimulationResult
from cpgtool.walking.model import GEOMETRY, biped_model


@dataclass
class WalkingView:
    t: np.ndarray
    stance: np.ndarray  # 1 or 2 per sample
    stance_x: np.ndarray  # x of the stance ankle (m)
    double_support: np.ndarray  # bool
    frames: dict  # name -> (N, 2) world (x, z)
    zmp: np.ndarray  # eq. (21), world x (m)
    rear: np.ndarray
    front: np.ndarray
    zmp_full: np.ndarray  # with the links' rotational inertias, world x (m)
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    @property
    def full_margin(self) -> np.ndarray:
        """The same for the full-inertia zero moment point (m)."""
        return np.minimum(self.zmp_full - self.rear, self.front - self.zmp_full)

    def torques(self, rows: np.ndarray | None = None) -> np.ndarray:
        """Joint torques (N m, RNEA, the ground wrench on the stance foot) at ``rows``."""
        bm = biped_model()
        rows = np.arange(self.t.size) if rows is None else np.asarray(rows)
        out = np.empty((rows.size, 6))
        for s in (1, 2):
            mine = self.stance[rows] == s
            if np.any(mine):
                r = rows[mine]
                out[mine] = bm.joint_torques(self.q[r], self.qd[r], self.qdd[r], s)
        return out

    def lowest_sole_point(self) -> np.ndarray:
        """Per sample, the lowest heel or toe height of either foot (m; < 0: in the floor)."""
        return np.min([self.frames[n][:, 1] for n in ("heel1", "toe1", "heel2", "toe2")], axis=0)

    def other_foot_slide(self, rows: np.ndarray) -> float:
        """Over ``rows``, how far the non-stance foot's ankle moves along the floor while both
        feet are down (m): the largest x range within one double-support interval."""
        worst = 0.0
        ds = np.zeros(self.t.size, dtype=bool)
        ds[rows] = self.double_support[rows]
        edges = np.flatnonzero(np.diff(np.r_[0, ds.astype(int), 0]))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            for s in (1, 2):
                mine = np.arange(a, b)[self.stance[a:b] == s]
                if mine.size:
                    x = self.frames[f"ankle{3 - s}"][mine, 0]
                    worst = max(worst, float(x.max() - x.min()))
        return worst

    @property
    def margin(self) -> np.ndarray:
        """Signed distance of the zero moment point inside the support polygon (m)."""
        return np.minimum(self.zmp - self.rear, self.front - self.zmp)

    def outside_intervals(self) -> list[tuple[float, float]]:
        """Time intervals where the zero moment point leaves the support polygon."""
        out = self.margin < 0
        intervals, start = [], None
        for k, o in enumerate(out):
            if o and start is None:
                start = self.t[k]
            if not o and start is not None:
                intervals.append((float(start), float(self.t[k - 1])))
                start = None
        if start is not None:
            intervals.append((float(start), float(self.t[-1])))
        return intervals


def gait_phase(motion, period, phi):
    """(stance foot, in double support) per phase for a gait or a transition between gaits
    (its steps, from its window's metadata); None for a posture."""
    if motion.is_constant:
        return None
    window = motion.transition
    if window is not None and window.stances:
        phi = np.asarray(phi, dtype=float)
        j, into, length = _transition_step(window, phi)
        return np.asarray(window.stances)[j], into <= length
    P, into, length = _gait_step(motion, period, phi)
    stance = np.where(np.mod(phi, P) < P / 2, 1, 2)
    return stance, into <= length


def double_support_left(motion, period, phi: float) -> tuple[float, float]:
    """(phase s left in the double support at phi, the double support's length) by the rule
    of :func:`gait_phase`, for a gait or a transition; (inf, inf) for a posture."""
    window = motion.transition
    if window is not None and window.stances:
        _, into, length = _transition_step(window, phi)
        return float(length - into), float(length)
    if motion.is_constant:
        return math.inf, math.inf
    _, into, length = _gait_step(motion, period, phi)
    return float(length - into), float(length)


def _transition_step(window, phi):
    """(the step of a transition's window at phi, the phase into it, its double support)."""
    starts = np.asarray(window.step_starts)
    j = np.clip(np.searchsorted(starts, phi, side="right") - 1, 0, starts.size - 1)
    return j, phi - starts[j], window.double_support * np.asarray(window.step_times)[j]


def _gait_step(motion, period, phi):
    """(the stride period, the phase into the step at phi, the step's double support)."""
    P = motion.period(period)
    d = float(motion.metadata.get("design", {}).get("double_support", 0.0))
    return P, np.mod(np.mod(phi, P), P / 2), d * P / 2


def walking_view(result: SimulationResult) -> WalkingView:
    tr = result.trajectory
    return view_of(
        tr.t, tr.y, tr.ydot, tr.yddot, tr.phi, tr.segment, tr.segments, tr.blend_progress, tr.blends
    )


def view_of(
    t, q, qd, qdd, phi, segment_index, segments, blend_progress=None, blends=(), zmp: bool = True
) -> WalkingView:
    """The view along samples; inside a blend into a posture (``blend_progress`` and the
    run's ``blends`` records) the source gait's rule holds while the gait still plays (before
    the blend's shape window), then its last stance foot stands alone until the blend ends."""
    bm = biped_model()
    g = GEOMETRY
    N = t.size
    stance = np.empty(N, dtype=int)
    ds = np.empty(N, dtype=bool)
    sigma = np.full(N, np.nan) if blend_progress is None else np.asarray(blend_progress)
    windows = {int(b["segment"]): b.get("shape_window", [0.5, 1.0]) for b in blends}
    last = 1
    for i, seg in enumerate(segments):
        idx = np.flatnonzero(segment_index == i)
        if idx.size == 0:
            continue
        ph = gait_phase(seg.motion, seg.period, phi[idx])
        if ph is None:
            stance[idx], ds[idx] = last, True
            prev = segments[i - 1] if i > 0 else None
            playing = idx[np.isfinite(sigma[idx]) & (sigma[idx] < windows.get(i, [0, 1])[0])]
            if prev is not None and not prev.motion.is_constant and playing.size:
                stance[playing], ds[playing] = gait_phase(prev.motion, prev.period, phi[playing])
                placing = idx[np.isfinite(sigma[idx]) & (sigma[idx] >= windows[i][0])]
                stance[placing], ds[placing] = stance[playing[-1]], False
        else:
            stance[idx], ds[idx] = ph
        last = int(stance[idx[-1]])
    stance_x = np.empty(N)
    frames: dict[str, np.ndarray] = {}
    zmps = np.full(N, np.nan)
    zmps_full = np.full(N, np.nan)
    runs = np.flatnonzero(np.diff(stance)) + 1
    bounds = np.r_[0, runs, N]
    # the stance positions chain from run to run: only the first sample of each run is needed
    x0 = 0.0
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        if a > 0:
            prev = int(stance[a - 1])
            seen = bm.frames(q[a : a + 1], prev, stance_x[a - 1])
            x0 = float(seen[f"ankle{int(stance[a])}"][0, 0])
        stance_x[a:b] = x0
    # then every sample of each stance foot at once
    for s in (1, 2):
        rows = np.flatnonzero(stance == s)
        if rows.size == 0:
            continue
        fr = bm.frames(q[rows], s, stance_x[rows])
        for name, v in fr.items():
            frames.setdefault(name, np.empty((N, 2)))[rows] = v
        if zmp:
            zmps[rows], zmps_full[rows] = bm.zmps(q[rows], qd[rows], qdd[rows], s, stance_x[rows])
    rear = np.where(ds, np.minimum(frames["heel1"][:, 0], frames["heel2"][:, 0]), stance_x - g.heel)
    front = np.where(ds, np.maximum(frames["toe1"][:, 0], frames["toe2"][:, 0]), stance_x + g.toe)
    return WalkingView(t, stance, stance_x, ds, frames, zmps, rear, front, zmps_full, q, qd, qdd)
