"""The oscillators of ``oscillator.md`` built once as CasADi expressions.

One :class:`OscillatorModel` serves every motion of a given shape (number of joints, number of
harmonics) and variant: the motion's Fourier coefficients, its played frequency, the bounds and
the gains are *parameters* of the model, so a motion switch or a gain sweep changes numbers,
never the compiled code. psi_phi and psi_s1 come from automatic differentiation of psi.

Variants:
- ``"eq11"``: bounded-output oscillator (eq. 8) with psi of eq. (11);
- ``"eq17"``: the same with the relaxed psi of eq. (17, 18), exponent ``p`` (a parameter);
- ``"accel"``: the bounded-acceleration oscillator (docs/oscillator.md, "Bounded
  acceleration"): the output's speed lives in a braking envelope and its acceleration is
  assigned and saturated, so |yddot| < a_max (a parameter) besides the bounds of eq. 8;
- ``"unbounded"``: the programmable oscillator of eq. (1).

State x = (s1, s2, phi) in R^(2n+1); for ``"unbounded"`` s1 = s and s2 = sdot.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import Motion, fourier_series_sx

#: Steps clip |s1| and |s2| to this. At |s| = 40 the distance to the bound is
#: 2 dy exp(-80) = 3.6e-35 dy, below one ulp of any bound larger than 1e-19 in magnitude, and
#: the map's slope dy sech^2(s) = 7e-35 dy; powers of it up to the third (which the Jacobian
#: of the right-hand side holds) are still normal float64 numbers, so the right-hand side and
#: its Jacobian stay finite (at 150 they did not: 1e-132 cubed underflows). States from robot
#: states never exceed about 19 (float64 cannot place y closer to a bound than that); the
#: dynamics can push further (a speed pinned at its limit drives s2 on).
STATE_LIMIT = 40.0

VARIANTS = ("eq11", "eq17", "accel", "unbounded")

#: Names of the rows returned by :attr:`OscillatorModel.outputs`, in order.
OUTPUT_NAMES = (
    "y",
    "ydot",
    "yddot",
    "e1",
    "e2",
    "V",
    "W",
    "psi",
    "phidot",
    "bound_distance",
    "dV_dt",
    "f",
    "fp",
)


def uses_relaxed_psi(variant: str) -> bool:
    """Whether ``variant`` has a psi defined on the whole state space without condition (16):
    eq. (17)'s, and the bounded-acceleration variant's (its psi is saturated inside the
    speed envelope; it asks the acceleration margin instead, see
    :func:`cpgtool.core.conditions.require_playable`)."""
    return variant in ("eq17", "accel")


def variant_for(gains: Gains, *, bounded: bool = True) -> str:
    """The model variant the gains ask for: eq. 17 when p is set, the bounded-acceleration
    variant when a_max is."""
    if not bounded:
        return "unbounded"
    if gains.a_max is not None:
        return "accel"
    return "eq11" if gains.p is None else "eq17"


@dataclass(frozen=True)
class ParameterLayout:
    """Where each quantity sits in the model's parameter vector."""

    n: int
    harmonics: int
    blended: bool = False
    #: the bounded-acceleration variant's layout: one more slot, a_max per joint
    accel: bool = False

    @property
    def slices(self) -> dict[str, slice]:
        n, h = self.n, self.harmonics
        sizes = [
            ("a0", n),
            ("a", n * h),
            ("b", n * h),
            ("w", 1),
            ("center", n),
            ("half_range", n),
            ("velocity", n),
            ("B", n),
            ("K", n),
            ("D", n),
            ("gamma", 1),
            ("p", 1),
            ("lower", n),
            ("upper", n),
            ("inner_lower", n),
            ("inner_upper", n),
            ("inner_velocity", n),
        ]
        if self.accel:
            sizes += [("a_max", n)]
        if self.blended:
            # a blend from the motion above (a0, a, b, played at w_from, evaluated at w) to
            # (a0_to, a_to, b_to) over 1 / inv_tau seconds; see OscillatorModel
            sizes += [
                ("a0_to", n),
                ("a_to", n * h),
                ("b_to", n * h),
                ("w_from", 1),
                ("w_to", 1),
                ("inv_tau", 1),
                ("shape_start", 1),
                ("shape_end", 1),
                ("tempo_with_shape", 1),
            ]
        out, i = {}, 0
        for name, size in sizes:
            out[name] = slice(i, i + size)
            i += size
        return out

    @property
    def size(self) -> int:
        return max(s.stop for s in self.slices.values())

    def pack(
        self, motion: Motion, period: float | None, limits: JointLimits, gains: Gains
    ) -> np.ndarray:
        if motion.n_joints != self.n or limits.n != self.n:
            raise CpgtoolError(
                f"motion {motion.name!r} has {motion.n_joints} joints, the model {self.n}, "
                f"the limits {limits.n}",
                field=f"motions/{motion.name}",
            )
        gains = gains.for_joints(self.n)
        a0, a, b = motion.padded_coefficients(self.harmonics)
        v = np.empty(self.size)
        s = self.slices
        v[s["a0"]] = a0
        v[s["a"]] = a.ravel(order="F")
        v[s["b"]] = b.ravel(order="F")
        v[s["w"]] = motion.angular_frequency(period)
        v[s["center"]] = limits.center
        v[s["half_range"]] = limits.half_range
        v[s["velocity"]] = limits.velocity
        v[s["B"]], v[s["K"]], v[s["D"]] = gains.B, gains.K, gains.D
        v[s["gamma"]] = gains.gamma
        v[s["p"]] = 0.0 if gains.p is None else gains.p
        v[s["lower"]], v[s["upper"]] = limits.lower, limits.upper
        inner_lower, inner_upper, inner_velocity = limits.inner_bounds()
        v[s["inner_lower"]], v[s["inner_upper"]] = inner_lower, inner_upper
        v[s["inner_velocity"]] = inner_velocity
        if self.accel:
            if gains.a_max is None:
                raise CpgtoolError(
                    "the bounded-acceleration model needs a_max in the gains", field="cpg.a_max"
                )
            v[s["a_max"]] = gains.a_max
        return v

    def pack_blend(self, blend: Blend, limits: JointLimits, gains: Gains) -> np.ndarray:
        """The parameters of a blended model (``blended`` layout) for one :class:`Blend`."""
        if not self.blended:
            raise ValueError("pack_blend needs the blended layout")
        plain = ParameterLayout(self.n, self.harmonics, accel=self.accel)
        v = np.empty(self.size)
        v[: plain.size] = plain.pack(
            blend.source.rotated(-blend.shift), blend.source_period, limits, gains
        )
        s = self.slices
        a0, a, b = blend.target.padded_coefficients(self.harmonics)
        if blend.target.n_joints != self.n:
            raise CpgtoolError(
                f"motion {blend.target.name!r} has {blend.target.n_joints} "
                f"joints, the model {self.n}",
                field=f"motions/{blend.target.name}",
            )
        v[s["a0_to"]], v[s["a_to"]], v[s["b_to"]] = a0, a.ravel(order="F"), b.ravel(order="F")
        v[s["w"]] = blend.reference_frequency
        v[s["w_from"]] = blend.source.angular_frequency(blend.source_period)
        v[s["w_to"]] = blend.target.angular_frequency(blend.target_period)
        v[s["inv_tau"]] = 1.0 / blend.duration
        v[s["shape_start"]], v[s["shape_end"]] = blend.shape_window
        v[s["tempo_with_shape"]] = float(blend.tempo_with_shape)
        return v


