"""A walker's joint controller: PD on every actuated joint around the reference, plus the
joint torques of the reference's inverse dynamics with the ground reaction shared between
the feet, plus torso-pitch stabilisation through the hips of the loaded legs.

* **Load shares.** Per sample, each foot's share of the weight, s_1 + s_2 = 1: 1 for the only
  foot down; in double support the lever rule on the reference's zero moment point between
  the two ankles (fading to an equal split when they are closer than ``LEVER_GAP``), held
  continuous where a foot lands (its share ramps up from 0) or lifts (ramps down to 0) over
  ``ramp`` s (at most half the double-support interval) by quintic smoothsteps.
* **Feedforward.** RNEA of the floating model along the reference gives the generalised
  forces; the feet's planar ground wrenches w_i = (F_x, F_z, M_y) at the ankles are the
  least-squares solution, weighted by the shares (sum_i |w_i|^2_W / s_i with moments scaled
  by a foot's half length), that leaves the unactuated root with no force; what remains on
  the joints is the feedforward.
* **Torso.** The torso's pitch error (measured minus reference, and its rate) times
  (``torso_kp``, ``torso_kd``) is added to each hip in proportion to its leg's share: a hip
  torque turns the torso the other way, so the loaded legs hold it upright.
* **Stance and swing gains** (explicit servo). A leg's joints use the schedule's gains in
  proportion to its foot's share and their swing gains for the rest: the same gains scaled
  down where needed so that the joint's servo, on the least inertia it has along the run,
  stays stable with a gain margin of 2 at the loop's delay, and the leg's joints together
  too (:func:`cpgtool.plant.servo_gains.swing_stable_scale`). A light foot swinging in the air
  cannot take the stiffness that holds the robot up on it.
* **Mass feedback** (``weight_feedback``). Inverse dynamics is linear in the bodies'
  masses and inertias, so the feedforward is the sum of the body (the root's link) and the
  limbs' parts, each computed with the other's inertias zeroed; their scales (s_b, s_l) are
  estimated online (:class:`MassEstimate`) from the feet's measured ground forces: what the
  forces give the root, sum_i J_i(x_cop)^T f_i, against the root rows of the two parts'
  inverse dynamics at the measured state (the acceleration from two consecutive measured
  rates: the ground forces are the real robot's momentum, not the plan's). Least squares
  forgetting over MASS_MEMORY s, with a weak prior on s_b - s_l: where the gait cannot tell
  the two apart (standing still) the estimate is a uniform scale, the measured weight. A
  robot uniformly off its model's mass and one whose body alone is (a heavier torso,
  lighter legs) both get their feedforward.
  That feedforward is then scaled by the measured normal force over the one expected at the
  estimated masses (the tick's load ratio, :meth:`WalkerController._tick_function`), which
  keeps each stance foot's centre of pressure where the plan puts it.
* **Ankles held to their soles** (explicit servo). A loaded foot's ankle torque is clipped to
  the ground moment its measured normal force can carry with the centre of pressure
  ``ankle_margin`` inside the sole (the tick's ankle hold).
* **Capture point feedback** (``cop_feedback``). The measured instantaneous capture point
  against the reference's, relative to the loaded ankles
  (:class:`cpgtool.walking.control.capture_point.CapturePoint`), filtered over CAPTURE_FILTER, moves
  each loaded foot's centre of pressure by ``cop_feedback`` times its error
  (the tick's centre of pressure shift), before the ankles are held to their soles: the
  ankle strategy, acting from the first measured step after a push.
* **The swinging foot held in the world** (``swing_feedback``). The swinging leg's setpoint
  corrected so that its foot keeps the reference's height above the floor and pitch when
  the body is tilted or lowered (:class:`cpgtool.walking.control.swing_foot.SwingFootHold`):
  no early strike of a low swing after a push.
* **Step adjustment** (``step_feedback``, off by default: docs/closed_loop.md, item 10).
  A foot the reference has lifted lands
  ``step_feedback`` times the capture point's error further along the floor (held to
  MAX_STEP_SHIFT), through the same hold (the tick's step shift): pushed
  forward, a longer step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import mujoco
import numpy as np
import pinocchio as pin

from cpgtool.engine.compiled import CFunction, VMFunction, compiled_callables
from cpgtool.engine.row_map import RowMap
from cpgtool.plant.controller_tick import TICK_NAME, ControllerTick
from cpgtool.plant.measurement import Measured
from cpgtool.plant.mujoco_model import Plant
from cpgtool.plant.native_rollout import TickCall
from cpgtool.plant.reference import JointReference
from cpgtool.plant.smoothstep import smoothstep
from cpgtool.robots.dynamics import CasadiDynamics, model_fingerprint
from cpgtool.robots.kinematics import CasadiKinematics
from cpgtool.walking.control.capture_point import CapturePoint
from cpgtool.walking.control.swing_foot import SwingFootHold

#: m: below this distance between the ankles the lever rule fades to an equal split
LEVER_GAP = 0.05


def lever_share(cop, ankle1, ankle2):
    """Foot 1's share by the lever rule on the point ``cop`` between the ankles: (ankle2 -
    cop) / gap, regularised so that feet side by side share equally, in [0, 1]."""
    gap, mid = ankle2 - ankle1, 0.5 * (ankle1 + ankle2)
    return np.clip(0.5 + (mid - cop) * gap / (gap**2 + LEVER_GAP**2), 0.0, 1.0)


def ramped_share(share, cap, foot: int):
    """Foot 1's ``share`` with foot ``foot``'s load held under ``cap`` (a landing foot's
    ramp up, a lifting foot's ramp down)."""
    return np.minimum(share, cap) if foot == 1 else np.maximum(share, 1 - cap)


def load_shares(
    t: np.ndarray,
    stance: np.ndarray,
    double_support: np.ndarray,
    cop: np.ndarray,
    ankle1: np.ndarray,
    ankle2: np.ndarray,
    ramp: float = 0.25,
) -> np.ndarray:
    """(N,): foot 1's share of the weight (foot 2 carries the rest); see module docstring."""
    share = np.where(stance == 1, 1.0, 0.0)
    lever = lever_share(cop, ankle1, ankle2)
    edges = np.flatnonzero(np.diff(np.r_[0, double_support.astype(int), 0]))
    N = t.size
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        rows = np.arange(a, b)
        s1 = lever[rows].copy()
        T = min(ramp, 0.5 * (t[b - 1] - t[a])) if b - 1 > a else 0.0
        if a > 0:  # a foot landed at a: the one not standing before
            landed = 3 - stance[a - 1]
            cap = smoothstep((t[rows] - t[a]) / T) if T > 0 else np.ones(rows.size)
            s1 = ramped_share(s1, cap, landed)
        if b < N:  # a foot lifts after b - 1: the one not standing then
            lifted = 3 - stance[b]
            cap = smoothstep((t[b - 1] - t[rows]) / T) if T > 0 else np.ones(rows.size)
            s1 = ramped_share(s1, cap, lifted)
        share[rows] = s1
    return share


@dataclass(frozen=True)
class TorsoGains:
    kp: float = 400.0  # N m / rad
    kd: float = 40.0  # N m s / rad


class WalkerController:
    """See the module docstring. ``reference`` is in the plant's coordinates (root, then the
    actuated joints); ``shares`` is (N,) foot 1's load share, for feet in ``plant.feet``
    order.

    The controller reads, per step k, row k of its tables (the reference, the shares, the
    feedforward's two parts, the loads the feet should carry, the stance ankles' inverse
    dynamics and the gains). Without a ``source`` every row is made here from the whole
    reference; with one (the CPG in the loop, :mod:`cpgtool.walking.closed_loop.online_walker`) the
    source writes row k of ``reference`` and ``shares`` from what the robot measures when
    step k comes, then calls :meth:`fill_row`."""

    def __init__(
        self,
        plant: Plant,
        model: pin.Model,
        reference: JointReference,
        shares: np.ndarray,
        torso: TorsoGains = TorsoGains(),
        foot_half_length: float = 0.15,
        swing_scale: np.ndarray | None = None,
        weight_feedback: bool = False,
        soles: tuple[tuple[float, float], ...] | None = None,
        ankle_margin: float | None = None,
        source=None,
        cop_feedback: float = 0.0,
        swing_feedback: float = 0.0,
        capture_point: bool = False,
        step_feedback: float = 0.0,
    ):
        self.plant = plant
        self.reference = reference
        self.shares = np.stack([shares, 1 - shares], axis=1)
        m = plant.model
        N, n_joints = reference.t.size, len(plant.actuated)
        # the feedforward in two parts, the body's and the limbs' (linear in the inertias)
        part_models = body_and_limbs(model, plant.root[-1])
        self.parts = np.zeros((N, n_joints, 2))
        # each part's normal force along the reference (N, 2): the load the feet should
        # measure at the estimated masses
        self._part_loads = np.zeros((N, 2))
        g = float(np.linalg.norm(model.gravity.linear))
        self._weights = np.array([g * sum(i.mass for i in p.inertias) for p in part_models])
        self._load_gain = plant.timestep / LOAD_TIME_CONSTANT
        # the stance ankles' torques held to what their feet can carry (explicit servo)
        legs = leg_joints(model, plant)
        # per leg, its joints' pinocchio velocity indices (the ankle first)
        leg_dofs = [
            np.array([model.joints[model.getJointId(plant.actuated[a])].idx_v for a in leg])
            for leg in legs
        ]
        self._ankles = [leg[0] for leg in legs]
        self._ankle_dofs = [int(dofs[0]) for dofs in leg_dofs]
        self._rnea_ankles = np.zeros((N, len(self._ankles), 2))
        self._ankle_limit = None
        self._moment_sign = np.array(_moment_signs(model, plant, reference.q[0], self._ankles))
        if plant.explicit and soles is not None and ankle_margin is not None:
            self._ankle_limit = (self._moment_sign, np.array(soles), ankle_margin)
        #: per foot (heel, toe): how far the sole reaches behind and ahead of the ankle
        self._soles = np.zeros((len(plant.feet), 2)) if soles is None else np.array(soles)
        self.cop_feedback = cop_feedback
        # the capture point is measured for the ankles' feedback, or (``capture_point``)
        # for the source's (the CPG in the loop's tempo)
        self._measured = cop_feedback > 0 or capture_point or step_feedback > 0
        self._capture_gain = plant.timestep / (CAPTURE_FILTER + plant.timestep)
        self.step_feedback = step_feedback
        self._swing_feedback = swing_feedback
        self._weight_feedback = weight_feedback
        pitch = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, plant.root[-1])
        self._pitch_q, self._pitch_v = int(m.jnt_qposadr[pitch]), int(m.jnt_dofadr[pitch])
        h1, h2 = (leg[-1] for leg in legs)
        self._hips = (h1, h2)
        self._torso = torso
        # per actuated joint, the foot of its leg: stance gains in proportion to its share,
        # swing gains (the plant's times swing_scale) for the rest
        leg = np.full(n_joints, -1)
        for i, joints in enumerate(legs):
            leg[joints] = i
        if np.any(leg < 0):
            raise ValueError("every actuated joint of a walker must move one leg")
        self._leg = leg
        #: per joint, its swing gains over its stance gains, where any is below 1 (the
        #: implicit servo keeps MuJoCo's own gains)
        self._swing = None
        if plant.explicit and swing_scale is not None and np.any(swing_scale < 1):
            self._swing = np.asarray(swing_scale, dtype=float)
        self.source = source
        key = (
            model_fingerprint(model),
            foot_half_length,
            plant.timestep,
            plant.actuated,
            plant.root,
            tuple(plant.feet),
            m.nq,
            m.nv,
            tuple(plant.qpos_index),
            tuple(plant.dof_index),
            self._soles.tobytes(),
            self._moment_sign.tobytes(),
        )
        built = _BUILT.get(key)
        if built is None:
            # what depends on the robot alone: built once per process (0.4 s of CasADi's
            # symbolic work; a robustness study makes a controller per case)
            self._capture = CapturePoint(model, tuple(plant.feet))
            self._swing_hold = SwingFootHold(model, tuple(plant.feet), leg_dofs, swing_feedback)
            self.masses = MassEstimate(part_models, plant.feet, len(plant.root), plant.timestep)
            splits = [
                self._split_function(part, foot_half_length, p)
                for p, part in enumerate(part_models)
            ]
            # one row of both parts (inverse dynamics through the split) as generated code: a
            # block of rows at a time for the whole reference, one row a step for a source's
            # (the CPG in the loop's)
            rows = _rows_function(
                [
                    _row_function(part, split, self._ankle_dofs, i)
                    for i, (part, split) in enumerate(zip(part_models, splits, strict=True))
                ]
            )
            built = _Built(
                self._capture,
                self._swing_hold.function,
                self.masses,
                rows,
                self._tick_function(),
            )
            _BUILT[key] = built
        else:
            self._capture, self.masses = built.capture, built.masses
            self._swing_hold = SwingFootHold(
                model, tuple(plant.feet), leg_dofs, swing_feedback, function=built.swing
            )
        self._tick = ControllerTick(
            "walker_controller",
            built.tick,
            np.zeros((N, self._row_width)),
            self._parameters(plant, torso),
            np.zeros(STATE_SIZE + model.nq + model.nv),
        )
        #: the step from Python (compiled at its first use)
        self.tick_call = TickCall(self._tick)
        if source is None:
            if built.blocks is None:
                built.blocks = RowMap("walker_feedforward_rows", built.rows)
            self._row_blocks = built.blocks
            self.fill(np.arange(N))
        else:
            if built.splits is None:
                (built.splits,) = compiled_callables("walker_feedforward_row", [built.rows])
            self._row_split = built.splits
        self._reset_state()

    @property
    def feedforward(self) -> np.ndarray:
        """(N, joints): the feedforward at the model's masses."""
        return self.parts.sum(axis=-1)

    def fill_row(self, k: int) -> None:
        """:meth:`fill` for row k alone, one compiled call (a source's step)."""
        ref, fn = self.reference, self._row_split
        fn.inputs[0][:], fn.inputs[1][:], fn.inputs[2][:] = ref.q[k], ref.qd[k], ref.qdd[k]
        fn.inputs[3][:] = self.shares[k]
        fn()
        self.parts[k] = fn.outputs[0].reshape(-1, 2)
        self._part_loads[k] = fn.outputs[1]
        self._rnea_ankles[k] = fn.outputs[2].reshape(-1, 2)
        self._pack(k)

    def fill(self, rows: np.ndarray) -> None:
        """Make the tables' ``rows`` (indices) from the same rows of the reference and the
        shares, a block of rows a generated call."""
        ref = self.reference
        joints, loads, ankles = self._row_blocks.along(
            ref.q[rows], ref.qd[rows], ref.qdd[rows], self.shares[rows]
        )
        self.parts[rows] = joints.reshape(rows.size, -1, 2)
        self._part_loads[rows] = loads
        self._rnea_ankles[rows] = ankles.reshape(rows.size, -1, 2)
        self._pack(rows)

    def _split_function(self, model, half_length, index: int) -> ca.Function:
        """(q, tau, shares) -> (joint torques, the feet's wrenches): the generalised forces
        tau less the feet's planar ground wrenches (F_x, F_z, M_y at each foot frame) that
        leave the root with no force, least squares weighted by the shares."""
        n_root, feet = len(self.plant.root), list(self.plant.feet)
        kin = CasadiKinematics(model)
        q = ca.SX.sym("q", model.nq)
        tau = ca.SX.sym("tau", model.nv)
        share = ca.SX.sym("share", len(feet))
        Js = [kin.jacobian(q, foot)[[0, 2, 4], :] for foot in feet]
        A = ca.horzcat(*[J[:, :n_root].T for J in Js])
        W = ca.vertcat(*[share[i] * ca.DM([1.0, 1.0, half_length**2]) for i in range(len(feet))])
        AW = A * ca.repmat(W.T, n_root, 1)
        wrench = W * (A.T @ ca.solve(AW @ A.T, tau[:n_root]))
        rest = tau
        for i, J in enumerate(Js):
            rest = rest - J.T @ wrench[3 * i : 3 * i + 3]
        return ca.Function(f"ground_wrench_split_{index}", [q, tau, share], [rest[n_root:], wrench])

    @property
    def weight_ratio(self) -> float:
        """The estimated weight over the model's."""
        return float(self.mass_scale @ self._weights / self._weights.sum())

    @property
    def mass_scale(self) -> np.ndarray:
        """The estimated scales (s_b, s_l) of the body's and the limbs' masses."""
        return self._tick.state[0:2]

    @property
    def load_ratio(self) -> float:
        """The filtered measured normal force over the expected one."""
        return float(self._tick.state[_LOAD_RATIO])

    @property
    def capture_error(self) -> float:
        """The filtered capture point error (m) of the last step."""
        return float(self._tick.state[_CAPTURE_ERROR])

    @property
    def native_tick(self) -> TickCall | None:
        """The tick where it is the whole step: with a source (the CPG in the loop) each
        step's row is written from Python first, so that loop stays in Python."""
        return self.tick_call if self.source is None else None

    def _reset_state(self) -> None:
        """The tick's memory at the start of a rollout: the masses the model's until
        measured, their information the prior's, no load or capture error, no foot lifted."""
        state = self._tick.state
        state[:] = 0.0
        state[0:2] = 1.0
        prior = self.masses.prior
        state[2:6] = prior.ravel(order="F")
        state[6:8] = prior @ np.ones(2)
        state[_LOAD_RATIO] = 1.0

    def initial_state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        self._reset_state()
        if self.source is not None:
            self.source.start(k)  # the reference up to step k, as planned
        return self.reference.q[k].copy(), self.reference.qd[k].copy()

    def apply(self, k: int, seen: Measured, ctrl: np.ndarray) -> None:
        if self.source is not None:
            self.source.advance(k, seen)  # row k from what the robot measures (fill_row)
        self.tick_call(k, seen.qpos, seen.qvel, seen.feet, ctrl)

    @property
    def _row_width(self) -> int:
        nq, nv, nj = self.reference.q.shape[1], self.reference.qd.shape[1], self._leg.size
        return nq + nv + 2 + 2 * nj + 2 + 4

    def _pack(self, rows) -> None:
        """The tick's table at ``rows`` (indices, or one step) from the controller's tables:
        the reference (q, qd), the shares, the two parts of the feedforward, their loads and
        the ankles' inverse dynamics."""
        ref, table = self.reference, self._tick.table
        parts = (ref.q, ref.qd, self.shares, self.parts, self._part_loads, self._rnea_ankles)
        one = np.isscalar(rows) or np.ndim(rows) == 0
        for part, (a, b) in zip(parts, self._pack_columns, strict=True):
            if one:
                table[rows, a:b] = part[rows].ravel()
            else:
                table[rows, a:b] = part[rows].reshape(len(rows), b - a)

    @property
    def _pack_columns(self) -> list[tuple[int, int]]:
        """The table's columns of each of _pack's parts."""
        if not hasattr(self, "_columns"):
            widths = [
                int(np.prod(a.shape[1:]))
                for a in (
                    self.reference.q,
                    self.reference.qd,
                    self.shares,
                    self.parts,
                    self._part_loads,
                    self._rnea_ankles,
                )
            ]
            ends = np.cumsum([0, *widths])
            self._columns = [(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:], strict=True)]
        return self._columns

    def _parameters(self, plant: Plant, torso: TorsoGains) -> np.ndarray:
        """The tick's parameters, in :data:`PARAMETERS`' order, then per joint the servo's
        kp, kd and the swing gains' scale."""
        n_joints = self._leg.size
        values = {
            "torso_kp": torso.kp,
            "torso_kd": torso.kd,
            "weight_feedback": float(self._weight_feedback),
            "cop_feedback": self.cop_feedback,
            "step_feedback": self.step_feedback,
            "swing_feedback": self._swing_feedback,
            "swing_hold": float(self._swing_feedback > 0 or self.step_feedback > 0),
            "ankle_limit": float(self._ankle_limit is not None),
            "capture_point": float(self._measured),
            "explicit": float(plant.explicit),
            "load_gain": self._load_gain,
            "capture_gain": self._capture_gain,
            "ankle_margin": (
                ANKLE_MARGIN_DEFAULT if self._ankle_limit is None else self._ankle_limit[2]
            ),
            "swing_gains": float(self._swing is not None),
        }
        swing = np.ones(n_joints) if self._swing is None else self._swing
        return np.concatenate([[values[k] for k in PARAMETERS], plant.kp, plant.kd, swing])

    def _tick_function(self) -> ca.Function:
        """(qpos, qvel, feet, row, parameters, state) -> (ctrl, state): one step of the
        controller (the module docstring, in the order it is listed there), every branch an
        ``if_else`` on the measured signals or on a parameter."""
        p, m = self.plant, self.plant.model
        nq, nv = self.reference.q.shape[1], self.reference.qd.shape[1]
        nj, nf = self._leg.size, len(p.feet)
        qpos, qvel = ca.SX.sym("qpos", m.nq), ca.SX.sym("qvel", m.nv)
        feet = ca.SX.sym("feet", 3 * nf)
        row = ca.SX.sym("row", self._row_width)
        par = ca.SX.sym("parameters", len(PARAMETERS) + 3 * nj)
        state = ca.SX.sym("state", STATE_SIZE + nq + nv)
        at = iter(np.cumsum([0, nq, nv, 2, 2 * nj, 2, 4]))
        cut = [int(v) for v in at]
        q_ref, qd_ref, share, parts, part_loads, rnea_ankles = (
            row[a:b] for a, b in zip(cut[:-1], cut[1:], strict=True)
        )
        parts = ca.reshape(parts, 2, nj).T  # row-major (joints, 2)
        rnea_ankles = ca.reshape(rnea_ankles, 2, nf).T
        (
            torso_kp,
            torso_kd,
            weight_on,
            cop_fb,
            step_fb,
            swing_gain,
            hold_on,
            ankle_on,
            capture_on,
            explicit,
            load_gain,
            capture_gain,
            margin,
            swing_on,
        ) = (par[i] for i in range(len(PARAMETERS)))
        kp0, kd0, swing = (
            par[len(PARAMETERS) + i * nj : len(PARAMETERS) + (i + 1) * nj] for i in range(3)
        )
        # each joint's gains: its leg's stance gains in proportion to the foot's share, the
        # swing gains for the rest
        load = ca.vertcat(*[share[int(leg)] for leg in self._leg])
        gain_scale = load + (1 - load) * swing
        kp = ca.if_else(swing_on > 0, kp0 * gain_scale, kp0)
        kd = ca.if_else(swing_on > 0, kd0 * gain_scale, kd0)
        scale, info, vector = state[0:2], ca.reshape(state[2:6], 2, 2), state[6:8]
        started, load_ratio, capture_error = state[8], state[_LOAD_RATIO], state[_CAPTURE_ERROR]
        lifted = state[11:13]
        q0, v0 = state[STATE_SIZE : STATE_SIZE + nq], state[STATE_SIZE + nq :]
        fz = [feet[3 * i + 1] for i in range(nf)]
        pq, pv = self._pitch_q, self._pitch_v
        u = torso_kp * (qpos[pq] - q_ref[pq]) + torso_kd * (qvel[pv] - qd_ref[pv])
        # the masses: one least-squares step from the previous sample and the feet's forces
        forces = ca.horzcat(
            *[
                ca.if_else(
                    ca.logic_and(fz[i] > 1e-9, ca.fabs(feet[3 * i + 2]) < ca.inf),
                    feet[3 * i : 3 * i + 3],
                    ca.DM.zeros(3),
                )
                for i in range(nf)
            ]
        )
        new_info, new_vector, estimate = self.masses.function(q0, v0, qvel, forces, info, vector)
        update = ca.logic_and(weight_on > 0, started > 0)
        info = ca.if_else(update, new_info, info)
        vector = ca.if_else(update, new_vector, vector)
        finite = ca.logic_and(ca.fabs(estimate[0]) < ca.inf, ca.fabs(estimate[1]) < ca.inf)
        lo, hi = MASS_SCALE_RANGE
        scale = ca.if_else(ca.logic_and(update, finite), ca.fmin(ca.fmax(estimate, lo), hi), scale)
        started = ca.if_else(weight_on > 0, 1.0, started)
        # the feedforward at the estimated masses, times the feet's measured normal force
        # over the one the reference gives at those masses, filtered over LOAD_TIME_CONSTANT:
        # where the robot presses on the floor harder or softer than planned (its vertical
        # motion off the plan's), each stance ankle's moment moves with its load, so the
        # centre of pressure stays where the reference puts it (alone, at the model's
        # masses, it was the weight feedback of earlier versions: exact only for a uniform
        # mass error)
        tau_fed = parts[:, 0] * scale[0] + parts[:, 1] * scale[1]
        expected = part_loads[0] * scale[0] + part_loads[1] * scale[1]
        measured = sum(fz[1:], fz[0])
        ratio = ca.fmin(ca.fmax(measured / expected, 1 / MAX_LOAD_RATIO), MAX_LOAD_RATIO)
        adapted = ca.if_else(
            expected > MIN_LOAD, load_ratio + load_gain * (ratio - load_ratio), load_ratio
        )
        load_ratio = ca.if_else(weight_on > 0, adapted, load_ratio)
        tau = ca.if_else(weight_on > 0, tau_fed * load_ratio, parts[:, 0] + parts[:, 1])
        # the torso through the loaded hips
        h1, h2 = self._hips
        tau[h1] = tau[h1] + share[0] * u
        tau[h2] = tau[h2] + share[1] * u
        q, qd = qpos[list(p.qpos_index)], qvel[list(p.dof_index)]
        # the capture point's error, filtered; each loaded foot (measured to carry more than
        # ANKLE_LOAD, its share at least MIN_ANKLE_SHARE) has its centre of pressure moved by
        # cop_feedback times the error (held to MAX_COP_SHIFT): the ankle torque sign * shift
        # * F_z (the moment sign as in the ankle hold below)
        error = self._capture.error_function(share, q_ref, qd_ref, qpos, qvel)
        capture_error = ca.if_else(
            capture_on > 0, capture_error + capture_gain * (error - capture_error), capture_error
        )
        loaded = [ca.logic_and(fz[i] > ANKLE_LOAD, share[i] >= MIN_ANKLE_SHARE) for i in range(nf)]
        shift = ca.fmin(ca.fmax(cop_fb * capture_error, -MAX_COP_SHIFT), MAX_COP_SHIFT)
        for i, a in enumerate(self._ankles):
            moved = tau[a] + self._moment_sign[i] * shift * fz[i]
            tau[a] = ca.if_else(ca.logic_and(cop_fb > 0, loaded[i]), moved, tau[a])
        # the swinging foot held in the world, moved by the step adjustment: per foot, how far
        # (m, world x) it lands further along the floor than the reference's, step_feedback
        # times the capture point's error (held to MAX_STEP_SHIFT), for a foot the reference
        # has lifted (above LIFTED_HEIGHT) until it carries its whole share again, faded in
        # proportion to the share it carries (a landed foot takes its load, and its shift
        # fades, over the load share's ramp)
        stepping = step_fb > 0
        lifted = ca.if_else(stepping, lifted * (share < 1.0), lifted)
        step = ca.fmin(ca.fmax(step_fb * capture_error, -MAX_STEP_SHIFT), MAX_STEP_SHIFT)
        step_shift = ca.if_else(stepping, lifted * (1.0 - share) * step, ca.DM.zeros(nf))
        setpoint, heights = self._swing_hold.function(q_ref, qpos, step_shift, swing_gain)
        q_set = ca.if_else(hold_on > 0, setpoint, q_ref)
        raised = ca.fmax(lifted, heights > LIFTED_HEIGHT)
        lifted = ca.if_else(stepping, raised, lifted)
        q_set, qd_set = q_set[list(p.qpos_index)], qd_ref[list(p.dof_index)]
        # the servo: explicit torques with each loaded foot's ankle torque clipped to the
        # ground moment its measured normal force can carry with the centre of pressure
        # ankle_margin inside the sole (the moment the ankle torque asks of the ground is
        # (RNEA_ankle - tau_ankle) / s, s the split's sign, and a vertical force F_z at d
        # ahead of the ankle on the sole's plane has the moment -d F_z); or the implicit
        # servo's command
        total = tau + kp * (q_set - q) + kd * (qd_set - qd)
        ankle_rnea = rnea_ankles[:, 0] * scale[0] + rnea_ankles[:, 1] * scale[1]
        for i, a in enumerate(self._ankles):
            heel, toe = self._soles[i]
            sign = self._moment_sign[i]
            moment = (ankle_rnea[i] - total[a]) / sign
            held = ca.fmin(ca.fmax(moment, -(toe - margin) * fz[i]), (heel - margin) * fz[i])
            total[a] = ca.if_else(
                ca.logic_and(ankle_on > 0, loaded[i]), ankle_rnea[i] - sign * held, total[a]
            )
        ctrl = ca.if_else(explicit > 0, total, q_set + (tau + kd * qd_set) / kp)
        next_state = ca.vertcat(
            scale, ca.vec(info), vector, started, load_ratio, capture_error, lifted, qpos, qvel
        )
        return ca.Function(TICK_NAME, [qpos, qvel, feet, row, par, state], [ctrl, next_state])


