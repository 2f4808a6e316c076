"""Hostile cases for the floating-point guarantee (issue 9): random limits, gains, motions,
periods, switches and starts on the edge of the bounds, drawn as a hostile user would.

Distribution: limits of width 1e-3 to 10 rad (log-uniform) and speed limits of 1e-2 to 10
rad/s; B and K log-uniform in [0.1, 100] with one K D / B^2 log-uniform in [0.05, 11] (A3.2 fails
below 1: those cases must be refused); gamma uniform in [0, 100]; eq. (17) in 30 % of cases (p
log-uniform in [0.5, 20]); Fourier motions of 0-4 harmonics (0: a posture) reaching up to
1 - 1e-6 of the half-range; periods log-uniform 1 ms to 1e4 s; 1-3 segments; 30 % of starts
within 1e-12 to 1e-9 rad of a bound and 20 % with the speed within 1e-12 to 1e-9 rad/s of its
limit; 15 % of offline runs on RK4.

With ``accel`` (the bounded-acceleration model, issue 27) the gains carry a_max log-uniform in
[1e-3, 1e4] rad/s^2 per joint (no p), starts have their speed inside the braking envelope
(20 % within 1e-12 to 1e-9 of its edge, relative), and every output sample's |yddot| must be
under a_max (else ``over_acceleration``).

Used by ``tests/test_float_guarantee.py`` (a derandomized CI count) and by
``benchmarks/float_guarantee.py`` (100,000 cases).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpgtool import CpgtoolError, Gains, JointLimits, Motion, Segment

OUTCOMES = ("ok", "refused", "solver_error", "nonfinite", "on_bound", "over_acceleration", "crash")


def _log_uniform(rng, lo, hi, size=None):
    return 10.0 ** rng.uniform(np.log10(lo), np.log10(hi), size)


def draw_limits(rng) -> JointLimits:
    n = int(rng.integers(1, 4))
    width = _log_uniform(rng, 1e-3, 10.0, n)
    lower = rng.uniform(-3.0, 3.0, n)
    return JointLimits(lower, lower + width, _log_uniform(rng, 1e-2, 10.0, n))


def draw_gains(rng, n: int, accel: bool = False) -> Gains:
    B = _log_uniform(rng, 0.1, 100.0, n)
    K = _log_uniform(rng, 0.1, 100.0, n)
    D = float(_log_uniform(rng, 0.05, 11.0)) * B**2 / K
    p = float(_log_uniform(rng, 0.5, 20.0)) if rng.random() < 0.3 else None
    gamma = float(rng.uniform(0.0, 100.0))
    if accel:
        return Gains(B, K, D, gamma, a_max=_log_uniform(rng, 1e-3, 1e4, n))
    return Gains(B, K, D, gamma, p)


def draw_motion(rng, lim: JointLimits, name: str) -> tuple[Motion, float | None]:
    """A motion reaching up to 1 - 1e-6 of the half-range, with a random period and a peak
    speed of 1 % to 120 % of the limit (so some are refused)."""
    n = lim.n
    H = int(rng.integers(0, 5))
    reach = 1.0 - _log_uniform(rng, 1e-6, 1.0, n)
    center = rng.uniform(-1.0, 1.0, n) * reach
    a0 = lim.center + lim.half_range * center
    if H == 0:
        return Motion.constant(name, a0), None
    k = np.arange(1, H + 1)
    a = rng.normal(size=(n, H)) / k**2
    b = rng.normal(size=(n, H)) / k**2
    T = float(_log_uniform(rng, 1e-3, 1e4))
    shape = Motion.fourier(name, T, np.zeros(n), a, b)
    f, df, _ = shape.evaluate(shape.phase_grid(256))
    room = (reach - np.abs(center)) * lim.half_range
    amp = np.minimum(
        room / np.abs(f).max(axis=0),
        rng.uniform(0.01, 1.2, n) * lim.velocity / np.abs(df).max(axis=0),
    )
    return Motion.fourier(name, T, a0, a * amp[:, None], b * amp[:, None]), T


def draw_robot_state(rng, lim: JointLimits, a_max=None) -> tuple[np.ndarray, np.ndarray]:
    n = lim.n
    y0 = lim.center + lim.half_range * rng.uniform(-0.999, 0.999, n)
    if rng.random() < 0.3:
        side = rng.choice([-1.0, 1.0], n)
        gap = _log_uniform(rng, 1e-12, 1e-9, n)
        y0 = np.where(side > 0, lim.upper - gap, lim.lower + gap)
    if a_max is not None:  # the speed inside the braking envelope at y0
        from cpgtool.core.oscillator import envelope_at

        middle, half = envelope_at(y0, lim.lower, lim.upper, lim.velocity, a_max)
        ratio = rng.uniform(-0.99, 0.99, n)
        if rng.random() < 0.2:
            ratio = rng.choice([-1.0, 1.0], n) * (1 - _log_uniform(rng, 1e-12, 1e-9, n))
        return y0, middle + ratio * half
    v0 = lim.velocity * rng.uniform(-0.99, 0.99, n)
    if rng.random() < 0.2:
        v0 = rng.choice([-1.0, 1.0], n) * (lim.velocity - _log_uniform(rng, 1e-12, 1e-9, n))
    return y0, v0


@dataclass
class Case:
    seed: int
    limits: JointLimits
    gains: Gains
    segments: list[Segment]
    y0: np.ndarray
    ydot0: np.ndarray
    phi0: float
    t: np.ndarray
    method: str
    dt: float


def draw_case(seed: int, accel: bool = False) -> Case:
    rng = np.random.default_rng(seed)
    lim = draw_limits(rng)
    gains = draw_gains(rng, lim.n, accel)
    n_seg = int(rng.integers(1, 4))
    duration = float(_log_uniform(rng, 1.0, 60.0))
    starts = np.sort(rng.uniform(0.0, duration, n_seg))
    starts[0] = 0.0
    segments = []
    for i, s in enumerate(starts):
        m, T = draw_motion(rng, lim, f"m{i}")
        segments.append(Segment(float(s), m, T))
    y0, v0 = draw_robot_state(rng, lim, gains.a_max)
    method = "rk4" if rng.random() < 0.15 else "cvodes"
    t = np.linspace(0.0, duration, int(rng.integers(50, 400)))
    dt = float(_log_uniform(rng, 1e-4, 1e-2))
    return Case(seed, lim, gains, segments, y0, v0, float(rng.uniform(0, 10)), t, method, dt)


def outputs_inside(lim: JointLimits, y, ydot, distance=None, yddot=None, a_max=None) -> str:
    """'ok', 'nonfinite', 'on_bound' or (with ``a_max``) 'over_acceleration' for output
    samples (N, n)."""
    y, ydot = np.atleast_2d(y), np.atleast_2d(ydot)
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(ydot))):
        return "nonfinite"
    if a_max is not None and not np.all(np.isfinite(yddot)):
        return "nonfinite"
    if distance is not None and not (np.all(np.isfinite(distance)) and np.all(distance > 0)):
        return "on_bound"
    if np.any(y <= lim.lower) or np.any(y >= lim.upper) or np.any(np.abs(ydot) >= lim.velocity):
        return "on_bound"
    if a_max is not None and np.any(np.abs(np.atleast_2d(yddot)) >= a_max):
        return "over_acceleration"
    return "ok"


def run_offline(case: Case, method: str | None = None) -> tuple[str, str]:
    """Integrate a case; return (outcome, detail)."""
    from cpgtool import integrate, state_from_robot

    try:
        a_max = case.gains.for_joints(case.limits.n).a_max
        x0 = state_from_robot(case.y0, case.ydot0, case.limits, case.phi0, a_max=a_max)
        tr = integrate(
            case.segments,
            case.limits,
            case.gains,
            x0,
            case.t,
            method=method or case.method,
            dt=case.dt,
        )
    except CpgtoolError as err:
        msg = str(err)
        kind = "solver_error" if "integration" in msg or "solver" in msg else "refused"
        return kind, msg
    except Exception as err:  # noqa: BLE001 - what the test counts
        return "crash", f"{type(err).__name__}: {err}"
    return outputs_inside(case.limits, tr.y, tr.ydot, tr.bound_distance, tr.yddot, a_max), ""


def classified_run(run) -> tuple[str, str]:
    """(outcome, detail) of ``run()``, which returns them for a finished run: a CpgtoolError
    raised while running is a located solver error, any other exception a crash."""
    try:
        return run()
    except CpgtoolError as err:
        return "solver_error", str(err)
    except Exception as err:  # noqa: BLE001 - what the tests count
        return "crash", f"{type(err).__name__}: {err}"


def run_online(
    seed: int,
    steps: int = 20_000,
    *,
    playable: bool = False,
    blends: bool = False,
    accel: bool = False,
) -> tuple[str, str]:
    """OnlineCPG from a hostile start, random dt in [1e-4, 1e-2], a random switch every
    500-5000 steps (a switch the generator refuses is skipped); every output checked.

    With ``playable`` the case is redrawn (up to 50 times) until the generator accepts its
    gains and first motion, so the run integrates instead of being refused (about 55 % of
    the distribution's gains break A3.2). With ``blends`` every other switch is blended over
    0.05-3 s."""
    from cpgtool import OnlineCPG

    rng = np.random.default_rng(10_000_000 + seed)
    for _attempt in range(50 if playable else 1):
        lim = draw_limits(rng)
        gains = draw_gains(rng, lim.n, accel)
        motions = [draw_motion(rng, lim, f"m{i}") for i in range(3)]
        y0, v0 = draw_robot_state(rng, lim, gains.a_max)
        dt = float(_log_uniform(rng, 1e-4, 1e-2))
        try:
            m, T = motions[0]
            cpg = OnlineCPG(lim, gains, m, T, y0=y0, ydot0=v0, harmonics=4)
            break
        except CpgtoolError as err:
            refusal = str(err)
    else:
        return "refused", refusal

    def run():
        next_switch = int(rng.integers(500, 5000))
        for k in range(steps):
            if k == next_switch:
                m, T = motions[int(rng.integers(0, 3))]
                blend = (
                    float(_log_uniform(rng, 0.05, 3.0)) if blends and rng.random() < 0.5 else 0.0
                )
                try:
                    cpg.switch(m, T, blend=blend)
                except CpgtoolError:
                    pass
                next_switch += int(rng.integers(500, 5000))
            if accel:
                y, ydot, yddot = cpg.step(dt, acceleration=True)
                verdict = outputs_inside(lim, y, ydot, None, yddot, cpg.gains.a_max)
            else:
                y, ydot = cpg.step(dt)
                verdict = outputs_inside(lim, y, ydot)
            if verdict != "ok":
                return verdict, f"step {k}"
        return "ok", ""

    return classified_run(run)


def run_batched(case: Case, columns: int = 4) -> tuple[str, str]:
    """The case's schedule on the batched integrator: the case's start plus columns - 1 more
    hostile starts, RK4 at the case's dt (rounded to divide the output interval)."""
    from cpgtool import state_from_robot
    from cpgtool.core.conditions import require_playable
    from cpgtool.core.oscillator import harmonics_bucket, uses_relaxed_psi, variant_for
    from cpgtool.engine.batch import BatchIntegrator

    rng = np.random.default_rng(20_000_000 + case.seed)
    lim = case.limits
    try:
        gains = case.gains.for_joints(lim.n).check()
        variant = variant_for(gains)
        harmonics = harmonics_bucket(max(s.motion.n_harmonics for s in case.segments))
        a_max = gains.a_max
        starts = [(case.y0, case.ydot0)] + [
            draw_robot_state(rng, lim, a_max) for _ in range(columns - 1)
        ]
        X = np.array([state_from_robot(y, v, lim, case.phi0, a_max=a_max) for y, v in starts])
        interval = float(case.t[1] - case.t[0])
        steps = max(1, int(np.ceil(interval / case.dt)))
        integ = BatchIntegrator(lim.n, harmonics, variant, columns, steps)
        params = []
        for i, s in enumerate(case.segments):
            require_playable(
                s.motion, lim, s.period, uses_relaxed_psi(variant), f"segment[{i}]", a_max
            )
            params.append(integ.model.layout.pack(s.motion, s.period, lim, gains))
    except CpgtoolError as err:
        return "refused", str(err)
    sl = integ.model.output_slices()
    seg_starts = np.array([s.start for s in case.segments])

    def run():
        integ.set_state(X)
        current = -1
        for k in range(1, case.t.size):
            i = int(np.searchsorted(seg_starts, case.t[k - 1], side="right") - 1)
            if i != current:
                integ.set_parameters(np.tile(params[i], (columns, 1)))
                current = i
            out = integ.advance(interval / steps)
            verdict = outputs_inside(
                lim,
                out[:, sl["y"]],
                out[:, sl["ydot"]],
                out[:, sl["bound_distance"]],
                out[:, sl["yddot"]],
                a_max,
            )
            if verdict != "ok":
                return verdict, f"sample {k}"
        return "ok", ""

    return classified_run(run)