def smoothstep(u):
    """The quintic smoothstep 10 u^3 - 15 u^4 + 6 u^5 on [0, 1] (0 below, 1 above): value 0 and
    1 at the ends with zero first and second derivatives, so a target blended with it keeps
    the right-hand side, and so y, ydot and yddot, continuous at both ends."""
    u = ca.fmin(ca.fmax(u, 0), 1)
    return u**3 * (10 + u * (-15 + 6 * u))


def blend_profile(sigma, w_from, w_to, shape_start, shape_end, tempo_with_shape=0.0):
    """The shape weight and the played angular frequency at blend progress sigma.

    The shape moves from source to target over [shape_start, shape_end] at the slower of the
    two tempos; before it the tempo falls from w_from to that with the source alone, after it
    it rises to w_to with the target alone (:attr:`Blend.shape_window` gives the window: the
    whole blend when the tempos are equal, its second or first half otherwise). Each ramp is
    a :func:`smoothstep`, so both profiles are C2. No motion is ever played faster than its
    own tempo while it has weight, so, up to the blend's own term w' (f_to - f_from) / tau
    (small for a long blend), the blended target keeps the speed limit and condition (16)
    whenever both motions do (the region of (16) is convex in (f, f')).

    With ``tempo_with_shape`` = 1 the tempo instead moves with the shape, w_from + (w_to -
    w_from) weight, so the blended shape is played at the blended tempo (a gait family's
    swing blends: a gait's shape played at another gait's tempo is what leaves the feet);
    the speed limit and condition (16) then rest on the blend check alone."""
    slowest = ca.fmin(w_from, w_to)
    weight = smoothstep((sigma - shape_start) / (shape_end - shape_start))
    omega = (
        w_from
        + (slowest - w_from) * smoothstep(sigma / ca.fmax(shape_start, 1e-300))
        + (w_to - slowest) * smoothstep((sigma - shape_end) / ca.fmax(1 - shape_end, 1e-300))
    )
    together = w_from + (w_to - w_from) * weight
    return weight, omega + tempo_with_shape * (together - omega)