@dataclass
class _Built:
    """A walker controller's functions for one robot (see :data:`_BUILT`)."""

    capture: CapturePoint
    swing: ca.Function
    masses: MassEstimate
    rows: ca.Function
    tick: ca.Function
    blocks: RowMap | None = None  # the rows' compiled blocks, once asked for
    splits: CFunction | VMFunction | None = None  # the rows compiled one at a time


#: per robot structure (the model's fingerprint, the plant's coordinates, feet and soles), the
#: controller's generated functions, their compiled forms once made
_BUILT: dict[tuple, _Built] = {}


#: the walker tick's parameters (then per joint kp, kd and the swing scale): the torso's
#: gains, each feedback's factor or switch (0 or 1), the filters' gains, the ankle margin
PARAMETERS = (
    "torso_kp",
    "torso_kd",
    "weight_feedback",
    "cop_feedback",
    "step_feedback",
    "swing_feedback",
    "swing_hold",
    "ankle_limit",
    "capture_point",
    "explicit",
    "load_gain",
    "capture_gain",
    "ankle_margin",
    "swing_gains",
)

#: the tick's memory: scale (2), information (4), vector (2), started, load ratio, capture
#: error, lifted (2); then the previous sample's qpos and qvel
STATE_SIZE = 13
_LOAD_RATIO, _CAPTURE_ERROR = 9, 10
#: m: the ankle margin the tick's code carries where the ankle limit is off (unused there)
ANKLE_MARGIN_DEFAULT = 0.01


