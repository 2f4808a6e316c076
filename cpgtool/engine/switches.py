"""How the oscillator enters a segment of the reference timeline: the one description of a
switch that every integrator plays.

:meth:`cpgtool.engine.integrator.Integrator.run` (CVODES and RK4), the batched sweep
integrator (:mod:`cpgtool.runs.sweep_batch`) and the online stepper
(:class:`cpgtool.engine.online.OnlineCPG`) walk a timeline the same way: inside a segment
they step on its motion's parameters; at a segment's start they ask the segment's
:class:`Switch` for an :class:`Entry` (the parameters to run on, the state to run from, and
whether the segment's blend window runs on the blended model); at the end of a blend window
they hand the state over with :func:`leave_blend`. A new kind of switch is one subclass of
:class:`Switch` given as ``Segment(..., switch=...)``: every integrator then plays it.

The kinds (chosen by :func:`switch_of` unless a segment names its own):

- :class:`Switch`: the paper's instantaneous switch, only the target changes;
- :class:`AlignedSwitch`: instantaneous, the phase set to the least Lyapunov value of the new
  motion from the state (``align`` with blend time 0);
- :class:`BlendedSwitch`: the target moves in over the segment's blend time on the blended
  model (state (s1, s2, phi, sigma)), built by :func:`build_blend` and checked over its
  whole window first;
- :class:`StepInSwitch` and :class:`StepOutSwitch`: into and out of a transition (a motion
  designed to connect two others over a window, e.g. a gait-to-gait step), instantaneous,
  the phase mapped so the target stays continuous to its second derivative.

What a switch needs from its integrator is a :class:`SwitchContext`: the plain compiled
model, the limits and gains, and how it packs and checks parameters (the online stepper
caches its checks, the offline integrators record them).

The exported C (:mod:`cpgtool.export.c_export`) plays the same kinds: each carries a
``name`` and, in :meth:`Switch.c_entry`, its entry as a C function (the built-in kinds' are
the files of ``switch_entries/`` beside this module). The export writes one
``cpg_enter_<name>`` per kind and a ``CPG_SWITCH_<NAME>`` constant for
``cpg_switch_as``; the C walk (``cpg_switch``, ``cpg_step``) is written once around them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Protocol

import numpy as np

from cpgtool.core.blend_check import BlendCheck, closest_angle, stopping_blend
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion
from cpgtool.core.oscillator import Blend
from cpgtool.core.reference_timeline import ReferenceTimeline, Segment
from cpgtool.engine.compiled_oscillator import CompiledOscillator

#: the segments a switch looks at: a schedule's timeline, or the online stepper's last two
Timeline = Sequence[Segment] | ReferenceTimeline


class SwitchContext(Protocol):
    """What a :class:`Switch` asks of the integrator that plays it."""

    @property
    def engine(self) -> CompiledOscillator:
        """The plain model."""
        ...

    @property
    def limits(self) -> JointLimits: ...

    @property
    def gains(self) -> Gains: ...

    def parameters(self, segment: Segment, index: int) -> np.ndarray:
        """The plain model's parameters of a segment (its motion checked playable)."""
        ...

    def blend_parameters(self, blend: Blend) -> np.ndarray:
        """The blended model's parameters of a blend."""
        ...

    def check_blend(self, blend: Blend, field: str) -> BlendCheck | None:
        """Raise a located error where the blend cannot be played; its check (or None)."""
        ...


@dataclass(frozen=True)
class Entry:
    """What an integrator runs from a switch on: these parameters from this state, on the
    blended model over the segment's blend window when ``blended`` (the state then ends in
    the blend progress sigma = 0), and what the run records of the switch."""

    parameters: np.ndarray
    state: np.ndarray
    blended: bool = False
    record: dict | None = None


#: the C entries of the built-in kinds, package data
C_ENTRIES = Path(__file__).resolve().parent / "switch_entries"