@dataclass(frozen=True)
class Blend:
    """A blend from ``source`` (played with ``source_period``) to ``target`` over ``duration``
    seconds, the target's phase ``shift`` (rad of its cycle) ahead of the phase the source is
    at (0: both at the same fraction of their cycles)."""

    source: Motion
    source_period: float | None
    target: Motion
    target_period: float | None
    duration: float
    shift: float = 0.0
    #: where the shape starts (progress), overriding the halves: a stop (see
    #: :func:`cpgtool.core.blend_check.stopping_blend`) slows the source for that long
    shape_start: float | None = None
    #: the tempo moves with the shape over the whole blend (:func:`blend_profile`), instead
    #: of before or after it at the slower of the two tempos
    tempo_with_shape: bool = False

    @property
    def shape_window(self) -> tuple[float, float]:
        """Where in the blend (progress 0..1) the shape moves: all of it when both tempos
        are equal; the second half when the source is faster (the first half slows it down);
        the first half when the target is faster (the second half speeds it up)."""
        if self.shape_start is not None:
            return self.shape_start, 1.0
        if self.tempo_with_shape:
            return 0.0, 1.0
        wa = self.source.angular_frequency(self.source_period)
        wb = self.target.angular_frequency(self.target_period)
        if np.isclose(wa, wb, rtol=1e-12, atol=0.0):
            return 0.0, 1.0
        return (0.5, 1.0) if wa > wb else (0.0, 0.5)

    @property
    def reference_frequency(self) -> float:
        """The frequency both series are evaluated at during the blend: the target's, else
        the source's (blending into a posture), else 1 (posture to posture)."""
        for motion, period in (
            (self.target, self.target_period),
            (self.source, self.source_period),
        ):
            w = motion.angular_frequency(period)
            if w > 0:
                return w
        return 1.0

    def entry_phase(self, phi: float) -> float:
        """The blended model's phase at the start, from the source segment's phase phi:
        (w_source phi + shift) / w_reference, so the source's target does not move."""
        w = self.source.angular_frequency(self.source_period)
        return (w * phi + self.shift) / self.reference_frequency


