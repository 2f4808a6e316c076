"""The CPG in the walker's loop (``[plant] cpg = "online"``): the run's schedule played by
:class:`cpgtool.engine.online.OnlineCPG` at the controller's step, one step each control
tick, hearing the robot.

Each tick k the source

1. reads the measured ground forces (delayed like every feedback path) and, at a foot's
   touchdown (loaded for TOUCHDOWN_HOLD s), resets the oscillator's phase
   (:meth:`OnlineCPG.phase_reset`) ``gain`` of the way to the step boundary the gait plans
   that touchdown at (phi = 0 modulo the step time) plus the lag such touchdowns are
   measured with (learned per gait and foot); only touchdowns within a quarter step of a
   boundary, by the foot that lands there, outside a blend. A transition step's boundaries
   are its window's steps' (its touchdown at the window's end is the target gait's first),
   and it aims at the lag the landing foot's touchdowns were learned with in the gaits
   (it is played once: nothing to learn from); a stop is played as planned;
   then corrects the phase from the torso: phi += ``correction`` dt (phi_m - phi), phi_m
   the gait phase whose torso angle and rate are nearest the measured
   (:meth:`OnlineCPG.nearest_phase`, within a quarter step), on gaits outside a blend;
   then adapts the tempo to the capture point: phi += ``tempo`` e dt, e the controller's
   capture point error (measured less reference, m) past 3 cm, the change of rate held to
   [-0.5, 4]: a push forward brings the next touchdown sooner, on gaits and transition
   steps;
2. makes the schedule's switches when the oscillator's clock reaches them: a blend or an
   instantaneous switch at its time, a change through a transition step asked for a quarter
   stride before its planned entry (``change_through`` then finds the entry from the
   phase, so it still falls on a step boundary after the phase has moved);
3. steps the oscillator (RK4, guarded) to y, ydot, yddot at tick k;
4. applies the stance rule of the walking view (:mod:`cpgtool.walking.walks.walking_view`) to that
   sample: the stance foot and double support from the phase, the stance position chained
   from the previous stance foot; maps it to the URDF's coordinates; and makes the sample's
   load share by the lever rule on its full-inertia zero moment point, ramped where a foot
   lands or lifts as :func:`cpgtool.walking.control.walker_control.load_shares` does along a whole
   reference (the end of a double support is the phase's);
5. hands row k to the controller (:meth:`WalkerController.fill_row`).

The oscillator's guarantees hold whatever the feedback does: y and ydot are functions of
the state (s1, s2) alone, and a phase reset, correction or tempo change moves only the
target (docs/oscillator.md, "Feedback into the CPG"). With ``gain``, ``correction`` and
``tempo`` 0 the oscillator hears nothing and the reference is the planned run's, up to the
online stepper's RK4 (a test).
"""

from __future__ import annotations

import math

import casadi as ca
import mujoco
import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.motion import Motion
from cpgtool.core.reference_timeline import Segment
from cpgtool.engine.compiled import CFunction, VMFunction, compiled_callables
from cpgtool.engine.online import OnlineCPG
from cpgtool.engine.switches import STEP_IN, STEP_OUT
from cpgtool.plant.measurement import Measured
from cpgtool.plant.reference import JointReference
from cpgtool.plant.smoothstep import smoothstep
from cpgtool.runs.simulation import SimulationResult
from cpgtool.walking.control.walker_control import lever_share, ramped_share
from cpgtool.walking.model import BipedModel
from cpgtool.walking.walks.walking_view import double_support_left, gait_phase

#: a foot whose measured normal force rises past this fraction of the robot's weight lands
TOUCHDOWN_FRACTION = 0.1
#: s: ... for this long (a scuff or a bounce is not a touchdown)
TOUCHDOWN_HOLD = 0.02
#: a touchdown is heard only this fraction of a step time from a step boundary
TOUCHDOWN_WINDOW = 0.25
#: the touchdowns that teach the measured touchdown's lag before any reset, the memory of
#: its running mean (touchdowns), and how far (s) from it a touchdown still teaches it
LAG_TOUCHDOWNS, LAG_MEMORY, LAG_BAND = 2, 8, 0.03
#: the phase correction's search: this fraction of a step either side of the phase
TORSO_WINDOW = 0.25
#: the torso's coordinate in the paper's (theta1..theta5, theta0), and theta0 - the URDF
#: root's pitch (rad)
TORSO, TORSO_OFFSET = 5, 0.5 * math.pi
#: m: the capture point's error the tempo adaptation leaves alone (undisturbed walking
#: stays within it), and the change of the phase's rate it may make, slower and faster
TEMPO_DEADBAND, TEMPO_SLOWER, TEMPO_FASTER = 0.03, 0.5, 4.0
#: 1/s: the least phase rate the time left in a double support is computed with
MIN_PHASE_RATE = 0.05


