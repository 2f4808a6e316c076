"""Integration of the oscillator through a list of motion segments.

What is tracked when is a :class:`cpgtool.core.reference_timeline.ReferenceTimeline` (a list
of segments: start time, motion, period, blend time). The state (s1, s2) is continuous across
a switch. An instantaneous switch changes only the desired motion; a blended one integrates
the blend window with the blended model (state (s1, s2, phi, sigma), ``docs/oscillator.md``),
entering it with the phase mapped so the target does not move and leaving it on the new
motion's phase. Three methods:

- ``"cvodes"`` (default): CVODES (BDF, Newton with the generated Jacobian) on the compiled
  right-hand side, with dense output on the requested grid;
- ``"rk4"``: the fixed-step classical Runge-Kutta stepper an online controller runs
  (:class:`cpgtool.engine.online.OnlineCPG` takes the same steps);
- ``"dopri5"``: Dormand-Prince 5(4) in one compiled call a segment, states on the grid by its
  continuous extension, stiff stretches by the guarded stepper
  (:mod:`cpgtool.engine.adaptive_run`).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cpgtool.core.blend_check import BlendCheck, require_blend_playable
from cpgtool.core.conditions import require_playable
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import checked_state
from cpgtool.core.limits import JointLimits
from cpgtool.core.oscillator import (
    OUTPUT_NAMES,
    Blend,
    harmonics_bucket,
    uses_relaxed_psi,
    variant_for,
)
from cpgtool.core.reference_timeline import ReferenceTimeline, Segment
from cpgtool.engine import adaptive_run
from cpgtool.engine.compiled_oscillator import (
    STEP_TOLERANCE,
    CompiledOscillator,
    compiled_oscillator,
)
from cpgtool.engine.guarded_stepper import GuardedStepper
from cpgtool.engine.switches import Entry, leave_blend, switch_of

#: the integration methods of Integrator.run
METHODS = ("cvodes", "rk4", "dopri5")

#: The shortest Dormand-Prince step, as a fraction of the run's dt (the guarded stepper's
#: step): below it the oscillator is stiff where it is, and six evaluations a step cost more
#: than ten times what the guarded stepper's RK4 step of dt would (a hostile case with
#: D = 1.4e4 held Dormand-Prince at 1.5e-5 s for 3 million steps, 33 times RK4's time), so
#: the guarded stepper takes the stretch.
DOPRI_MIN_STEP_FRACTION = 1 / 8
#: How far the guarded stepper goes first (s, at most to the next output time) before
#: Dormand-Prince tries again; doubled each time Dormand-Prince gives up again at once, up
#: to DOPRI_GUARDED_SPAN_MAX (an oscillator stiff everywhere is not retried every 10 ms).
DOPRI_GUARDED_SPAN = 0.01
DOPRI_GUARDED_SPAN_MAX = 1.0
#: (motion, period) pairs an Integrator keeps checked and packed (then it starts afresh).
KEPT_MOTIONS = 1024
#: Steps in one compiled call before the run's time budget is checked.
DOPRI_STEPS_A_CALL = 200_000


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

    # the model's outputs (``OUTPUT_NAMES``), one row per sample: named, so tools see them
    @property
    def y(self) -> np.ndarray:
        """Joint positions (rad)."""
        return self.outputs["y"]

    @property
    def ydot(self) -> np.ndarray:
        """Joint speeds (rad/s)."""
        return self.outputs["ydot"]

    @property
    def yddot(self) -> np.ndarray:
        """Joint accelerations (rad/s^2)."""
        return self.outputs["yddot"]

    @property
    def e1(self) -> np.ndarray:
        """s1 - g_p(phi): the position error in the oscillator's coordinates."""
        return self.outputs["e1"]

    @property
    def e2(self) -> np.ndarray:
        """s2 - psi: the speed error in the oscillator's coordinates."""
        return self.outputs["e2"]

    @property
    def V(self) -> np.ndarray:
        """The Lyapunov function V3 (one value per sample)."""
        return self.outputs["V"]

    @property
    def W(self) -> np.ndarray:
        """W of the phase dynamics (one value per sample)."""
        return self.outputs["W"]

    @property
    def psi(self) -> np.ndarray:
        return self.outputs["psi"]

    @property
    def phidot(self) -> np.ndarray:
        """The phase rate (one value per sample)."""
        return self.outputs["phidot"]

    @property
    def bound_distance(self) -> np.ndarray:
        """Distance of y to the nearer bound per joint (rad)."""
        return self.outputs["bound_distance"]

    @property
    def dV_dt(self) -> np.ndarray:
        """dV3/dt along the flow (one value per sample)."""
        return self.outputs["dV_dt"]

    @property
    def f(self) -> np.ndarray:
        """The target f(phi) tracked (inside a blend, the blended one)."""
        return self.outputs["f"]

    @property
    def fp(self) -> np.ndarray:
        """df/dphi of the target tracked."""
        return self.outputs["fp"]

    @property
    def n(self) -> int:
        return self.limits.n

    @property
    def s1(self) -> np.ndarray:
        return self.x[:, : self.n]

    @property
    def s2(self) -> np.ndarray:
        return self.x[:, self.n : 2 * self.n]

    @property
    def phi(self) -> np.ndarray:
        return self.x[:, 2 * self.n]

    @property
    def motion_names(self) -> list[str]:
        return [self.segments[i].motion.name for i in self.segment]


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
            raise CpgtoolError(
                f"the run used its budget of {self.seconds:g} s of wall clock "
                f"at t = {t:.6g} s (raise {self.field})",
                field=self.field,
            )


