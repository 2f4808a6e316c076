"""The bounded-output guarantee in float64 (issue 9): never NaN or inf, never on a bound,
never a raw solver error, on CVODES, RK4, the batched integrator and the online stepper."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hostile_cases import run_batched, run_offline, run_online
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cpgtool import (
    CpgtoolError,
    Gains,
    JointLimits,
    Motion,
    OnlineCPG,
    Segment,
    integrate,
    oscillator_model,
    state_from_robot,
)
from cpgtool.engine.compiled_oscillator import STATE_LIMIT

LIM = JointLimits(lower=[-1.0, -0.5], upper=[1.0, 1.5], velocity=[1.2, 1.2])
CIRCLE = Motion.fourier("circle", 10.0, a0=[0.0, 0.5], a=[[0.5], [0.0]], b=[[0.0], [0.5]])
GAINS = Gains(B=15, K=10, D=25, gamma=10)

#: never NaN or inf, never a sample on a bound, never a solver error (located or not), never
#: an uncaught exception: a run either integrates or its input is refused with a one-line
#: error (A3.2, condition 16, a speed over its limit, ...)
ACCEPTABLE = ("ok", "refused")


@pytest.mark.slow
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10**6))
def test_hostile_cases_never_emit_nan_or_a_bound(seed):
    from hostile_cases import draw_case

    case = draw_case(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        offline = run_offline(case)
        batched = run_batched(case)
    assert offline[0] in ACCEPTABLE, offline
    assert batched[0] in ACCEPTABLE, batched


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10**6))
def test_online_hostile_runs_with_switches_never_emit_nan_or_a_bound(seed):
    outcome = run_online(seed, steps=5000)
    assert outcome[0] in ACCEPTABLE, outcome


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10**6))
def test_online_playable_hostile_runs_with_blended_switches(seed):
    """The online distribution redrawn until the generator accepts it (so the run
    integrates, instead of being refused for A3.2 as about half the draws are), with half
    the switches blended: every step completes, never NaN, never on a bound."""
    outcome = run_online(seed, steps=3000, playable=True, blends=True)
    assert outcome[0] == "ok", outcome


@pytest.mark.parametrize("gap", [1e-5, 1e-12])
def test_readme_example_from_just_inside_a_bound(gap):
    """The README's OnlineCPG from rest `gap` rad inside both upper bounds, 60 s at 1 ms."""
    cpg = OnlineCPG(LIM, GAINS, CIRCLE, period=10.0, y0=[1.0 - gap, 1.5 - gap])
    out = np.array([np.concatenate(cpg.step(1e-3)) for _ in range(60_000)])
    y, ydot = out[:, :2], out[:, 2:]
    assert np.all(np.isfinite(out))
    assert np.all(y > LIM.lower) and np.all(y < LIM.upper)
    assert np.all(np.abs(ydot) < LIM.velocity)
    f, df, _ = CIRCLE.evaluate([cpg.phi], 10.0)
    assert np.abs(y[-1] - f[0]).max() < 1e-6
    assert np.abs(ydot[-1] - df[0]).max() < 1e-6


def test_guarded_online_steps_agree_with_cvodes_through_the_stiff_start():
    """From 1e-9 rad inside a bound the first steps are RODAS3 substeps: they must follow the
    adaptive CVODES solution, not merely stay finite."""
    y0 = [1.0 - 1e-9, 0.5]
    x0 = state_from_robot(y0, [0.0, 0.0], LIM)
    t = np.arange(0, 5001) * 1e-3
    ref = integrate([Segment(0.0, CIRCLE, 10.0)], LIM, GAINS, x0, t, rtol=1e-12, atol=1e-12)
    cpg = OnlineCPG(LIM, GAINS, CIRCLE, period=10.0, state=x0)
    ys = np.array([cpg.step(1e-3)[0] for _ in range(5000)])
    assert cpg.stats["substeps"] > 0
    assert np.abs(ys - ref.y[1:]).max() < 1e-5


