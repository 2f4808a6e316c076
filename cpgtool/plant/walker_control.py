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
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import mujoco
import numpy as np
import pinocchio as pin

from cpgtool.plant.mujoco_model import Plant
from cpgtool.plant.reference import JointReference
from cpgtool.robots.kinematics import CasadiKinematics


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10 + x * (-15 + 6 * x))


#: m: below this distance between the ankles the lever rule fades to an equal split
LEVER_GAP = 0.05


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
    gap, mid = ankle2 - ankle1, 0.5 * (ankle1 + ankle2)
    # (ankle2 - cop) / gap, regularised so that feet side by side share equally
    lever = np.clip(0.5 + (mid - cop) * gap / (gap**2 + LEVER_GAP**2), 0.0, 1.0)
    edges = np.flatnonzero(np.diff(np.r_[0, double_support.astype(int), 0]))
    N = t.size
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        rows = np.arange(a, b)
        s1 = lever[rows].copy()
        T = min(ramp, 0.5 * (t[b - 1] - t[a])) if b - 1 > a else 0.0
        if a > 0:  # a foot landed at a: the one not standing before
            landed = 3 - stance[a - 1]
            cap = smoothstep((t[rows] - t[a]) / T) if T > 0 else np.ones(rows.size)
            s1 = np.minimum(s1, cap) if landed == 1 else np.maximum(s1, 1 - cap)
        if b < N:  # a foot lifts after b - 1: the one not standing then
            lifted = 3 - stance[b]
            cap = smoothstep((t[b - 1] - t[rows]) / T) if T > 0 else np.ones(rows.size)
            s1 = np.minimum(s1, cap) if lifted == 1 else np.maximum(s1, 1 - cap)
        share[rows] = s1
    return share


@dataclass(frozen=True)
class TorsoGains:
    kp: float = 400.0  # N m / rad
    kd: float = 40.0  # N m s / rad


class WalkerController:
    """See the module docstring. ``reference`` is in the plant's coordinates (root, then the
    actuated joints); ``shares`` is (N,) foot 1's load share, for feet in ``plant.feet``
    order."""

    def __init__(
        self,
        plant: Plant,
        model: pin.Model,
        reference: JointReference,
        shares: np.ndarray,
        torso: TorsoGains = TorsoGains(),
        foot_half_length: float = 0.15,
    ):
        self.plant = plant
        self.reference = reference
        self.shares = np.stack([shares, 1 - shares], axis=1)
        m = plant.model
        self.feedforward = self._feedforward(model, reference, foot_half_length)
        self._ctrl = plant.servo_command(
            reference.q[:, plant.qpos_index], reference.qd[:, plant.dof_index], self.feedforward
        )
        pitch = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, plant.root[-1])
        self._pitch_q, self._pitch_v = int(m.jnt_qposadr[pitch]), int(m.jnt_dofadr[pitch])
        self._pitch_ref = reference.q[:, self._pitch_q]
        self._pitch_rate_ref = reference.qd[:, self._pitch_v]
        h1, h2 = _hips_of_feet(model, plant)
        self._hips = (h1, h2)
        # per sample, how much of the torso torque each hip's command carries
        self._torso_share = self.shares / plant.kp[[h1, h2]]
        self._torso = torso

    def _feedforward(self, model, ref, half_length) -> np.ndarray:
        N = ref.t.size
        data = model.createData()
        tau = np.empty((N, model.nv))
        for k in range(N):
            tau[k] = pin.rnea(model, data, ref.q[k], ref.qd[k], ref.qdd[k])
        split = self._split_function(model, half_length).map(N)
        joints, _ = split(ref.q.T, tau.T, self.shares.T)
        return np.asarray(joints).T

    def _split_function(self, model, half_length) -> ca.Function:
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
        return ca.Function("ground_wrench_split", [q, tau, share], [rest[n_root:], wrench])

    def initial_state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        return self.reference.q[k].copy(), self.reference.qd[k].copy()

    def apply(self, k: int, data: mujoco.MjData) -> None:
        u = self._torso.kp * (data.qpos[self._pitch_q] - self._pitch_ref[k]) + self._torso.kd * (
            data.qvel[self._pitch_v] - self._pitch_rate_ref[k]
        )
        ctrl = data.ctrl
        ctrl[:] = self._ctrl[k]
        h1, h2 = self._hips
        a1, a2 = self._torso_share[k]
        ctrl[h1] += a1 * u
        ctrl[h2] += a2 * u


def _hips_of_feet(model: pin.Model, plant: Plant) -> list[int]:
    """Per foot, the actuator index of the joint that carries its leg from the root body."""
    root_joint = model.getJointId(plant.root[-1])
    out = []
    for foot in plant.feet:
        j = model.frames[model.getFrameId(foot)].parentJoint
        while model.parents[j] != root_joint:
            j = model.parents[j]
        out.append(plant.actuated.index(model.names[j]))
    return out