class Switch:
    """The paper's instantaneous switch: the new motion's parameters, the state kept."""

    #: what the kind is called (a C identifier: the exported ``cpg_enter_<name>``)
    name: ClassVar[str] = "instant"
    #: whether the segment's blend window runs on the blended model
    blended = False

    def enter(self, ctx: SwitchContext, timeline: Timeline, i: int, x: np.ndarray) -> Entry:
        """The entry into segment ``i`` of ``timeline`` from state ``x`` at its start."""
        return Entry(ctx.parameters(timeline[i], i), np.asarray(x, dtype=float))

    def c_entry(self) -> str:
        """The kind in exported C: the definition of
        ``static int cpg_enter_<name>(cpg_t *c, int motion, double played, double blend)``.
        ``cpg_switch_as`` calls it with ``c->p`` already the new motion's plain parameters
        (``played`` its played period, 0 for a posture), ``c->z`` the state and
        ``c->motion``, ``c->period`` still the previous motion's; it may set the state
        ``c->z`` (the rate is recomputed after it) or start a blend (``c->zb``, ``c->pb``,
        ``c->blend_end``, ``c->in_blend``) and returns ``CPG_OK``. Helpers it may call:
        ``cpg_pack``, ``cpg_omega``, ``cpg_rhs``, ``cpg_lowest_lyapunov_phase``."""
        path = C_ENTRIES / f"{self.name}.c"
        if not path.is_file():
            raise CpgtoolError(
                f"the kind of switch {self.name!r} has no C entry (define its c_entry)",
                field="switches",
            )
        return path.read_text(encoding="utf-8")


class AlignedSwitch(Switch):
    """Instantaneous, entering the motion at the phase of least Lyapunov value from the state
    (:func:`lowest_lyapunov_phase`); s1 and s2 kept. Into a posture it is the instantaneous
    switch."""

    name = "aligned"

    def enter(self, ctx, timeline, i, x) -> Entry:
        seg = timeline[i]
        p = ctx.parameters(seg, i)
        if seg.played_period is None:  # a posture has no phase to choose
            return Entry(p, np.asarray(x, dtype=float))
        phase = lowest_lyapunov_phase(ctx.engine, p, x, seg.played_period)
        return Entry(p, np.r_[x[:-1], phase])


class BlendedSwitch(Switch):
    """The target moves in over the segment's blend time (``docs/oscillator.md``, "Blended
    switches"): the blend from the previous segment's motion (for the first segment: from
    the posture the state is at), checked over its whole window, entered with the phase
    mapped so the target does not move. A segment without a blend time is entered as by
    the instantaneous switch. (Exported C plays it without ``align``.)"""

    name = "blended"
    blended = True

    def enter(self, ctx, timeline, i, x) -> Entry:
        if not timeline[i].blend > 0:
            return INSTANT.enter(ctx, timeline, i, x)
        blend, report = blend_into(ctx, timeline, i, x)
        record = {
            "segment": i,
            "shift_rad": blend.shift,
            "shape_window": list(blend.shape_window),
            **(report.__dict__ if report is not None else {}),
        }
        return Entry(
            ctx.blend_parameters(blend), np.r_[x[:-1], blend.entry_phase(x[-1]), 0.0], True, record
        )


class StepInSwitch(Switch):
    """Into a transition (a motion with a :class:`cpgtool.core.motion.TransitionWindow`) from
    its source, at the source's planned entry point: instantaneous, the phase mapped to the
    window's (:meth:`TransitionWindow.entry_phase`). The transition agrees with the source
    in q, qd and qdd there, so the target is continuous to its second derivative and so are
    y, ydot and yddot."""

    name = "step_in"

    def enter(self, ctx, timeline, i, x) -> Entry:
        seg, prev = timeline[i], timeline[i - 1]
        window = seg.motion.transition
        period = prev.played_period
        if window is None or period is None:
            raise CpgtoolError(
                f"{seg.motion.name} is not a transition from a periodic motion",
                field=f"segment[{i}].motion",
            )
        phase = window.entry_phase(float(x[-1]), period)
        return Entry(ctx.parameters(seg, i), np.r_[x[:-1], phase])


class StepOutSwitch(Switch):
    """Out of a transition's window into its target, at the target's planned phase
    (:meth:`TransitionWindow.exit_phase`): instantaneous and, as at the entry, continuous to
    yddot."""

    name = "step_out"

    def enter(self, ctx, timeline, i, x) -> Entry:
        window = timeline[i - 1].motion.transition
        if window is None:
            raise CpgtoolError(
                f"{timeline[i - 1].motion.name} is not a transition",
                field=f"segment[{i - 1}].motion",
            )
        return Entry(ctx.parameters(timeline[i], i), np.r_[x[:-1], window.exit_phase(x[-1])])


