"""Issue 45: the engine near the machine's limit. The guarantee's online hole (a blend that
broke condition (16) in a narrow window the check did not see, and a stepper that could not
get through it); a segment in one compiled call (Dormand-Prince 5(4) with dense output, the
guarded stepper where it is stiff) against CVODES."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from engine_limit_case import (
    BROKEN_BLEND,
    LIMITS,
    M1,
    M2,
    online_case,
    run_online_case,
)
from hostile_cases import draw_case, run_offline
from synthetic import IIWA_GAINS, IIWA_LIMITS, table2_like_segments

import cpgtool.engine.online as online
from cpgtool import CpgtoolError, Integrator, state_from_robot
from cpgtool.core.blend_check import _margins, check_blend, shortest_blend
from cpgtool.core.oscillator import U_CONTINUED, Blend, continued_atanh

THETA = np.arange(256) * 2 * np.pi / 256


def dense_least_margin(blend: Blend) -> float:
    """The least condition (16) and scaled speed margin over 42,000 blend progresses, dense
    towards both ends (geometric from 1e-12) and uniform in between: the check's truth."""
    sigma = np.unique(
        np.concatenate(
            [
                np.geomspace(1e-12, 1, 20000),
                1 - np.geomspace(1e-12, 1, 2000),
                np.linspace(0, 1, 20001),
            ]
        )
    )
    return min(_margins(blend, LIMITS, s, THETA)[2].min() for s in np.array_split(sigma, 40))


def test_blend_check_sees_the_narrow_window_out_of_a_posture_near_a_bound():
    broken = Blend(M2, None, M1, M1.period(None), BROKEN_BLEND, 0.0, None)
    assert dense_least_margin(broken) < 0
    report = check_blend(broken, LIMITS)
    assert not report.ok(False) and report.condition16_margin < 0 and report.sigma < 0.02
    shortest = shortest_blend(broken, LIMITS, False)
    assert shortest is not None and shortest > BROKEN_BLEND
    for tau, holds in ((shortest, True), (shortest / 1.02, False)):
        blend = Blend(M2, None, M1, M1.period(None), tau, 0.0, None)
        assert check_blend(blend, LIMITS).ok(False) is holds
        assert bool(dense_least_margin(blend) >= 0) is holds, tau


def test_switch_refuses_the_broken_blend_and_runs_the_shortest_to_the_end():
    cpg, switches = online_case()
    with pytest.raises(CpgtoolError, match="condition \\(16\\).*shortest blend that works is"):
        run_online_case(cpg, switches)
    shortest = shortest_blend(
        Blend(M2, None, M1, M1.period(None), BROKEN_BLEND, 0.0, None), LIMITS, False
    )
    cpg, switches = online_case(last_blend=shortest)
    assert run_online_case(cpg, switches) > 0


def test_the_stepper_gets_through_a_blend_that_breaks_condition_16(monkeypatch):
    """With the check bypassed the blend takes |u| through 1 on q3; psi's continuation keeps
    the rate of s2 finite and the stepper runs to the end, strictly inside the bounds (before,
    its substeps shrank towards the clamp of u and the step failed after 2000)."""
    monkeypatch.setattr(online, "require_blend_playable", lambda *args, **kwargs: None)
    cpg, switches = online_case()
    assert run_online_case(cpg, switches) > 0
    assert cpg.stats["substeps"] > 0  # the stiff part was taken by the substeps


def test_continued_atanh_is_atanh_in_the_exact_part_and_c1_bounded_beyond():
    u = ca.SX.sym("u")
    psi = continued_atanh(u)
    value = ca.Function("psi", [u], [psi, ca.jacobian(psi, u)])
    plain = ca.Function("atanh", [u], [ca.atanh(u)])
    inside = np.concatenate(
        [np.linspace(-U_CONTINUED, U_CONTINUED, 2001), [U_CONTINUED, -U_CONTINUED, 0.0]]
    )
    got = np.asarray(value(ca.DM(inside).T)[0]).ravel()
    want = np.asarray(plain(ca.DM(inside).T)).ravel()
    assert np.array_equal(got, want)  # bit for bit, not to a tolerance
    for side in (1.0, -1.0):
        edge = side * U_CONTINUED
        below, slope_below = (float(v) for v in value(edge))
        above, slope_above = (float(v) for v in value(edge + side * 1e-15))
        assert abs(above - below) < 1e-8 and abs(slope_above / slope_below - 1) < 1e-6
    beyond = np.asarray(value(ca.DM(np.linspace(1.0, 1e6, 1001)).T)[0]).ravel()
    assert np.all(np.isfinite(beyond)) and np.all(np.diff(beyond) >= 0)
    assert beyond.max() < np.arctanh(U_CONTINUED) + 1 / (1 + U_CONTINUED)