def _plays_a_cycle(cpg: OnlineCPG) -> bool:
    """The oscillator plays a gait or a transition step (a periodic motion, not a posture)
    outside a blend: what the feedbacks act on."""
    return not cpg.in_blend and cpg.period is not None and not cpg.motion.is_constant


class ScheduleOnline:
    """A run's planned segments as calls on an :class:`OnlineCPG` (see the module
    docstring): ``requests`` are (time, what), made when the oscillator's clock reaches the
    time."""

    def __init__(self, result: SimulationResult):
        schedule, tr = result.schedule, result.trajectory
        lib, lim = schedule.library, schedule.library.limits
        n = lim.n
        x0 = np.asarray(schedule.x0, dtype=float)
        posture = Motion.constant("posture", lim.output(x0[:n], x0[n : 2 * n])[0])
        self.cpg = OnlineCPG(lim, schedule.gains, posture, state=x0)
        self.requests: list[tuple[float, tuple]] = []
        segs = tr.segments
        for i, seg in enumerate(segs):
            if seg.tempo_with_shape:
                raise CpgtoolError(
                    "the CPG in the loop plays a schedule's library gaits, transitions and "
                    "blends; a commanded gait's swing blends are not played online yet",
                    field="cpg",
                )
            if seg.switch is STEP_OUT:
                continue  # change_through makes it at the end of the transition's window
            if seg.switch is STEP_IN:
                copies = [
                    m
                    for m in lib
                    if m.transition is not None
                    and m.transition.source == segs[i - 1].motion.name
                    and m.transition.target == segs[i + 1].motion.name
                ]
                stride = segs[i - 1].played_period
                assert stride is not None
                asked = max(seg.start - stride / 4, segs[i - 1].blend_end)
                self.requests.append((asked, ("through", copies, segs[i + 1])))
                continue
            self.requests.append((seg.start, ("switch", seg)))
        self._next = 0

    def before_step(self) -> None:
        """Make the requests due at the oscillator's time."""
        cpg = self.cpg
        while self._next < len(self.requests) and cpg.t >= self.requests[self._next][0] - 1e-9:
            _, what = self.requests[self._next]
            if what[0] == "through":
                target: Segment = what[2]
                cpg.change_through(what[1], target.motion, target.period)
            else:
                seg: Segment = what[1]
                cpg.switch(
                    seg.motion,
                    seg.period,
                    blend=seg.blend,
                    align=seg.align,
                    kind=seg.switch,  # type: ignore[arg-type]
                    tempo_with_shape=seg.tempo_with_shape,
                )
            self._next += 1


def sample_functions(bm: BipedModel) -> dict[int, CFunction | VMFunction]:
    """Per stance foot, (y, ydot, yddot, stance ankle x) -> (the URDF's q, qd, qdd, the
    full-inertia zero moment point x, ankle 1's x, ankle 2's x), compiled (one call a step)."""
    n = 6
    y, yd, ydd = (ca.SX.sym(name, n) for name in ("y", "yd", "ydd"))
    x0 = ca.SX.sym("x0")
    fns = []
    names = bm.frame_names
    for stance in (1, 2):
        qp, vp, ap = bm.pinocchio_state_expression(y, yd, ydd, stance, x0)
        num, spin, den = ca.vertsplit(bm.zmp_terms_expression(y, yd, ydd, stance, x0))
        frames = bm.frame_expression(y, stance, x0)
        ankles = [frames[0, names.index(f"ankle{i}")] for i in (1, 2)]
        fns.append(
            ca.Function(
                f"online_walker_sample_{stance}",
                [y, yd, ydd, x0],
                [qp, vp, ap, ca.vertcat((num - spin) / den, *ankles)],
            )
        )
    return dict(zip((1, 2), compiled_callables("online_walker_sample", fns), strict=True))