def test_a_joint_driven_into_its_bound_is_braked_as_the_exact_flow_brakes_it():
    """7.5e-11 rad from its bound at 0.9999998 of the speed limit into it: the exact flow
    brakes within about 1e-10 s (s1 runs to 20), then the joint returns on the slow manifold.
    The online stepper (braked at once in the bound layer, then RODAS3 substeps) follows
    CVODES on the true equations at 1e-12 within the substep tolerance (1e-4 in the state;
    measured 4.3e-5), y to 1e-7 rad (measured 1.2e-8), ydot to 1e-4 rad/s (4.3e-5)."""
    lim = JointLimits([-1.0], [1.0], [1.0])
    gains = Gains(B=2.0, K=4.0, D=2.0, gamma=0.0)
    wave = Motion.fourier("wave", 10.0, a0=[0.0], a=[[0.5]], b=[[0.0]])
    x0 = np.array([12.0, 8.0, 0.0])
    t = np.arange(0, 3001) * 1e-3
    ref = integrate([Segment(0.0, wave, 10.0)], lim, gains, x0, t, rtol=1e-12, atol=1e-12)
    cpg = OnlineCPG(lim, gains, wave, 10.0, state=x0)
    states, outputs = [], []
    for _ in range(3000):
        outputs.append(np.concatenate(cpg.step(1e-3)))
        states.append(cpg.state)
    states, outputs = np.array(states), np.array(outputs)
    assert cpg.stats["substeps"] > 0 and "cvodes_intervals" not in cpg.stats
    assert states[0, 0] > 19.9 and abs(outputs[0, 1]) < 1e-12  # braked at the bound
    assert np.abs(states - ref.x[1:]).max() < 1e-4
    assert np.abs(outputs[:, 0] - ref.y[1:, 0]).max() < 1e-7
    assert np.abs(outputs[:, 1] - ref.ydot[1:, 0]).max() < 1e-4


def test_an_interval_past_the_substep_budget_goes_to_cvodes_else_a_located_error(monkeypatch):
    """Every stepper bounds the substep attempts of one interval (no interval can run for
    ever): past the budget CVODES covers the interval and agrees with the substeps that the
    default budget lets finish (33 for this braking step); where CVODES fails too the call
    raises CpgtoolError and leaves the state as it was."""
    from cpgtool.engine.compiled_oscillator import compiled_oscillator
    from cpgtool.engine.guarded_stepper import OFFLINE_MAX_SUBSTEPS, GuardedStepper

    lim = JointLimits([-1.0], [1.0], [1.0])
    wave = Motion.fourier("wave", 10.0, a0=[0.0], a=[[0.5]], b=[[0.0]])
    engine = compiled_oscillator(1, 1, "eq11")
    p = engine.model.layout.pack(wave, 10.0, lim, Gains(B=2.0, K=4.0, D=2.0, gamma=0.0))
    x0 = [12.0, 8.0, 0.0]

    def stepper(budget):
        st = GuardedStepper(engine, max_substeps=budget)
        st.set_parameters(p)
        st.set_state(x0)
        return st

    free, capped = stepper(OFFLINE_MAX_SUBSTEPS), stepper(3)
    y_free, _ = free.advance(1e-3)
    y_capped, _ = capped.advance(1e-3)
    assert 3 < free.stats["substeps"] < OFFLINE_MAX_SUBSTEPS
    assert "cvodes_intervals" not in free.stats and capped.stats["cvodes_intervals"] == 1
    np.testing.assert_allclose(capped.x, free.x, rtol=0, atol=1e-6)
    assert abs(y_capped[0] - y_free[0]) < 1e-12 and y_capped[0] < lim.upper[0]

    failing = stepper(3)
    monkeypatch.setattr(engine, "cvodes", lambda *a, **k: (None, {}))
    with pytest.raises(CpgtoolError, match="needs more than 3 substeps"):
        failing.advance(1e-3)
    np.testing.assert_array_equal(failing.x, x0)