def _row_function(part: pin.Model, split: ca.Function, ankle_dofs, index: int) -> ca.Function:
    """(q, qd, qdd, shares) -> (joint feedforward, the feet's total normal force, the ankles'
    generalised forces) of one part at one row: its inverse dynamics
    (:class:`~cpgtool.robots.dynamics.CasadiDynamics`) through the ground-wrench split, what
    :meth:`WalkerController.fill` computes for a whole reference with pinocchio's RNEA."""
    q = ca.SX.sym("q", part.nq)
    qd = ca.SX.sym("qd", part.nv)
    qdd = ca.SX.sym("qdd", part.nv)
    shares = ca.SX.sym("shares", split.size1_in(2))
    tau = CasadiDynamics(part).inverse_dynamics(q, qd, qdd)
    joints, wrench = split(q, tau, shares)
    load = ca.sum1(wrench[1::3])
    return ca.Function(
        f"feedforward_row_{index}", [q, qd, qdd, shares], [joints, load, tau[list(ankle_dofs)]]
    )


def _rows_function(rows: list[ca.Function]) -> ca.Function:
    """The parts' rows (:func:`_row_function`) as one function of (q, qd, qdd, shares): per
    joint its parts' feedforward, the parts' loads, per ankle its parts' generalised force,
    each part side by side (row by row: the tables' (joints, parts) layout)."""
    args = [ca.SX.sym(rows[0].name_in(i), rows[0].sparsity_in(i)) for i in range(4)]
    out = [fn.call(args) for fn in rows]
    joints = ca.horzcat(*[o[0] for o in out])
    ankles = ca.horzcat(*[o[2] for o in out])
    loads = ca.vertcat(*[o[1] for o in out])
    return ca.Function("feedforward_rows", args, [ca.vec(joints.T), loads, ca.vec(ankles.T)])


