"""A gait family: gaits at any step length L and step time T inside a range, as data.

The library stores the family's *nodes*, gaits designed by the gait NLP on a tensor grid of
step lengths L_i and step frequencies f_j = 1 / T_j (each an ordinary gait of the library:
a symmetric Fourier series of period 2 T in the stride angle), and a record of the grid
(library metadata ``families``). The gait at (L, T) is interpolated **in task space**: over
step 1 (stance foot 1 flat at x = 0) each node's hip point, swing ankle point, swing sole
angle and torso angle at the same fraction of the step, bilinearly in (L, 1 / T); then the
two legs' two-link inverse kinematics give the joint angles, the mirror image S(q) gives step
2, and the stride is fitted with the nodes' harmonics (a DFT of 256 samples). At a node it
is that node's gait. Interpolating the joint angles instead is
nonlinear in the feet: between step lengths 0.1 m apart it puts the swing sole up to 10 mm
into the floor at lift-off and slides the rear foot 3 mm in double support; in task space the
feet stay where both nodes put them (the soles on the floor at lift-off and touchdown, the
rear foot L behind). Balance is not linear either, which is why the builder checks the
family on a grid twice as dense as the nodes (``check`` in the record) and why the grid is
uniform in frequency: the gaits change fastest at fast tempos.

Changing gait inside the family is a chain of **swing blends**: at the lift-off of a step
the target moves to the next member over the swing, so that the blend ends exactly at the
touchdown (the stance foot never changes inside a blend and the step length changes while
the foot is in the air); between two members at most ``max_change`` apart per step. A
command further away is reached over several steps (:meth:`GaitFamily.next_toward`).
Evaluating a member and planning a step cost microseconds: no NLP and no model build.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.motion import Motion
from cpgtool.core.oscillator import Blend

#: samples of step 1 a member is interpolated on (the stride: twice as many, fitted by a DFT)
STEP_SAMPLES = 128


def mirror(q: np.ndarray) -> np.ndarray:
    """S(q) of the planar biped's coordinates [theta1..theta5, theta0]: the posture with the
    roles of the legs exchanged (works on (..., 6) arrays)."""
    q = np.asarray(q, dtype=float)
    return np.stack(
        [q[..., 4], 2 * np.pi - q[..., 3], 2 * np.pi - q[..., 2], 2 * np.pi - q[..., 1]]
        + [q[..., 0], q[..., 5]],
        axis=-1,
    )


def two_link(base, target, l_a: float, l_b: float, forward_sign: float):
    """Directions (rad) of the two links of a planar two-link chain from ``base`` to ``target``
    ((N, 2) points), the middle joint on the side ``forward_sign``; a target out of reach is
    taken at 0.999 of the reach."""
    d = target - base
    D = np.linalg.norm(d, axis=1)
    D = np.minimum(D, 0.999 * (l_a + l_b))
    alpha = np.arccos(np.clip((l_a**2 + D**2 - l_b**2) / (2 * l_a * D), -1, 1))
    a1 = np.arctan2(d[:, 1], d[:, 0]) + forward_sign * alpha
    mid = base + l_a * np.stack([np.cos(a1), np.sin(a1)], axis=1)
    e = target - mid
    return a1, np.arctan2(e[:, 1], e[:, 0])


@dataclass(frozen=True)
class PlanarLegs:
    """The planar biped's legs (shank and thigh lengths, m) in its coordinates
    [theta1..theta5, theta0], stance foot 1 flat at the origin: the task variables of a
    posture (hip x, z; swing ankle x, z; swing sole angle; torso angle) and back."""

    shank: float
    thigh: float

    def task(self, q: np.ndarray) -> np.ndarray:
        t1, t2, t3, t4, t5, t0 = (q[:, k] for k in range(6))
        aS1 = t1
        aT1 = aS1 + np.pi - t2
        aT2 = aT1 + t3
        aS2 = aT2 + np.pi - t4
        aF2 = aS2 + np.pi - t5
        hip = self.shank * _u(aS1) + self.thigh * _u(aT1)
        ankle = hip + self.thigh * _u(aT2) + self.shank * _u(aS2)
        return np.column_stack([hip, ankle, _wrap(aF2), t0])

    def joint_angles(self, task: np.ndarray) -> np.ndarray:
        hip, ankle, aF2, t0 = task[:, 0:2], task[:, 2:4], task[:, 4], task[:, 5]
        aS1, aT1 = two_link(np.zeros_like(hip), hip, self.shank, self.thigh, -1.0)
        aT2, aS2 = two_link(hip, ankle, self.thigh, self.shank, +1.0)
        return np.column_stack(
            [aS1, np.pi - (aT1 - aS1), aT2 - aT1, np.pi - (aS2 - aT2), aS2 + np.pi - aF2, t0]
        )


def _u(a):
    return np.column_stack([np.cos(a), np.sin(a)])


def _wrap(a):
    return np.mod(np.asarray(a) + np.pi, 2 * np.pi) - np.pi


def _corners(wi: float, wj: float):
    """The cell's corners (di, dj) and their bilinear weights, zero weights left out."""
    out = []
    for a, b in ((0, 0), (1, 0), (0, 1), (1, 1)):
        w = (wi if a else 1 - wi) * (wj if b else 1 - wj)
        if w > 0:
            out.append(((a, b), w))
    return out


