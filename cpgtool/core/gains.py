"""CPG gains B, K, D, gamma and the relaxation exponent p, with the check of assumption A3.2."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.limits import _vector

#: The range accepted for each of B, K and D (1/s and so on). Outside it the oscillator's time
#: scales leave what float64 integration can follow (1e300 gains gave raw CVODES failures).
GAIN_RANGE = (1e-6, 1e6)
#: The largest gamma accepted (the paper's runs use up to 10; sweeps up to 100).
GAMMA_MAX = 1e6
#: The largest eq. (17) exponent p accepted (p = 20 is already within 1e-9 of eq. 11's psi).
P_MAX = 1e3


@dataclass(frozen=True)
class Gains:
    """Diagonal gains of eq. (8). ``p`` selects psi: None for eq. (11), a number for eq. (17).
    ``a_max`` (rad/s^2 or m/s^2 per joint), when set, selects the bounded-acceleration
    variant (docs/oscillator.md, "Bounded acceleration"): |yddot| < a_max at every instant.

    A3.2 asks B, K, D > 0 and K D / B - B > 0 per joint (K D > B^2); gamma >= 0.
    The unbounded oscillator (eq. 1) uses B, K and gamma only.
    """

    B: np.ndarray
    K: np.ndarray
    D: np.ndarray
    gamma: float
    p: float | None = None
    a_max: np.ndarray | None = None

    def __init__(self, B, K, D, gamma, p=None, *, a_max=None, n: int | None = None):
        if n is None:
            given = (B, K, D) if a_max is None else (B, K, D, a_max)
            n = max(np.atleast_1d(np.asarray(v, dtype=float)).size for v in given)
        b = _vector(B, n, "cpg.B")
        k = _vector(K, n, "cpg.K")
        d = _vector(D, n, "cpg.D")
        g = float(gamma)
        if not np.isfinite(g):
            raise CpgtoolError("gamma must be finite", field="cpg.gamma")
        if p is not None:
            p = float(p)
            if not np.isfinite(p) or p <= 0:
                raise CpgtoolError(f"p must be a positive number, got {p}", field="cpg.p")
        for name, v in (("B", b), ("K", k), ("D", d)):
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        if a_max is not None:
            if p is not None:
                raise CpgtoolError(
                    "a_max selects the bounded-acceleration variant, which has its own psi: "
                    "leave p out",
                    field="cpg.a_max",
                )
            a_max = _vector(a_max, n, "cpg.a_max")
            if np.any(a_max <= 0):
                raise CpgtoolError(f"must be positive, got {a_max.min():g}", field="cpg.a_max")
            a_max.setflags(write=False)
        object.__setattr__(self, "gamma", g)
        object.__setattr__(self, "p", p)
        object.__setattr__(self, "a_max", a_max)

    FIELDS = ("B", "K", "D", "gamma", "p", "a_max")
    #: fields a stored form may leave out (files written before they existed)
    OPTIONAL = ("a_max",)

    def to_dict(self) -> dict:
        """The gains as JSON-ready data: B, K and D a number where every joint has the same
        value, else a list per joint; gamma; p (None for eq. 11). Inverse: :meth:`from_dict`."""

        def compact(v: np.ndarray):
            return float(v[0]) if np.all(v == v[0]) else [float(x) for x in v]

        out = {
            "B": compact(self.B),
            "K": compact(self.K),
            "D": compact(self.D),
            "gamma": self.gamma,
            "p": self.p,
        }
        if self.a_max is not None:  # left out otherwise: eq. 11 and 17 outputs unchanged
            out["a_max"] = compact(self.a_max)
        return out

    @classmethod
    def from_dict(
        cls, data, n: int | None = None, *, file: str | None = None, field: str = "gains"
    ) -> Gains:
        """Gains from :meth:`to_dict`'s form; a missing, unknown or malformed entry raises a
        located :class:`CpgtoolError` (``field.B`` and so on)."""
        if not isinstance(data, dict):
            raise CpgtoolError("must be a table of B, K, D, gamma, p", file=file, field=field)
        unknown = sorted(set(data) - set(cls.FIELDS))
        missing = [k for k in cls.FIELDS if k not in data and k not in cls.OPTIONAL]
        if unknown or missing:
            what = f"unknown {unknown}" if unknown else f"missing {missing}"
            raise CpgtoolError(f"{what} (expected {list(cls.FIELDS)})", file=file, field=field)
        try:
            return cls(
                data["B"],
                data["K"],
                data["D"],
                data["gamma"],
                data["p"],
                a_max=data.get("a_max"),
                n=n,
            )
        except CpgtoolError as err:
            raise CpgtoolError(
                err.message, file=file, field=f"{field}.{(err.field or '').split('.')[-1]}"
            ) from None
        except (TypeError, ValueError) as err:
            raise CpgtoolError(f"not numbers ({err})", file=file, field=field) from None

    @property
    def n(self) -> int:
        return self.B.size

    def for_joints(self, n: int) -> Gains:
        """The same gains broadcast to n joints (scalars are repeated)."""
        if self.n == n:
            return self
        if self.n != 1:
            raise CpgtoolError(
                f"gains are given for {self.n} joints, the motion has {n}", field="cpg"
            )
        return Gains(self.B, self.K, self.D, self.gamma, self.p, a_max=self.a_max, n=n)

    def a32_margin(self) -> np.ndarray:
        """K D / B - B per joint: positive where A3.2 holds."""
        return self.K * self.D / self.B - self.B

    def problems(self, *, bounded: bool = True) -> list[tuple[str, str]]:
        """Every way these gains break A3.2 (bounded) or eq. (1)'s needs, as (field, message)."""
        out = []
        low, high = GAIN_RANGE
        for name in ("B", "K") + (("D",) if bounded else ()):
            v = getattr(self, name)
            if np.any(v <= 0):
                out.append((f"cpg.{name}", f"must be positive, got {v.min():g}"))
            elif np.any(v < low) or np.any(v > high):
                bad = v[(v < low) | (v > high)][0]
                out.append((f"cpg.{name}", f"must be in [{low:g}, {high:g}], got {bad:g}"))
        if self.gamma < 0:
            out.append(("cpg.gamma", f"must be >= 0, got {self.gamma:g}"))
        elif self.gamma > GAMMA_MAX:
            out.append(("cpg.gamma", f"must be <= {GAMMA_MAX:g}, got {self.gamma:g}"))
        if self.p is not None and self.p > P_MAX:
            out.append(("cpg.p", f"must be <= {P_MAX:g}, got {self.p:g}"))
        if bounded and not out:
            m = self.a32_margin()
            if np.any(m <= 0):
                j = int(np.argmin(m))
                out.append(
                    (
                        "cpg",
                        f"A3.2 fails at joint {j}: K D = {self.K[j] * self.D[j]:g} "
                        f"must exceed B^2 = {self.B[j] ** 2:g}",
                    )
                )
        return out

    def check(self, *, bounded: bool = True) -> Gains:
        """Raise CpgtoolError naming the first gain that breaks A3.2; return self otherwise."""
        problems = self.problems(bounded=bounded)
        if problems:
            field, message = problems[0]
            raise CpgtoolError(message, field=field)
        return self
