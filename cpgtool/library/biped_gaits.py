"""ZMP-constrained Fourier gaits for the seven-link biped, by IPOPT over the coefficients.

A gait is a truncated Fourier series of q(t) with the stride period 2T. The two steps of a
stride are mirror images (imposed as linear constraints on the coefficients):

    q(t + T) = S(q(t)),   S(q) = (theta5, 2pi - theta4, 2pi - theta3, 2pi - theta2, theta1, theta0)

which is the same posture seen from the other foot. So the constraints are imposed on step 1
only, t in [0, T), with foot 1 the stance foot at x = 0 (``docs/biped_gaits.md``):

- double support, t in [0, d T]: the feet a closed chain. Foot 2's pose in foot 1's frame
  (ankle x, ankle z, sole angle) is held at (-L, 0, 0), and its velocity and acceleration at
  zero, within small bands; so the zero moment point is the same in both feet's frames;
- single support, t in (d T, T): foot 2's heel and toe above clearance sin^3(pi s) (s the
  swing fraction), and above a floor over the middle of the swing; the cube because lift-off
  and touch-down are at rest. By the symmetry foot 2 lands flat L ahead of foot 1 at t = T;
- the zero moment point inside the support polygon by a margin, both from point masses
  (eq. 21) and with the links' rotational inertias: [-b1, b2] in single support, from the
  rear heel to the front toe in double support;
- every coordinate inside the paper's bounds by a margin, knee flexion in [5, 100] deg, speeds
  under a fraction of 180 deg/s, and condition (16) with a margin.

The objective is the mean squared joint acceleration plus a torso-upright term. The seed is the
paper's construction: a ZMP path through the feet, the centre of mass from the cart-table
model (eq. 20: g zmp = g x - h xdd, solved periodically), the hip on it at constant height, a
swing-foot path, and two-link inverse kinematics of both legs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from cpgtool.core.motion import Motion
from cpgtool.library.solver_progress import with_progress
from cpgtool.robots.biped_model import GEOMETRY, GRAVITY, LOWER, SPEED_LIMIT, UPPER, biped_model

DEG = np.pi / 180
KNEE_FLEXION_NLP = (5.5 * DEG, 99.5 * DEG)  # imposed on the samples, inside KNEE_FLEXION


def mirror(q: np.ndarray) -> np.ndarray:
    """S(q): the posture with the roles of the legs exchanged (works on (..., 6) arrays)."""
    q = np.asarray(q, dtype=float)
    return np.stack(
        [
            q[..., 4],
            2 * np.pi - q[..., 3],
            2 * np.pi - q[..., 2],
            2 * np.pi - q[..., 1],
            q[..., 0],
            q[..., 5],
        ],
        axis=-1,
    )


MIRROR_P = mirror(np.eye(6)) - mirror(np.zeros((1, 6)))  # S(q) = q @ MIRROR_P + MIRROR_C
MIRROR_C = mirror(np.zeros(6))


@dataclass(frozen=True)
class GaitDesign:
    """What one gait must satisfy, and how the problem is discretised."""

    name: str
    step_length: float
    step_time: float
    double_support: float = 0.3  # fraction of the step
    harmonics: int = 12
    samples: int = 80  # per step, for the NLP
    hip_height: float | None = None  # seed only
    zmp_margin: float = 0.025  # m, NLP, both ways and both frames (acceptance: 0.02)
    clearance: float = 0.042  # m at mid-swing, NLP (acceptance: 0.04)
    clearance_floor: float = 0.012  # m over the middle 60 % of the swing (0.01)
    foot_tolerance: float = 0.0003  # m: rear ankle's x and z in double support
    foot_angle_tolerance: float = 0.0003  # rad: rear sole's angle in double support
    foot_speed_tolerance: float = 0.002  # m/s, the rear ankle's in double support
    foot_angular_speed_tolerance: float = 0.005  # rad/s
    foot_acceleration_tolerance: float = 0.03  # m/s^2
    foot_angular_acceleration_tolerance: float = 0.03  # rad/s^2
    bound_margin: float = 3 * DEG
    speed_fraction: float = 0.9
    condition16_margin: float = 0.02
    torso_weight: float = 10.0
    hip_height_weight: float = 0.0  # objective weight on (z_hip - seed hip height)^2
    extra: dict = field(default_factory=dict)

    @property
    def stride(self) -> float:
        return 2 * self.step_time


def _fourier_rows(t, H, w):
    """Rows [1, cos(k w t), sin(k w t)] and their first and second time derivatives."""
    t = np.atleast_1d(t)[:, None]
    k = np.arange(1, H + 1)[None, :]
    c, s = np.cos(k * w * t), np.sin(k * w * t)
    z = np.zeros((t.shape[0], 1))
    kw = k * w
    return (
        np.hstack([z + 1, c, s]),
        np.hstack([z, -kw * s, kw * c]),
        np.hstack([z, -(kw**2) * c, -(kw**2) * s]),
    )


def coefficients_to_motion(C: np.ndarray, design: GaitDesign, meta: dict) -> Motion:
    H = design.harmonics
    return Motion.fourier(design.name, design.stride, C[:, 0], C[:, 1 : H + 1], C[:, H + 1 :], meta)


# -- the paper's construction, used as the seed -------------------------------------------------
def _two_link(base, target, l_a, l_b, forward_sign):
    d = target - base
    D = np.linalg.norm(d, axis=1)
    D = np.minimum(D, 0.999 * (l_a + l_b))
    alpha = np.arccos(np.clip((l_a**2 + D**2 - l_b**2) / (2 * l_a * D), -1, 1))
    a1 = np.arctan2(d[:, 1], d[:, 0]) + forward_sign * alpha
    mid = base + l_a * np.stack([np.cos(a1), np.sin(a1)], axis=1)
    e = target - mid
    a2 = np.arctan2(e[:, 1], e[:, 0])
    return a1, a2


def seed_hip_height(design: GaitDesign) -> float:
    """The hip height of the seed: the recipe's, or 0.80 m lowered until the stance leg reaches
    half a step ahead and behind with 4 % of its length to spare."""
    g = GEOMETRY
    if design.hip_height is not None:
        return design.hip_height
    return float(
        min(0.80, np.sqrt((0.96 * (g.shank + g.thigh)) ** 2 - (design.step_length / 2 + 0.05) ** 2))
    )


def seed_samples(design: GaitDesign, n_stride: int = 256) -> np.ndarray:
    """q over one stride (n_stride samples from t = 0) by the paper's construction."""
    g = GEOMETRY
    L, T, d = design.step_length, design.step_time, design.double_support
    n = n_stride // 2
    t = np.arange(n) * T / n
    foot_mid = (g.toe - g.heel) / 2
    s_ds = np.clip(t / (d * T), 0, 1)
    blend = 0.5 - 0.5 * np.cos(np.pi * s_ds)
    zmp = (-L + foot_mid) + L * blend
    h = seed_hip_height(design)
    com_h = h + 0.2
    r = zmp - L * t / T
    rk = np.fft.rfft(r)
    k = np.arange(rk.size)
    x_com = np.fft.irfft(rk / (1 + com_h / GRAVITY * (2 * np.pi * k / T) ** 2), n) + L * t / T
    hip = np.stack([x_com, np.full(n, h)], axis=1)
    s_sw = np.clip((t - d * T) / ((1 - d) * T), 0, 1)
    foot_x = -L + 2 * L * (s_sw - np.sin(2 * np.pi * s_sw) / (2 * np.pi))
    foot_z = 0.06 * (0.5 - 0.5 * np.cos(2 * np.pi * s_sw))
    ankle1 = np.zeros((n, 2))
    ankle2 = np.stack([foot_x, foot_z], axis=1)
    aS1, aT1 = _two_link(ankle1, hip, g.shank, g.thigh, -1.0)
    aT2, aS2 = _two_link(hip, ankle2, g.thigh, g.shank, +1.0)
    aF2 = np.zeros(n)
    q = np.stack(
        [
            aS1,
            np.pi - (aT1 - aS1),
            aT2 - aT1,
            np.pi - (aS2 - aT2),
            aS2 + np.pi - aF2,
            np.full(n, np.pi / 2),
        ],
        axis=1,
    )
    centre = (LOWER + UPPER) / 2
    q = centre + np.mod(q - centre + np.pi, 2 * np.pi) - np.pi
    return np.vstack([q, mirror(q)])