@pytest.fixture(scope="module")
def table2():
    segs = table2_like_segments()
    x0 = state_from_robot(np.zeros(7), np.zeros(7), IIWA_LIMITS)
    integ = Integrator(IIWA_LIMITS, IIWA_GAINS, max(s.motion.n_harmonics for s in segs))
    t = np.linspace(0.0, 120.0, 12001)
    reference = integ.run(segs, x0, t, rtol=1e-13, atol=1e-13)
    return integ, segs, x0, t, reference


def test_dopri5_runs_table2_to_its_tolerance_against_cvodes(table2):
    integ, segs, x0, t, reference = table2
    for tol, bound in ((1e-6, 2.6e-6), (1e-10, 2e-9)):
        run = integ.run(segs, x0, t, method="dopri5", rtol=tol, atol=tol)
        assert np.abs(run.y - reference.y).max() <= bound, tol
        assert np.abs(run.ydot - reference.ydot).max() <= 10 * bound, tol
    assert run.stats["steps"] > 0 and run.stats.get("rk4_rejected", 0) == 0


def test_dopri5_output_grid_does_not_change_the_solution(table2):
    """The steps do not depend on where outputs are asked (only on the segments' ends): the
    states at common times are bit-identical from a 100 Hz and a 1 kHz grid."""
    integ, segs, x0, _, _ = table2
    fine = np.arange(120001) * 1e-3
    coarse = integ.run(segs, x0, fine[::10], method="dopri5", rtol=1e-8, atol=1e-8)
    dense = integ.run(segs, x0, fine, method="dopri5", rtol=1e-8, atol=1e-8)
    assert np.array_equal(dense.x[::10], coarse.x)


def test_dopri5_hands_a_stiff_stretch_next_to_a_bound_to_the_guarded_stepper(table2):
    integ, segs, _, _, _ = table2
    y0 = np.asarray(IIWA_LIMITS.upper) - 1e-9
    x0 = state_from_robot(y0, 0.9 * np.asarray(IIWA_LIMITS.velocity), IIWA_LIMITS)
    t = np.linspace(0.0, 5.0, 501)
    run = integ.run(segs, x0, t, method="dopri5", rtol=1e-8, atol=1e-8)
    reference = integ.run(segs, x0, t, rtol=1e-12, atol=1e-12)
    assert run.stats["guarded_stretches"] >= 1
    assert np.all(run.y < np.asarray(IIWA_LIMITS.upper)) and np.all(run.bound_distance > 0)
    assert np.abs(run.y - reference.y).max() < 1e-5


@pytest.mark.parametrize("first", [0, 40])
def test_dopri5_on_hostile_cases_never_emits_nan_or_a_bound(first):
    outcomes = [run_offline(draw_case(seed), "dopri5") for seed in range(first, first + 40)]
    bad = [
        (seed, o)
        for seed, o in zip(range(first, first + 40), outcomes, strict=True)
        if o[0] not in ("ok", "refused")
    ]
    assert not bad, bad


def test_outputs_over_threads_are_the_rows_of_one_thread(table2, monkeypatch):
    """The output map split over threads gives bit-identical rows (each state alone)."""
    integ, segs, x0, t, reference = table2
    p = integ.parameters(segs[0])
    X = np.repeat(reference.x, 2, axis=0)[:20001]
    monkeypatch.setenv("CPGTOOL_THREADS", "1")
    one = integ.engine.outputs(X, p)
    subset = integ.engine.outputs(X, p, ("ydot", "y"))
    monkeypatch.setenv("CPGTOOL_THREADS", "3")
    assert np.array_equal(integ.engine.outputs(X, p), one)
    several = integ.engine.outputs(X, p, ("ydot", "y"))
    assert np.array_equal(several, subset)
    sl = integ.engine.output_slices()
    assert np.array_equal(several[:, :7], one[:, sl["ydot"]])
    assert np.array_equal(several[:, 7:], one[:, sl["y"]])


def test_outputs_over_threads_in_a_forked_child(table2, monkeypatch):
    """A child forked after the parent used its output threads gets threads of its own (the
    inherited pool has none: work given to it would wait forever)."""
    import multiprocessing

    integ, segs, _, _, reference = table2
    p = integ.parameters(segs[0])
    X = np.repeat(reference.x, 2, axis=0)[:20001]
    monkeypatch.setenv("CPGTOOL_THREADS", "2")
    expected = integ.engine.outputs(X, p)  # the parent's pool exists now
    _FORKED_CASE[:] = [integ.engine, X, p]  # the child inherits them
    context = multiprocessing.get_context("fork")
    with context.Pool(1) as pool:
        got = pool.apply_async(_forked_outputs).get(timeout=120)
    assert np.array_equal(got, expected)


_FORKED_CASE: list = []


def _forked_outputs():
    engine, X, p = _FORKED_CASE
    return engine.outputs(X, p)
