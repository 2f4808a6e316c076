"""The CasADi model against independent computations: a hand derivation in NumPy, the
paper's dV3/dt (eq. 42), and finite differences of psi."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reference_numpy import bounded_rhs, lyapunov_rate
from strategies import gains, limits, motions

from cpgtool.core.oscillator import harmonics_bucket, oscillator_model

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def random_state(data, lim, period):
    n = lim.n
    s1 = np.array(data.draw(st.lists(st.floats(-3, 3), min_size=n, max_size=n)))
    s2 = np.array(data.draw(st.lists(st.floats(-3, 3), min_size=n, max_size=n)))
    phi = data.draw(st.floats(0, 3 * period))
    return np.concatenate([s1, s2, [phi]])


@SETTINGS
@given(st.data())
def test_model_matches_hand_derived_numpy_and_eq42(data):
    lim = data.draw(limits())
    motion, period = data.draw(motions(lim))
    g = data.draw(gains(lim.n))
    model = oscillator_model(lim.n, harmonics_bucket(motion.n_harmonics), "eq11")
    p = model.layout.pack(motion, period, lim, g)
    rhs = bounded_rhs(motion, period, lim, g)
    x = random_state(data, lim, period)
    xdot = np.asarray(model.rhs(x, p)).ravel()
    ref = rhs(0.0, x)
    np.testing.assert_allclose(xdot, ref, rtol=1e-10, atol=1e-10 * (1 + np.abs(ref).max()))
    out = model.evaluate_outputs(x, p)
    expected = lyapunov_rate(x, motion, period, lim, g)
    assert abs(out["dV_dt"][0] - expected) <= 1e-9 * (1 + abs(expected))


@SETTINGS
@given(st.data(), st.sampled_from(["eq11", "eq17"]))
def test_psi_derivatives_agree_with_finite_differences(data, variant):
    lim = data.draw(limits())
    motion, period = data.draw(motions(lim))
    g = data.draw(gains(lim.n))
    if variant == "eq17":
        g = type(g)(g.B, g.K, g.D, g.gamma, p=data.draw(st.floats(2.0, 40.0)))
    model = oscillator_model(lim.n, harmonics_bucket(motion.n_harmonics), variant)
    p = model.layout.pack(motion, period, lim, g)
    x = random_state(data, lim, period)
    psi, psi_phi, psi_s1 = (np.asarray(v).ravel() for v in model.psi_terms(x, p))
    n, h = lim.n, 1e-6

    def psi_at(xx):
        return np.asarray(model.psi_terms(xx, p)[0]).ravel()

    e_phi = np.zeros_like(x)
    e_phi[2 * n] = h
    fd_phi = (psi_at(x + e_phi) - psi_at(x - e_phi)) / (2 * h)
    np.testing.assert_allclose(psi_phi, fd_phi, rtol=1e-5, atol=1e-6)
    for j in range(n):
        e = np.zeros_like(x)
        e[j] = h
        fd = (psi_at(x + e) - psi_at(x - e)) / (2 * h)
        assert abs(psi_s1[j] - fd[j]) <= 1e-5 * (1 + abs(fd[j]))
        others = np.delete(fd, j)
        assert np.all(np.abs(others) < 1e-8)  # psi_j depends on s1_j only


@SETTINGS
@given(st.data())
def test_desired_motion_in_casadi_matches_numpy_and_tempo_rule(data):
    lim = data.draw(limits())
    motion, _ = data.draw(motions(lim))
    T = data.draw(st.floats(1.0, 20.0))
    model = oscillator_model(lim.n, harmonics_bucket(motion.n_harmonics), "eq11")
    p = model.layout.pack(motion, T, lim, data.draw(gains(lim.n)))
    phi = np.linspace(0, 2 * T, 37)
    f, df, ddf = motion.evaluate(phi, T)
    fs, dfs, ddfs = (np.asarray(v).T for v in model.desired(phi[None, :], p))
    np.testing.assert_allclose(fs, f, atol=1e-12)
    np.testing.assert_allclose(dfs, df, atol=1e-11)
    np.testing.assert_allclose(ddfs, ddf, atol=1e-10)
    # corrected eq. (19): f(phi) = f_n(Tn phi / T), f' = (Tn/T) f_n', f'' = (Tn/T)^2 f_n''
    Tn = motion.nominal_period
    fn, dfn, ddfn = motion.evaluate(Tn * phi / T)
    np.testing.assert_allclose(f, fn, atol=1e-12)
    np.testing.assert_allclose(df, (Tn / T) * dfn, atol=1e-11)
    np.testing.assert_allclose(ddf, (Tn / T) ** 2 * ddfn, atol=1e-10)
