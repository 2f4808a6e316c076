"""Closed periodic paths of a robot frame in Cartesian space (``docs/recipe_format.md``).

Every path maps the phase phi (s) to a point, th = 2 pi phi / T_n running once around per
nominal period T_n: ``circle``, ``ellipse``, ``figure_eight`` (a lemniscate of Gerono),
``line`` (back and forth, cosine-timed so it stops smoothly at both ends) and ``waypoints``
(a closed periodic cubic spline through the points, parametrised by chord length). Each is
made from a recipe's ``[[motion]]`` table by :func:`path_from_entry`, which rejects unknown
keys and impossible values naming the field.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from cpgtool.files.fields import Fields

#: keys every path entry may have besides its own
COMMON_KEYS = {"name", "type", "description", "nominal_period"}


def _plane(normal, start, fields: Fields, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(u, v): the in-plane unit axes, u along ``start`` projected on the plane, v = n x u."""
    n = np.asarray(normal, float)
    if np.linalg.norm(n) < 1e-12:
        raise fields.error("must not be zero", "normal")
    n = n / np.linalg.norm(n)
    u = np.asarray(start, float)
    u = u - n * (u @ n)
    if np.linalg.norm(u) < 1e-9:
        raise fields.error("is parallel to the normal", key)
    u = u / np.linalg.norm(u)
    return u, np.cross(n, u)


@dataclass(frozen=True)
class TaskPath:
    """A periodic path: ``points(phi)`` (N, 3), its centre (where the regularising posture
    is solved) and, for provenance, the recipe's description of it."""

    name: str
    kind: str
    nominal_period: float
    center: np.ndarray
    spec: dict = field(default_factory=dict)

    def angle(self, phi) -> np.ndarray:
        return 2 * np.pi * np.asarray(phi, float) / self.nominal_period

    def points(self, phi) -> np.ndarray:
        raise NotImplementedError


@dataclass(frozen=True)
class PlanarCurve(TaskPath):
    """center + x(th) u + y(th) v in the plane through ``center`` with axes u, v."""

    u: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    x_of: Callable[[np.ndarray], np.ndarray] = np.cos
    y_of: Callable[[np.ndarray], np.ndarray] = np.sin

    def points(self, phi) -> np.ndarray:
        th = self.angle(phi)
        return (
            self.center[None, :] + self.x_of(th)[:, None] * self.u + self.y_of(th)[:, None] * self.v
        )


@dataclass(frozen=True)
class SplineLoop(TaskPath):
    spline: CubicSpline = None

    def points(self, phi) -> np.ndarray:
        s = np.mod(self.angle(phi) / (2 * np.pi), 1.0)
        return self.spline(s)


def _circle(f: Fields, base: dict) -> TaskPath:
    f.reject_unknown(COMMON_KEYS | {"center", "normal", "start", "radius"})
    r = f.number("radius", positive=True)
    u, v = _plane(f.vector("normal", 3), f.vector("start", 3), f, "start")
    return PlanarCurve(
        **base,
        center=f.vector("center", 3),
        u=u,
        v=v,
        x_of=lambda th: r * np.cos(th),
        y_of=lambda th: r * np.sin(th),
    )


def _ellipse(f: Fields, base: dict) -> TaskPath:
    f.reject_unknown(COMMON_KEYS | {"center", "normal", "start", "radii"})
    a, b = f.vector("radii", 2)
    if not (a > 0 and b > 0):
        raise f.error("both radii must be positive", "radii")
    u, v = _plane(f.vector("normal", 3), f.vector("start", 3), f, "start")
    return PlanarCurve(
        **base,
        center=f.vector("center", 3),
        u=u,
        v=v,
        x_of=lambda th: a * np.cos(th),
        y_of=lambda th: b * np.sin(th),
    )


def _figure_eight(f: Fields, base: dict) -> TaskPath:
    f.reject_unknown(COMMON_KEYS | {"center", "normal", "start", "size"})
    length, width = f.vector("size", 2)
    if not (length > 0 and width > 0):
        raise f.error("length and width must be positive", "size")
    u, v = _plane(f.vector("normal", 3), f.vector("start", 3), f, "start")
    return PlanarCurve(
        **base,
        center=f.vector("center", 3),
        u=u,
        v=v,
        x_of=lambda th: length / 2 * np.sin(th),
        y_of=lambda th: width / 2 * np.sin(2 * th),
    )


def _line(f: Fields, base: dict) -> TaskPath:
    f.reject_unknown(COMMON_KEYS | {"center", "direction", "length"})
    d = f.vector("direction", 3)
    if np.linalg.norm(d) < 1e-12:
        raise f.error("must not be zero", "direction")
    length = f.number("length", positive=True)
    d = d / np.linalg.norm(d)
    return PlanarCurve(
        **base,
        center=f.vector("center", 3),
        u=d,
        v=np.zeros(3),
        x_of=lambda th: length / 2 * np.cos(th),
        y_of=lambda th: 0 * th,
    )


def _waypoints(f: Fields, base: dict) -> TaskPath:
    f.reject_unknown(COMMON_KEYS | {"points"})
    raw = f.raw("points")
    if (
        not isinstance(raw, list)
        or len(raw) < 3
        or not all(
            isinstance(p, list)
            and len(p) == 3
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in p)
            for p in raw
        )
    ):
        raise f.error("expected three or more points [x, y, z]", "points")
    P = np.asarray(raw, dtype=float)
    if not np.all(np.isfinite(P)):
        raise f.error("values must be finite", "points")
    chords = np.linalg.norm(np.diff(np.vstack([P, P[:1]]), axis=0), axis=1)
    if np.any(chords < 1e-6):
        raise f.error("two consecutive points coincide (the loop closes by itself)", "points")
    s = np.r_[0.0, np.cumsum(chords)] / chords.sum()
    spline = CubicSpline(s, np.vstack([P, P[:1]]), bc_type="periodic", axis=0)
    return SplineLoop(**base, center=P.mean(axis=0), spline=spline)


PATHS = {
    "circle": _circle,
    "ellipse": _ellipse,
    "figure_eight": _figure_eight,
    "line": _line,
    "waypoints": _waypoints,
}


def path_from_entry(f: Fields) -> TaskPath:
    """The path a recipe's ``[[motion]]`` entry describes (its ``type`` one of PATHS)."""
    kind = f.string("type")
    base = {
        "name": f.name("name"),
        "kind": kind,
        "nominal_period": f.number("nominal_period", positive=True, maximum=1e5),
        "spec": {k: v for k, v in f.table.items() if k not in ("name", "description")},
    }
    return PATHS[kind](f, base)