#: m: the most the capture point's error moves a swinging foot along the floor
MAX_STEP_SHIFT = 0.3
#: m: a foot the reference lifts this high swings (its step may be adjusted)
LIFTED_HEIGHT = 0.02
#: s: the first-order filter on the measured capture point's error (encoder noise)
CAPTURE_FILTER = 0.01
#: m: the most the capture point feedback moves a foot's centre of pressure
MAX_COP_SHIFT = 0.2
#: N: a foot measured to carry more than this has its ankle torque held to its sole
ANKLE_LOAD = 50.0
#: ... and whose load share is at least this
MIN_ANKLE_SHARE = 0.05
#: s: the filter on the measured load that scales the feedforward
LOAD_TIME_CONSTANT = 0.5
#: N: below this total reference normal force the load is not compared
MIN_LOAD = 20.0
#: the most the measured load may scale the feedforward by (and 1 / this the least)
MAX_LOAD_RATIO = 2.0
#: s: how long the mass estimate remembers (the forgetting of its least squares)
MASS_MEMORY = 2.0
#: m: the moment row of the root's equations is divided by this (a foot's length), so a
#: newton and a newton-metre weigh alike
MOMENT_ARM = 0.3
#: the prior on s_b - s_l, as so many samples of the weight's own information
MASS_PRIOR_SAMPLES = 0.5
#: the range of each estimated scale
MASS_SCALE_RANGE = (0.5, 2.0)


