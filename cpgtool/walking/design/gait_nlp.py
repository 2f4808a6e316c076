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

import casadi as ca
import numpy as np

from cpgtool.engine.compiled import compile_functions
from cpgtool.library.solver_progress import interrupts_at_iterations, with_progress
from cpgtool.walking.design.gait_seed import seed_coefficients, seed_hip_height
from cpgtool.walking.gaits import (
    KNEE_FLEXION_NLP,
    MIRROR_C,
    MIRROR_P,
    GaitDesign,
    GaitSolution,
    coefficients_to_motion,
    fourier_rows,
)
from cpgtool.walking.model import GEOMETRY, GRAVITY, LOWER, SPEED_LIMIT, UPPER, biped_model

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
#: a sample's parameters: the zero moment point's band (lo, hi) and the rear foot's distance
N_PARAMETERS = 3


def sample_function(design: GaitDesign) -> ca.Function:
    """Per sample (q, qd, qdd) of step 1 and its parameters (the zero moment point's band
    [lo, hi] there and the distance L behind the stance foot where the rear foot stands in
    double support) -> the constrained quantities (``SAMPLE_OUTPUTS``) and the cost term.

    ``zmp_band``: (zmp - lo) and (hi - zmp) for eq. (21) and for the full-inertia zero
    moment point, each multiplied by den / (M g) (den the vertical ground force, M g the
    weight), so they are >= 0 exactly when the point is in the band, and in metres near
    static balance; then foot 2's heel and toe heights; foot 2's pose in foot 1's frame
    (ankle x + L, ankle z, sole angle) with its velocity and acceleration, which double
    support holds at zero: the feet then form a closed chain, and the zero moment point is
    the same in both feet's frames; the coordinates, their speeds and the margins of
    condition (16)."""
    bm = biped_model()
    q, qd, qdd = (ca.SX.sym(n, 6) for n in ("q", "qd", "qdd"))
    band = ca.SX.sym("band", N_PARAMETERS)
    L = band[2]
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
        foot[:, 0] + ca.vertcat(L, 0, 0),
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
    """(3, N): the sample parameters at step times t: where the zero moment point must be,
    the support polygon shrunk by the margin (from the rear heel in double support, or the
    stance heel, to the stance toe; at the end of double support already on the front foot),
    and the step length behind the stance foot where the rear foot stands."""
    g = GEOMETRY
    L, T, d = design.step_length, design.step_time, design.double_support
    rear = np.where(t < d * T - 1e-12, -L - g.heel, -g.heel) + design.zmp_margin
    return np.stack([rear, np.full(t.size, g.toe - design.zmp_margin), np.full(t.size, L)])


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


def compiled_blocks(*functions: ca.Function) -> tuple[ca.Function, ...]:
    """The per-sample blocks as compiled C (the first with its Jacobian, so that CasADi can
    differentiate the constraints through it) (CasADi ``external`` Functions from the compile
    cache, :mod:`cpgtool.engine.compiled`), else as they are (CasADi's virtual machine, the
    same numbers): IPOPT evaluates them at every iteration for every sample, and compiled
    they cost 6 and 16 ms a sweep of 60 samples against 22 and 54 ms. They are compiled
    without optimisation (7 s the first time, then cached; -O1 would be 5x faster to
    evaluate and 9x slower to compile); the same design's blocks are the same code, so a
    family of gaits compiles them once."""
    path = compile_functions(
        "gait_nlp_blocks",
        list(functions),
        jacobians=(functions[0].name(),),
        rarely_run=tuple(f.name() for f in functions),
    )
    if path is None:
        return functions
    return tuple(ca.external(f.name(), str(path)) for f in functions)


