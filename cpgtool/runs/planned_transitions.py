"""Changes of motion through a library's transitions, placed on a schedule's timeline.

A schedule segment with ``transition = true`` asks for a change from the previous segment's
motion A to its own motion B through the library's transition from A to B (a motion with a
:class:`cpgtool.core.motion.TransitionWindow`, e.g. a designed gait-to-gait step). A
transition can only begin where A is at one of its planned entry points (for gaits: a step
boundary, foot 1 or foot 2 about to stand, each served by one of the transition's two
copies), so the segment becomes two: into the transition at the first such point at or after
the segment's start (:class:`cpgtool.engine.switches.StepInSwitch`), and into B at the end
of its window (:class:`cpgtool.engine.switches.StepOutSwitch`).

Where A is at a given time is planned on its orbit: the phase advances like time in a steady
segment (on the orbit the phase dynamics' correction W vanishes), a blend advances it by the
integral of its tempo, and the switches whose entry phase depends only on the motions (the
instantaneous switch, a blend without ``align``, a blend from a posture, the transitions
themselves) carry the plan on. A switch whose entry phase is chosen from the state when the
run gets there (``align`` between two periodic motions) ends the plan: a transition right
after one is refused. At run time the switches map the phase relative to the nearest planned
point, so a run slightly off its plan still enters the window where it should.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cpgtool.core.blend_check import blend_profile_at, closest_angle
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion
from cpgtool.core.oscillator import Blend
from cpgtool.core.reference_timeline import Segment
from cpgtool.engine.phase_planner import PhasePlanner
from cpgtool.engine.switches import STEP_IN, STEP_OUT

#: Simpson points over a blend for its phase advance
ADVANCE_SAMPLES = 4001


def phase_advance(blend: Blend) -> float:
    """How far (s of the reference phase) the phase moves over a blend on its orbit: the
    integral of the played tempo omega(sigma) / w_ref over the blend (Simpson's rule; the
    tempo profile is a C2 piecewise polynomial)."""
    sigma = np.linspace(0.0, 1.0, ADVANCE_SAMPLES)
    _, _, omega = blend_profile_at(sigma, blend)
    weights = np.ones(ADVANCE_SAMPLES)
    weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0
    mean = float(weights @ omega) / (3.0 * (ADVANCE_SAMPLES - 1))
    return blend.duration * mean / blend.reference_frequency


def _transitions_from(motions: Sequence[Motion], source: str, target: str) -> list[Motion]:
    return [
        m
        for m in motions
        if m.transition is not None
        and m.transition.source == source
        and m.transition.target == target
    ]


def place_transitions(
    segments: list[Segment],
    wanted: list[bool],
    motions: Sequence[Motion],
    phi0: float,
    posture: np.ndarray,
    limits: JointLimits,
    path: Path,
    commands: Sequence[tuple[PhasePlanner, tuple[float, float]] | None] | None = None,
) -> list[Segment]:
    """The schedule's segments with each one marked in ``wanted`` replaced by the switch
    into the library's transition at the first planned entry point at or after its start
    and the switch into its own motion at the end of the window (see the module
    docstring); ``phi0`` and ``posture`` are the initial phase and posture. A segment with
    a ``commands`` entry (a gait family and the (L, T) asked for) becomes the swing blends
    that reach that member from the previous gait."""
    out: list[Segment] = []
    plan: tuple[float, float] | None = (0.0, phi0)  # (t, phase): phase(t') = phase + t' - t
    where = str(path)
    for i, seg in enumerate(segments):
        command = commands[i] if commands is not None else None
        if command is not None:
            steps, plan = _through_family(i, seg, out, segments, plan, command, where)
            out.extend(steps)
            continue
        if wanted[i]:
            out.extend(_through_transition(i, seg, out, segments, plan, motions, where))
            last = out[-1]
            window = out[-2].motion.transition
            assert window is not None
            plan = (last.start, window.target_phase)
            continue
        if seg.blend > 0:
            if i == 0 or out[-1].motion.is_constant:
                source = Motion.constant("posture", posture if i == 0 else out[-1].motion.a0)
                shift = closest_angle(seg.motion, source.a0, limits) if seg.align else 0.0
                if seg.motion.is_constant:
                    plan = None
                else:
                    blend = Blend(source, None, seg.motion, seg.period, seg.blend, shift)
                    plan = (seg.blend_end, blend.entry_phase(0.0) + phase_advance(blend))
            elif seg.align or plan is None or seg.motion.is_constant:
                plan = None  # chosen from the state when the run gets there
            else:
                prev = out[-1]
                blend = Blend(prev.motion, prev.period, seg.motion, seg.period, seg.blend)
                phase = plan[1] + seg.start - plan[0]
                plan = (seg.blend_end, blend.entry_phase(phase) + phase_advance(blend))
        elif seg.align and i > 0 and not seg.motion.is_constant:
            plan = None
        out.append(seg)
    return out


def _through_transition(
    i: int,
    seg: Segment,
    placed: list[Segment],
    segments: list[Segment],
    plan: tuple[float, float] | None,
    motions: Sequence[Motion],
    where: str,
) -> list[Segment]:
    field = f"segment[{i}].transition"
    if i == 0 or placed[-1].motion.is_constant:
        raise CpgtoolError(
            "a transition changes from one periodic motion to another: the previous segment "
            "must be one",
            file=where,
            field=field,
        )
    prev = placed[-1]
    a, b = prev.motion, seg.motion
    found = _transitions_from(motions, a.name, b.name)
    if not found:
        raise CpgtoolError(
            f"the library has no transition from {a.name} to {b.name} (add a [[transition]] "
            "to its recipe, or change through a blend)",
            file=where,
            field=field,
        )
    if seg.blend > 0 or seg.align:
        raise CpgtoolError(
            "a change through a transition has no blend and no align", file=where, field=field
        )
    for s, name in ((prev, a.name), (seg, b.name)):
        nominal = s.motion.nominal_period
        if s.period is not None and nominal is not None and not np.isclose(s.period, nominal):
            raise CpgtoolError(
                f"a transition is designed for {name} at its nominal period "
                f"({nominal:g} s), not {s.period:g} s",
                file=where,
                field=field,
            )
    plan = _planned(
        prev, seg, plan, where, field, "enter it without align, from a posture, or by a transition"
    )
    P = a.period(prev.period)
    assert P is not None  # a periodic motion
    phase = plan[1] + seg.start - plan[0]
    best = None
    for m in found:
        window = m.transition
        assert window is not None
        wait = float(np.mod(window.source_phase - phase, P))
        if wait > P - 1e-9:
            wait = 0.0
        if best is None or wait < best[0]:
            best = (wait, m)
    assert best is not None
    wait, motion = best
    window = motion.transition
    assert window is not None
    start = seg.start + wait
    end = start + window.window
    nxt = segments[i + 1].start if i + 1 < len(segments) else None
    if nxt is not None and end >= nxt:
        raise CpgtoolError(
            f"the transition from {a.name} to {b.name} runs from {start:g} s (the first step "
            f"boundary) to {end:g} s, past the next switch at {nxt:g} s",
            file=where,
            field=field,
        )
    return [
        dataclasses.replace(seg, start=start, motion=motion, period=None, switch=STEP_IN),
        dataclasses.replace(seg, start=end, switch=STEP_OUT),
    ]


def _planned(
    prev: Segment, seg: Segment, plan: tuple[float, float] | None, where: str, field: str, hint: str
) -> tuple[float, float]:
    """The plan, where a change planned at ``seg``'s start from ``prev`` can use it: refused
    when ``prev``'s entry phase is chosen only at run time, or ``prev`` is still blending in."""
    if plan is None:
        raise CpgtoolError(
            f"where {prev.motion.name} is at {seg.start:g} s is chosen only when the run gets "
            f"there (its entry is aligned from the state): {hint}",
            file=where,
            field=field,
        )
    if prev.blend_end > seg.start:
        raise CpgtoolError(
            f"{prev.motion.name} is still blending in at {seg.start:g} s", file=where, field=field
        )
    return plan