class _PackedRun:
    """The :class:`~cpgtool.engine.switches.SwitchContext` of one run: the integrator's, with
    the parameters of the run's segments checked and packed once, before the run."""

    def __init__(self, integrator: Integrator, segments: Sequence[Segment], params: list):
        self._integrator, self._segments, self._params = integrator, segments, params
        self.engine, self.limits, self.gains = (
            integrator.engine,
            integrator.limits,
            integrator.gains,
        )
        self.blend_parameters = integrator.blend_parameters
        self.check_blend = integrator.check_blend

    def parameters(self, segment: Segment, index: int) -> np.ndarray:
        if index < len(self._segments) and self._segments[index] is segment:
            return self._params[index]
        return self._integrator.parameters(segment, index)


class Integrator:
    """Integrates one shape of oscillator through segments. Build once, run many times."""

    def __init__(self, limits: JointLimits, gains: Gains, harmonics: int, *, bounded=True):
        self.limits = limits
        self.gains = gains.for_joints(limits.n)
        self.gains.check(bounded=bounded)
        self.bounded = bool(bounded)
        self.variant = variant_for(self.gains, bounded=bounded)
        self.harmonics = harmonics_bucket(harmonics)
        self.engine: CompiledOscillator = compiled_oscillator(
            limits.n, self.harmonics, self.variant
        )
        self.model = self.engine.model
        self._blend_engine: CompiledOscillator | None = None
        #: (id(motion), period) -> (motion, packed parameters): checked and packed once
        self._packed: dict[tuple, tuple] = {}
        #: (id(motion), period) -> motion, checked playable (shared by with_gains)
        self._playable: dict[tuple, object] = {}

    def with_gains(self, gains: Gains) -> Integrator:
        """An Integrator of the same limits and shape with other gains; where the variant and
        the acceleration limit are the same it shares the motions already checked playable
        (the check does not depend on B, K, D and gamma): a sweep checks each motion once."""
        other = Integrator(self.limits, gains, self.harmonics, bounded=self.bounded)
        same_limit = np.array_equal(
            np.asarray(other.gains.a_max if other.gains.a_max is not None else np.nan),
            np.asarray(self.gains.a_max if self.gains.a_max is not None else np.nan),
            equal_nan=True,
        )
        if other.variant == self.variant and same_limit:
            other._playable = self._playable
        return other

    @property
    def blend_engine(self) -> CompiledOscillator:
        """The blended model of the same shape and variant (built on first use)."""
        if self._blend_engine is None:
            self._blend_engine = compiled_oscillator(
                self.limits.n, self.harmonics, self.variant, True
            )
        return self._blend_engine

    # -- the SwitchContext of cpgtool.engine.switches ---------------------------------------
    def parameters(self, segment: Segment, index: int = 0) -> np.ndarray:
        """The plain model's parameters of a segment, its motion checked playable first
        (once per motion and period: an Integrator is built once and run many times)."""
        key = (id(segment.motion), segment.period)
        known = self._packed.get(key)
        if known is not None and known[0] is segment.motion:
            return known[1]
        if self.model.bounded and self._playable.get(key) is not segment.motion:
            require_playable(
                segment.motion,
                self.limits,
                segment.period,
                relaxed=uses_relaxed_psi(self.variant),
                field=f"segment[{index}]",
                a_max=self.gains.a_max,
            )
            if len(self._playable) >= KEPT_MOTIONS:  # a long-lived Integrator fed new motions
                self._playable.clear()
            self._playable[key] = segment.motion  # held: its id stays its own
        packed = self.model.layout.pack(segment.motion, segment.period, self.limits, self.gains)
        packed.flags.writeable = False  # shared by every run that plays this motion
        if len(self._packed) >= KEPT_MOTIONS:
            self._packed.clear()
        self._packed[key] = (segment.motion, packed)
        return packed

    def blend_parameters(self, blend: Blend) -> np.ndarray:
        return self.blend_engine.model.layout.pack_blend(blend, self.limits, self.gains)

    def check_blend(self, blend: Blend, field: str) -> BlendCheck:
        return require_blend_playable(
            blend,
            self.limits,
            uses_relaxed_psi(self.variant) or not self.model.bounded,
            field=field,
            a_max=self.gains.a_max,
        )

    def run(
        self,
        segments: ReferenceTimeline | Sequence[Segment],
        x0,
        t_grid,
        *,
        method: str = "cvodes",
        rtol: float = 1e-10,
        atol: float = 1e-10,
        dt: float = 1e-3,
        budget: TimeBudget | None = None,
        outputs: tuple[str, ...] | None = None,
    ) -> Trajectory:
        """The run through ``segments`` from ``x0``, sampled on ``t_grid``; ``outputs``: the
        names of OUTPUT_NAMES to compute (default all; ``traj.outputs`` then holds those)."""
        t_grid = np.asarray(t_grid, dtype=float)
        if t_grid.ndim != 1 or t_grid.size < 1 or np.any(np.diff(t_grid) <= 0):
            raise CpgtoolError("the output grid must be strictly increasing", field="t")
        timeline = ReferenceTimeline.of(segments)
        timeline.require_covers(float(t_grid[0]))
        segs = timeline.segments
        x0 = np.asarray(x0, dtype=float).ravel()
        if x0.size != self.model.state_size or not np.all(np.isfinite(x0)):
            raise CpgtoolError(
                f"initial state must be {self.model.state_size} finite numbers", field="initial"
            )
        if self.model.bounded:
            x0 = checked_state(x0, self.model.n)
        if method not in METHODS:
            raise CpgtoolError(f"unknown method {method!r} ({', '.join(METHODS)})", field="method")
        params = [self.parameters(s, i) for i, s in enumerate(segs)]
        packed = _PackedRun(self, segs, params)  # a switch reads them, not packs them again
        seg_of = timeline.index_at(t_grid)
        X = np.empty((t_grid.size, x0.size))
        sigma = np.full(t_grid.size, np.nan)
        if outputs is not None:
            outputs = tuple(outputs)
            unknown = sorted(set(outputs) - set(OUTPUT_NAMES))
            if unknown or not outputs or len(set(outputs)) != len(outputs):
                raise CpgtoolError(
                    f"outputs: {unknown or list(outputs)} are not distinct names of "
                    f"{', '.join(OUTPUT_NAMES)}",
                    field="outputs",
                )
        slices = self.engine.output_slices(outputs)
        res = np.empty((t_grid.size, max(s.stop for s in slices.values())))
        stats: dict[str, float] = {"steps": 0, "rhs_evaluations": 0}
        blends = []
        x = x0
        t = float(t_grid[0])
        for piece in timeline.pieces(t_grid):
            i, idx, stop_times = piece.index, piece.rows, piece.stop_times
            seg = segs[i]
            if piece.blend and t > seg.start:
                raise CpgtoolError(
                    f"the output grid starts at {t:.9g} s, inside the "
                    f"blend from {seg.start:g} s: start it at or before "
                    "the blend",
                    field=f"segment[{i}].blend",
                )
            if piece.blend or t == seg.start:  # a switch: its kind says how
                entry = switch_of(seg, i).enter(packed, timeline, i, x)
                if entry.record is not None:
                    blends.append(entry.record)
            else:  # inside the segment: after its blend, or the grid's start
                entry = Entry(params[i], x)
            engine = self.blend_engine if entry.blended else self.engine
            p, state = entry.parameters, entry.state
            if budget is not None:
                budget.check(t)
            try:
                if method == "cvodes":
                    xs = self._cvodes(engine, state, t, stop_times, p, rtol, atol, stats, i, budget)
                elif method == "dopri5":
                    xs = self._dopri5(
                        engine, state, t, stop_times, p, rtol, atol, dt, stats, i, budget
                    )
                else:
                    xs = self._rk4(engine, state, t, stop_times, p, dt, stats, budget)
            except CpgtoolError as err:
                if err.field == getattr(budget, "field", None):
                    raise
                raise CpgtoolError(
                    f"integration from t = {t:.9g} s: {err.message}", field=f"segment[{i}]"
                ) from None
            if not np.all(np.isfinite(xs)):
                raise CpgtoolError(
                    f"integration produced non-finite values from t = {t:.9g} s",
                    field=f"segment[{i}]",
                )
            if idx.size:
                res[idx] = engine.outputs(xs[: idx.size], p, outputs)
            if entry.blended:
                sigma[idx] = xs[: idx.size, -1]
                xs = leave_blend(xs)  # leave the blend on the new motion's phase
            X[idx] = xs[: idx.size]
            x, t = xs[-1], float(stop_times[-1])
        traj = Trajectory(
            t_grid,
            X,
            seg_of,
            segs,
            self.limits,
            self.gains,
            self.variant,
            stats=stats,
            blend_progress=sigma,
            blends=blends,
        )
        traj.outputs = {
            name: res[:, sl][:, 0] if name in ("V", "W", "phidot", "dV_dt") else res[:, sl]
            for name, sl in slices.items()
        }
        return traj

    def _cvodes(self, engine, x, t0, times, p, rtol, atol, stats, index, budget=None) -> np.ndarray:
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
        X, counts = engine.cvodes(
            x, p, t0, times[first:], rtol=rtol, atol=atol, max_steps=1_000_000
        )
        _add_counts(stats, counts)
        if X is not None:
            xs[first:] = X
            return xs
        warnings.warn(
            f"segment[{index}]: CVODES failed from t = {t0:.9g} s, also at BDF order "
            f"2; integrated with the guarded RODAS3 stepper (local error "
            f"{STEP_TOLERANCE:g}) instead",
            RuntimeWarning,
            stacklevel=4,
        )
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

    def _dopri5(
        self, engine, x, t0, times, p, rtol, atol, dt, stats, index, budget=None
    ) -> np.ndarray:
        """Dormand-Prince 5(4) in one compiled call per stretch (adaptive_run); where its step
        falls below DOPRI_MIN_STEP_FRACTION dt (stiff: next to a bound, or damping too strong
        for an explicit method), the guarded stepper in steps of at most dt up to the next
        output time or a span on (DOPRI_GUARDED_SPAN, doubling while Dormand-Prince gives up
        at once), then Dormand-Prince again. Without a compiler, CVODES."""
        run = engine.adaptive_run()
        if run is None:
            return self._cvodes(engine, x, t0, times, p, rtol, atol, stats, index, budget)
        xs = np.empty((times.size, x.size))
        k = 0
        if times[0] <= t0:
            xs[0] = x
            k = 1
        x = np.array(x, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        times = np.ascontiguousarray(times, dtype=float)
        t, h, stepper = t0, 0.0, None
        h_min, span = DOPRI_MIN_STEP_FRACTION * dt, DOPRI_GUARDED_SPAN
        while k < times.size:
            if budget is not None:
                budget.check(t)
            started = t
            status, t, written, h = run.integrate(
                x,
                p,
                t,
                times[k:],
                xs[k:],
                rtol=rtol,
                atol=atol,
                h_min=h_min,
                max_steps=DOPRI_STEPS_A_CALL,
                h=h,
            )
            k += written
            if status == adaptive_run.DONE or status == adaptive_run.MAX_STEPS:
                continue
            if t > started:  # it went some way: try it again soon
                span = DOPRI_GUARDED_SPAN
            else:
                span = min(2 * span, DOPRI_GUARDED_SPAN_MAX)
            # stiff (or a right-hand side that reported an error): the guarded stepper
            if stepper is None:
                stepper = GuardedStepper(engine)
                stepper.set_parameters(p)
            stepper.set_state(x)
            until = min(float(times[k]), t + span)
            m = max(1, math.ceil((until - t) / dt - 1e-9))
            for _ in range(m):
                stepper.advance((until - t) / m)
            x[:] = stepper.x
            stats["guarded_stretches"] = stats.get("guarded_stretches", 0) + 1
            if until == times[k]:
                xs[k] = x
                k += 1
            t, h = until, 0.0
        _add_counts(stats, run.counts)
        if stepper is not None:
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


def integrate(
    segments: Sequence[Segment],
    limits: JointLimits,
    gains: Gains,
    x0,
    t_grid,
    *,
    method: str = "cvodes",
    rtol: float = 1e-10,
    atol: float = 1e-10,
    dt: float = 1e-3,
    bounded: bool = True,
) -> Trajectory:
    """Run the oscillator through ``segments`` from state ``x0`` and sample it on ``t_grid``."""
    harmonics = max(s.motion.n_harmonics for s in segments) if segments else 0
    integ = Integrator(limits, gains, harmonics, bounded=bounded)
    return integ.run(segments, x0, t_grid, method=method, rtol=rtol, atol=atol, dt=dt)