def body_and_limbs(model: pin.Model, root_joint: str) -> list[pin.Model]:
    """Two copies of the model: the body alone (the inertia of the root's last joint, the
    limbs' zeroed), and the limbs alone. Their inverse dynamics add up to the model's."""
    root = model.getJointId(root_joint)
    body, limbs = pin.Model(model), pin.Model(model)
    for j in range(1, model.njoints):
        (limbs if j == root else body).inertias[j] = pin.Inertia.Zero()
    return [body, limbs]


class MassEstimate:
    """The scales (s_b, s_l) of the body's and the limbs' masses, from the feet's measured
    ground forces (see the module docstring). Each step it takes the measured state two
    samples apart (the rates' difference is the acceleration), the root rows of the two
    parts' inverse dynamics there, and what the feet's forces of that step give the root;
    the forces read at step k are those of the step before the state read then."""

    def __init__(self, parts: list[pin.Model], feet, n_root: int, dt: float):
        self._n_root = n_root
        self._dt = dt
        self._forget = 1.0 - dt / MASS_MEMORY
        weights = np.ones(n_root)
        weights[-1] = 1.0 / MOMENT_ARM  # the pitch row is a moment
        g = float(np.linalg.norm(parts[0].gravity.linear))
        weight = g * sum(sum(i.mass for i in m.inertias) for m in parts)
        diff = np.array([[1.0, -1.0], [-1.0, 1.0]])
        self._prior = MASS_PRIOR_SAMPLES * weight**2 * (diff + 1e-6 * np.eye(2))
        forget = 1.0 - dt / MASS_MEMORY
        #: (q0, v0, v, feet, info, vector) -> (info, vector, estimate): compiled at the first
        #: update from Python (a walker's controller tick inlines it instead)
        self.function = _mass_step_function(parts, feet, n_root, dt, forget, weights, self._prior)
        self._compiled = None
        self.reset()

    @property
    def prior(self) -> np.ndarray:
        """The information the estimate starts from (2 x 2), at the model's masses."""
        return self._prior

    @property
    def _step(self):
        if self._compiled is None:  # compiled once per model (the key is the code)
            (self._compiled,) = compiled_callables("walker_mass_estimate", [self.function])
            self._compiled.inputs[4][:] = self._info
            self._compiled.inputs[5][:] = self._vector
        return self._compiled

    def reset(self) -> None:
        self.scale = np.ones(2)
        self._info = self._prior.ravel(order="F")  # the information, column-major
        self._vector = self._prior @ self.scale
        if self._compiled is not None:
            self._compiled.inputs[4][:], self._compiled.inputs[5][:] = self._info, self._vector
        self._started = False

    def weight_ratio(self, weights: np.ndarray) -> float:
        return float(self.scale @ weights / weights.sum())

    def update(self, seen: Measured) -> None:
        """One step of the least squares from the measured state and the feet's forces (the
        generated step of :func:`_mass_step_function`); the information and the vector live
        in its input buffers, the previous state too."""
        step = self._step
        if self._started:
            step.inputs[2][:] = seen.qvel
            # the forces read with this state are those of the step that started at the
            # previous one; a foot without force (or without a centre of pressure) gives the
            # root nothing
            feet = step.inputs[3].reshape(3, -1, order="F")
            for i, (fx, fz, x) in enumerate(seen.feet):
                on = fz > 1e-9 and math.isfinite(x)
                feet[:, i] = (fx, fz, x) if on else (0.0, 0.0, 0.0)
            step()
            step.inputs[4][:], step.inputs[5][:] = step.outputs[0], step.outputs[1]
            e0, e1 = step.outputs[2]
            if math.isfinite(e0) and math.isfinite(e1):
                lo, hi = MASS_SCALE_RANGE
                self.scale = np.array([min(max(e0, lo), hi), min(max(e1, lo), hi)])
        self._started = True
        step.inputs[0][:], step.inputs[1][:] = seen.qpos, seen.qvel