#: The largest float64 below 1: the clamp of u in eq. (11) (see OscillatorModel).
U_MAX = float(np.nextafter(1.0, 0.0))

#: |u| up to which eq. (11)'s psi is atanh(u) exactly; beyond, :func:`continued_atanh`.
#: Condition (16) with margin m gives |u| <= 1 - m / (1 - r^2) <= 1 - m on the whole state
#: space, so every motion with m >= 1e-6 never leaves the exact part.
U_CONTINUED = 1.0 - 1e-6


def continued_atanh(u):
    """atanh(u) for |u| <= U_CONTINUED, continued beyond by a bounded C1 tail:

        psi = atanh(u_c) + sign(u) k delta x / (1 + x),  x = (|u| - U_CONTINUED) / delta,

    with u_c = u clipped to +-U_CONTINUED, k = 1 / (1 - U_CONTINUED^2) (atanh's slope there)
    and delta = 1 - U_CONTINUED, so the tail adds at most k delta ~ 0.5. atanh clamped at
    nextafter(1, 0) instead is continuous but its slope, 1 / (1 - u^2), grows without bound
    on the way: where a blend or a resync takes |u| through 1 (condition (16) broken) the
    rate of s2 reached 1e9 /s and beyond, and the substeps, each moving s2 by at most
    MAX_MOVE_S2 at its starting rate, shrank as fast as they approached the clamp and never
    reached it (issue 45's online case). With the tail the rate of psi is at most
    |du/dt| / (1 - U_CONTINUED^2). In the exact part the tail is exactly 0 (not a rounding)."""
    a = ca.fabs(u)
    delta = 1.0 - U_CONTINUED
    slope = 1.0 / (1.0 - U_CONTINUED**2)
    x = ca.fmax(a - U_CONTINUED, 0) / delta
    clipped = ca.fmin(ca.fmax(u, -U_CONTINUED), U_CONTINUED)
    return ca.atanh(clipped) + ca.sign(u) * (slope * delta) * x / (1 + x)


def output_map(s1, s2, par):
    """y, ydot and the distance of y to its nearer bound, in float64 without cancellation.

    The distance d = dy (1 - |tanh s1|) = 2 dy / (1 + exp(2 |s1|)) is computed directly from
    s1, and y = upper - d (s1 >= 0) or lower + d (s1 < 0), so y is exact to rounding where it
    is close to a bound. Where the exact y is closer to a bound than float64 can resolve, it
    is rounded *inwards*: y lies in [nextafter(lower, +inf), nextafter(upper, -inf)] and |ydot|
    is at most nextafter(dv, 0), so the output is at least one ulp strictly inside its bounds.
    The distance returned is the exact one (not the rounded y's).
    """
    dy, dv = par["half_range"], par["velocity"]
    e = ca.exp(-2 * ca.fabs(s1))
    d = 2 * dy * e / (1 + e)
    y = ca.if_else(s1 >= 0, par["upper"] - d, par["lower"] + d)
    y = ca.fmin(ca.fmax(y, par["inner_lower"]), par["inner_upper"])
    v = par["inner_velocity"]
    ydot = ca.fmin(ca.fmax(dv * ca.tanh(s2), -v), v)
    return y, ydot, d


def sech2(s):
    """1 / cosh(s)^2 = 4 e / (1 + e)^2 with e = exp(-2 |s|): one exponential (cosh would
    bring sinh in its derivative), no overflow for any |s| (it underflows past |s| = 372)."""
    e = ca.exp(-2 * ca.fabs(s))
    return 4 * e / (1 + e) ** 2


def sat_p(u, p):
    """sat_p(u) = u / (1 + |u|^p)^(1/p)  (eq. 18).

    |u|^p is taken as 0 at u = 0 by an if_else: p is a symbol, and the derivative of a^p
    carries a^p log(a) (for p), which is 0 * -inf = NaN at a = 0 even with a zero seed; that
    NaN reached the Jacobian (and so CVODES and the substeps) at every state of a posture."""
    a = ca.fabs(u)
    a_p = ca.if_else(a > 0, a**p, 0)
    return u / (1 + a_p) ** (1 / p)


