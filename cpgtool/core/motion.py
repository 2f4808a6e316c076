"""A desired joint motion as data: a truncated Fourier series per joint, or a constant posture.

The series is written in the phase phi (seconds: on the limit cycle phi advances like time)::

    f_n(phi) = a0 + sum_k a_k cos(k w_n phi) + b_k sin(k w_n phi),   w_n = 2 pi / T_n

Playing the motion with another period T (the corrected eq. 19 of ``oscillator.md``) is
f(phi) = f_n(T_n phi / T), which is the same series with w = 2 pi / T: the factors T_n / T of
f' and (T_n / T)^2 of f'' follow from differentiating it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.names import check_name

FOURIER = "fourier"
CONSTANT = "constant"


def fourier_series_sx(phi, a0, a, b, w):
    """f(phi) as a CasADi expression: a0 (n), a and b (n x H), angular frequency w (scalar).

    cos(k w phi) and sin(k w phi) come from the angle-addition recurrence, so the hot path
    evaluates one sine and one cosine whatever the number of harmonics.
    """
    f = a0
    n_harm = a.shape[1]
    if n_harm == 0:
        return f
    c1, s1 = ca.cos(w * phi), ca.sin(w * phi)
    c, s = c1, s1
    for k in range(n_harm):
        f = f + a[:, k] * c + b[:, k] * s
        c, s = c * c1 - s * s1, s * c1 + c * s1
    return f


@dataclass(frozen=True)
class TransitionWindow:
    """What makes a motion a transition between two others (its ``transition`` metadata):
    it is entered from ``source`` where that motion is at ``source_phase`` (modulo its
    period), played over its window [0, ``window``) of phase, and left into ``target`` at
    that motion's ``target_phase``; the motion, its first two derivatives and the two
    motions agree at both ends. For gaits, ``steps`` start at ``step_starts`` (phase), last
    ``step_times``, stand on foot ``stances`` and begin with ``double_support`` of
    themselves on both feet."""

    source: str
    target: str
    source_phase: float
    window: float
    target_phase: float
    step_starts: tuple[float, ...] = ()
    step_times: tuple[float, ...] = ()
    stances: tuple[int, ...] = ()
    double_support: float = 0.0

    @classmethod
    def of(cls, metadata: Mapping[str, Any]) -> TransitionWindow | None:
        tr = metadata.get("transition")
        if not isinstance(tr, Mapping):
            return None
        return cls(
            str(tr["from"]),
            str(tr["to"]),
            float(tr["source_phase"]),
            float(tr["window"]),
            float(tr["target_phase"]),
            tuple(float(v) for v in tr.get("step_starts", ())),
            tuple(float(v) for v in tr.get("step_times", ())),
            tuple(int(v) for v in tr.get("stances", ())),
            float(tr.get("double_support", 0.0)),
        )

    def entry_phase(self, phi: float, source_period: float) -> float:
        """The window's phase when the source, at phase phi, is entered from: phi less the
        source's nearest planned entry point (so a source slightly off its plan enters the
        window as far from its start as it is from that point)."""
        s0 = self.source_phase
        return float(phi - (s0 + source_period * np.round((phi - s0) / source_period)))

    def exit_phase(self, phi: float) -> float:
        """The target's phase when it is entered from the window at phase phi."""
        return float(self.target_phase + (phi - self.window))