def _mass_step_function(
    parts: list[pin.Model],
    feet,
    n_root: int,
    dt: float,
    forget: float,
    weights: np.ndarray,
    prior: np.ndarray,
) -> ca.Function:
    """(q0, v0, v, feet, info, vector) -> (info, vector, estimate): one step of the mass
    estimate's forgetting least squares. The regressors X are the root rows of each part's
    inverse dynamics at (q0, v0, (v - v0) / dt) and the target y the root's generalised
    forces from the feet's ground forces (:func:`_mass_rows_function`), both rows weighted;
    info = forget info + X^T X + (1 - forget) prior, vector likewise with X^T y and the prior
    at the model's masses, and the estimate their 2 x 2 solution (Cramer's rule: the prior
    keeps the information positive definite)."""
    model = parts[0]
    q0 = ca.SX.sym("q0", model.nq)
    v0 = ca.SX.sym("v0", model.nv)
    v = ca.SX.sym("v", model.nv)
    forces = ca.SX.sym("feet", 3, len(feet))
    info = ca.SX.sym("info", 2, 2)
    vector = ca.SX.sym("vector", 2)
    X, y = _mass_rows_function(parts, feet, n_root)(q0, v0, (v - v0) / dt, forces)
    W = ca.DM(weights)
    X = X * ca.repmat(W, 1, 2)
    y = y * W
    keep = 1.0 - forget
    P = ca.DM(prior)
    info_new = forget * info + X.T @ X + keep * P
    vector_new = forget * vector + X.T @ y + keep * (P @ ca.DM.ones(2))
    r00, r01, r10, r11 = info_new[0, 0], info_new[0, 1], info_new[1, 0], info_new[1, 1]
    b0, b1 = vector_new[0], vector_new[1]
    det = r00 * r11 - r01 * r10
    estimate = ca.vertcat((r11 * b0 - r01 * b1) / det, (r00 * b1 - r10 * b0) / det)
    return ca.Function(
        "walker_mass_estimate",
        [q0, v0, v, forces, info, vector],
        [info_new, vector_new, estimate],
    )