def relaxed_psi(u, p):
    """psi = atanh(sat_p(u)) of eq. (17) without rounding sat_p onto +-1.

    For |u| > 1, 1 - sat_p(|u|) = 1 - (1 + |u|^-p)^(-1/p) = -expm1(-log1p(|u|^-p) / p) is
    computed directly: the direct form rounds sat_p to exactly 1 once |u|^-p / p < 1e-16
    (|u| = 20 at p = 15), and atanh(1) = inf made the right-hand side NaN. The distance is
    kept >= 2 exp(-2 STATE_LIMIT), so |psi| <= STATE_LIMIT + 0.35 (s2 is clipped to 40)."""
    a = ca.fabs(u)
    near = a <= 1
    far_a = ca.if_else(near, 2, a)  # keeps the branch not taken finite
    d = ca.fmax(-ca.expm1(-ca.log1p(far_a ** (-p)) / p), 2 * np.exp(-2 * STATE_LIMIT))
    far = ca.sign(u) * 0.5 * (ca.log(2 - d) - ca.log(d))
    return ca.if_else(near, ca.atanh(sat_p(u, p)), far)


#: The bounded-acceleration variant (docs/oscillator.md, "Bounded acceleration"). Within
#: about BRAKING_LAYER dy of a bound the speed allowed towards it falls linearly with the
#: distance, so no bound is reached in finite time; farther out it is the braking curve
#: sqrt(2 a_b d) of the deceleration a_b = BRAKING_SHARE a_max; and it never exceeds dv.
BRAKING_LAYER = 1e-3
BRAKING_SHARE = 0.5
#: Shares of the speed envelope and of a_max inside which the variant's psi and its
#: acceleration are left unsaturated: a motion within them is tracked exactly (the analogue
#: of condition (16), :func:`cpgtool.core.conditions.check_acceleration`).
ENVELOPE_SHARE = 0.99
ACCELERATION_SHARE = 0.9
#: |yddot| is kept under a_max (1 - ACCELERATION_ROUNDING), so rounding cannot reach it.
ACCELERATION_ROUNDING = 1e-9


def soft_clip(x, k, *, where=None):
    """x for |x| <= k, else sign(x) (k + (1 - k) w / (1 + w)), w = (|x| - k) / (1 - k): C1,
    odd, the identity inside [-k, k] and strictly inside (-1, 1) everywhere. The tail is
    rational, not a tanh: its slope falls like 1 / w^2, so atanh of it grows only like
    log(w) / 2 and its rate stays moderate far out (a tanh tail made atanh linear in w, with
    slope 1 / (1 - k): psi's phase rate, and with gamma the phase, became stiff). Written once
    for CasADi and NumPy (``where`` defaults to CasADi's if_else)."""
    where = ca.if_else if where is None else where
    a = abs(x)
    w = (a - k) / (1 - k)
    outer = k + (1 - k) * w / (1 + w)
    return where(a <= k, x, outer * (2 * (x >= 0) - 1))


def braking_speed(d, dy, dv, a_max, *, sqrt=None):
    """The speed V(d) allowed towards a bound at distance d (>= 0): dv sat_8(V_b / dv) with
    V_b = lam d / sqrt(1 + lam^2 d / (2 a_b)), a_b = BRAKING_SHARE a_max and
    lam = sqrt(a_b / (BRAKING_LAYER dy)); sat_8(w) = w / (1 + w^8)^(1/8). V(0) = 0,
    V <= min(lam d, sqrt(2 a_b d), dv), and V V' < a_b: moving at V towards the bound,
    slowing along the envelope needs less than a_b. Written once for CasADi and NumPy."""
    sqrt = ca.sqrt if sqrt is None else sqrt
    a_b = BRAKING_SHARE * a_max
    lam = sqrt(a_b / (BRAKING_LAYER * dy))
    w = lam * d / sqrt(1 + lam**2 * d / (2 * a_b)) / dv
    return dv * w / sqrt(sqrt(sqrt(1 + w**8)))


