"""Integration of the oscillator through a list of motion segments.

What is tracked when is a :class:`cpgtool.core.reference_timeline.ReferenceTimeline` (a list
of segments: start time, motion, period). The state (s1, s2, phi) is continuous across a
switch; only the desired motion changes. Two methods:

- ``"cvodes"`` (default): CVODES (BDF, Newton with the generated Jacobian) on the compiled
  right-hand side, with dense output on the requested grid;
- ``"rk4"``: the fixed-step classical Runge-Kutta stepper an online controller runs
  (:class:`cpgtool.engine.online.OnlineCPG` takes the same steps).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cpgtool.core.conditions import require_playable
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import checked_state
from cpgtool.core.limits import JointLimits
from cpgtool.core.oscillator import harmonics_bucket, uses_relaxed_psi, variant_for
from cpgtool.core.reference_timeline import ReferenceTimeline, Segment
from cpgtool.engine.compiled_oscillator import (
    STEP_TOLERANCE,
    CompiledOscillator,
    compiled_oscillator,
)
from cpgtool.engine.guarded_stepper import GuardedStepper


@dataclass
class Trajectory:
    """Samples of a run. Arrays have one row per time in ``t``; see ``OUTPUT_NAMES``."""

    t: np.ndarray
    x: np.ndarray
    segment: np.ndarray
    segments: tuple[Segment, ...]
    limits: JointLimits
    gains: Gains
    variant: str
    outputs: dict[str, np.ndarray] = field(default_factory=dict)
    stats: dict[str, float] = field(default_factory=dict)

    def __getattr__(self, name):
        outputs = self.__dict__.get("outputs", {})
        if name in outputs:
            return outputs[name]
        raise AttributeError(name)

    @property
    def n(self) -> int:
        return self.limits.n

    @property
    def s1(self) -> np.ndarray:
        return self.x[:, :self.n]

    @property
    def s2(self) -> np.ndarray:
        return self.x[:, self.n:2 * self.n]

    @property
    def phi(self) -> np.ndarray:
        return self.x[:, 2 * self.n]

    @property
    def motion_names(self) -> list[str]:
        return [self.segments[i].motion.name for i in self.segment]


def _add_counts(stats: dict, counts: dict) -> None:
    for key, value in counts.items():
        stats[key] = stats.get(key, 0) + value


class Integrator:
    """Integrates one shape of oscillator through segments. Build once, run many times."""

    def __init__(self, limits: JointLimits, gains: Gains, harmonics: int, *, bounded=True):
        self.limits = limits
        self.gains = gains.for_joints(limits.n)
        self.gains.check(bounded=bounded)
        self.variant = variant_for(self.gains, bounded=bounded)
        self.harmonics = harmonics_bucket(harmonics)
        self.engine: CompiledOscillator = compiled_oscillator(limits.n, self.harmonics,
                                                              self.variant)
        self.model = self.engine.model

    def parameters(self, segment: Segment, index: int = 0) -> np.ndarray:
        if self.model.bounded:
            require_playable(segment.motion, self.limits, segment.period,
                             relaxed=uses_relaxed_psi(self.variant), field=f"segment[{index}]")
        return self.model.layout.pack(segment.motion, segment.period, self.limits, self.gains)

    def run(self, segments: ReferenceTimeline | Sequence[Segment], x0, t_grid, *,
            method: str = "cvodes", rtol: float = 1e-10, atol: float = 1e-10,
            dt: float = 1e-3) -> Trajectory:
        t_grid = np.asarray(t_grid, dtype=float)
        if t_grid.ndim != 1 or t_grid.size < 1 or np.any(np.diff(t_grid) <= 0):
            raise CpgtoolError("the output grid must be strictly increasing", field="t")
        timeline = ReferenceTimeline.of(segments)
        timeline.require_covers(float(t_grid[0]))
        segs = timeline.segments
        x0 = np.asarray(x0, dtype=float).ravel()
        if x0.size != self.model.state_size or not np.all(np.isfinite(x0)):
            raise CpgtoolError(f"initial state must be {self.model.state_size} finite numbers",
                               field="initial")
        if self.model.bounded:
            x0 = checked_state(x0, self.model.n)
        params = [self.parameters(s, i) for i, s in enumerate(segs)]
        seg_of = timeline.index_at(t_grid)
        X = np.empty((t_grid.size, x0.size))
        stats = {"steps": 0, "rhs_evaluations": 0}
        x = x0
        t = float(t_grid[0])
        for piece in timeline.pieces(t_grid):
            i, idx, stop_times = piece.index, piece.rows, piece.stop_times
            try:
                if method == "cvodes":
                    xs = self._cvodes(x, t, stop_times, params[i], rtol, atol, stats, i)
                elif method == "rk4":
                    xs = self._rk4(x, t, stop_times, params[i], dt, stats)
                else:
                    raise CpgtoolError(f"unknown method {method!r} (cvodes or rk4)",
                                       field="method")
            except CpgtoolError as err:
                if err.field == "method":
                    raise
                raise CpgtoolError(f"integration from t = {t:.9g} s: {err.message}",
                                   field=f"segment[{i}]") from None
            if not np.all(np.isfinite(xs)):
                raise CpgtoolError(f"integration produced non-finite values from t = {t:.9g} s",
                                   field=f"segment[{i}]")
            X[idx] = xs[:idx.size]
            x, t = xs[-1], float(stop_times[-1])
        traj = Trajectory(t_grid, X, seg_of, segs, self.limits, self.gains, self.variant,
                          stats=stats)
        traj.outputs = self._outputs(X, seg_of, params)
        return traj

    def _outputs(self, X, seg_of, params) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        slices = self.model.output_slices()
        res = np.empty((X.shape[0], max(s.stop for s in slices.values())))
        for i, p in enumerate(params):
            idx = np.flatnonzero(seg_of == i)
            if idx.size:
                res[idx] = self.engine.outputs(X[idx], p)
        for name, sl in slices.items():
            block = res[:, sl]
            out[name] = block[:, 0] if name in ("V", "W", "phidot", "dV_dt") else block
        return out

    def _cvodes(self, x, t0, times, p, rtol, atol, stats, index) -> np.ndarray:
        """CVODES (BDF up to order 5); where it fails, again limited to BDF2 (A-stable: fast
        oscillating modes can make orders 3-5 unstable); where that fails too, the guarded
        stepper (RK4, else L-stable ROS2 substeps at local error STEP_TOLERANCE), with a
        warning."""
        xs = np.empty((times.size, x.size))
        first = 0
        if times[0] <= t0:
            xs[0] = x
            first = 1
        if first == times.size:
            return xs
        X, counts = self.engine.cvodes(x, p, t0, times[first:], rtol=rtol, atol=atol,
                                       max_steps=1_000_000)
        _add_counts(stats, counts)
        if X is not None:
            xs[first:] = X
            return xs
        warnings.warn(f"segment[{index}]: CVODES failed from t = {t0:.9g} s, also at BDF order "
                      f"2; integrated with the guarded ROS2 stepper (local error "
                      f"{STEP_TOLERANCE:g}) instead", RuntimeWarning, stacklevel=4)
        stats["guarded_segments"] = stats.get("guarded_segments", 0) + 1
        stepper = GuardedStepper(self.engine)
        stepper.set_state(x)
        stepper.set_parameters(p)
        t = t0
        for k in range(first, times.size):
            stepper.advance(times[k] - t)
            xs[k] = stepper.x
            t = times[k]
        _add_counts(stats, stepper.stats)
        return xs

    def _rk4(self, x, t0, times, p, dt, stats) -> np.ndarray:
        stepper = GuardedStepper(self.engine)
        stepper.set_state(x)
        stepper.set_parameters(p)
        advance = stepper.advance
        xs = np.empty((times.size, x.size))
        t = t0
        for k, tk in enumerate(times):
            span = tk - t
            if span > 0:
                m = max(1, math.ceil(span / dt - 1e-9))
                h = span / m
                for _ in range(m):
                    advance(h)
                stats["steps"] += m
                stats["rhs_evaluations"] += 4 * m
            xs[k] = stepper.x
            t = tk
        _add_counts(stats, stepper.stats)
        return xs


def integrate(segments: Sequence[Segment], limits: JointLimits, gains: Gains, x0, t_grid, *,
              method: str = "cvodes", rtol: float = 1e-10, atol: float = 1e-10,
              dt: float = 1e-3, bounded: bool = True) -> Trajectory:
    """Run the oscillator through ``segments`` from state ``x0`` and sample it on ``t_grid``."""
    harmonics = max(s.motion.n_harmonics for s in segments) if segments else 0
    integ = Integrator(limits, gains, harmonics, bounded=bounded)
    return integ.run(segments, x0, t_grid, method=method, rtol=rtol, atol=atol, dt=dt)