def _mass_rows_function(parts: list[pin.Model], feet, n_root: int) -> ca.Function:
    """(q0, v0, a, feet) -> (X, y): the root rows of each part's inverse dynamics at (q0, v0,
    a) (n_root x parts), and the root's generalised forces from the feet's ground forces
    (f_x, f_z) at their centres of pressure x on the floor (3 x feet): J^T of that floor
    point, from each foot frame's Jacobian (LOCAL_WORLD_ALIGNED rows v_x, v_z, w_y) moved by
    w_y x (p - o). Generated once per model (:class:`~cpgtool.robots.dynamics.CasadiDynamics`,
    held to pinocchio's RNEA by a test)."""
    model = parts[0]
    q = ca.SX.sym("q", model.nq)
    v = ca.SX.sym("v", model.nv)
    a = ca.SX.sym("a", model.nv)
    forces = ca.SX.sym("feet", 3, len(feet))
    X = ca.horzcat(*[CasadiDynamics(m).inverse_dynamics(q, v, a)[:n_root] for m in parts])
    kin = CasadiKinematics(model)
    y = ca.SX.zeros(n_root)
    for i, foot in enumerate(feet):
        J = kin.jacobian(q, foot)
        _, o = kin.placement(q, foot)
        fx, fz, x = forces[0, i], forces[1, i], forces[2, i]
        y += (J[0, :n_root].T - o[2] * J[4, :n_root].T) * fx
        y += (J[2, :n_root].T - (x - o[0]) * J[4, :n_root].T) * fz
    return ca.Function("walker_mass_rows", [q, v, a, forces], [X, y])