INSTANT, ALIGNED, BLENDED = Switch(), AlignedSwitch(), BlendedSwitch()
STEP_IN, STEP_OUT = StepInSwitch(), StepOutSwitch()
#: the kinds every export carries, in the order of their ``CPG_SWITCH_*`` numbers
BUILT_IN = (INSTANT, ALIGNED, BLENDED, STEP_IN, STEP_OUT)


def switch_of(segment: Segment, index: int) -> Switch:
    """The kind of the switch into a segment: its own (``Segment.switch``), else blended
    where it has a blend time, aligned where it asks for ``align`` into a periodic motion
    after the first segment, else instantaneous."""
    if isinstance(segment.switch, Switch):
        return segment.switch
    if segment.blend > 0:
        return BLENDED
    if segment.align and index > 0 and not segment.motion.is_constant:
        return ALIGNED
    return INSTANT


def leave_blend(x: np.ndarray) -> np.ndarray:
    """The plain state (s1, s2, phi) a blend window hands over: sigma dropped, the phase
    already the new motion's."""
    return np.asarray(x)[..., :-1]


#: Phases tried by :func:`lowest_lyapunov_phase`, over one period.
ALIGNMENT_PHASES = 512


def lowest_lyapunov_phase(
    engine: CompiledOscillator, p: np.ndarray, x: np.ndarray, period: float
) -> float:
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


def build_blend(
    engine: CompiledOscillator,
    limits: JointLimits,
    gains: Gains,
    source: Motion,
    source_period: float | None,
    target: Motion,
    target_period: float | None,
    duration: float,
    align: bool,
    x: np.ndarray,
    field: str,
    tempo_with_shape: bool = False,
) -> Blend:
    """The blend from ``source`` (tracked in state x) into ``target`` over ``duration`` s, not
    yet checked. Without ``align`` the target enters at the cycle fraction the source is at.
    With it: into a posture, the source stops where it passes closest to it
    (:func:`stopping_blend`); from a posture, the target enters where it passes closest to
    the posture (so from standing a gait starts at mid-swing and no foot slides); between
    motions, at the phase of least Lyapunov value (:func:`lowest_lyapunov_phase`)."""
    phase_angle = source.angular_frequency(source_period) * x[2 * engine.model.n]
    if align and target.is_constant and not source.is_constant:
        return stopping_blend(
            source, source_period, target, duration, phase_angle, limits, field=field
        )
    shift = 0.0
    if align and not target.is_constant:
        if source.is_constant:
            angle = closest_angle(target, source.a0, limits)
        else:
            p = engine.model.layout.pack(target, target_period, limits, gains)
            played = target.period(target_period)
            assert played is not None  # a periodic target
            angle = target.angular_frequency(target_period) * lowest_lyapunov_phase(
                engine, p, x, played
            )
        shift = float(np.mod(angle - phase_angle, 2 * np.pi))
    return Blend(
        source, source_period, target, target_period, duration, shift, None, tempo_with_shape
    )


def blend_into(
    ctx: SwitchContext, timeline: Timeline, i: int, x: np.ndarray
) -> tuple[Blend, BlendCheck | None]:
    """The blend into segment i from state x at its start, checked by the context: from the
    previous segment's motion, or for the first segment from the posture the state is at."""
    seg = timeline[i]
    if i > 0:
        source, source_period = timeline[i - 1].motion, timeline[i - 1].period
    else:
        y0 = ctx.engine.outputs(
            x[None, :], ctx.engine.model.layout.pack(seg.motion, seg.period, ctx.limits, ctx.gains)
        )[0, : ctx.engine.model.n]
        source, source_period = Motion.constant("initial posture", y0), None
    field = f"segment[{i}].blend"
    blend = build_blend(
        ctx.engine,
        ctx.limits,
        ctx.gains,
        source,
        source_period,
        seg.motion,
        seg.period,
        seg.blend,
        seg.align,
        x,
        field,
        seg.tempo_with_shape,
    )
    return blend, ctx.check_blend(blend, field)