@pytest.mark.parametrize("s1", [0.714, 7.9])
def test_full_speed_runs_into_and_off_a_bound_complete_every_step(s1):
    """eq. (17): a joint at the speed limit 5.5 mrad from its lower bound (s1 = 0.714), and
    one leaving its upper bound (s1 = 7.9) at the limit across its whole range, both run
    into the lower bound within the first 2.9 ms step (the exact flow then brakes deeper than
    float64 reaches): every step completes within the online substep budget, and the joint
    then settles on its posture (from the bound to within 1e-9 rad in 11.6 s)."""
    lim = JointLimits([-2.18], [-2.173], [5.44])
    gains = Gains(B=0.155, K=20.3, D=0.0088, gamma=30.0, p=0.66)
    cpg = OnlineCPG(lim, gains, Motion.constant("rest", [-2.176]), state=[s1, -13.834, 0.0])
    out = np.array([np.concatenate(cpg.step(2.9e-3)) for _ in range(4000)])
    assert "cvodes_intervals" not in cpg.stats  # no step needed the last resort
    assert np.all(np.isfinite(out))
    assert np.all(out[:, 0] > lim.lower) and np.all(out[:, 0] < lim.upper)
    assert np.all(np.abs(out[:, 1]) < lim.velocity)
    assert np.abs(out[0, 0] - lim.lower[0]) < 1e-15
    assert np.abs(out[-1, 0] + 2.176) < 1e-9


def test_guarded_intervals_follow_cvodes_on_a_joint_swinging_between_its_speed_limits():
    """Hostile seed 1837 on the batched path (eq. 17, p = 17.2, gamma = 65, a 3.3 ms period,
    intervals of 7.3 ms that RK4 refuses): joint 1's speed swings between its limits (s2
    between -11 and +10) twice an interval. From each CVODES state (rtol 1e-12) one guarded
    interval (RODAS3 substeps) lands within 0.2 dv of CVODES in ydot and 2e-3 dy in y
    (measured 0.11 dv, 5.5e-4 dy). A saturated s2 is slow (its rate is linear in s2), so its
    own error must count; counted by its effect on ydot only, it was 1.9 dv and 5.1e-3 dy.
    Without the growth entry of the substep error (an unstable phase mode, d phidot / dphi =
    +2.5e12) the substeps cycle between two states here and the intervals never finish."""
    from hostile_cases import draw_case

    from cpgtool.core.oscillator import harmonics_bucket
    from cpgtool.engine.compiled_oscillator import compiled_oscillator
    from cpgtool.engine.guarded_stepper import GuardedStepper

    case = draw_case(1837)
    lim, seg = case.limits, case.segments[0]
    gains = case.gains.for_joints(lim.n).check()
    engine = compiled_oscillator(lim.n, harmonics_bucket(4), "eq17")
    p = engine.model.layout.pack(seg.motion, seg.period, lim, gains)
    x0 = [0.07717442, 0.02515057, -1.19352237, -0.87601092, -1.94016364, 0.61232974, 2.04458306]
    interval = float(case.t[1] - case.t[0]) / 16
    X, _ = engine.cvodes(
        x0, p, 0.0, interval * np.arange(1, 17), rtol=1e-12, atol=1e-12, max_steps=10**7
    )
    X = np.vstack([x0, X])
    stepper = GuardedStepper(engine)
    stepper.set_parameters(p)
    y_err, v_err = [], []
    for k in range(16):
        stepper.set_state(X[k])
        y, ydot = stepper.advance(interval)
        exact = engine.outputs(X[k + 1][None, :], p)[0]
        y_err.append(np.abs(y - exact[: lim.n]) / ((lim.upper - lim.lower) / 2))
        v_err.append(np.abs(ydot - exact[lim.n : 2 * lim.n]) / lim.velocity)
    assert stepper.stats["rk4_rejected"] == 16 and stepper.stats["substeps"] > 16
    assert np.max(y_err) < 2e-3 and np.max(v_err) < 0.2