@dataclass(frozen=True, eq=False)
class Motion:
    """One motion of a library. ``kind`` is ``"fourier"`` (periodic) or ``"constant"`` (a posture).

    Coefficients are in the joint units of the library (rad); ``a`` and ``b`` have shape
    (n_joints, n_harmonics); a constant motion has no harmonics and no nominal period.
    """

    name: str
    kind: str
    a0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    nominal_period: float | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        a0 = np.atleast_1d(np.asarray(self.a0, dtype=float))
        n = a0.size
        a = np.asarray(self.a, dtype=float).reshape(n, -1)
        b = np.asarray(self.b, dtype=float).reshape(n, -1)
        check_name(self.name, group=True, field="motions")
        where = f"motions/{self.name}"
        if a.shape != b.shape:
            raise CpgtoolError("cosine and sine coefficients differ in shape", field=where)
        if self.kind not in (FOURIER, CONSTANT):
            raise CpgtoolError(
                f"unknown kind {self.kind!r} (fourier or constant)", field=f"{where}/kind"
            )
        for key, arr in (("a0", a0), ("a", a), ("b", b)):
            if not np.all(np.isfinite(arr)):
                raise CpgtoolError("coefficients must be finite", field=f"{where}/{key}")
            arr.setflags(write=False)
        if self.kind == FOURIER:
            T = self.nominal_period
            if T is None or not np.isfinite(T) or T <= 0:
                raise CpgtoolError(
                    "a periodic motion needs a positive nominal period",
                    field=f"{where}/nominal_period",
                )
            object.__setattr__(self, "nominal_period", float(T))
        else:
            if a.shape[1] and (np.any(a) or np.any(b)):
                raise CpgtoolError("a constant motion has no harmonics", field=where)
            a = b = np.zeros((n, 0))
            object.__setattr__(self, "nominal_period", None)
        object.__setattr__(self, "a0", a0)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "metadata", dict(self.metadata))

    # -- construction -------------------------------------------------------------------
    @classmethod
    def fourier(cls, name, nominal_period, a0, a, b, metadata=None) -> Motion:
        return cls(name, FOURIER, a0, a, b, nominal_period, metadata or {})

    @classmethod
    def constant(cls, name, posture, metadata=None) -> Motion:
        q = np.atleast_1d(np.asarray(posture, dtype=float))
        return cls(
            name, CONSTANT, q, np.zeros((q.size, 0)), np.zeros((q.size, 0)), None, metadata or {}
        )

    @classmethod
    def fit(cls, name, samples, nominal_period, harmonics, metadata=None) -> Motion:
        """Least-squares truncated Fourier series of samples taken uniformly over one period.

        ``samples`` has shape (N, n) at phases k T_n / N, k = 0..N-1; needs N > 2 harmonics.
        """
        q = np.asarray(samples, dtype=float)
        N = q.shape[0]
        if N <= 2 * harmonics:
            raise CpgtoolError(f"{N} samples cannot fix {harmonics} harmonics", field=name)
        c = np.fft.rfft(q, axis=0) / N
        a0 = c[0].real
        a = 2.0 * c[1 : harmonics + 1].real.T
        b = -2.0 * c[1 : harmonics + 1].imag.T
        return cls.fourier(name, nominal_period, a0, a, b, metadata)

    # -- properties ---------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return self.a0.size

    @property
    def n_harmonics(self) -> int:
        return self.a.shape[1]

    @property
    def is_constant(self) -> bool:
        return self.kind == CONSTANT

    @property
    def transition(self) -> TransitionWindow | None:
        """Where this motion connects two others (None: it is not a transition)."""
        return TransitionWindow.of(self.metadata)

    def period(self, period: float | None = None) -> float | None:
        """The period a run plays (the nominal one unless given); None for a posture."""
        if self.is_constant:
            return None
        if period is None:
            return self.nominal_period
        period = float(period)
        if not np.isfinite(period) or period <= 0:
            raise CpgtoolError(f"period must be positive, got {period}", field="period")
        return period

    def angular_frequency(self, period: float | None = None) -> float:
        """w = 2 pi / T of the played series (0 for a posture)."""
        T = self.period(period)
        return 0.0 if T is None else 2.0 * np.pi / T

    def rotated(self, shift: float) -> Motion:
        """The same motion with its phase advanced by ``shift`` rad of its cycle: the series
        g(theta) = f(theta + shift) (theta = w phi). A posture is returned unchanged."""
        if self.is_constant or shift == 0.0:
            return self
        h = np.arange(1, self.n_harmonics + 1)[None, :] * shift
        c, s = np.cos(h), np.sin(h)
        return Motion(
            self.name,
            self.kind,
            self.a0,
            self.a * c + self.b * s,
            self.b * c - self.a * s,
            self.nominal_period,
            self.metadata,
        )

    def padded_coefficients(self, n_harmonics: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(a0, a, b) with zero harmonics appended up to n_harmonics."""
        if n_harmonics < self.n_harmonics:
            raise ValueError(f"motion {self.name} has {self.n_harmonics} harmonics")
        pad = ((0, 0), (0, n_harmonics - self.n_harmonics))
        return self.a0, np.pad(self.a, pad), np.pad(self.b, pad)

    # -- evaluation ---------------------------------------------------------------------
    def evaluate(self, phi, period: float | None = None):
        """f, f' and f'' at the phases phi (seconds), each of shape (len(phi), n)."""
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        n_p = phi.size
        f = np.broadcast_to(self.a0, (n_p, self.n_joints)).copy()
        df = np.zeros_like(f)
        ddf = np.zeros_like(f)
        if self.is_constant or self.n_harmonics == 0:
            return f, df, ddf
        w = self.angular_frequency(period)
        k = np.arange(1, self.n_harmonics + 1)
        kw = k * w
        ang = np.outer(phi.ravel(), kw)
        c, s = np.cos(ang), np.sin(ang)
        f += c @ self.a.T + s @ self.b.T
        df += (s * -kw) @ self.a.T + (c * kw) @ self.b.T
        ddf += (c * -(kw**2)) @ self.a.T + (s * -(kw**2)) @ self.b.T
        return f, df, ddf

    def phase_grid(self, samples: int, period: float | None = None) -> np.ndarray:
        """``samples`` phases uniformly over one played period (a single phase for a posture)."""
        T = self.period(period)
        if T is None:
            return np.zeros(1)
        return np.arange(samples) * (T / samples)

    def peak_speed(self, period: float | None = None, samples: int = 4096) -> np.ndarray:
        """max over phi of |f'| per joint, at the played period."""
        _, df, _ = self.evaluate(self.phase_grid(samples, period), period)
        return np.abs(df).max(axis=0)