def speed_envelope(upper_distance, lower_distance, dy, dv, a_max, *, sqrt=None):
    """The centre m and half-width r of the speeds allowed at a position: ydot in
    (-V(lower_distance), V(upper_distance)); r > 0 everywhere (the two distances add up
    to 2 dy)."""
    up = braking_speed(upper_distance, dy, dv, a_max, sqrt=sqrt)
    down = braking_speed(lower_distance, dy, dv, a_max, sqrt=sqrt)
    return 0.5 * (up - down), 0.5 * (up + down)


def envelope_at(y, limits_lower, limits_upper, dv, a_max):
    """:func:`speed_envelope` (m, r) at positions y, in NumPy (initial states, resync and
    the playability checks)."""
    dy = 0.5 * (np.asarray(limits_upper) - np.asarray(limits_lower))
    return speed_envelope(limits_upper - y, y - limits_lower, dy, dv, a_max, sqrt=np.sqrt)


class OscillatorModel:
    """Symbolic right-hand side and outputs of one oscillator variant for (n joints, H harmonics).

    Attributes (CasADi Functions of (x, p)): ``rhs`` -> xdot; ``outputs`` -> the rows of
    :data:`OUTPUT_NAMES` stacked (each n long, except the scalars V, W, phidot, dV_dt);
    ``psi_terms`` -> (psi, psi_phi, diag psi_s1) for checks.
    """

    def __init__(
        self, n_joints: int, n_harmonics: int, variant: str = "eq11", blended: bool = False
    ):
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; one of {VARIANTS}")
        self.n, self.harmonics, self.variant = int(n_joints), int(n_harmonics), variant
        self.blended = bool(blended)
        self.layout = ParameterLayout(
            self.n, self.harmonics, self.blended, accel=variant == "accel"
        )
        n = self.n
        x = ca.SX.sym("x", 2 * n + 1 + self.blended)
        p = ca.SX.sym("p", self.layout.size)
        s1, s2, phi = x[:n], x[n : 2 * n], x[2 * n]
        sl = self.layout.slices
        par = {k: p[v] for k, v in sl.items()}

        def series(prefix):
            return fourier_series_sx(
                phi,
                par[f"a0{prefix}"],
                ca.reshape(par[f"a{prefix}"], n, self.harmonics),
                ca.reshape(par[f"b{prefix}"], n, self.harmonics),
                par["w"],
            )

        f = series("")
        if self.blended:
            # docs/oscillator.md, "Blended switches": the target moves from the source series
            # to the target series with the weight smoothstep(sigma), sigma = (t - t_s) / tau a
            # state; the phase advances at r = w(sigma) / w_ref with the played frequency
            # blended too, so neither the target's phase nor its tempo jumps
            sigma = x[2 * n + 1]
            weight, omega = blend_profile(
                sigma,
                par["w_from"],
                par["w_to"],
                par["shape_start"],
                par["shape_end"],
                par["tempo_with_shape"],
            )
            f = (1 - weight) * f + weight * series("_to")
            tempo = omega / par["w"]

            def phase_rate(e):  # the rate of e along the phase at fixed sigma
                return tempo * ca.jacobian(e, phi)

            def rate(e):  # the nominal rate of e: phase and blend clock
                return phase_rate(e) + par["inv_tau"] * ca.jacobian(e, sigma)
        else:
            tempo = 1

            def phase_rate(e):
                return ca.jacobian(e, phi)

            rate = phase_rate
        fp = rate(f)
        fpp = rate(fp)
        fp_phase = fp if not self.blended else phase_rate(f)
        B, K, D, gamma = par["B"], par["K"], par["D"], par["gamma"]
        if variant == "unbounded":
            e1, e2 = s1 - f, s2 - fp
            s1dot = s2
            s2dot = fpp - B * e2 - K * e1
            W = ca.dot(e1, K * fp_phase) + ca.dot(e2, fpp if not self.blended else phase_rate(fp))
            V = 0.5 * ca.dot(K * e1, e1) + 0.5 * ca.dot(e2, e2)
            y, ydot, psi = s1, s2, fp
            yddot = s2dot
            bound_distance = ca.DM.inf(n)
            psi_phi = rate(psi)
            psi_s1: Any = ca.DM.zeros(n)
        else:
            c, dy, dv = par["center"], par["half_range"], par["velocity"]
            r = (f - c) / dy
            g_p = ca.atanh(r)
            J_gp = dy * (1 - r**2)  # dy (1 - tanh(g_p)^2)
            t2 = ca.tanh(s2)
            J_s1 = dy * sech2(s1)  # dy (1 - tanh(s1)^2), no cancellation
            u = (J_s1 / J_gp) * (fp / dv)  # tanh(g_v) = f' / dv
            if variant == "accel":
                # docs/oscillator.md, "Bounded acceleration": ydot = m + r tanh(s2) inside
                # the braking envelope (-V(d_lower), V(d_upper)) of the position
                a_max = par["a_max"]
                _, _, d = output_map(s1, s2, par)
                far = 2 * dy - d
                middle, half = speed_envelope(
                    ca.if_else(s1 >= 0, d, far), ca.if_else(s1 >= 0, far, d), dy, dv, a_max
                )
                speed = middle + half * t2
                tanh_psi = soft_clip(((J_s1 / J_gp) * fp - middle) / half, ENVELOPE_SHARE)
                tanh_psi = ca.fmin(ca.fmax(tanh_psi, -U_MAX), U_MAX)
                psi = ca.atanh(tanh_psi)
            elif variant == "eq11":
                # eq. (11) is defined for |u| < 1, which condition (16) gives on the whole
                # state space; beyond 1 - 1e-6 psi is continued (continued_atanh), and the
                # damping's tanh(psi) is u clamped where rounding puts |u| on 1
                tanh_psi = ca.fmin(ca.fmax(u, -U_MAX), U_MAX)
                psi = continued_atanh(u)
            else:
                tanh_psi = sat_p(u, par["p"])
                psi = relaxed_psi(u, par["p"])
            if variant != "accel":
                speed, half = dv * t2, dv
            s1dot = speed / J_s1  # (8a)
            psi_phi = rate(psi)  # the feed-forward: nominal rate
            psi_s1 = ca.diag(ca.jacobian(psi, s1))
            e1, e2 = s1 - g_p, s2 - psi
            s2dot = (
                psi_phi
                + ca.jtimes(psi, s1, s1dot)
                - B * e1
                - K * e2
                - (D / B) * half * (t2 - tanh_psi) / J_s1
            )  # (8b)
            if variant == "accel":
                # the acceleration this s2dot gives, saturated under a_max; s2dot is then
                # the one that gives the saturated acceleration
                s2_gain = half * sech2(s2)
                drift = ca.jtimes(speed, s1, s1dot)
                wanted = drift + s2_gain * s2dot
                top = a_max * (1 - ACCELERATION_ROUNDING)
                inside = ca.fabs(wanted) <= ACCELERATION_SHARE * top
                yddot = ca.if_else(
                    inside, wanted, top * soft_clip(wanted / top, ACCELERATION_SHARE)
                )
                s2dot = ca.if_else(inside, s2dot, (yddot - drift) / s2_gain)
            g_p_dot = fp_phase / J_gp
            psi_phase = psi_phi if not self.blended else phase_rate(psi)
            W = ca.dot(D * e1 + B * e2, g_p_dot) + ca.dot(B * e1 + K * e2, psi_phase)
            V = 0.5 * (ca.dot(D * e1, e1) + 2 * ca.dot(B * e1, e2) + ca.dot(K * e2, e2))
            y, ydot, bound_distance = output_map(s1, s2, par)
            if variant == "accel":
                v = par["inner_velocity"]
                ydot = ca.fmin(ca.fmax(speed, -v), v)
            else:
                yddot = dv * (1 - t2**2) * s2dot
        phidot = tempo * (1 + gamma * W) if self.blended else 1 + gamma * W  # (8c)
        rows = [s1dot, s2dot, phidot] + ([par["inv_tau"]] if self.blended else [])
        # cse: AD of the Fourier series and of psi repeats subexpressions (about 20 % of the
        # right-hand side with 8 harmonics); merging them changes no value, only the cost
        xdot = ca.cse(ca.densify(ca.vertcat(*rows)))
        dV_dt = ca.jtimes(V, x, xdot)
        self.x, self.p, self.xdot = x, p, xdot
        self.rhs = ca.Function("rhs", [x, p], [xdot], ["x", "p"], ["xdot"])
        self.outputs = ca.Function(
            "outputs",
            [x, p],
            [
                ca.cse(
                    ca.densify(
                        ca.vertcat(
                            y, ydot, yddot, e1, e2, V, W, psi, phidot, bound_distance, dV_dt, f, fp
                        )
                    )
                )
            ],
            ["x", "p"],
            ["out"],
        )
        self.psi_terms = ca.Function(
            "psi_terms",
            [x, p],
            [ca.densify(v) for v in (psi, psi_phi, psi_s1)],
            ["x", "p"],
            ["psi", "psi_phi", "psi_s1"],
        )
        # the frame of the speed at a position y: ydot = middle + half tanh(s2) (eq. 8:
        # 0 and dv; the bounded-acceleration variant: its braking envelope), for maps
        # from robot states (the exported C's initial state and resync)
        y_at = ca.SX.sym("y", n)
        if variant == "accel":
            frame = speed_envelope(
                par["upper"] - y_at, y_at - par["lower"], par["half_range"], par["velocity"], a_max
            )
        else:
            frame = (ca.DM.zeros(n), par["velocity"])
        self.speed_frame = ca.Function(
            "speed_frame",
            [y_at, p],
            [ca.densify(v) for v in frame],
            ["y", "p"],
            ["middle", "half"],
        )
        # f, its nominal rate and second rate: of (phi, p), or of (x, p) for a blend
        self.desired = ca.Function(
            "desired",
            [x if self.blended else phi, p],
            [f, fp, fpp],
            ["x" if self.blended else "phi", "p"],
            ["f", "fp", "fpp"],
        )

    @property
    def bounded(self) -> bool:
        return self.variant != "unbounded"

    @property
    def state_size(self) -> int:
        return 2 * self.n + 1 + self.blended

    def output_slices(self) -> dict[str, slice]:
        n, out, i = self.n, {}, 0
        for name in OUTPUT_NAMES:
            size = 1 if name in ("V", "W", "phidot", "dV_dt") else n
            out[name] = slice(i, i + size)
            i += size
        return out

    def evaluate_outputs(self, x: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """Outputs at states x of shape (N, 2n+1) with one parameter vector: arrays (N, ...)."""
        x = np.atleast_2d(x)
        res = np.asarray(self.outputs(x.T, p)).T
        out = {}
        for name, sl in self.output_slices().items():
            block = res[:, sl]
            out[name] = (
                block[:, 0]
                if sl.stop - sl.start == 1 and name in ("V", "W", "phidot", "dV_dt")
                else block
            )
        return out


@functools.lru_cache(maxsize=64)
def oscillator_model(
    n_joints: int, n_harmonics: int, variant: str = "eq11", blended: bool = False
) -> OscillatorModel:
    """The shared model for a shape and variant (built once per process)."""
    return OscillatorModel(n_joints, n_harmonics, variant, blended)


def harmonics_bucket(n_harmonics: int) -> int:
    """Models are shared by motions padded to the next power of two harmonics (0 stays 0)."""
    if n_harmonics <= 0:
        return 0
    return 1 << (int(n_harmonics) - 1).bit_length()
