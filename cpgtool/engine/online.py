"""The online stepper a controller runs: fixed-step RK4 on the compiled model, one call a step.

    cpg = OnlineCPG(limits, gains, motion, period=10.0, y0=q_measured)
    cpg.precheck([(motion, 10.0, other_motion, 7.0)], blend=2.0)   # at start-up
    while running:
        y, ydot, yddot = cpg.step(0.001, acceleration=True)   # joint references
        if new_motion_requested:
            cpg.switch(other_motion, period=7.0, blend=2.0)   # C2: yddot stays continuous
        if new_gait_requested:     # through a designed transition, at the next step boundary
            cpg.change_through(library["walk_A_to_walk_B"], library["walk_B"])
        if new_step_requested:     # any member of a gait family, reached step by step
            cpg.command_gait(family, step_length=0.6, step_time=1.5)
        if tracking_lost:
            cpg.resync(q_measured, qdot_measured)

The state (s1, s2, phi) is continuous across ``switch``. With ``blend = 0`` (the paper's
switch) only the desired motion changes and the acceleration steps; with ``blend = tau`` the
target moves in over tau seconds on the blended model, exactly as the offline integrator's
blends (``docs/oscillator.md``, "Blended switches"), and y, ydot, yddot stay continuous.
Each ``step`` is one RK4 step when that is accurate, else adaptive L-stable substeps
(:mod:`cpgtool.engine.guarded_stepper`): the references are never NaN or inf and always at
least one ulp strictly inside the bounds; a dt that is not positive and finite is refused.

Real time: both models are built (and compiled) when the stepper is made, so ``switch`` and
``step`` never build one (a motion with more harmonics than the stepper was made for is the
exception: pass ``harmonics``). The feasibility checks of a switch (the motion against its
period, the blend over its window) cost milliseconds; :meth:`precheck` runs them ahead and
``switch`` then only looks them up. An aligned blend's entry phase depends on the state, so
it is checked in ``switch``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from cpgtool.core.blend_check import require_blend_playable
from cpgtool.core.conditions import require_playable
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import checked_state, state_from_robot
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion
from cpgtool.core.oscillator import Blend, harmonics_bucket, uses_relaxed_psi, variant_for
from cpgtool.core.reference_timeline import Segment
from cpgtool.engine.compiled_oscillator import compiled_oscillator
from cpgtool.engine.guarded_stepper import ONLINE_MAX_SUBSTEPS, GuardedStepper
from cpgtool.engine.phase_planner import PhasePlanner
from cpgtool.engine.switches import (
    STEP_IN,
    STEP_OUT,
    Switch,
    lowest_lyapunov_phase,
    switch_of,
)

_INF = math.inf
#: the grid of :meth:`OnlineCPG.nearest_phase`, samples a cycle
NEAREST_PHASE_SAMPLES = 2000


class OnlineCPG:
    """Bounded-output CPG advanced by ``step(dt)``; ``switch`` changes the motion at any step."""

    def __init__(
        self,
        limits: JointLimits,
        gains: Gains,
        motion: Motion,
        period: float | None = None,
        *,
        y0=None,
        ydot0=None,
        phi0: float = 0.0,
        state=None,
        harmonics: int | None = None,
        clip_margin: float | None = None,
    ):
        self.limits = limits
        self.gains = gains.for_joints(limits.n).check()
        self.variant = variant_for(self.gains)
        self._harmonics = harmonics_bucket(max(harmonics or 0, motion.n_harmonics))
        self._build()
        if state is None:
            y0 = motion.evaluate([phi0], period)[0][0] if y0 is None else y0
            ydot0 = np.zeros(limits.n) if ydot0 is None else ydot0
            state = state_from_robot(
                y0, ydot0, limits, phi0, clip_margin=clip_margin, a_max=self.gains.a_max
            )
        self._stepper.set_state(checked_state(state, limits.n, field="state"))
        self.t = 0.0
        self.segment: Segment | None = None
        self._timeline: list[Segment] = []
        #: a change through a transition under way: (stage, transition, target, its period,
        #: the phase at which the next stage's switch falls)
        self._pending: tuple | None = None
        #: a commanded gait of a family: (family, the swing blends still to play), and the
        #: phase of the next lift-off (None inside a swing blend: found when it ends)
        self._command: tuple | None = None
        self._lift_off: float | None = None
        self.switch(motion, period)

    def _build(self):
        self._engine = compiled_oscillator(self.limits.n, self._harmonics, self.variant)
        self._stepper = GuardedStepper(self._engine, max_substeps=ONLINE_MAX_SUBSTEPS)
        blended = compiled_oscillator(self.limits.n, self._harmonics, self.variant, True)
        self._blend_stepper = GuardedStepper(blended, max_substeps=ONLINE_MAX_SUBSTEPS)
        self._acceleration_of = {
            id(self._stepper): self._engine.acceleration_function(),
            id(self._blend_stepper): blended.acceleration_function(),
        }
        self._advance = self._stepper.advance
        self._blend_end = None  # time the running blend ends, None outside one
        self._checked: set = set()
        self._held: dict[int, Motion] = {}
        self._cycles: dict = {}  # per (motion, period, joint): one cycle, for nearest_phase

    def _relaxed(self) -> bool:
        return uses_relaxed_psi(self.variant)

    def _key(self, motion: Motion, period) -> tuple:
        self._held[id(motion)] = motion  # a checked motion's id is never reused
        return (id(motion), motion.period(period))

    def precheck(self, switches, blend: float = 0.0) -> None:
        """Run the feasibility checks of switches ahead of time: ``switches`` holds tuples
        (source, source period, target, target period); each target is checked at its
        period and, with ``blend`` > 0, the blend (entry shift 0) over its window. Raises
        the same one-line errors ``switch`` would."""
        for source, source_period, target, target_period in switches:
            self._check_motion(target, target_period)
            if blend > 0:
                self._check_blend(Blend(source, source_period, target, target_period, float(blend)))

    def _check_motion(self, motion: Motion, period) -> None:
        key = ("motion", *self._key(motion, period))
        if key not in self._checked:
            require_playable(
                motion,
                self.limits,
                period,
                relaxed=self._relaxed(),
                field="motion",
                a_max=self.gains.a_max,
            )
            self._checked.add(key)

    def _check_blend(self, blend: Blend) -> None:
        key = (
            "blend",
            *self._key(blend.source, blend.source_period),
            *self._key(blend.target, blend.target_period),
            blend.duration,
            blend.shift,
            blend.shape_start,
            blend.tempo_with_shape,
        )
        if key not in self._checked:
            require_blend_playable(
                blend, self.limits, self._relaxed(), field="blend", a_max=self.gains.a_max
            )
            self._checked.add(key)

    def switch(
        self,
        motion: Motion,
        period: float | None = None,
        *,
        blend: float = 0.0,
        align: bool = False,
        kind: Switch | None = None,
        tempo_with_shape: bool = False,
    ) -> None:
        """Track ``motion`` played with ``period`` from the next step on: at once (``blend``
        0, the paper's switch) or blended in over ``blend`` seconds. With ``align`` a
        periodic motion enters at the phase of least Lyapunov value from the state, and a
        blend into a posture stops the current motion where it passes closest to it; else
        the motion enters at the cycle fraction the current one is at. ``kind`` plays another
        kind of switch (:mod:`cpgtool.engine.switches`), as the offline integrators would.
        A switch inside a running blend starts from that blend's target motion (so it is C1,
        not C2)."""
        if not (0.0 <= blend < _INF):
            raise CpgtoolError(f"blend must be >= 0 s and finite, got {blend!r}", field="blend")
        self._check_motion(motion, period)
        self._pending = None  # a pending transition's switches are made by this method too
        self._command = None  # and so are a commanded gait's
        if motion.n_harmonics > self._harmonics:
            state = self.state
            self._harmonics = harmonics_bucket(motion.n_harmonics)
            self._build()
            self._stepper.set_state(state)
            if self.segment is not None:  # the tracked motion, packed for the new model
                self._params = self.parameters(self.segment, 0)
                self._stepper.set_parameters(self._params)
        if self._blend_end is not None:
            # a switch inside a blend starts from the blend's target motion, not from the
            # blended target it had reached: that switch is C1 (like blend 0), not C2
            self._finish_blend()
        first = self.segment is None  # the first motion: nothing to blend from
        segment = Segment(
            self.t, motion, period, 0.0 if first else float(blend), align, kind, tempo_with_shape
        )
        # what is tracked now and before: the two segments a switch looks at (kept only
        # once the entry is made: a kind that refuses leaves the stepper as it was)
        timeline = [segment] if first else [self._timeline[-1], segment]
        i = len(timeline) - 1
        entry = switch_of(segment, i).enter(self, timeline, i, self._stepper.x)
        self._timeline = timeline
        if entry.blended:
            self._blend_stepper.set_parameters(entry.parameters)
            self._blend_stepper.set_state(entry.state)
            self._blend_end = self.t + segment.blend
            self._params = self.parameters(segment, i)  # the target's, after the blend
        else:
            self._params = entry.parameters
            self._stepper.set_state(entry.state)
        self._stepper.set_parameters(self._params)
        #: what is tracked now: a segment from the time of this switch
        self.segment = segment
        self.motion, self.period = motion, motion.period(period)

    def change_through(
        self, transitions: Motion | Sequence[Motion], target: Motion, period: float | None = None
    ) -> float:
        """Change to ``target`` through a transition (a motion designed to connect the
        current motion to ``target``, with a :class:`cpgtool.core.motion.TransitionWindow`:
        a gait-to-gait step); of several (a transition's copies from either foot) the one
        whose entry point comes first. The switch into it falls at that entry point of the
        current motion, found from the phase as the run goes (so it is exact off the plan
        too), and the switch into ``target`` at the end of its window; both are instantaneous
        and continuous to yddot (:class:`cpgtool.engine.switches.StepInSwitch`,
        :class:`~cpgtool.engine.switches.StepOutSwitch`). Returns the phase (s) left until the
        transition begins. The motions are checked here (milliseconds, once: pass the copies
        and the target to :meth:`precheck` at start-up to keep them out of the control loop),
        so the steps that play it only compare phases; a ``switch`` before it begins cancels
        it."""
        if self._blend_end is not None or self.period is None:
            raise CpgtoolError(
                "a transition starts from a periodic motion, not inside a blend",
                field="transition",
            )
        best = None
        for transition in [transitions] if isinstance(transitions, Motion) else transitions:
            window = transition.transition
            if window is None:
                raise CpgtoolError(f"{transition.name} is not a transition", field="transition")
            if window.source != self.motion.name or window.target != target.name:
                raise CpgtoolError(
                    f"{transition.name} changes from {window.source} to {window.target}, not "
                    f"from {self.motion.name} to {target.name}",
                    field="transition",
                )
            s0, P = window.source_phase, self.period
            entry = s0 + P * math.ceil((self.phi - s0) / P - 1e-9)
            if best is None or entry < best[1]:
                best = (transition, entry)
        if best is None:
            raise CpgtoolError("no transition given", field="transition")
        self._check_motion(best[0], None)
        self._check_motion(target, period)
        self._pending = ("in", best[0], target, period, best[1])
        return best[1] - self.phi

    def command_gait(self, family: PhasePlanner, step_length: float, step_time: float) -> int:
        """Walk towards the member (L, T) of ``family`` (a :class:`~cpgtool.engine.
        phase_planner.PhasePlanner`, such as :class:`cpgtool.walking.gait_family.GaitFamily`)
        from the gait being played: at each lift-off a swing blend moves the gait at most the
        family's ``max_change`` towards the command and ends exactly at the touchdown, so the
        stance foot changes only at step boundaries and y, ydot, yddot stay continuous. A new
        command replaces the previous one (from the gait reached so far); ``switch`` or
        ``change_through`` cancels it. A command outside the family's range is
        refused in one line. Returns the number of steps it takes. Nothing here builds a model
        or solves an NLP: a member is an interpolation of stored coefficients (0.4 ms). The
        members and the blends are made and checked here (about 8 ms a step: measured 33 ms
        median, 164 ms worst, over 200 random commands), so the steps that play them only
        compare phases and enter a checked blend (0.8 ms median); call it outside a hard
        real-time tick."""
        command = (float(step_length), float(step_time))
        blends = family.swing_blends(self.motion, self.period, command)
        for blend in blends:
            self._check_motion(blend.target, None)
            self._check_blend(blend)
        self._command = (family, blends) if blends else None
        self._pending = None
        self._lift_off = (
            None
            if self._blend_end is not None
            else family.next_lift_off(self.motion, self.period, self.phi)
        )
        return len(blends)

    def _play_command(self, dt: float) -> None:
        """The commanded gait's next swing blend, where the phase has reached a lift-off."""
        assert self._command is not None
        family, blends = self._command
        if self._lift_off is None:
            self._lift_off = family.next_lift_off(self.motion, self.period, self.phi)
        if self.phi < self._lift_off - 0.5 * dt:
            return
        blend = blends[0]
        self.switch(blend.target, blend=blend.duration, tempo_with_shape=True)
        self._command = (family, blends[1:]) if len(blends) > 1 else None
        self._lift_off = None

    def _play_transition(self, dt: float) -> None:
        """The pending transition's next switch, where the phase has reached it (within half
        a step)."""
        assert self._pending is not None
        stage, transition, target, period, at = self._pending
        if self.phi < at - 0.5 * dt:
            return
        if stage == "in":
            self.switch(transition, kind=STEP_IN)
            self._pending = ("out", transition, target, period, transition.transition.window)
        else:
            self.switch(target, period, kind=STEP_OUT)

    # -- the SwitchContext of cpgtool.engine.switches (checks cached for real time) ---------
    @property
    def engine(self):
        return self._engine

    def parameters(self, segment: Segment, index: int) -> np.ndarray:
        self._check_motion(segment.motion, segment.period)
        return self._engine.model.layout.pack(
            segment.motion, segment.period, self.limits, self.gains
        )

    def blend_parameters(self, blend: Blend) -> np.ndarray:
        layout = self._blend_stepper.engine.model.layout
        return layout.pack_blend(blend, self.limits, self.gains)

    def check_blend(self, blend: Blend, field: str) -> None:
        self._check_blend(blend)

    def _finish_blend(self) -> None:
        """Hand the blended state (s1, s2, phi) over to the plain stepper of the target."""
        self._stepper.set_state(self._blend_stepper.x[:-1].copy())
        self._blend_end = None

    def step(self, dt: float, *, acceleration: bool = False):
        """Advance by dt seconds (positive and finite); return (y, ydot) at the new time
        (copies), finite and at least one ulp strictly inside the bounds, and with
        ``acceleration`` also yddot (rad/s^2)."""
        if not 0.0 < dt < _INF:
            raise CpgtoolError(
                f"the step must be a positive, finite number of seconds, got {dt!r}", field="dt"
            )
        if self._pending is not None:
            self._play_transition(dt)
        if self._command is not None and self._blend_end is None:
            self._play_command(dt)
        if self._blend_end is None:
            y, ydot = self._advance(dt)
            stepper = self._stepper
        else:
            left = self._blend_end - self.t
            if dt < left * (1 - 1e-12):
                y, ydot = self._blend_stepper.advance(dt)
                stepper = self._blend_stepper
            else:
                if left > 0:
                    self._blend_stepper.advance(left)
                self._finish_blend()
                rest = dt - max(left, 0.0)
                stepper = self._stepper
                if rest > dt * 1e-12:
                    y, ydot = self._advance(rest)
                else:
                    out = self._engine.outputs(stepper.x[None, :], self._params)[0]
                    n = self.limits.n
                    y, ydot = out[:n], out[n : 2 * n]
        self.t += dt
        if not acceleration:
            return y.copy(), ydot.copy()
        return y.copy(), ydot.copy(), self._acceleration(stepper)

    def _acceleration(self, stepper: GuardedStepper) -> np.ndarray:
        """yddot = dv sech^2(s2) s2dot from the stepper's kept rhs(x) (no extra evaluation);
        the bounded-acceleration variant's is one of its outputs (the saturated one)."""
        n = self.limits.n
        acc = self._acceleration_of[id(stepper)]
        if acc is not None:
            acc.inputs[0][:] = stepper.x
            acc.inputs[1][:] = stepper.parameters
            acc()
            return acc.outputs[0].copy()
        s2 = stepper.x[n : 2 * n]
        s2dot = stepper.z[stepper.x.size + n : stepper.x.size + 2 * n]
        if not stepper.engine.model.bounded:
            return s2dot.copy()
        return self.limits.velocity * (1.0 - np.tanh(s2) ** 2) * s2dot

    def resync(self, y, ydot, *, phase: bool = False) -> None:
        """Set the state from measured joint positions and velocities (strictly inside the
        bounds and the speed limits), keeping any running blend's progress. The phase is
        kept, or with ``phase`` (outside a blend, on a periodic motion) set to where the
        motion is closest to the measured state, by the oscillator's own Lyapunov function
        (the phase an aligned switch picks): after a disturbance the reference resumes the
        gait from where the robot is instead of dragging it back to the plan."""
        stepper = self._blend_stepper if self._blend_end is not None else self._stepper
        x = stepper.x.copy()
        n = self.limits.n
        robot = state_from_robot(y, ydot, self.limits, 0.0, a_max=self.gains.a_max)
        x[: 2 * n] = robot[: 2 * n]
        if phase and self._blend_end is None and self.period is not None:
            x[2 * n] = lowest_lyapunov_phase(self._engine, self._params, x, self.period)
        stepper.set_state(x)

    def shift_phase(self, delta: float) -> None:
        """Phase feedback: move the oscillator's phase by ``delta`` seconds. y and ydot are
        functions of (s1, s2) alone, so they stay continuous and strictly inside the bounds
        and speed limits whatever the feedback does; the target moves along its motion and
        the oscillator converges to it (yddot steps, as at an instantaneous switch: spread a
        large correction over several steps)."""
        if not math.isfinite(delta):
            raise CpgtoolError(f"a phase shift must be finite, got {delta!r}", field="delta")
        stepper = self._blend_stepper if self._blend_end is not None else self._stepper
        x = stepper.x.copy()
        x[2 * self.limits.n] += delta
        stepper.set_state(x)

    def phase_reset(
        self, event_phase: float, *, gain: float = 1.0, period: float | None = None
    ) -> float:
        """Phase resetting at a sensed event (a foot's touchdown, a contact): the motion
        plans that event at the phases ``event_phase + m period`` (m whole; ``period`` by
        default the played one); the phase moves ``gain`` (in (0, 1]) of the way to the
        nearest of them. Returns the shift (s)."""
        period = self.period if period is None else float(period)
        if not (0.0 < gain <= 1.0):
            raise CpgtoolError(f"the gain must be in (0, 1], got {gain!r}", field="gain")
        if not (period is not None and 0.0 < period < _INF) or not math.isfinite(event_phase):
            raise CpgtoolError(
                "a phase reset needs a finite event phase and a positive period (a posture "
                "has none)",
                field="period",
            )
        gap = event_phase - self.phi
        gap -= period * round(gap / period)
        self.shift_phase(gain * gap)
        return gain * gap

    def nearest_phase(self, joint: int, position: float, rate: float, window: float) -> float:
        """Phase estimation from one measured coordinate: the phase within ``window`` s of
        the oscillator's at which the played periodic motion's ``joint`` has the position and
        rate nearest the measured (each difference over its standard deviation along the
        cycle, sqrt(sum_k (a_k^2 + b_k^2) / 2) and the same with k w a_k, k w b_k; on a grid of
        NEAREST_PHASE_SAMPLES a cycle; the exported C's ``cpg_nearest_phase`` is the same).
        For a phase correction, phi <- phi + kappa dt (nearest - phi) each step
        (:meth:`shift_phase`)."""
        P = self.period
        if P is None or not (0.0 < P < _INF) or not (0.0 <= window < _INF):
            raise CpgtoolError(
                "phase estimation needs a periodic motion and a finite window", field="window"
            )
        key = (self.motion.name, P, joint)
        if key not in self._cycles:
            grid = np.arange(NEAREST_PHASE_SAMPLES) * (P / NEAREST_PHASE_SAMPLES)
            y, yd, _ = self.motion.evaluate(grid, P)
            power = (self.motion.a[joint] ** 2 + self.motion.b[joint] ** 2) / 2
            kw = np.arange(1, power.size + 1) * (2 * math.pi / P)
            spread = (
                max(math.sqrt(float(power.sum())), 1e-9),
                max(math.sqrt(float((kw**2 * power).sum())), 1e-9),
            )
            self._cycles[key] = (y[:, joint], yd[:, joint], spread)
        ys, rates, (sy, sr) = self._cycles[key]
        h = P / ys.size
        phi = self.phi
        half = int(window / h)
        centre = int(round(phi / h))
        idx = np.arange(centre - half, centre + half + 1)
        j = idx % ys.size
        cost = ((ys[j] - position) / sy) ** 2 + ((rates[j] - rate) / sr) ** 2
        return float(idx[int(np.argmin(cost))] * h)

    @property
    def stats(self) -> dict[str, int]:
        """Counts of RK4 steps refused by the guard, RODAS3 substeps and refused substeps."""
        return dict(self._stepper.stats)

    @property
    def state(self) -> np.ndarray:
        """(s1, s2, phi), a copy (inside a blend phi is the blend's, the target's phase)."""
        if self._blend_end is not None:
            return self._blend_stepper.x[:-1].copy()
        return self._stepper.x.copy()

    @property
    def in_blend(self) -> bool:
        return self._blend_end is not None

    @property
    def phi(self) -> float:
        return float(self.state[-1])