def _through_family(
    i: int,
    seg: Segment,
    placed: list[Segment],
    segments: list[Segment],
    plan: tuple[float, float] | None,
    command: tuple[PhasePlanner, tuple[float, float]],
    where: str,
) -> tuple[list[Segment], tuple[float, float]]:
    """A commanded member of a gait family (any :class:`~cpgtool.engine.phase_planner.
    PhasePlanner`), reached from the previous gait by its swing blends, each from a lift-off
    to the touchdown, placed on the planned orbit; and the plan at the end of the last."""
    field = f"segment[{i}].motion"
    family, target = command
    prev = placed[-1] if placed else None
    if prev is None or prev.motion.is_constant:
        raise CpgtoolError(
            "a commanded gait is reached from walking: the previous segment must be a gait",
            file=where,
            field=field,
        )
    plan = _planned(prev, seg, plan, where, field, "enter it without align")
    try:
        blends = family.swing_blends(prev.motion, prev.period, target)
    except CpgtoolError as err:
        raise CpgtoolError(err.message, file=where, field=field) from None
    t, phase = seg.start, plan[1] + seg.start - plan[0]
    out: list[Segment] = []
    for blend in blends:
        lift = family.next_lift_off(blend.source, blend.source_period, phase)
        start = t + (lift - phase)
        out.append(
            dataclasses.replace(
                seg,
                start=start,
                motion=blend.target,
                period=None,
                blend=blend.duration,
                tempo_with_shape=True,
            )
        )
        t = start + blend.duration
        phase = blend.entry_phase(lift) + phase_advance(blend)
    nxt = segments[i + 1].start if i + 1 < len(segments) else None
    if nxt is not None and t >= nxt:
        raise CpgtoolError(
            f"reaching L = {target[0]:g} m, T = {target[1]:g} s from {prev.motion.name} takes "
            f"{len(out)} steps (until {t:g} s), past the next switch at {nxt:g} s",
            file=where,
            field=field,
        )
    return out, (t, phase)