def stride_coefficients(motion: Motion) -> np.ndarray:
    """A gait's Fourier coefficients as one table (n_joints, 2H + 1): [a0, a_1..a_H,
    b_1..b_H] per joint, the layout the family stores, interpolates and fits."""
    return np.hstack([motion.a0[:, None], motion.a, motion.b])


def _fit_stride(q: np.ndarray, H: int) -> np.ndarray:
    """Fourier coefficients [a0, a_1..a_H, b_1..b_H] per joint of uniform stride samples."""
    N = q.shape[0]
    F = np.fft.rfft(q, axis=0) / N
    return np.hstack([F[0].real[:, None], 2 * F[1 : H + 1].real.T, -2 * F[1 : H + 1].imag.T])


@dataclass(frozen=True)
class GaitFamily:
    """Nodes C[i, j] (6 x (2H + 1) Fourier coefficients of the stride: a0, a_k, b_k) at
    step lengths ``step_lengths[i]`` (m) and step frequencies ``step_frequencies[j]`` (1/s),
    both increasing; ``max_change``: the largest change of L and of 1 / T one swing blend
    makes."""

    name: str
    step_lengths: np.ndarray
    step_frequencies: np.ndarray
    coefficients: np.ndarray  # (nL, nf, n_joints, 2H + 1)
    double_support: float
    max_step_length_change: float
    max_step_frequency_change: float
    #: the walking speed L / T above which nodes are not built (too fast for the robot)
    max_speed: float = math.inf
    legs: PlanarLegs = PlanarLegs(0.4428, 0.441)
    node_names: tuple[tuple[str | None, ...], ...] = ()
    record: Mapping[str, Any] | None = None
    #: cells (i, j) left out of the range: a point of the builder's check in them failed
    excluded: frozenset = frozenset()
    #: the step length may change at most this times T^2 a step too (m/s^2; T the step time
    #: the step starts from): a blend over a short swing changes the shape fast
    step_length_change_per_s2: float = math.inf
    _joints: np.ndarray = field(init=False, repr=False, compare=False)
    _task: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        """Each node's step 1 sampled: joint angles and task variables (the interpolants)."""
        C = self.coefficients
        nL, nf, n = C.shape[:3]
        H = (C.shape[-1] - 1) // 2
        joints = np.zeros((nL, nf, STEP_SAMPLES, n))
        task = np.zeros((nL, nf, STEP_SAMPLES, n))
        angle = np.pi * np.arange(STEP_SAMPLES) / STEP_SAMPLES  # step 1: half the stride
        k = np.arange(1, H + 1)
        c, s = np.cos(np.outer(angle, k)), np.sin(np.outer(angle, k))
        for i in range(nL):
            for j in range(nf):
                if not self.built(i, j):
                    continue
                a0, a, b = C[i, j, :, 0], C[i, j, :, 1 : H + 1], C[i, j, :, H + 1 :]
                joints[i, j] = a0 + c @ a.T + s @ b.T
                task[i, j] = self.legs.task(joints[i, j])
        object.__setattr__(self, "_joints", joints)
        object.__setattr__(self, "_task", task)

    def built(self, i: int, j: int) -> bool:
        """Whether node (i, j) is a designed gait: named in ``node_names`` (a node the NLP
        could not make, or faster than ``max_speed``, is None there)."""
        if self.node_names:
            return self.node_names[i][j] is not None
        L, f = self.step_lengths[i], self.step_frequencies[j]
        return bool(L * f <= self.max_speed * (1 + 1e-12))

    def walks(self, step_length: float, step_time: float) -> bool:
        """Whether (L, T) is a member: inside the range, every node it is interpolated from
        built."""
        (l0, l1), (t0, t1) = self.step_length_range, self.step_time_range
        tol = 1e-9
        if not (
            math.isfinite(step_length)
            and math.isfinite(step_time)
            and l0 - tol <= step_length <= l1 + tol
            and t0 - tol <= step_time <= t1 + tol
        ):
            return False
        wi, i = _cell(self.step_lengths, step_length)
        wj, j = _cell(self.step_frequencies, 1.0 / step_time)
        if (i, j) in self.excluded:
            return False
        return all(self.built(i + a, j + b) for (a, b), _ in _corners(wi, wj))

    @property
    def step_length_range(self) -> tuple[float, float]:
        return float(self.step_lengths[0]), float(self.step_lengths[-1])

    @property
    def step_time_range(self) -> tuple[float, float]:
        return 1.0 / float(self.step_frequencies[-1]), 1.0 / float(self.step_frequencies[0])

    def require_inside(self, step_length: float, step_time: float, field: str = "motion") -> None:
        """Refuse (one line) an (L, T) outside the family's range (or not finite)."""
        if not self.walks(step_length, step_time):
            (l0, l1), (t0, t1) = self.step_length_range, self.step_time_range
            raise CpgtoolError(
                f"gait family {self.name!r} walks step lengths in [{l0:g}, {l1:g}] m and step "
                f"times in [{t0:g}, {t1:g}] s (cells whose four gaits were built, up to "
                f"{self.max_speed:g} m/s, and passed the check); L = "
                f"{step_length!r} m, T = {step_time!r} s is outside",
                field=field,
            )

    def coefficients_at(self, step_length: float, step_time: float) -> np.ndarray:
        """The member's coefficients (n_joints, 2H + 1) (see the module docstring)."""
        self.require_inside(step_length, step_time)
        wi, i = _cell(self.step_lengths, step_length)
        wj, j = _cell(self.step_frequencies, 1.0 / step_time)
        corners = _corners(wi, wj)
        if len(corners) == 1:  # a node: its own gait
            (a, b), _ = corners[0]
            return self.coefficients[i + a, j + b].copy()
        task = np.zeros((STEP_SAMPLES, 6))
        joints = np.zeros((STEP_SAMPLES, 6))
        for (a, b), w in corners:
            task += w * self._task[i + a, j + b]
            joints += w * self._joints[i + a, j + b]
        q1 = self.legs.joint_angles(task)
        q1 = joints + _wrap(q1 - joints)  # the branch of the nodes' angles
        return _fit_stride(np.vstack([q1, mirror(q1)]), (self.coefficients.shape[-1] - 1) // 2)

    def gait(self, step_length: float, step_time: float, name: str | None = None) -> Motion:
        """The member at (L, T) as a motion of nominal period 2 T (microseconds)."""
        step_length, step_time = float(step_length), float(step_time)
        C = self.coefficients_at(step_length, step_time)
        H = (C.shape[1] - 1) // 2
        meta = {
            "family": {"name": self.name, "step_length": step_length, "step_time": step_time},
            "design": {
                "step_length": step_length,
                "step_time": step_time,
                "double_support": self.double_support,
            },
        }
        label = name or f"{self.name}_L{step_length:.4g}_T{step_time:.4g}"
        return Motion.fourier(label, 2 * step_time, C[:, 0], C[:, 1 : H + 1], C[:, H + 1 :], meta)

    def next_toward(
        self, current: tuple[float, float], command: tuple[float, float]
    ) -> tuple[float, float]:
        """The member one swing blend takes from ``current`` towards ``command`` ((L, T)
        pairs): L and the step frequency 1 / T each move at most their ``max_change``, L
        also at most ``step_length_change_per_s2`` T^2 (scaled together, so the path is a
        straight line in (L, 1 / T))."""
        scale = self._scale(current, command)
        if scale <= 1.0 + 1e-9:  # (a rounding above 1 would make a last step of nothing)
            return float(command[0]), float(command[1])
        (l0, t0), (l1, t1) = current, command
        f = 1.0 / t0 + (1.0 / t1 - 1.0 / t0) / scale
        return float(l0 + (l1 - l0) / scale), float(1.0 / f)

    def _scale(self, current: tuple[float, float], command: tuple[float, float]) -> float:
        (l0, t0), (l1, t1) = current, command
        length = min(self.max_step_length_change, self.step_length_change_per_s2 * t0**2)
        return max(abs(l1 - l0) / length, abs(1.0 / t1 - 1.0 / t0) / self.max_step_frequency_change)

    def steps_to(self, current: tuple[float, float], command: tuple[float, float]) -> int:
        """How many swing blends reach ``command`` from ``current``."""
        return len(self.path(current, command))

    def swing_blend(self, source: Motion, source_period: float | None, target: Motion) -> Blend:
        """The blend from the gait ``source`` to the member ``target`` that starts at a lift-off
        of ``source`` and ends exactly at the touchdown (shift 0: the target's stride angle is
        the source's), the tempo moving with the shape: it lasts the swing's angle
        pi (1 - d) over the blend's mean tempo, (w_source + w_target) / 2 (the smoothstep's
        mean is 1/2)."""
        d = float(source.metadata.get("design", {}).get("double_support", self.double_support))
        mean = 0.5 * (source.angular_frequency(source_period) + target.angular_frequency(None))
        return Blend(
            source, source_period, target, None, math.pi * (1.0 - d) / mean, tempo_with_shape=True
        )

    def swing_blends(
        self, source: Motion, source_period: float | None, command: tuple[float, float]
    ) -> list[Blend]:
        """The swing blends, one a step, that take the gait ``source`` (played with
        ``source_period``) to the member ``command`` = (L, T), each to the member
        :meth:`next_toward` gives; empty when ``source`` is that member already."""
        self.require_inside(*command, field="command")
        design = source.metadata.get("design", {})
        period = source.period(source_period)
        if period is None or source.transition is not None or "step_length" not in design:
            raise CpgtoolError(
                f"{source.name} is not a gait with a step length: a commanded gait is reached "
                "from walking",
                field="command",
            )
        current = (float(design["step_length"]), 0.5 * period)
        out: list[Blend] = []
        for point in self.path(current, command):
            out.append(self.swing_blend(source, source_period, self.gait(*point)))
            source, source_period = out[-1].target, None
        return out

    def path(self, current: tuple[float, float], command: tuple[float, float]) -> list:
        """The members (L, T), one a step, from ``current`` to ``command`` inside the range:
        the straight line in (L, 1 / T) if every step of it is a member, else the tempo
        first and then the step length, or the other way round (the range is not convex:
        it ends at a walking speed and may leave out a cell). Refused in one line when none
        of the three stays inside."""
        (l0, t0), (l1, t1) = current, command
        legs = ([command], [(l0, t1), command], [(l1, t0), command])
        for corners in legs:
            points, here = [], current
            for corner in corners:
                while here != corner:
                    here = self.next_toward(here, corner)
                    points.append(here)
            if all(self.walks(*p) for p in points):
                return points
        raise CpgtoolError(
            f"gait family {self.name!r}: no way of whole steps from L = {l0:.4g} m, T = "
            f"{t0:.4g} s to L = {l1:.4g} m, T = {t1:.4g} s stays inside its range (command "
            "a gait between them first)",
            field="command",
        )

    def next_lift_off(self, gait: Motion, period: float | None, phi: float) -> float:
        """The phase (s) of the first lift-off of ``gait`` (played with ``period``) at or
        after phi: where the swing of step 1 or step 2 begins, at the stride angles pi d and
        pi (1 + d)."""
        d = float(gait.metadata.get("design", {}).get("double_support", self.double_support))
        w = gait.angular_frequency(period)
        return min(
            (a + 2 * math.pi * math.ceil((w * phi - a) / (2 * math.pi) - 1e-9)) / w
            for a in (math.pi * d, math.pi * (1.0 + d))
        )

    # -- the library's record ---------------------------------------------------------------
    @classmethod
    def from_library(cls, library, name: str | None = None) -> GaitFamily:
        """The family ``name`` (or the only one) of a library, from its record and nodes."""
        families = dict(library.metadata.get("families") or {})
        if not families:
            raise CpgtoolError(
                f"library {library.name!r} has no gait family (add a [family] to its recipe)",
                field="families",
            )
        if name is None:
            if len(families) > 1:
                raise CpgtoolError(
                    f"library {library.name!r} has {len(families)} gait families: name one",
                    field="families",
                )
            name = next(iter(families))
        if name not in families:
            raise CpgtoolError(
                f"library {library.name!r} has no gait family {name!r}", field="families"
            )
        rec = families[name]
        try:
            names = tuple(tuple(None if n is None else str(n) for n in row) for row in rec["nodes"])
            built = {n: stride_coefficients(library[n]) for row in names for n in row if n}
            zero = np.zeros_like(next(iter(built.values())))
            coefficients = np.array([[built[n] if n else zero for n in row] for row in names])
            change = rec["max_change"]
            family = cls(
                name,
                np.asarray(rec["step_lengths"], dtype=float),
                np.asarray(rec["step_frequencies"], dtype=float),
                coefficients,
                float(rec["double_support"]),
                float(change["step_length"]),
                float(change["step_frequency"]),
                float(rec["max_speed"]),
                PlanarLegs(float(rec["legs"]["shank"]), float(rec["legs"]["thigh"])),
                names,
                rec,
                frozenset((int(i), int(j)) for i, j in rec.get("excluded_cells", [])),
                float(change.get("step_length_per_step_time_squared", math.inf)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CpgtoolError(
                f"gait family {name!r}: its record is incomplete or inconsistent ({exc})",
                field=f"families/{name}",
            ) from exc
        family._check_shape()
        return family

    def _check_shape(self) -> None:
        L, f, C = self.step_lengths, self.step_frequencies, self.coefficients
        if (
            L.ndim != 1
            or f.ndim != 1
            or L.size < 2
            or f.size < 2
            or np.any(np.diff(L) <= 0)
            or np.any(np.diff(f) <= 0)
            or C.shape[:2] != (L.size, f.size)
            or not np.all(np.isfinite(C))
            or self.max_step_length_change <= 0
            or self.max_step_frequency_change <= 0
        ):
            raise CpgtoolError(
                f"gait family {self.name!r}: the grid must be increasing step lengths and "
                "frequencies (two or more each) with a finite gait at every node",
                field=f"families/{self.name}",
            )


def _cell(nodes: np.ndarray, x: float) -> tuple[float, int]:
    """(weight of the upper node, index of the lower one) of x in increasing ``nodes``."""
    i = int(np.clip(np.searchsorted(nodes, x, side="left") - 1, 0, nodes.size - 2))
    w = (x - nodes[i]) / (nodes[i + 1] - nodes[i])
    return float(min(max(w, 0.0), 1.0)), i
