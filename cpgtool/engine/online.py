"""The online stepper a controller runs: fixed-step RK4 on the compiled model, one call a step.

    cpg = OnlineCPG(limits, gains, motion, period=10.0, y0=q_measured)
    while running:
        y, ydot = cpg.step(0.001)          # joint position and velocity references
        if new_motion_requested:
            cpg.switch(other_motion, period=7.0)

The state (s1, s2, phi) is continuous across ``switch``; only the desired motion changes.
Each ``step`` is one RK4 step when that is accurate, else adaptive L-stable substeps
(:mod:`cpgtool.engine.guarded_stepper`): the references are never NaN or inf and always at least
one ulp strictly inside the bounds; a dt that is not positive and finite is refused.
"""

from __future__ import annotations

import math

import numpy as np

from cpgtool.core.conditions import require_playable
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import checked_state, state_from_robot
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion
from cpgtool.core.oscillator import harmonics_bucket, uses_relaxed_psi, variant_for
from cpgtool.core.reference_timeline import Segment
from cpgtool.engine.compiled_oscillator import compiled_oscillator
from cpgtool.engine.guarded_stepper import ONLINE_MAX_SUBSTEPS, GuardedStepper

_INF = math.inf


class OnlineCPG:
    """Bounded-output CPG advanced by ``step(dt)``; ``switch`` changes the motion at any step."""

    def __init__(self, limits: JointLimits, gains: Gains, motion: Motion,
                 period: float | None = None, *, y0=None, ydot0=None, phi0: float = 0.0,
                 state=None, harmonics: int | None = None, clip_margin: float | None = None):
        self.limits = limits
        self.gains = gains.for_joints(limits.n).check()
        self.variant = variant_for(self.gains)
        self._harmonics = harmonics_bucket(max(harmonics or 0, motion.n_harmonics))
        self._build()
        if state is None:
            y0 = motion.evaluate([phi0], period)[0][0] if y0 is None else y0
            ydot0 = np.zeros(limits.n) if ydot0 is None else ydot0
            state = state_from_robot(y0, ydot0, limits, phi0, clip_margin=clip_margin)
        self._stepper.set_state(checked_state(state, limits.n, field="state"))
        self.t = 0.0
        self.switch(motion, period)

    def _build(self):
        self._engine = compiled_oscillator(self.limits.n, self._harmonics, self.variant)
        self._stepper = GuardedStepper(self._engine, max_substeps=ONLINE_MAX_SUBSTEPS)
        self._advance = self._stepper.advance

    def switch(self, motion: Motion, period: float | None = None) -> None:
        """Track ``motion`` played with ``period`` from the next step on."""
        require_playable(motion, self.limits, period, relaxed=uses_relaxed_psi(self.variant),
                         field="motion")
        if motion.n_harmonics > self._harmonics:
            state = self.state
            self._harmonics = harmonics_bucket(motion.n_harmonics)
            self._build()
            self._stepper.set_state(state)
        self._stepper.set_parameters(self._engine.model.layout.pack(motion, period, self.limits,
                                                                    self.gains))
        #: what is tracked now: a segment from the time of this switch
        self.segment = Segment(self.t, motion, period)
        self.motion, self.period = motion, motion.period(period)

    def step(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance by dt seconds (positive and finite); return (y, ydot) at the new time
        (copies), finite and at least one ulp strictly inside the bounds."""
        if not 0.0 < dt < _INF:
            raise CpgtoolError(f"the step must be a positive, finite number of seconds, got "
                               f"{dt!r}", field="dt")
        y, ydot = self._advance(dt)
        self.t += dt
        return y.copy(), ydot.copy()

    @property
    def stats(self) -> dict[str, int]:
        """Counts of RK4 steps refused by the guard, ROS2 substeps and refused substeps."""
        return dict(self._stepper.stats)

    @property
    def state(self) -> np.ndarray:
        """(s1, s2, phi), a copy."""
        return self._stepper.x.copy()

    @property
    def phi(self) -> float:
        return float(self._stepper.x[-1])
