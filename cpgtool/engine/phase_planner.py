"""What the online stepper and the schedule need from a planner of phase-timed blends: a
chain of blended switches, each entered where the phase reaches a point the planner names.

A gait family (:class:`cpgtool.walking.gait_family.GaitFamily`) is one: from the gait being
played it plans the swing blends that reach a commanded step length and time, each entered
at a lift-off. Any object with these two methods serves; the engine knows nothing of feet.
"""

from __future__ import annotations

from typing import Protocol

from cpgtool.core.motion import Motion
from cpgtool.core.oscillator import Blend


class PhasePlanner(Protocol):
    def swing_blends(
        self, source: Motion, source_period: float | None, command: tuple[float, float]
    ) -> list[Blend]:
        """The blends, in order, that take ``source`` (played with ``source_period``) to the
        motion ``command`` names; empty when ``source`` is that motion already. Refuses (a
        one-line :class:`~cpgtool.core.errors.CpgtoolError`) a command it cannot reach."""
        ...

    def next_lift_off(self, motion: Motion, period: float | None, phi: float) -> float:
        """The phase (s) at or after ``phi`` at which the next blend of the chain may begin
        while ``motion`` is played with ``period``."""
        ...
