"""Integration of the oscillator through a list of motion segments.

What is tracked when is a :class:`cpgtool.core.reference_timeline.ReferenceTimeline` (a list
of segments: start time, motion, period, blend time). The state (s1, s2) is continuous across
a switch. An instantaneous switch changes only the desired motion; a blended one integrates
the blend window with the blended model (state (s1, s2, phi, sigma), ``docs/oscillator.md``),
entering it with the phase mapped so the target does not move and leaving it on the new
motion's phase. Two methods:

- ``"cvodes"`` (default): CVODES (BDF, Newton with the generated Jacobian) on the compiled
  right-hand side, with dense output on the requested grid;
- ``"rk4"``: the fixed-step classical Runge-Kutta stepper an online controller runs
  (:class:`cpgtool.engine.online.OnlineCPG` takes the same steps).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cpgtool.core.blend_check import (
    BlendCheck,
    closest_angle,
    require_blend_playable,
    stopping_blend,
)
from cpgtool.core.conditions import require_playable
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import checked_state
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion
from cpgtool.core.oscillator import Blend, harmonics_bucket, uses_relaxed_psi, variant_for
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
    #: per sample, the blend progress sigma in [0, 1) inside a blend window, NaN outside
    blend_progress: np.ndarray | None = None
    #: per blended switch: segment index, entry shift (rad) and the blend's check margins
    blends: list[dict] = field(default_factory=list)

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


#: Phases tried by :func:`lowest_lyapunov_phase`, over one period.
ALIGNMENT_PHASES = 512


def lowest_lyapunov_phase(engine: CompiledOscillator, p: np.ndarray, x: np.ndarray,
                          period: float) -> float:
    """Phase alignment: the phase (s, in [0, period)) at which the motion of the parameters
    ``p`` should be entered from the state x = (s1, s2, .) so the oscillator is closest to
    its orbit, measured by its own Lyapunov function V3 (e1, e2 against g_p and psi there):
    V3 only decreases along the flow, so the smallest start bounds the whole transient. The
    best of 512 phases, refined by a parabola through it and its neighbours."""
    phis = np.arange(ALIGNMENT_PHASES) * period / ALIGNMENT_PHASES
    X = np.tile(x, (phis.size, 1))
    X[:, -1] = phis
    V = engine.outputs(X, p)[:, engine.model.output_slices()["V"]][:, 0]
    k = int(np.argmin(V))
    lo, mid, hi = V[(k - 1) % phis.size], V[k], V[(k + 1) % phis.size]
    curv = lo - 2 * mid + hi
    shift = 0.5 * (lo - hi) / curv if curv > 0 else 0.0
    return float((phis[k] + np.clip(shift, -1, 1) * period / ALIGNMENT_PHASES) % period)


def build_blend(engine: CompiledOscillator, limits: JointLimits, gains: Gains, source: Motion,
                source_period: float | None, target: Motion, target_period: float | None,
                duration: float, align: bool, x: np.ndarray, field: str) -> Blend:
    """The blend from ``source`` (tracked in state x) into ``target`` over ``duration`` s, not
    yet checked; the one place the offline integrators and the online stepper build one.
    Without ``align`` the target enters at the cycle fraction the source is at. With it: into
    a posture, the source stops where it passes closest to it (:func:`stopping_blend`); from
    a posture, the target enters where it passes closest to the posture (so from standing a
    gait starts at mid-swing and no foot slides); between motions, at the phase of least
    Lyapunov value (:func:`lowest_lyapunov_phase`)."""
    phase_angle = source.angular_frequency(source_period) * x[2 * engine.model.n]
    if align and target.is_constant and not source.is_constant:
        return stopping_blend(source, source_period, target, duration, phase_angle, limits,
                              field=field)
    shift = 0.0
    if align and not target.is_constant:
        if source.is_constant:
            angle = closest_angle(target, source.a0, limits)
        else:
            p = engine.model.layout.pack(target, target_period, limits, gains)
            angle = target.angular_frequency(target_period) * lowest_lyapunov_phase(
                engine, p, x, target.period(target_period))
        shift = float(np.mod(angle - phase_angle, 2 * np.pi))
    return Blend(source, source_period, target, target_period, duration, shift)


def _add_counts(stats: dict, counts: dict) -> None:
    for key, value in counts.items():
        stats[key] = stats.get(key, 0) + value


class TimeBudget:
    """A wall-clock budget (s) for one run, checked between segments and output samples;
    running out is a located error naming ``field`` (where the budget was set)."""

    def __init__(self, seconds: float, field: str = "time_budget"):
        self.seconds, self.field = float(seconds), field
        self.deadline = time.monotonic() + self.seconds

    def check(self, t: float) -> None:
        if time.monotonic() > self.deadline:
            raise CpgtoolError(f"the run used its budget of {self.seconds:g} s of wall clock "
                               f"at t = {t:.6g} s (raise {self.field})", field=self.field)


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
        self._blend_engine: CompiledOscillator | None = None

    @property
    def blend_engine(self) -> CompiledOscillator:
        """The blended model of the same shape and variant (built on first use)."""
        if self._blend_engine is None:
            self._blend_engine = compiled_oscillator(self.limits.n, self.harmonics,
                                                     self.variant, True)
        return self._blend_engine

    def aligned_state(self, timeline: ReferenceTimeline, i: int, x: np.ndarray) -> np.ndarray:
        """At an instantaneous switch with ``align``: the state with its phase set to
        :func:`lowest_lyapunov_phase` for segment i's motion (s1, s2 kept)."""
        seg = timeline[i]
        p = self.model.layout.pack(seg.motion, seg.period, self.limits, self.gains)
        return np.r_[x[:-1], lowest_lyapunov_phase(self.engine, p, x, seg.played_period)]

    def blend_into(self, timeline: ReferenceTimeline, i: int, x: np.ndarray
                   ) -> tuple[Blend, BlendCheck]:
        """The blend into segment i from state x (at its start), checked (see
        :func:`build_blend`): from the previous segment's motion, or for the first segment from
        the posture the state is at. Returns the blend and its check."""
        seg = timeline[i]
        if i > 0:
            source, source_period = timeline[i - 1].motion, timeline[i - 1].period
        else:
            y0 = self.engine.outputs(x[None, :], self.model.layout.pack(
                seg.motion, seg.period, self.limits, self.gains))[0, :self.model.n]
            source, source_period = Motion.constant("initial posture", y0), None
        field = f"segment[{i}].blend"
        blend = build_blend(self.engine, self.limits, self.gains, source, source_period,
                            seg.motion, seg.period, seg.blend, seg.align, x, field)
        report = require_blend_playable(blend, self.limits, uses_relaxed_psi(self.variant) or
                                        not self.model.bounded, field=field)
        return blend, report

    def parameters(self, segment: Segment, index: int = 0) -> np.ndarray:
        if self.model.bounded:
            require_playable(segment.motion, self.limits, segment.period,
                             relaxed=uses_relaxed_psi(self.variant), field=f"segment[{index}]")
        return self.model.layout.pack(segment.motion, segment.period, self.limits, self.gains)

    def run(self, segments: ReferenceTimeline | Sequence[Segment], x0, t_grid, *,
            method: str = "cvodes", rtol: float = 1e-10, atol: float = 1e-10,
            dt: float = 1e-3, budget: TimeBudget | None = None) -> Trajectory:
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
        if method not in ("cvodes", "rk4"):
            raise CpgtoolError(f"unknown method {method!r} (cvodes or rk4)", field="method")
        params = [self.parameters(s, i) for i, s in enumerate(segs)]
        seg_of = timeline.index_at(t_grid)
        X = np.empty((t_grid.size, x0.size))
        sigma = np.full(t_grid.size, np.nan)
        slices = self.model.output_slices()
        res = np.empty((t_grid.size, max(s.stop for s in slices.values())))
        stats = {"steps": 0, "rhs_evaluations": 0}
        blends = []
        x = x0
        t = float(t_grid[0])
        for piece in timeline.pieces(t_grid):
            i, idx, stop_times = piece.index, piece.rows, piece.stop_times
            engine, p, state = self.engine, params[i], x
            seg = segs[i]
            if (not piece.blend and seg.blend == 0 and seg.align and i > 0
                    and t == seg.start and not seg.motion.is_constant):
                state = self.aligned_state(timeline, i, x)
            if piece.blend:
                if t > seg.start:
                    raise CpgtoolError(f"the output grid starts at {t:.9g} s, inside the "
                                       f"blend from {seg.start:g} s: start it at or before "
                                       "the blend", field=f"segment[{i}].blend")
                blend, report = self.blend_into(timeline, i, x)
                engine = self.blend_engine
                p = engine.model.layout.pack_blend(blend, self.limits, self.gains)
                state = np.r_[x[:-1], blend.entry_phase(x[-1]), 0.0]
                blends.append({"segment": i, "shift_rad": blend.shift,
                               "shape_window": list(blend.shape_window), **report.__dict__})
            if budget is not None:
                budget.check(t)
            try:
                if method == "cvodes":
                    xs = self._cvodes(engine, state, t, stop_times, p, rtol, atol, stats, i,
                                      budget)
                else:
                    xs = self._rk4(engine, state, t, stop_times, p, dt, stats, budget)
            except CpgtoolError as err:
                if err.field == getattr(budget, "field", None):
                    raise
                raise CpgtoolError(f"integration from t = {t:.9g} s: {err.message}",
                                   field=f"segment[{i}]") from None
            if not np.all(np.isfinite(xs)):
                raise CpgtoolError(f"integration produced non-finite values from t = {t:.9g} s",
                                   field=f"segment[{i}]")
            if idx.size:
                res[idx] = engine.outputs(xs[:idx.size], p)
            if piece.blend:
                sigma[idx] = xs[:idx.size, -1]
                xs = xs[:, :-1]          # leave the blend on the new motion's phase
            X[idx] = xs[:idx.size]
            x, t = xs[-1], float(stop_times[-1])
        traj = Trajectory(t_grid, X, seg_of, segs, self.limits, self.gains, self.variant,
                          stats=stats, blend_progress=sigma, blends=blends)
        traj.outputs = {name: res[:, sl][:, 0] if name in ("V", "W", "phidot", "dV_dt")
                        else res[:, sl] for name, sl in slices.items()}
        return traj

    def _cvodes(self, engine, x, t0, times, p, rtol, atol, stats, index, budget=None
                ) -> np.ndarray:
        """CVODES (BDF up to order 5); where it fails, again limited to BDF2 (A-stable: fast
        oscillating modes can make orders 3-5 unstable); where that fails too, the guarded
        stepper (RK4, else L-stable RODAS3 substeps at local error STEP_TOLERANCE), with a
        warning."""
        xs = np.empty((times.size, x.size))
        first = 0
        if times[0] <= t0:
            xs[0] = x
            first = 1
        if first == times.size:
            return xs
        X, counts = engine.cvodes(x, p, t0, times[first:], rtol=rtol, atol=atol,
                                  max_steps=1_000_000)
        _add_counts(stats, counts)
        if X is not None:
            xs[first:] = X
            return xs
        warnings.warn(f"segment[{index}]: CVODES failed from t = {t0:.9g} s, also at BDF order "
                      f"2; integrated with the guarded RODAS3 stepper (local error "
                      f"{STEP_TOLERANCE:g}) instead", RuntimeWarning, stacklevel=4)
        stats["guarded_segments"] = stats.get("guarded_segments", 0) + 1
        stepper = GuardedStepper(engine)
        stepper.set_state(x)
        stepper.set_parameters(p)
        t = t0
        for k in range(first, times.size):
            if budget is not None:
                budget.check(t)
            stepper.advance(times[k] - t)
            xs[k] = stepper.x
            t = times[k]
        _add_counts(stats, stepper.stats)
        return xs

    def _rk4(self, engine, x, t0, times, p, dt, stats, budget=None) -> np.ndarray:
        stepper = GuardedStepper(engine)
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
                for done in range(0, m, 4096):
                    for _ in range(min(4096, m - done)):
                        advance(h)
                    if budget is not None:
                        budget.check(t + done * h)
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