def lifted_derivatives(
    fn: ca.Function,
    band: np.ndarray,
    n_coef: int,
    lift: tuple[ca.DM, np.ndarray],
    equalities: tuple[ca.DM, np.ndarray],
    keep: np.ndarray,
) -> tuple[ca.Function, ca.Function, ca.Function]:
    """The constraint function, the same with its Jacobian, and the Lagrangian's Hessian, of a
    lifted NLP over Fourier coefficients c and samples z_k (see :func:`design_gait`), assembled from
    per-sample SX blocks (CasADi AD of the sample function ``fn``). The constraints are, in
    order: the linear equalities E c = e (``equalities``), the lifting z_k = A_k c + a_k
    (``lift``: A stacked, a stacked) and the kept rows of the sample outputs. The Jacobian is
    [[E, 0], [-A, I], [0, P blockdiag(J_k)]] with P the kept rows, the Hessian
    blockdiag(0, H_1 .. H_N) with H_k the 18 x 18 Hessian of sigma cost_k / N + lam_k^T out_k."""
    A, a = lift
    E, e = equalities
    N = band.shape[1]
    m = fn.size1_out(0)
    z = ca.SX.sym("z", 18)
    lam = ca.SX.sym("lam", m)
    sigma = ca.SX.sym("sigma")
    b = ca.SX.sym("band", band.shape[0])
    samples = ca.SX.sym("samples")
    out, cost = fn(z[:6], z[6:12], z[12:], b)
    out_fn, jac_fn, hess_fn = compiled_blocks(
        ca.Function("gait_output_block", [z, b], [out]),
        ca.Function("gait_jacobian_block", [z, b], [out, ca.jacobian(out, z)]),
        ca.Function(
            "gait_hessian_block",
            [z, b, lam, sigma, samples],
            [ca.triu(ca.hessian(sigma * cost / samples + ca.dot(lam, out), z)[0])],
        ),
    )
    jac_block = jac_fn.map(N, "serial")
    hess_block = hess_fn.map(N, "serial")
    kept = np.flatnonzero(keep)
    P = ca.DM(ca.Sparsity.triplet(kept.size, m * N, list(range(kept.size)), kept.tolist()), 1.0)
    n_eq = E.shape[0] + 18 * N
    x = ca.MX.sym("x", n_coef + 18 * N)
    p = ca.MX.sym("p", 0)
    c, zs = x[:n_coef], x[n_coef:]
    Z = ca.reshape(zs, 18, N)
    _, Js = jac_block(Z, ca.DM(band))
    outs = out_fn.map(N, "serial")(Z, ca.DM(band))
    J_out = P @ ca.diagcat(*(Js[:, 18 * k : 18 * (k + 1)] for k in range(N)))
    J = ca.vertcat(
        ca.horzcat(E, ca.DM(E.shape[0], 18 * N)),
        ca.horzcat(-A, ca.DM.eye(18 * N)),
        ca.horzcat(ca.DM(kept.size, n_coef), J_out),
    )
    g = ca.vertcat(E @ c - ca.DM(e), zs - A @ c - ca.DM(a), P @ ca.vec(outs))
    jac_g = ca.Function("jac_g", [x, p], [g, J], ["x", "p"], ["g", "jac_g_x"])
    constraints = ca.Function("g", [x, p], [g])
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", n_eq + kept.size)
    Lam = ca.reshape(P.T @ lam_g[n_eq:], m, N)
    Hs = hess_block(Z, ca.DM(band), Lam, lam_f, N)
    Hess = ca.diagcat(ca.DM(n_coef, n_coef), *(Hs[:, 18 * k : 18 * (k + 1)] for k in range(N)))
    hess = ca.Function(
        "hess_lag", [x, p, lam_f, lam_g], [Hess], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"]
    )
    return constraints, jac_g, hess