class OnlineWalkerReference:
    """The source of a :class:`~cpgtool.walking.control.walker_control.WalkerController` that steps
    the CPG in the loop (see the module docstring). ``reference`` and ``shares`` are the
    controller's tables, written row by row; ``phi``, ``segment``, ``blend_progress`` and
    ``resets`` record the oscillator (the last: (time s, phase shift s) per reset)."""

    def __init__(
        self,
        result: SimulationResult,
        model: BipedModel,
        n_steps: int,
        dt: float,
        ramp: float,
        gain: float,
        weight: float,
        correction: float,
        tempo: float,
        plant_model,
        root_pitch: str,
    ):
        self.result = result
        self.bm = model
        self.dt = dt
        self.ramp = ramp
        self.gain = gain
        self.touchdown = TOUCHDOWN_FRACTION * weight
        self._hold = max(1, int(round(TOUCHDOWN_HOLD / dt)))
        self.windows = {
            int(b["segment"]): b.get("shape_window", [0.5, 1.0]) for b in result.trajectory.blends
        }
        N, nq, nv = n_steps, model.model.nq, model.model.nv
        self.reference = JointReference(
            dt * np.arange(N), np.zeros((N, nq)), np.zeros((N, nv)), np.zeros((N, nv))
        )
        self.shares = np.zeros(N)  # foot 1's
        self.y = np.zeros((N, 3, result.schedule.library.limits.n))  # y, ydot, yddot
        self.phi = np.zeros(N)
        self.segment = np.zeros(N, dtype=int)
        self.blend_progress = np.full(N, np.nan)
        self.stance = np.zeros(N, dtype=int)
        self.stance_x = np.zeros(N)
        self.double_support = np.zeros(N, dtype=bool)
        self.resets: list[tuple[float, float]] = []
        self.controller = None  # set by attach
        self._made = -1
        self._sample = sample_functions(model)
        self.correction = correction
        self.tempo = tempo
        m = plant_model
        pitch = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, root_pitch)
        self._pitch_q, self._pitch_v = int(m.jnt_qposadr[pitch]), int(m.jnt_dofadr[pitch])

    def attach(self, controller) -> None:
        self.controller = controller

    # -- the controller's calls

    def start(self, k: int) -> None:
        """A rollout starts at step k: the oscillator from the run's start to k as planned
        (hearing nothing: the robot starts on the reference there)."""
        self._schedule = ScheduleOnline(self.result)
        self._segment_obj: Segment | None = None
        self._seg_index = -1
        self._ds_since = math.inf
        self._landed = 0
        self._loaded = np.full(2, self._hold)  # steps each foot has been loaded for
        self._last_stance = 1
        self.resets = []
        #: per (gait, landing foot): the learned touchdown lag (s) and touchdowns heard
        self.lags: dict[tuple[str, int], list] = {}
        self._last_boundary: tuple[str, int] | None = None
        self._made = -1
        for j in range(k + 1):
            self._make(j)
        self._loaded[:] = self._hold

    def advance(self, k: int, seen: Measured) -> None:
        if k <= self._made:
            return
        self._hear(seen)
        self._correct_phase(seen)
        self._adapt_tempo()
        self._make(k)

    def _adapt_tempo(self) -> None:
        """Tempo adaptation from the capture point: the phase's rate 1 + ``tempo`` e, e the
        controller's (filtered, measured less reference) capture point error past
        TEMPO_DEADBAND, the change held to [-TEMPO_SLOWER, TEMPO_FASTER]: pushed forward,
        the step comes sooner (where the reference's own centre of pressure is at the toe
        already, as at the end of a slow step, only a sooner step catches the body);
        pushed back, later. On gaits and transition steps outside a blend."""
        cpg = self._schedule.cpg
        if self.tempo <= 0 or self.controller is None or not _plays_a_cycle(cpg):
            return
        e = float(self.controller.capture_error)
        excess = math.copysign(max(abs(e) - TEMPO_DEADBAND, 0.0), e)
        change = min(max(self.tempo * excess, -TEMPO_SLOWER), TEMPO_FASTER)
        if change != 0.0:
            cpg.shift_phase(change * self.dt)

    def _correct_phase(self, seen: Measured) -> None:
        """Phase correction from the torso: the phase of the gait whose torso angle and rate
        (theta0, theta0dot) are nearest the measured (:meth:`OnlineCPG.nearest_phase`,
        within ``TORSO_WINDOW`` of a step of the oscillator's phase); the phase moves by
        ``correction`` dt (that phase - phi) each step."""
        cpg = self._schedule.cpg
        if self.correction <= 0 or not _plays_a_cycle(cpg) or cpg.motion.transition is not None:
            return
        assert cpg.period is not None
        theta0 = seen.qpos[self._pitch_q] + TORSO_OFFSET
        best = cpg.nearest_phase(
            TORSO, theta0, seen.qvel[self._pitch_v], TORSO_WINDOW * 0.5 * cpg.period
        )
        cpg.shift_phase(self.correction * self.dt * (best - cpg.phi))

    # -- the loop

    def _hear(self, seen: Measured) -> None:
        """Phase resetting at a measured touchdown (see the module docstring)."""
        loaded = seen.feet[:, 1] > self.touchdown
        self._loaded = np.where(loaded, self._loaded + 1, 0)
        landed = np.flatnonzero(self._loaded == self._hold)  # loaded TOUCHDOWN_HOLD s now
        cpg = self._schedule.cpg
        if self.gain <= 0 or landed.size == 0 or not _plays_a_cycle(cpg):
            return
        nearest = self._nearest_boundary(cpg)
        if nearest is None:
            return
        key, at, foot, step = nearest
        late = cpg.phi - at
        if (foot - 1) not in landed or key == self._last_boundary:
            return
        if abs(late) > TOUCHDOWN_WINDOW * step:
            return
        self._last_boundary = key
        if cpg.motion.transition is not None:
            # a transition is played once: it aims at the lag its lander's touchdowns were
            # learned with in the gaits
            lag = self._foot_lag(foot)
            if lag is None:
                return
            shift = self.gain * (at + lag - cpg.phi)
            cpg.shift_phase(shift)
            self.resets.append((cpg.t, shift))
            return
        # the touchdown is measured late (the loop's delay, the force's rise): the lag of
        # undisturbed touchdowns is learned, and the reset aims at the boundary plus it
        learned = self.lags.setdefault((cpg.motion.name, foot), [0.0, 0])
        lag, heard = learned
        learning = heard < LAG_TOUCHDOWNS
        if learning or abs(late - lag) < LAG_BAND:
            learned[1] = heard + 1
            learned[0] = lag + (late - lag) / min(heard + 1, LAG_MEMORY)
        if learning:
            return
        shift = cpg.phase_reset(at + learned[0], gain=self.gain, period=step)
        self.resets.append((cpg.t, shift))

    def _nearest_boundary(self, cpg: OnlineCPG):
        """(a key, the phase, the foot that lands there, the step time) of the step boundary
        nearest the oscillator's phase: a gait's, every half stride; a transition's, where
        its window's steps after the first begin and where the window ends (its entry is the
        source's boundary); None for a transition without steps."""
        window = cpg.motion.transition
        if window is None:
            assert cpg.period is not None
            step = cpg.period / 2
            b = round(cpg.phi / step)
            foot = int(gait_phase(cpg.motion, cpg.period, (b + 1e-6) * step)[0])
            return (cpg.motion.name, b), b * step, foot, step
        if not window.stances:
            return None
        ends = (*window.step_starts[1:], window.window)
        j = int(np.argmin([abs(cpg.phi - e) for e in ends]))
        after = window.stances[j + 1] if j + 1 < len(window.stances) else None
        foot = int(after if after is not None else 3 - window.stances[j])
        return (cpg.motion.name, j), ends[j], foot, window.step_times[j]

    def _foot_lag(self, foot: int) -> float | None:
        """The mean of the touchdown lags learned for ``foot`` in the gaits played so far."""
        lags = [v[0] for (_, f), v in self.lags.items() if f == foot and v[1] >= LAG_TOUCHDOWNS]
        return float(np.mean(lags)) if lags else None

    def _make(self, k: int) -> None:
        """Row k: the oscillator stepped to tick k (row 0: its start), the stance rule, the
        URDF reference and the load share."""
        sch = self._schedule
        cpg = sch.cpg
        sch.before_step()
        if k == 0:
            n = cpg.limits.n
            x = cpg.state
            y, yd = cpg.limits.output(x[:n], x[n : 2 * n])
            out = (y, yd, np.asarray(self.result.trajectory.yddot[0]))
        else:
            out = cpg.step(self.dt, acceleration=True)
        if cpg.segment is not self._segment_obj:
            self._segment_obj = cpg.segment
            self._seg_index += 1
        self.y[k] = out
        self.phi[k], self.segment[k] = cpg.phi, self._seg_index
        seg = cpg.segment
        assert seg is not None
        sigma = (cpg.t - seg.start) / seg.blend if cpg.in_blend and seg.blend > 0 else math.nan
        self.blend_progress[k] = sigma
        stance, ds, left, length = self._stance_rule(k, seg, sigma)
        x0 = 0.0 if k == 0 else float(self.stance_x[k - 1])
        if k > 0 and stance != self.stance[k - 1]:
            # the new stance ankle, seen from the old stance foot
            x0 = float(self._evaluate(out, int(self.stance[k - 1]), x0)[3][stance])
        self.stance[k], self.stance_x[k], self.double_support[k] = stance, x0, ds
        q, qd, qdd, zmp_ankles = self._evaluate(out, stance, x0)
        ref = self.reference
        ref.q[k], ref.qd[k], ref.qdd[k] = q, qd, qdd
        # the phase's rate turns the phase left in the double support into time
        rate = (self.phi[k] - self.phi[k - 1]) / self.dt if k > 0 else 1.0
        left = left / max(rate, MIN_PHASE_RATE)
        self.shares[k] = self._share(k, zmp_ankles, stance, ds, left, length)
        self._made = k
        if self.controller is not None:
            self.controller.shares[k] = (self.shares[k], 1 - self.shares[k])
            self.controller.fill_row(k)

    def _evaluate(self, out, stance: int, x0: float):
        fn = self._sample[stance]
        for buf, v in zip(fn.inputs, (*out, x0), strict=True):
            buf[:] = v
        fn()
        return fn.outputs

    def _stance_rule(self, k: int, seg: Segment, sigma: float):
        """(stance foot, double support, phase s left in it, its length) at row k: the
        walking view's rule for the segment's motion, or inside a blend into a posture the
        source gait's while it still plays, then its last stance foot alone."""
        phi = self.phi[k]
        ph = gait_phase(seg.motion, seg.period, phi)
        motion, period = seg.motion, seg.period
        if ph is None:
            i = self.segment[k]
            prev = self.result.trajectory.segments[i - 1] if i > 0 else None
            stance, ds = self._last_stance, True
            if prev is not None and not prev.motion.is_constant and np.isfinite(sigma):
                if sigma < self.windows.get(int(i), [0.0, 1.0])[0]:
                    ph = gait_phase(prev.motion, prev.period, phi)
                    motion, period = prev.motion, prev.period
                else:
                    stance, ds = self._last_stance, False
        if ph is None:  # a posture, or its last stance foot placing the other
            return stance, ds, (math.inf if ds else 0.0), (math.inf if ds else 0.0)
        stance, ds = int(ph[0]), bool(ph[1])
        self._last_stance = stance
        left, length = double_support_left(motion, period, phi) if ds else (0.0, 0.0)
        return stance, ds, left, length

    def _share(
        self, k: int, zmp_ankles, stance: int, ds: bool, left: float, length: float
    ) -> float:
        """Foot 1's load share at row k (see
        :func:`cpgtool.walking.control.walker_control.load_shares`): ``left`` is the time left
        in the double support, ``length`` its planned length."""
        if not ds:
            self._ds_since = math.inf
            return 1.0 if stance == 1 else 0.0
        if k == 0:  # the run starts in a double support: nothing landed
            self._ds_since, self._landed = math.inf, 0
        elif not self.double_support[k - 1]:  # a double support begins: a foot landed
            self._ds_since, self._landed = 0.0, 3 - int(self.stance[k - 1])
        elif np.isfinite(self._ds_since):
            self._ds_since += self.dt
        zmp, a1, a2 = (float(v) for v in zmp_ankles)
        s1 = float(lever_share(zmp, a1, a2))
        since = self._ds_since
        total = since + left if np.isfinite(since) else length
        T = min(self.ramp, 0.5 * total) if np.isfinite(total) else self.ramp
        if np.isfinite(since) and self._landed:
            cap = float(smoothstep(np.array(since / T))) if T > 0 else 1.0
            s1 = float(ramped_share(s1, cap, self._landed))
        if np.isfinite(left):  # the other foot lifts when it ends
            cap = float(smoothstep(np.array(left / T))) if T > 0 else 1.0
            s1 = float(ramped_share(s1, cap, 3 - stance))
        return s1