#: online seeds whose first step the order-2 Rosenbrock stepper of session 5 could not
#: complete (a joint within 1e-9 of a bound, or at the speed limit near one, driven into it
#: or across the range)
PRESSED_SEEDS = (165, 200, 246, 249, 263, 296, 336, 388, 482, 519)


@pytest.mark.parametrize("seed", PRESSED_SEEDS)
def test_online_starts_pressed_against_a_bound_complete_every_step(seed):
    outcome = run_online(seed, steps=3000, playable=True, blends=True)
    assert outcome[0] == "ok", outcome


#: seeds of session 6's hostile count (5,550 cases) that ended in a located solver error:
#: eq. (17)'s psi rounded to inf (2161, 3620, 5134; and 2906, left out: its phase runs at
#: 1e8 rad/s, 200 s), and a joint running into its bound at full speed just short of the
#: bound layer (4464: s1 = 14.2, ds1/dt = 1.6e14 /s, substeps of 2.6e-16 s = 3.6e-16 of the
#: interval, once shorter than the stepper then allowed)
COUNT_SEEDS = (2161, 3620, 4464, 5134)


@pytest.mark.parametrize("seed", COUNT_SEEDS)
def test_hostile_count_failures_now_integrate(seed):
    from hostile_cases import draw_case

    case = draw_case(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        assert run_offline(case) == ("ok", "")
        assert run_batched(case) == ("ok", "")


def test_ordinary_steps_are_plain_rk4():
    """Away from the bounds the guard never acts: no substep on the iiwa-like schedule."""
    cpg = OnlineCPG(LIM, GAINS, CIRCLE, period=10.0)
    for _ in range(20_000):
        cpg.step(1e-3)
    assert cpg.stats["rk4_rejected"] == 0 and cpg.stats["substeps"] == 0


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), float("inf"), -float("inf")])
def test_online_step_refuses_a_bad_dt(dt):
    cpg = OnlineCPG(LIM, GAINS, CIRCLE, period=10.0)
    before = cpg.state
    with pytest.raises(CpgtoolError, match="dt: the step must be a positive, finite"):
        cpg.step(dt)
    np.testing.assert_array_equal(cpg.state, before)


def test_output_map_rounds_inwards_and_reports_the_exact_distance():
    """Where tanh(s1) rounds to 1 the output is the last float64 inside the bound, and the
    reported distance is 2 dy exp(-2|s1|) / (1 + exp(-2|s1|)) to rounding (checked in
    extended precision), down to the state limit."""
    lim = JointLimits([0.25], [0.75], [0.5])
    model = oscillator_model(1, 0, "eq11")
    p = model.layout.pack(Motion.constant("c", [0.5]), None, lim, Gains(15, 10, 25, 0))
    s = np.concatenate([np.linspace(-STATE_LIMIT, STATE_LIMIT, 801), [18.7, 19.0, 25.0]])
    X = np.column_stack([s, s, np.zeros_like(s)])
    out = model.evaluate_outputs(X, p)
    y, ydot, d = out["y"][:, 0], out["ydot"][:, 0], out["bound_distance"][:, 0]
    assert np.all(y > 0.25) and np.all(y < 0.75) and np.all(np.abs(ydot) < 0.5)
    far = np.abs(s) > 19
    assert np.all(y[far & (s > 0)] == np.nextafter(0.75, 0))
    assert np.all(y[far & (s < 0)] == np.nextafter(0.25, 1))
    e = np.exp(-2 * np.abs(s).astype(np.longdouble))
    exact = 2 * np.longdouble(0.25) * e / (1 + e)
    assert np.all(d > 0)
    assert np.max(np.abs((d - exact) / exact)) < 1e-14
    # the NumPy mirror of the map agrees to an ulp (NumPy's exp is not the C library's)
    y_np, v_np = lim.output(s[:, None], s[:, None])
    np.testing.assert_array_max_ulp(y_np[:, 0], y, maxulp=1)
    np.testing.assert_array_max_ulp(v_np[:, 0], ydot, maxulp=1)