def solve_lifted(
    fn: ca.Function,
    band: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray],
    lift: tuple[ca.DM, np.ndarray],
    equalities: tuple[ca.DM, np.ndarray],
    c0: np.ndarray,
    name: str,
    progress: Callable[[str], None] | None,
    solver_options: dict | None,
) -> tuple[np.ndarray, dict]:
    """Solve a lifted NLP (:func:`lifted_derivatives`) with IPOPT (exact Hessian) from the
    coefficients ``c0``; bounds (N, outputs) on the sample outputs, rows with no finite bound
    left out. The coefficients found and IPOPT's statistics; a KeyboardInterrupt raised in
    ``progress`` stops the solve and is raised again."""
    A, a = lift
    E, _ = equalities
    n_coef = c0.size
    N = band.shape[1]
    lo, hi = bounds[0].T.ravel(order="F"), bounds[1].T.ravel(order="F")
    keep = np.isfinite(lo) | np.isfinite(hi)
    x = ca.MX.sym("x", n_coef + 18 * N)
    Z = ca.reshape(x[n_coef:], 18, N)
    _, cost = fn.map(N, "serial")(Z[:6, :], Z[6:12, :], Z[12:, :], ca.DM(band))
    constraints, jac_g, hess = lifted_derivatives(fn, band, n_coef, lift, equalities, keep)
    g = constraints(x, ca.MX(0, 1))
    n_eq = E.shape[0] + 18 * N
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
        # nothing needs the multipliers of the (empty) parameters or of the bounds, whose
        # reverse derivatives would go through the compiled blocks (which have none)
        "calc_lam_p": False,
        "calc_lam_x": False,
    }
    opts.update(solver_options or {})
    opts, callback = with_progress(opts, nlp, progress, f"{name}_progress")
    solver = ca.nlpsol(name, "ipopt", nlp, opts)  # type: ignore[arg-type]
    with interrupts_at_iterations(callback):
        res = solver(x0=np.concatenate([c0, np.asarray(A @ c0).ravel() + a]), lbg=lbg, ubg=ubg)
    if callback is not None:
        callback.reraise()
    return np.asarray(res["x"][:n_coef]).ravel(), solver.stats()


def lifting(F: np.ndarray, mirrored: np.ndarray | None = None) -> tuple[ca.DM, np.ndarray]:
    """z_k = A_k c + a_k for Fourier rows F (N, 3, ncoef) at the samples: (q, qd, qdd)_k =
    C F_k; where ``mirrored`` is set, the sample is S(q) and its rates (the posture seen from
    the other foot, so the step is constrained as step 1 with that foot standing)."""
    N = F.shape[0]
    mirrored = np.zeros(N, dtype=bool) if mirrored is None else mirrored
    eye, P = np.eye(6), MIRROR_P.T
    A = ca.sparsify(
        ca.DM(np.concatenate([np.kron(F[k], P if mirrored[k] else eye) for k in range(N)]))
    )
    a = np.zeros((N, 18))
    a[mirrored, :6] = MIRROR_C
    return A, a.ravel()


def design_gait(
    design: GaitDesign,
    progress: Callable[[str], None] | None = None,
    solver_options: dict | None = None,
    start: np.ndarray | None = None,
) -> GaitSolution:
    """Solve the gait NLP of the module docstring with IPOPT (exact Hessian).

    The problem is lifted: besides the Fourier coefficients c, the samples z_k = (q, qd, qdd)
    at the constrained times are variables, tied to c by the linear equalities z_k = A_k c
    (A_k = kron(Fourier rows at t_k, I_6)). Every nonlinear constraint and cost term then
    depends on one z_k only, so the Jacobian and Hessian are sparse (18-wide blocks, see
    :func:`lifted_derivatives`) and the KKT system stays sparse for MUMPS, where the
    coefficients alone would make every row dense. Constraint rows with no finite bound are
    left out. IPOPT's iterations are reported to ``progress``; a KeyboardInterrupt it raises
    stops the solve. ``start`` (6 x (2H + 1) coefficients, a neighbouring gait's) replaces
    the seed as IPOPT's starting point: a family of gaits solved by continuation."""
    H = design.harmonics
    w = 2 * np.pi / design.stride
    ncoef = 2 * H + 1
    t = sample_times(design)
    F = np.stack(fourier_rows(t, H, w), axis=1)  # (N, 3, ncoef)
    C0 = seed_coefficients(design) if start is None else np.asarray(start, dtype=float)
    c, st = solve_lifted(
        sample_function(design),
        zmp_band(design, t),
        sample_bounds(design, t),
        lifting(F),
        (_symmetry_matrix(H), np.asarray(_symmetry_offset(ncoef)).ravel()),
        C0.ravel(order="F"),
        "gait",
        progress,
        solver_options,
    )
    Copt = c.reshape(6, ncoef, order="F")
    meta = {"solver_status": st["return_status"], "iterations": st["iter_count"]}
    seed = coefficients_to_motion(C0, design, {})
    return GaitSolution(
        coefficients_to_motion(Copt, design, meta),
        seed,
        st["return_status"],
        st["iter_count"],
        bool(st["success"]),
    )