def seed_coefficients(design: GaitDesign) -> np.ndarray:
    q = seed_samples(design)
    m = Motion.fit(design.name, q, design.stride, design.harmonics)
    return np.hstack([m.a0[:, None], m.a, m.b])


# -- the NLP ------------------------------------------------------------------------------------
@dataclass
class GaitSolution:
    motion: Motion
    seed: Motion
    status: str
    iterations: int
    success: bool


#: The outputs of :func:`sample_function`, in order (each one row unless a count is given).
SAMPLE_OUTPUTS = (
    ("zmp_band", 4),
    ("heel2_z", 1),
    ("toe2_z", 1),
    ("foot_pose", 3),
    ("foot_velocity", 3),
    ("foot_acceleration", 3),
    ("q", 6),
    ("qd", 6),
    ("condition16", 6),
)


def _output_slices() -> dict[str, slice]:
    out, k = {}, 0
    for name, n in SAMPLE_OUTPUTS:
        out[name] = slice(k, k + n)
        k += n
    return out


OUTPUT = _output_slices()
N_OUTPUTS = sum(n for _, n in SAMPLE_OUTPUTS)


def sample_function(design: GaitDesign) -> ca.Function:
    """Per sample (q, qd, qdd) of step 1 and the zero moment point's band [lo, hi] there ->
    the constrained quantities (``SAMPLE_OUTPUTS``) and the cost term.

    ``zmp_band``: (zmp - lo) and (hi - zmp) for eq. (21) and for the full-inertia zero
    moment point, each multiplied by den / (M g) (den the vertical ground force, M g the
    weight), so they are >= 0 exactly when the point is in the band, and in metres near
    static balance; then foot 2's heel and toe heights; foot 2's pose in foot 1's frame
    (ankle x + L, ankle z, sole angle) with its velocity and acceleration, which double
    support holds at zero: the feet then form a closed chain, and the zero moment point is
    the same in both feet's frames; the coordinates, their speeds and the margins of
    condition (16)."""
    bm = biped_model()
    L = design.step_length
    q, qd, qdd = (ca.SX.sym(n, 6) for n in ("q", "qd", "qdd"))
    band = ca.SX.sym("band", 2)
    fr = bm.frame_expression(q, 1, 0.0)
    heel2, toe2 = fr[:, 2], fr[:, 3]
    foot = bm.foot_motion_expression(q, qd, qdd, 1, 0.0)
    terms = bm.zmp_terms_expression(q, qd, qdd, 1, 0.0)
    num, spin, den = terms[0], terms[1], terms[2]
    weight = bm.mass * GRAVITY
    zmp_rows = (
        ca.vertcat(
            num - band[0] * den,
            band[1] * den - num,
            num - spin - band[0] * den,
            band[1] * den - num + spin,
        )
        / weight
    )
    center, half = (LOWER + UPPER) / 2, (UPPER - LOWER) / 2
    r = (q - center) / half
    m16 = 1 - r**2 - ca.sqrt(qd**2 + 1e-12) / SPEED_LIMIT
    out = ca.vertcat(
        zmp_rows,
        heel2[1],
        toe2[1],
        foot[:, 0] + ca.DM([L, 0, 0]),
        foot[:, 1],
        foot[:, 2],
        q,
        qd,
        m16,
    )
    assert out.shape[0] == N_OUTPUTS
    hip_z = fr[1, 8]
    cost = (
        ca.sumsqr(qdd)
        + design.torso_weight * (q[5] - np.pi / 2) ** 2
        + design.hip_height_weight * (hip_z - seed_hip_height(design)) ** 2
    )
    return ca.Function("gait_sample", [q, qd, qdd, band], [out, cost])


