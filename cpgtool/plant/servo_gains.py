"""Joint servo gains: explicit per-joint kp, kd, or a bandwidth and damping ratio applied to
each joint's own inertia (the diagonal of the joint-space mass matrix at a posture), so the
light wrist and the heavy shoulder get the same natural frequency.

A joint with Coulomb friction f in its URDF gets at least kp = f / STICTION_ERROR, so that
where it barely moves friction cannot hold it more than STICTION_ERROR rad off the reference
(a wrist of Tiago's: 1 N m against the 37 N m/rad of a 5 Hz servo held it 0.027 rad off),
as long as its natural frequency stays under MAX_STEP_FREQUENCY / timestep.

An explicit servo (a drive that computes its torque from measured, delayed signals) is a
sampled loop: on a joint of inertia I, torques held over each timestep dt and computed from
the state ``delay`` steps old, it is stable only while the gains are small enough against
I / dt (:func:`delayed_pd_radius`; the joints together through M(q)^-1:
:func:`coupled_pd_radius`). ``delay_stable_scale`` gives, per joint, the largest factor
c <= 1 on (kp, kd) that keeps its loop stable with the gains doubled (a gain margin of 2): a
walker's swing gains. ``coupled_stable_scale`` gives one factor for all joints together,
along a run's postures: the bandwidth and friction rules of an arm are held to it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cpgtool.core.errors import CpgtoolError
from cpgtool.plant.settings import PlantSettings

#: rad: how far Coulomb friction may hold a joint off its reference (the bandwidth rule).
STICTION_ERROR = 1e-3
#: The largest natural frequency times the timestep the friction rule may raise a joint to.
MAX_STEP_FREQUENCY = 0.5


#: The gain margin an explicit servo keeps: the loop stays stable with its gains doubled.
GAIN_MARGIN = 2.0


def delayed_pd_radius(kp: float, kd: float, inertia: float, dt: float, delay: int) -> float:
    """The spectral radius of the sampled loop I qdd = u, u held over each step of dt and
    u_k = -kp q_{k-delay} - kd qd_{k-delay} (exact zero-order-hold integration): < 1 is
    stable. The one-joint case of :func:`coupled_pd_radius`."""
    return coupled_pd_radius(np.array([kp]), np.array([kd]), np.array([[inertia]]), dt, delay)


def _largest_stable(stable) -> float:
    """The largest c in (0, 1] with ``stable(c)``, by bisection to 1e-3 relative (1.0 when
    the gains as given are stable)."""
    if stable(1.0):
        return 1.0
    lo, hi = 0.0, 1.0
    while hi - lo > 1e-3 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def delay_stable_scale(
    kp: np.ndarray, kd: np.ndarray, inertia: np.ndarray, dt: float, delay: int
) -> np.ndarray:
    """Per joint, the largest c in (0, 1] with the loop of (GAIN_MARGIN c kp, GAIN_MARGIN c
    kd) on ``inertia`` stable."""
    g = GAIN_MARGIN
    return np.array(
        [
            _largest_stable(
                lambda c, p=p, d=d, i=i: delayed_pd_radius(g * c * p, g * c * d, i, dt, delay) < 1
            )
            for p, d, i in np.broadcast(kp, kd, inertia)
        ]
    )


def swing_stable_scale(
    kp: np.ndarray,
    kd: np.ndarray,
    model: pin.Model,
    postures: np.ndarray,
    legs: list[np.ndarray],
    n_root: int,
    dt: float,
    delay: int,
) -> np.ndarray:
    """A walker's swing gains: per actuated joint, :func:`delay_stable_scale` on its least
    effective inertia along ``postures``, then per leg (``legs``: actuated joint indices,
    the pinocchio dofs are these plus ``n_root``) one more factor, the largest in (0, 1] that
    keeps the leg's joints together stable with their gains doubled on the inertia the leg
    meets with every other dof free, ((M^-1)[leg, leg])^-1, at every posture (at most 64):
    the single-joint rule alone misses the leg's coupling (with it the biped failed at 5 ms
    of delay, a foot driven 27 mm into the floor in walk_L80_T1.7)."""
    dofs = np.arange(n_root, model.nv)
    scale = delay_stable_scale(kp, kd, least_inertia(model, postures, dofs), dt, delay)
    data = model.createData()
    rows = [postures[int(i)] for i in np.linspace(0, len(postures) - 1, min(64, len(postures)))]
    inverses = [np.linalg.inv(_mass_matrix(model, data, q)) for q in rows]
    for leg in legs:
        idx = n_root + np.asarray(leg)
        blocks = [np.linalg.inv(Mi[np.ix_(idx, idx)]) for Mi in inverses]
        p, d = (kp * scale)[leg], (kd * scale)[leg]

        def stable(c: float, p=p, d=d, blocks=blocks) -> bool:
            g = GAIN_MARGIN * c
            return all(coupled_pd_radius(g * p, g * d, M, dt, delay) < 1 for M in blocks)

        scale[leg] *= _largest_stable(stable)
    return scale


def _mass_matrix(model: pin.Model, data: pin.Data, q) -> np.ndarray:
    """M(q), both triangles (pinocchio's CRBA fills the upper one)."""
    M = pin.crba(model, data, np.asarray(q, dtype=float))
    return np.triu(M) + np.triu(M, 1).T


def effective_inertia(model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """Per dof, 1 / (M(q)^-1)_jj: the inertia a torque at joint j meets when every other
    joint (and a floating base) is free, the least it can meet at q."""
    return 1.0 / np.diag(np.linalg.inv(_mass_matrix(model, data, q)))


def least_inertia(model: pin.Model, q: np.ndarray, dofs: np.ndarray, samples: int = 200):
    """Per dof, the least effective inertia over ``samples`` rows of the trajectory q
    (N, nq): the lightest the joint's servo ever drives."""
    data = model.createData()
    rows = np.unique(np.linspace(0, len(q) - 1, min(samples, len(q))).astype(int))
    return np.min([effective_inertia(model, data, q[k])[dofs] for k in rows], axis=0)


@dataclass(frozen=True)
class ServoGains:
    kp: np.ndarray  # N m / rad per actuated joint
    kd: np.ndarray  # N m s / rad

    @classmethod
    def from_bandwidth(
        cls,
        model: pin.Model,
        q: np.ndarray,
        dofs: np.ndarray,
        bandwidth_hz: float,
        damping_ratio: float,
        timestep: float | None = None,
        delay: int | None = None,
        postures: np.ndarray | None = None,
    ) -> ServoGains:
        """kp = I w^2, kd = 2 zeta I w with I = M(q)[j, j] for each actuated dof j; with a
        ``timestep``, w raised where the URDF's friction needs it (see the module); with a
        ``delay`` (steps, an explicit servo), all gains scaled by one factor so that the
        loop of the joints together stays stable with the gains doubled at q and at every
        row of ``postures`` (:func:`coupled_stable_scale`)."""
        M = pin.crba(model, model.createData(), np.asarray(q, dtype=float))
        inertia = np.diag(M)[dofs]
        w = np.full(inertia.shape, 2 * np.pi * bandwidth_hz)
        friction = np.asarray(model.friction, dtype=float)[dofs]
        if timestep is not None and np.any(friction > 0):
            needed = np.sqrt(friction / STICTION_ERROR / inertia)
            w = np.maximum(w, np.minimum(needed, MAX_STEP_FREQUENCY / timestep))
        kp, kd = inertia * w**2, 2 * damping_ratio * inertia * w
        if timestep is not None and delay is not None:
            rows = [q] if postures is None else [q, *postures]
            c = coupled_stable_scale(kp, kd, model, rows, dofs, timestep, delay)
            kp, kd = kp * c, kd * c
        return cls(kp, kd)

    @classmethod
    def from_settings(
        cls,
        settings: PlantSettings,
        model: pin.Model,
        q: np.ndarray,
        dofs: np.ndarray,
        postures: np.ndarray | None = None,
    ) -> ServoGains:
        """The ``[plant]`` kp, kd (one number, or one per actuated joint), else the bandwidth
        rule at posture q (held stable at the delay over ``postures``)."""
        n = np.asarray(dofs).size
        if settings.kp is None:
            return cls.from_bandwidth(
                model,
                q,
                dofs,
                settings.bandwidth,
                settings.damping_ratio,
                settings.timestep,
                settings.delay_steps if settings.servo == "explicit" else None,
                postures,
            )
        out = []
        for key in ("kp", "kd"):
            v = np.asarray(getattr(settings, key))
            if v.size not in (1, n):
                raise CpgtoolError(
                    f"expected 1 or {n} numbers (one per actuated joint), got {v.size}", field=key
                )
            out.append(np.broadcast_to(v, n).astype(float))
        return cls(*out)


def coupled_pd_radius(kp, kd, M: np.ndarray, dt: float, delay: int) -> float:
    """The spectral radius of the sampled loop M qdd = u of all joints together (M the
    joint-space mass matrix at a posture), u held over each step of dt and u_k = -Kp
    q_{k-delay} - Kd qd_{k-delay} with diagonal gains: < 1 is stable."""
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    P, D = Mi * np.asarray(kp)[None, :], Mi * np.asarray(kd)[None, :]
    size = 2 * n * (delay + 1)
    A = np.zeros((size, size))
    eye = np.eye(n)
    A[:n, :n] = eye
    A[:n, n : 2 * n] = dt * eye
    A[n : 2 * n, n : 2 * n] = eye
    old = 2 * n * delay
    A[:n, old : old + n] -= P * dt * dt / 2
    A[:n, old + n : old + 2 * n] -= D * dt * dt / 2
    A[n : 2 * n, old : old + n] -= P * dt
    A[n : 2 * n, old + n : old + 2 * n] -= D * dt
    for i in range(1, delay + 1):
        A[2 * n * i : 2 * n * (i + 1), 2 * n * (i - 1) : 2 * n * i] = np.eye(2 * n)
    return float(np.abs(np.linalg.eigvals(A)).max())


def coupled_stable_scale(kp, kd, model: pin.Model, postures, dofs, dt: float, delay: int):
    """The largest c in (0, 1] with the coupled loop of
    (GAIN_MARGIN c kp, GAIN_MARGIN c kd) stable at every posture (at most 64 of them, evenly
    spread): :func:`coupled_pd_radius` on the mass matrix's block of ``dofs``."""
    data = model.createData()
    rows = [postures[int(i)] for i in np.linspace(0, len(postures) - 1, min(64, len(postures)))]
    blocks = [_mass_matrix(model, data, q)[np.ix_(dofs, dofs)] for q in rows]

    def stable(c: float) -> bool:
        g = GAIN_MARGIN * c
        return all(coupled_pd_radius(g * kp, g * kd, M, dt, delay) < 1 for M in blocks)

    return _largest_stable(stable)