def test_a_state_beyond_the_range_is_refused_and_bounds_too_close_for_float64():
    with pytest.raises(CpgtoolError, match="must not exceed"):
        OnlineCPG(LIM, GAINS, CIRCLE, period=10.0, state=[STATE_LIMIT + 1, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(CpgtoolError, match="too close"):
        JointLimits([1.0], [np.nextafter(np.nextafter(1.0, 2), 2)], [1.0])


def test_posture_under_eq17_has_a_finite_jacobian():
    """|u|^p with a symbolic p: its derivative must not be 0 * -inf at u = 0 (a posture)."""
    import casadi as ca

    model = oscillator_model(2, 0, "eq17")
    p = model.layout.pack(Motion.constant("c", [0.0, 0.5]), None, LIM, Gains(15, 10, 25, 10, p=1.4))
    J = ca.Function("J", [model.x, model.p], [ca.jacobian(model.xdot, model.x)])
    for x in ([0.1, -0.2, 0.3, 0.0, 1.0], [-9.5, -9.0, -11.0, 12.5, 3.2]):
        assert np.all(np.isfinite(np.array(J(x, p))))


def test_batched_columns_fall_back_to_the_guarded_stepper_and_match_single_runs():
    """A column started 1e-9 rad inside a bound, moving towards it at 99 % of the speed limit,
    is recomputed by the guarded stepper; both columns equal the single-run RK4 path."""
    from cpgtool.engine.batch import BatchIntegrator

    starts = [([0.2, 0.5], [0.0, 0.0]), ([1.0 - 1e-9, 0.5], [0.99 * 1.2, 0.0])]
    X = np.array([state_from_robot(y, v, LIM) for y, v in starts])
    integ = BatchIntegrator(2, 1, "eq11", 2, 10)
    p = integ.model.layout.pack(CIRCLE, 10.0, LIM, GAINS)
    integ.set_state(X)
    integ.set_parameters(np.tile(p, (2, 1)))
    sl = integ.model.output_slices()
    ys = np.array([integ.advance(1e-3)[:, sl["y"]].copy() for _ in range(300)])
    assert integ.fallbacks > 0
    assert np.all(np.isfinite(ys)) and np.all(ys < LIM.upper) and np.all(ys > LIM.lower)
    t = np.arange(301) * 1e-2
    for c in range(2):
        single = integrate([Segment(0.0, CIRCLE, 10.0)], LIM, GAINS, X[c], t, method="rk4", dt=1e-3)
        np.testing.assert_allclose(ys[:, c], single.y[1:], rtol=0, atol=1e-12)


def test_relaxed_psi_of_eq17_never_rounds_onto_the_limit():
    """psi = atanh(sat_p(u)): where sat_p(|u|) rounds to 1 in float64 (|u| = 20 at p = 15),
    the direct form gave inf and the right-hand side NaN; relaxed_psi agrees with the
    exact value (decimal, 200 digits) to 1e-12 relative, and its derivative is finite."""
    import decimal

    import casadi as ca

    from cpgtool.core.oscillator import relaxed_psi

    u, p = ca.SX.sym("u"), ca.SX.sym("p")
    psi = relaxed_psi(u, p)
    f = ca.Function("f", [u, p], [psi, ca.jacobian(psi, u)])
    decimal.getcontext().prec = 200
    D = decimal.Decimal
    for pv in (0.5, 1.4, 4.7, 7.5, 15.0, 20.0):
        for uv in np.concatenate([-np.logspace(-3, 6, 40), np.logspace(-3, 6, 40)]):
            got, slope = (float(v) for v in f(uv, pv))
            a = D(abs(float(uv)))
            sat = a / (1 + a ** D(pv)) ** (1 / D(pv))
            exact = float((((1 + sat) / (1 - sat)).ln() / 2).copy_sign(D(float(uv))))
            assert np.isfinite(slope)
            if abs(exact) < 40:  # beyond, psi is held at 40.35 (s2 is clipped at 40)
                assert abs(got - exact) <= 1e-12 * max(1.0, abs(exact)), (uv, pv, got, exact)
