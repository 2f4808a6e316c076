"""What the CPG tracks at time t: one object for every consumer of a switch.

A :class:`ReferenceTimeline` is a sequence of :class:`Segment` (start time, motion, period).
From a segment's start on, its motion is the target, played with its period; the oscillator
state is continuous across a switch (the paper's instantaneous switch: only the target
changes). A sample at exactly a switch time belongs to the new segment.

The offline integrators (CVODES and RK4), the batched sweep integrator and ``simulate`` ask
this object which segment is active and where the switches fall; the online stepper, whose
switches its caller decides in real time, holds its current :class:`Segment`.
"""

from __future__ import annotations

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

    @property
    def played_period(self) -> float | None:
        return self.motion.period(self.period)


@dataclass(frozen=True)
class Piece:
    """The samples of one segment: its index, the rows of the output grid it owns, and the
    times an integrator must stop at (those rows, then the next switch if it falls inside
    the grid)."""

    index: int
    rows: np.ndarray
    stop_times: np.ndarray


class ReferenceTimeline:
    """Segments with strictly increasing starts; see the module docstring."""

    def __init__(self, segments: Sequence[Segment]):
        segs = tuple(segments)
        if not segs:
            raise CpgtoolError("at least one segment is needed", field="segment")
        for i, (a, b) in enumerate(zip(segs, segs[1:], strict=False)):
            if not b.start > a.start:
                raise CpgtoolError(f"segment starts must increase ({a.start} then {b.start})",
                                   field=f"segment[{i + 1}].start")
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

    @property
    def switch_times(self) -> np.ndarray:
        return self.starts[1:]

    def index_at(self, t) -> np.ndarray:
        """The active segment at each time of ``t`` (a switch time belongs to the new one);
        -1 before the first start."""
        return np.searchsorted(self.starts, np.asarray(t, dtype=float), side="right") - 1

    def require_covers(self, t0: float) -> None:
        if self.starts[0] > t0:
            raise CpgtoolError(f"the first segment starts at {self.starts[0]} s, after the "
                               f"first output time {t0} s", field="segment[0].start")

    def pieces(self, t_grid: np.ndarray) -> Iterator[Piece]:
        """The output grid cut at the switches, in order, for integration segment by
        segment (segments without a sample and before the grid's end still stop at their
        switch)."""
        t_grid = np.asarray(t_grid, dtype=float)
        owner = self.index_at(t_grid)
        for i in range(len(self.segments)):
            rows = np.flatnonzero(owner == i)
            times = t_grid[rows]
            end = self.starts[i + 1] if i + 1 < len(self.segments) else None
            stops = np.append(times, end) if end is not None and end <= t_grid[-1] else times
            if stops.size:
                yield Piece(i, rows, stops)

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
        """The same switches with every periodic motion played ``factor`` times slower."""
        return ReferenceTimeline([Segment(s.start, s.motion, None if s.motion.is_constant else
                                          s.motion.period(s.period) * factor)
                                  for s in self.segments])