def swing_clearance(design: GaitDesign, s: np.ndarray) -> np.ndarray:
    """The height the swing foot's heel and toe must keep at swing fraction s:
    clearance sin^3(pi s), at least ``clearance_floor`` over the middle 60 % of the swing.
    The cube: lift-off and touch-down are at rest (double support holds the foot's velocity
    and acceleration at zero), so the foot rises like s^3, which a profile growing like s
    would forbid."""
    lower = design.clearance * np.sin(np.pi * s) ** 3
    middle = (s >= 0.17) & (s <= 0.83)  # the floor from a little before 20 % to 80 %
    return np.where(middle, np.maximum(lower, design.clearance_floor), lower)


def zmp_band(design: GaitDesign, t: np.ndarray) -> np.ndarray:
    """(2, N): where the zero moment point must be at step times t, the support polygon
    shrunk by the margin: from the rear heel (double support) or the stance heel to the
    stance toe. At the end of double support it must already be on the front foot."""
    g = GEOMETRY
    L, T, d = design.step_length, design.step_time, design.double_support
    rear = np.where(t < d * T - 1e-12, -L - g.heel, -g.heel) + design.zmp_margin
    return np.stack([rear, np.full(t.size, g.toe - design.zmp_margin)])


def sample_bounds(design: GaitDesign, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds (N, N_OUTPUTS) of the sample function's outputs at step times
    t."""
    T, d = design.step_time, design.double_support
    N = t.size
    lo, hi = np.full((N, N_OUTPUTS), -np.inf), np.full((N, N_OUTPUTS), np.inf)
    ds = t <= d * T + 1e-12
    ss = ~ds
    lo[:, OUTPUT["zmp_band"]] = 0.0
    s = np.clip((t - d * T) / ((1 - d) * T), 0, 1)
    clearance = swing_clearance(design, s)
    for key in ("heel2_z", "toe2_z"):
        lo[ss, OUTPUT[key]] = clearance[ss, None]
    tol = design.foot_tolerance
    bands = {
        "foot_pose": [tol, tol, design.foot_angle_tolerance],
        "foot_velocity": [
            design.foot_speed_tolerance,
            design.foot_speed_tolerance,
            design.foot_angular_speed_tolerance,
        ],
        "foot_acceleration": [
            design.foot_acceleration_tolerance,
            design.foot_acceleration_tolerance,
            design.foot_angular_acceleration_tolerance,
        ],
    }
    for key, band in bands.items():
        lo[ds, OUTPUT[key]] = -np.array(band)
        hi[ds, OUTPUT[key]] = np.array(band)
    lo_q = LOWER + design.bound_margin
    hi_q = UPPER - design.bound_margin
    lo_q[1], hi_q[1] = np.pi - KNEE_FLEXION_NLP[1], np.pi - KNEE_FLEXION_NLP[0]
    lo_q[3], hi_q[3] = np.pi + KNEE_FLEXION_NLP[0], np.pi + KNEE_FLEXION_NLP[1]
    lo[:, OUTPUT["q"]], hi[:, OUTPUT["q"]] = lo_q, hi_q
    vmax = design.speed_fraction * SPEED_LIMIT
    lo[:, OUTPUT["qd"]], hi[:, OUTPUT["qd"]] = -vmax, vmax
    lo[:, OUTPUT["condition16"]] = design.condition16_margin
    return lo, hi


def sample_times(design: GaitDesign) -> np.ndarray:
    """Step-1 times where the NLP constrains the gait: a uniform grid over [0, T), refined to a
    quarter interval around the end of double support and over the last two intervals up to
    T itself (where the support polygon changes and the zero moment point moves fastest)."""
    T, N = design.step_time, design.samples
    h = T / N
    tail = T - 2 * h + np.arange(1, 9) * h / 4
    lift = design.double_support * T + np.arange(-4, 5) * h / 4
    return np.unique(np.round(np.r_[np.arange(N) * h, tail, lift], 12))


def _symmetry_matrix(H: int) -> ca.DM:
    """The linear map c -> vec((-1)^k a_k - P a_k) of the step symmetry (c = vec(C))."""
    ncoef = 2 * H + 1
    sign = np.r_[1.0, (-1.0) ** np.arange(1, H + 1), (-1.0) ** np.arange(1, H + 1)]
    P = MIRROR_P.T
    return ca.sparsify(ca.DM(np.kron(np.diag(sign), np.eye(6)) - np.kron(np.eye(ncoef), P)))


def _symmetry_offset(ncoef: int) -> ca.DM:
    return ca.DM(np.r_[MIRROR_C, np.zeros(6 * (ncoef - 1))])


def _lifted_derivatives(
    design: GaitDesign, band: np.ndarray, n_coef: int, A: ca.DM, sym: ca.DM, keep: np.ndarray
) -> tuple[ca.Function, ca.Function]:
    """The constraint Jacobian and the Lagrangian's Hessian of the lifted NLP (see
    :func:`design_gait`), assembled from per-sample SX blocks (CasADi AD of the sample
    function): the Jacobian is [[S, 0], [-A, I], [0, P blockdiag(J_k)]] with P the kept rows,
    the Hessian blockdiag(0, H_1 .. H_N) with H_k the 18 x 18 Hessian of
    sigma cost_k / N + lam_k^T out_k."""
    N = band.shape[1]
    fn = sample_function(design)
    m = fn.size1_out(0)
    z = ca.SX.sym("z", 18)
    lam = ca.SX.sym("lam", m)
    sigma = ca.SX.sym("sigma")
    b = ca.SX.sym("band", 2)
    out, cost = fn(z[:6], z[6:12], z[12:], b)
    jac_block = ca.Function("gait_jacobian_block", [z, b], [out, ca.jacobian(out, z)]).map(
        N, "serial"
    )
    hess_block = ca.Function(
        "gait_hessian_block",
        [z, b, lam, sigma],
        [ca.triu(ca.hessian(sigma * cost / N + ca.dot(lam, out), z)[0])],
    ).map(N, "serial")
    kept = np.flatnonzero(keep)
    P = ca.DM(ca.Sparsity.triplet(kept.size, m * N, list(range(kept.size)), kept.tolist()), 1.0)
    n_eq = sym.shape[0] + 18 * N
    x = ca.MX.sym("x", n_coef + 18 * N)
    p = ca.MX.sym("p", 0)
    c, zs = x[:n_coef], x[n_coef:]
    Z = ca.reshape(zs, 18, N)
    outs, Js = jac_block(Z, ca.DM(band))
    J_out = P @ ca.diagcat(*(Js[:, 18 * k : 18 * (k + 1)] for k in range(N)))
    J = ca.vertcat(
        ca.horzcat(sym, ca.DM(sym.shape[0], 18 * N)),
        ca.horzcat(-A, ca.DM.eye(18 * N)),
        ca.horzcat(ca.DM(kept.size, n_coef), J_out),
    )
    g = ca.vertcat(sym @ c - _symmetry_offset(n_coef // 6), zs - A @ c, P @ ca.vec(outs))
    jac_g = ca.Function("jac_g", [x, p], [g, J], ["x", "p"], ["g", "jac_g_x"])
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", n_eq + kept.size)
    Lam = ca.reshape(P.T @ lam_g[n_eq:], m, N)
    Hs = hess_block(Z, ca.DM(band), Lam, lam_f)
    Hess = ca.diagcat(ca.DM(n_coef, n_coef), *(Hs[:, 18 * k : 18 * (k + 1)] for k in range(N)))
    hess = ca.Function(
        "hess_lag", [x, p, lam_f, lam_g], [Hess], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"]
    )
    return jac_g, hess


def design_gait(
    design: GaitDesign,
    progress: Callable[[str], None] | None = None,
    solver_options: dict | None = None,
) -> GaitSolution:
    """Solve the gait NLP of the module docstring with IPOPT (exact Hessian).

    The problem is lifted: besides the Fourier coefficients c, the samples z_k = (q, qd, qdd)
    at the constrained times are variables, tied to c by the linear equalities z_k = A_k c
    (A_k = kron(Fourier rows at t_k, I_6)). Every nonlinear constraint and cost term then
    depends on one z_k only, so the Jacobian and Hessian are sparse (18-wide blocks, see
    :func:`_lifted_derivatives`) and the KKT system stays sparse for MUMPS, where the
    coefficients alone would make every row dense. Constraint rows with no finite bound are
    left out. IPOPT's iterations are reported to ``progress``; a KeyboardInterrupt it raises
    stops the solve."""
    H = design.harmonics
    w = 2 * np.pi / design.stride
    ncoef = 2 * H + 1
    n_coef = 6 * ncoef
    t = sample_times(design)
    N = t.size
    F = np.stack(_fourier_rows(t, H, w), axis=1)  # (N, 3, ncoef)
    x = ca.MX.sym("x", n_coef + 18 * N)  # vec(C) column-major, vec(Z)
    Z = ca.reshape(x[n_coef:], 18, N)
    band = zmp_band(design, t)
    _, cost = sample_function(design).map(N, "serial")(Z[:6, :], Z[6:12, :], Z[12:, :], ca.DM(band))
    lo, hi = sample_bounds(design, t)
    lo, hi = lo.T.ravel(order="F"), hi.T.ravel(order="F")
    keep = np.isfinite(lo) | np.isfinite(hi)
    # z_k = A_k c: (q, qd, qdd)_k = C @ F[k, level] for level 0, 1, 2
    A = ca.sparsify(ca.DM(np.concatenate([np.kron(F[k], np.eye(6)) for k in range(N)])))
    sym = _symmetry_matrix(H)
    jac_g, hess = _lifted_derivatives(design, band, n_coef, A, sym, keep)
    g = jac_g(x, ca.MX(0, 1))[0]
    n_eq = sym.shape[0] + 18 * N
    lbg = np.concatenate([np.zeros(n_eq), lo[keep]])
    ubg = np.concatenate([np.zeros(n_eq), hi[keep]])
    nlp = {"x": x, "f": ca.sum2(cost) / N, "g": g}
    opts = {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": 3000,
        "ipopt.tol": 1e-8,
        "ipopt.acceptable_tol": 1e-6,
        "ipopt.mu_strategy": "adaptive",
        "jac_g": jac_g,
        "hess_lag": hess,
    }
    opts.update(solver_options or {})
    opts, callback = with_progress(opts, nlp, progress, "gait_progress")
    solver = ca.nlpsol("gait", "ipopt", nlp, opts)  # type: ignore[arg-type]
    C0 = seed_coefficients(design)
    c0 = C0.ravel(order="F")
    res = solver(x0=np.concatenate([c0, np.asarray(A @ c0).ravel()]), lbg=lbg, ubg=ubg)
    if callback is not None:
        callback.reraise()
    st = solver.stats()
    Copt = np.asarray(res["x"][:n_coef]).reshape(6, ncoef, order="F")
    meta = {"solver_status": st["return_status"], "iterations": st["iter_count"]}
    seed = coefficients_to_motion(C0, design, {})
    return GaitSolution(
        coefficients_to_motion(Copt, design, meta),
        seed,
        st["return_status"],
        st["iter_count"],
        bool(st["success"]),
    )


# -- verification on a dense grid ----------------------------------------------------------------
def support_polygon(t: np.ndarray, design: GaitDesign) -> tuple[np.ndarray, np.ndarray]:
    """(rear, front) x of the support polygon over the stride: step 1 stance foot 1 at 0, step 2
    stance foot 2 at L; double support spans from the rear heel to the front toe."""
    g = GEOMETRY
    L, T, d = design.step_length, design.step_time, design.double_support
    tau = np.mod(t, 2 * T)
    second = tau >= T
    local = tau - T * second
    base = np.where(second, L, 0.0)
    ds = local <= d * T
    rear = base - g.heel - np.where(ds, L, 0.0)
    front = base + g.toe
    return rear, front


def stride_kinematics(motion: Motion, design: GaitDesign, samples: int = 2000) -> dict:
    """Frames, zero moment points and the support polygon over one stride, in the stance
    rule's frame (foot 1 flat at x = 0 in step 1, foot 2 at x = L in step 2) and, for the
    double-support checks, in the other foot's frame (foot 2 at x = -L in step 1, foot 1 at
    x = 0 in step 2), where it is computed as if that foot were the one fixed to the floor."""
    bm = biped_model()
    T, L = design.step_time, design.step_length
    t = np.arange(samples) * design.stride / samples
    q, qd, qdd = motion.evaluate(t)
    second = t >= T
    out = {"t": t, "q": q, "qd": qd, "qdd": qdd, "second_step": second}
    frames: dict[str, np.ndarray] = {}
    zmp = {
        key: np.empty(samples)
        for key in ("point_mass", "full", "point_mass_other", "full_other", "centroidal")
    }
    foot = np.empty((samples, 3, 3))
    for stance, mask, x0, other_x0 in ((1, ~second, 0.0, -L), (2, second, L, 0.0)):
        other = 3 - stance
        fr = bm.frames(q[mask], stance, x0)
        for name, v in fr.items():
            frames.setdefault(name, np.empty((samples, 2)))[mask] = v
        args = (q[mask], qd[mask], qdd[mask])
        zmp["point_mass"][mask], zmp["full"][mask] = bm.zmps(*args, stance, x0)
        zmp["centroidal"][mask] = bm.zmp_centroidal(*args, stance, x0)
        zmp["point_mass_other"][mask], zmp["full_other"][mask] = bm.zmps(*args, other, other_x0)
        pose = bm.foot_motion(*args, stance, x0)
        pose[:, 0, 0] -= other_x0  # deviation from where the other foot belongs
        foot[mask] = pose
    out["frames"], out["zmp"], out["foot_motion"] = frames, zmp, foot
    out["polygon"] = support_polygon(t, design)
    return out


def verify_gait(motion: Motion, design: GaitDesign, samples: int = 2000) -> dict[str, float]:
    """The acceptance margins of a stored gait on ``samples`` points per stride: distances in
    m, angles in deg, rates in m/s (rad/s) and m/s^2 (rad/s^2)."""
    g = GEOMETRY
    T, L, d = design.step_time, design.step_length, design.double_support
    k = stride_kinematics(motion, design, samples)
    t, fr = k["t"], k["frames"]
    local = np.mod(t, T)
    second = k["second_step"]

    def foot(i):
        heel, toe = fr[f"heel{i}"], fr[f"toe{i}"]
        angle = np.degrees(np.arctan2(toe[:, 1] - heel[:, 1], toe[:, 0] - heel[:, 0]))
        return heel, toe, angle

    h1, t1, ang1 = foot(1)
    h2, t2, ang2 = foot(2)
    # foot 1 is down from its landing (t = 0) until it lifts (t = T + d T); foot 2 lands at T
    down1 = (~second) | (local <= d * T)
    dev1 = np.max(np.abs(np.c_[h1[down1] - [-g.heel, 0.0], t1[down1, 1]]))
    down2_ds = (~second) & (local <= d * T)
    dev2 = np.max(np.abs(np.c_[h2[down2_ds] - [-L - g.heel, 0.0], t2[down2_ds, 1]]))
    still = max(dev1, dev2)
    flat = max(np.abs(ang1[down1]).max(), np.abs(ang2[down2_ds]).max())
    swing = (~second) & (local > d * T)
    lowest = np.minimum(h2[swing, 1], t2[swing, 1])
    s = (local[swing] - d * T) / ((1 - d) * T)
    mid = np.abs(s - 0.5) < 0.02
    middle = (s >= 0.2) & (s <= 0.8)
    # landing, seen from foot 1 (the frame before the switch of reference foot)
    landing = second & (local <= d * T)
    seen = biped_model().frames(k["q"][landing], 1, 0.0)
    landing_error = np.max(np.abs(np.c_[seen["heel2"] - [L - g.heel, 0.0], seen["toe2"][:, 1]]))
    rear, front = k["polygon"]
    z = k["zmp"]

    def margin(x):
        return np.minimum(x - rear, front - x)

    ds = local <= d * T
    zmp_margin = margin(z["point_mass"])
    fm = k["foot_motion"][ds]
    q, qd = k["q"], k["qd"]
    bound_margin = np.degrees(np.minimum(q - LOWER, UPPER - q).min())
    flex1 = np.degrees(np.pi - q[:, 1])
    flex2 = np.degrees(q[:, 3] - np.pi)
    center, half = (LOWER + UPPER) / 2, (UPPER - LOWER) / 2
    m16 = 1 - ((q - center) / half) ** 2 - np.abs(qd) / SPEED_LIMIT
    imin = int(np.argmin(zmp_margin))
    return {
        "samples": samples,
        "stance_foot_still_max_deviation_m": float(still),
        "stance_foot_flat_max_angle_deg": float(flat),
        "swing_foot_min_height_m": float(lowest.min()),
        "swing_foot_min_height_interior_m": float(lowest[(s > 0.02) & (s < 0.98)].min()),
        "swing_foot_mid_swing_clearance_m": float(lowest[mid].min()),
        "swing_heel_toe_min_height_middle_60_m": float(lowest[middle].min()),
        "landing_error_m": float(landing_error),
        "zmp_min_margin_m": float(zmp_margin.min()),
        "zmp_min_margin_time_s": float(t[imin]),
        "zmp_full_min_margin_m": float(margin(z["full"]).min()),
        "zmp_double_support_other_frame_min_margin_m": float(
            margin(z["point_mass_other"])[ds].min()
        ),
        "zmp_full_double_support_other_frame_min_margin_m": float(
            margin(z["full_other"])[ds].min()
        ),
        "zmp_double_support_frame_difference_max_m": float(
            max(
                np.abs(z["point_mass"] - z["point_mass_other"])[ds].max(),
                np.abs(z["full"] - z["full_other"])[ds].max(),
            )
        ),
        "zmp_point_mass_vs_centroidal_max_m": float(
            np.abs(z["point_mass"] - z["centroidal"]).max()
        ),
        "zmp_full_vs_pinocchio_centroidal_max_m": float(np.abs(z["full"] - z["centroidal"]).max()),
        "double_support_foot_offset_max_m": float(np.abs(fm[:, :2, 0]).max()),
        "double_support_foot_angle_max_deg": float(np.degrees(np.abs(fm[:, 2, 0]).max())),
        "double_support_foot_speed_max_m_s": float(np.abs(fm[:, :2, 1]).max()),
        "double_support_foot_angular_speed_max_rad_s": float(np.abs(fm[:, 2, 1]).max()),
        "double_support_foot_acceleration_max_m_s2": float(np.abs(fm[:, :2, 2]).max()),
        "double_support_foot_angular_acceleration_max_rad_s2": float(np.abs(fm[:, 2, 2]).max()),
        "bound_min_margin_deg": float(bound_margin),
        "max_speed_deg_s": float(np.degrees(np.abs(qd).max())),
        "knee_flexion_min_deg": float(min(flex1.min(), flex2.min())),
        "knee_flexion_max_deg": float(max(flex1.max(), flex2.max())),
        "condition16_min_margin": float(m16.min()),
    }


ACCEPTANCE = {
    "stance_foot_still_max_deviation_m": ("<=", 0.001),
    "stance_foot_flat_max_angle_deg": ("<=", 0.5),
    "swing_foot_min_height_m": (">", 0.0),
    "swing_foot_mid_swing_clearance_m": (">=", 0.04),
    "swing_heel_toe_min_height_middle_60_m": (">=", 0.01),
    "landing_error_m": ("<=", 0.001),
    "zmp_min_margin_m": (">=", 0.02),
    "zmp_full_min_margin_m": (">=", 0.02),
    "zmp_double_support_other_frame_min_margin_m": (">=", 0.015),
    "zmp_full_double_support_other_frame_min_margin_m": (">=", 0.015),
    "bound_min_margin_deg": (">", 0.0),
    "max_speed_deg_s": ("<", 180.0),
    "knee_flexion_min_deg": (">=", 5.0),
    "knee_flexion_max_deg": ("<=", 100.0),
    "condition16_min_margin": (">=", 0.0),
}


def acceptance_failures(report: dict[str, float]) -> list[str]:
    """The acceptance criteria of a gait that its verification report does not meet."""
    ops = {"<=": np.less_equal, "<": np.less, ">=": np.greater_equal, ">": np.greater}
    return [
        f"{key} = {report[key]:.4g} (needs {op} {limit:g})"
        for key, (op, limit) in ACCEPTANCE.items()
        if not ops[op](report[key], limit)
    ]


def standing_posture(
    reference: np.ndarray, com_x: float | None = None, solver_options: dict | None = None
) -> tuple[np.ndarray, dict]:
    """Both feet flat side by side, the centre of mass over the middle of the feet, knees bent
    (flexion in the design range), as close as possible to ``reference`` (IPOPT)."""
    bm = biped_model()
    g = GEOMETRY
    target = (g.toe - g.heel) / 2 if com_x is None else com_x
    q = ca.SX.sym("q", 6)
    zero = ca.SX.zeros(6)
    cons = ca.vertcat(
        q[2] - np.pi,
        q[3] - (2 * np.pi - q[1]),
        q[4] - q[0],
        bm.zmp_expression(q, zero, zero, 1, 0.0) - target,
    )
    lo = LOWER + 3 * DEG
    hi = UPPER - 3 * DEG
    lo[1], hi[1] = np.pi - KNEE_FLEXION_NLP[1], np.pi - KNEE_FLEXION_NLP[0]
    lo[3], hi[3] = np.pi + KNEE_FLEXION_NLP[0], np.pi + KNEE_FLEXION_NLP[1]
    solver = ca.nlpsol(
        "stand",
        "ipopt",
        {"x": q, "f": ca.sumsqr(q - reference), "g": cons},
        {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": 1e-12,
            **(solver_options or {}),
        },
    )
    res = solver(x0=np.clip(reference, lo, hi), lbx=lo, ubx=hi, lbg=0, ubg=0)
    st = solver.stats()
    return np.asarray(res["x"]).ravel(), {
        "solver_status": st["return_status"],
        "iterations": st["iter_count"],
        "success": bool(st["success"]),
    }
