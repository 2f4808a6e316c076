"""What the CPG tracks at time t: one object for every consumer of a switch.

A :class:`ReferenceTimeline` is a sequence of :class:`Segment` (start time, motion, period,
blend time). From a segment's start on, its motion is the target, played with its period; the
oscillator state is continuous across a switch. With blend time 0 this is the paper's
instantaneous switch: only the target changes, and the acceleration steps. With blend time
tau > 0 the target moves from the previous segment's motion (for the first segment: the
initial posture) to this one over [start, start + tau] with a quintic weight, the tempo moving
with it (``docs/oscillator.md``, "Blended switches"), so y, ydot and yddot stay continuous. A
sample at exactly a switch time belongs to the new segment; a sample at exactly the end of a
blend to the segment's steady part.

The offline integrators (CVODES and RK4), the batched sweep integrator and ``simulate`` ask
this object which segment is active and where the switches fall; the online stepper, whose
switches its caller decides in real time, holds its current :class:`Segment`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.motion import Motion


@dataclass(frozen=True)
class Segment:
    """From ``start`` (s) on, track ``motion`` played with ``period`` (nominal when None)."""

    start: float
    motion: Motion
    period: float | None = None
    #: s over which the target moves in from the previous segment's motion (0: at once)
    blend: float = 0.0
    #: enter a periodic motion at the phase of least Lyapunov value; into a posture, stop
    #: the previous motion where it passes closest to the posture
    align: bool = False
    #: the kind of switch into this segment (a :class:`cpgtool.engine.switches.Switch`);
    #: None: chosen from ``blend`` and ``align`` (:func:`cpgtool.engine.switches.switch_of`)
    switch: object | None = None
    #: in a blend, the tempo moves with the shape (:class:`cpgtool.core.oscillator.Blend`)
    tempo_with_shape: bool = False

    @property
    def played_period(self) -> float | None:
        return self.motion.period(self.period)

    @property
    def blend_end(self) -> float:
        return self.start + self.blend


@dataclass(frozen=True)
class Piece:
    """The samples of one segment's blend or of its steady part: the segment's index, the
    rows of the output grid it owns, the times an integrator must stop at (those rows, then
    the piece's end if it falls inside the grid), and whether it is the blend."""

    index: int
    rows: np.ndarray
    stop_times: np.ndarray
    blend: bool = False


class ReferenceTimeline:
    """Segments with strictly increasing starts; see the module docstring."""

    def __init__(self, segments: Sequence[Segment]):
        segs = tuple(segments)
        if not segs:
            raise CpgtoolError("at least one segment is needed", field="segment")
        for i, (a, b) in enumerate(zip(segs, segs[1:], strict=False)):
            if not b.start > a.start:
                raise CpgtoolError(
                    f"segment starts must increase ({a.start} then {b.start})",
                    field=f"segment[{i + 1}].start",
                )
        for i, seg in enumerate(segs):
            if not (np.isfinite(seg.blend) and seg.blend >= 0):
                raise CpgtoolError(
                    f"blend time must be >= 0 s, got {seg.blend}", field=f"segment[{i}].blend"
                )
            if i + 1 < len(segs) and seg.blend_end > segs[i + 1].start:
                raise CpgtoolError(
                    f"the blend ends at {seg.blend_end:g} s, after the next "
                    f"switch ({segs[i + 1].start:g} s)",
                    field=f"segment[{i}].blend",
                )
        self.segments = segs
        self.starts = np.array([s.start for s in segs], dtype=float)

    @classmethod
    def of(cls, segments: ReferenceTimeline | Sequence[Segment]) -> ReferenceTimeline:
        return segments if isinstance(segments, ReferenceTimeline) else cls(segments)

    def __len__(self) -> int:
        return len(self.segments)

    def __getitem__(self, i: int) -> Segment:
        return self.segments[i]

    def __iter__(self) -> Iterator[Segment]:
        return iter(self.segments)

    def index_at(self, t) -> np.ndarray:
        """The active segment at each time of ``t`` (a switch time belongs to the new one);
        -1 before the first start."""
        return np.searchsorted(self.starts, np.asarray(t, dtype=float), side="right") - 1

    def require_covers(self, t0: float) -> None:
        if self.starts[0] > t0:
            raise CpgtoolError(
                f"the first segment starts at {self.starts[0]} s, after the "
                f"first output time {t0} s",
                field="segment[0].start",
            )

    def pieces(self, t_grid: np.ndarray) -> Iterator[Piece]:
        """The output grid cut at the switches, in order, for integration segment by
        segment (segments without a sample and before the grid's end still stop at their
        switch)."""
        t_grid = np.asarray(t_grid, dtype=float)
        owner = self.index_at(t_grid)
        last = t_grid[-1]
        for i, seg in enumerate(self.segments):
            mine = owner == i
            end = self.starts[i + 1] if i + 1 < len(self.segments) else None
            if seg.blend > 0:
                in_blend = mine & (t_grid < seg.blend_end)
                rows = np.flatnonzero(in_blend)
                times = t_grid[rows]
                stops = np.append(times, seg.blend_end) if seg.blend_end <= last else times
                if stops.size:
                    yield Piece(i, rows, stops, blend=True)
                mine = mine & ~in_blend
                if seg.blend_end > last:
                    continue
            rows = np.flatnonzero(mine)
            times = t_grid[rows]
            stops = np.append(times, end) if end is not None and end <= last else times
            if stops.size:
                yield Piece(i, rows, stops)

    @property
    def blended(self) -> bool:
        """Whether any switch is blended."""
        return any(s.blend > 0 for s in self.segments)

    def in_blend(self, t) -> np.ndarray:
        """Whether each time of ``t`` lies in a blend window [start, start + blend)."""
        t = np.asarray(t, dtype=float)
        owner = self.index_at(t)
        blend = np.array([s.blend for s in self.segments])
        starts = self.starts
        ok = owner >= 0
        out = np.zeros(t.shape, dtype=bool)
        out[ok] = t[ok] < starts[owner[ok]] + blend[owner[ok]]
        return out

    def desired(self, phi: np.ndarray, owner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """f(phi) and f'(phi) of the segment each sample belongs to (``owner`` from
        :meth:`index_at`), rows like ``phi``."""
        phi = np.asarray(phi, dtype=float)
        n = self.segments[0].motion.n_joints
        f, df = np.empty((phi.size, n)), np.empty((phi.size, n))
        for i, seg in enumerate(self.segments):
            rows = np.flatnonzero(owner == i)
            if rows.size:
                f[rows], df[rows], _ = seg.motion.evaluate(phi[rows], seg.period)
        return f, df

    def with_periods_scaled(self, factor: float) -> ReferenceTimeline:
        """The same switches with every periodic motion played ``factor`` times slower. A
        timeline that changes motion through transitions is refused for any factor but 1: a
        transition is designed for its motions' nominal periods and placed at their planned
        entry points."""
        if factor != 1.0 and any(s.motion.transition is not None for s in self.segments):
            raise CpgtoolError(
                f"the schedule changes motion through transitions, designed for the motions' "
                f"nominal periods: it plays only at period scale 1, not {factor:g}",
                field="period_scale",
            )
        return ReferenceTimeline(
            [
                dataclasses.replace(
                    s, period=None if s.motion.is_constant else float(s.played_period or 0) * factor
                )
                for s in self.segments
            ]
        )