def leg_joints(model: pin.Model, plant: Plant) -> list[list[int]]:
    """Per foot (``plant.feet`` order), the actuator indices of its leg's actuated joints
    from the foot up to the root body: the ankle first, the hip last."""
    root_joint = model.getJointId(plant.root[-1])
    legs = []
    for foot in plant.feet:
        chain, j = [], model.frames[model.getFrameId(foot)].parentJoint
        while j != root_joint and j > 0:
            if model.names[j] in plant.actuated:
                chain.append(plant.actuated.index(model.names[j]))
            j = model.parents[j]
        legs.append(chain)
    return legs


def _moment_signs(model: pin.Model, plant: Plant, q: np.ndarray, ankles: list[int]) -> list[float]:
    """Per foot, the foot's angular-y Jacobian entry at its ankle (LOCAL_WORLD_ALIGNED, +1 or
    -1): the ground moment M_y enters the ankle's torque times it in the split."""
    data = model.createData()
    pin.computeJointJacobians(model, data, np.asarray(q, float))
    pin.updateFramePlacements(model, data)
    out = []
    for foot, a in zip(plant.feet, ankles, strict=True):
        J = pin.getFrameJacobian(
            model, data, model.getFrameId(foot), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        out.append(float(J[4, model.joints[model.getJointId(plant.actuated[a])].idx_v]))
    return out
