"""Blended switches (issue 11): the blended model against the plain ones at both ends, the
Lyapunov function through a blend, continuity of the acceleration on the shipped runs, the
instantaneous switch unchanged, blends checked and refused with the shortest that works."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from cli_runner import invoke
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from cpgtool.core.blend_check import check_blend, shortest_blend
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import state_from_robot
from cpgtool.core.oscillator import Blend, harmonics_bucket, oscillator_model
from cpgtool.core.reference_timeline import Segment
from cpgtool.engine.integrator import Integrator
from cpgtool.engine.switches import STEP_IN, STEP_OUT
from cpgtool.library.store import MotionLibrary
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.validate import validate

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"
IIWA = MotionLibrary.load(ROOT / "libraries" / "iiwa.h5")
GAINS = Gains(np.full(7, 15.0), np.full(7, 10.0), np.full(7, 25.0), 10.0, None)


def _models(variant, gains=GAINS):
    A, B = IIWA["horizontal_circle"], IIWA["vertical_circle"]
    H = harmonics_bucket(max(A.n_harmonics, B.n_harmonics))
    return A, B, H, oscillator_model(7, H, variant), oscillator_model(7, H, variant, True)


@pytest.mark.parametrize("variant", ["eq11", "eq17", "unbounded"])
@pytest.mark.parametrize("periods", [(10.0, 7.0), (7.0, 15.0), (7.0, 7.0)])
def test_blended_model_equals_the_plain_ones_at_both_ends(variant, periods):
    """At sigma = 0 the blended right-hand side is the source's (through the phase map), at
    sigma = 1 the target's: so the acceleration cannot step entering or leaving a blend."""
    gains = GAINS if variant != "eq17" else dataclasses.replace(GAINS, p=20.0)
    A, B, H, plain, blended = _models(variant, gains)
    TA, TB = periods
    lim = IIWA.limits
    blend = Blend(A, TA, B, TB, 4.0, 0.7)
    pb = blended.layout.pack_blend(blend, lim, gains)
    pA = plain.layout.pack(A, TA, lim, gains)
    pB = plain.layout.pack(B, TB, lim, gains)
    rng = np.random.default_rng(3)
    scale = blend.source.angular_frequency(TA) / blend.reference_frequency
    for _ in range(20):
        s, phi = rng.normal(size=14) * 0.8, rng.uniform(0, 30)
        start = np.asarray(blended.rhs(np.r_[s, blend.entry_phase(phi), 0.0], pb)).ravel()
        source = np.asarray(plain.rhs(np.r_[s, phi], pA)).ravel()
        np.testing.assert_allclose(start[:14], source[:14], rtol=1e-11, atol=1e-11)
        assert start[14] == pytest.approx(source[14] * scale, rel=1e-11, abs=1e-11)
        end = np.asarray(blended.rhs(np.r_[s, phi, 1.0], pb)).ravel()
        np.testing.assert_array_equal(end[:15], np.asarray(plain.rhs(np.r_[s, phi], pB)).ravel())


@pytest.mark.parametrize("variant", ["eq11", "unbounded"])
def test_lyapunov_function_does_not_increase_inside_a_blend(variant):
    A, B, H, _, blended = _models(variant)
    lim = IIWA.limits
    p = blended.layout.pack_blend(Blend(A, 10.0, B, 7.0, 5.0), lim, GAINS)
    rng = np.random.default_rng(8)
    X = np.c_[
        rng.normal(size=(3000, 14)) * rng.uniform(0.01, 2, (3000, 1)),
        rng.uniform(0, 20, 3000),
        rng.uniform(0, 1, 3000),
    ]
    out = blended.evaluate_outputs(X, p)
    V = np.abs(out["V"]) + 1e-300
    assert np.all(out["dV_dt"] <= 1e-9 * V)


def _run(path, **changes):
    sched = Schedule.load(path)
    segs = (
        [dataclasses.replace(s, **changes) for s in sched.segments] if changes else (sched.segments)
    )
    integ = Integrator(sched.library.limits, sched.gains, sched.library.max_harmonics)
    return sched, integ, segs


def _peak_motion_acceleration(segments):
    peak = 0.0
    for seg in segments:
        if not seg.motion.is_constant:
            T = seg.motion.period(seg.period)
            peak = max(
                peak, np.abs(seg.motion.evaluate(seg.motion.phase_grid(4096, T), T)[2]).max()
            )
    return peak


@pytest.mark.parametrize("name", ["iiwa_rehab", "biped_walk"])
def test_shipped_smooth_runs_have_no_acceleration_step(name):
    """yddot on a 1 kHz grid around every switch and every blend end: the largest change in
    one millisecond is a small fraction of the instantaneous run's step there; the peak
    |yddot| of the whole run is at most 2x the peak |f''| of the motions it plays."""
    sched, integ, segs = _run(EXPERIMENTS / f"{name}.toml")
    # blended, or through a transition designed to match both motions to yddot
    assert all(s.blend > 0 or s.switch in (STEP_IN, STEP_OUT) for s in segs)
    events = sorted({s.start for s in segs} | {s.blend_end for s in segs})
    paper = Schedule.load(EXPERIMENTS / f"{name}_instant.toml")
    instant = integ.run(paper.segments, paper.x0, paper.times)
    smooth = integ.run(segs, sched.x0, sched.times)
    peak = np.abs(smooth.yddot).max()
    assert peak <= 2.0 * _peak_motion_acceleration(segs)
    windows = [np.clip(t_e + np.arange(-50, 51) * 1e-3, 0, sched.duration) for t_e in events]
    fine = integ.run(segs, sched.x0, np.unique(np.concatenate([[0.0], *windows])))
    for t_e, window in zip(events, windows, strict=True):
        rows = np.searchsorted(fine.t, np.unique(window))
        jumps = np.abs(np.diff(fine.yddot[rows], axis=0)).max()
        assert jumps <= 0.02 * peak, (t_e, jumps)
    # the instantaneous run does step (so the check above can see a step)
    k = np.searchsorted(paper.times, paper.segments[1].start)
    assert np.abs(instant.yddot[k] - instant.yddot[k - 1]).max() > 0.1 * peak


@pytest.mark.parametrize("name", ["iiwa_rehab", "biped_walk"])
def test_zero_blend_is_the_instantaneous_switch_bit_for_bit(name):
    sched, integ, segs = _run(EXPERIMENTS / f"{name}_instant.toml")
    a = integ.run(segs, sched.x0, sched.times)
    b = integ.run([dataclasses.replace(s, blend=0.0) for s in segs], sched.x0, sched.times)
    np.testing.assert_array_equal(a.x, b.x)
    for key in ("y", "ydot", "yddot"):
        np.testing.assert_array_equal(a.outputs[key], b.outputs[key])
    # a blend changes nothing before it starts
    later = [
        s if i < 2 else dataclasses.replace(s, blend=min(5.0, 0.5 * (s.start - segs[i - 1].start)))
        for i, s in enumerate(segs)
    ]
    c = integ.run(later, sched.x0, sched.times)
    rows = sched.times < segs[2].start
    np.testing.assert_array_equal(a.x[rows], c.x[rows])


def test_cvodes_and_rk4_agree_through_blends():
    sched, integ, segs = _run(EXPERIMENTS / "iiwa_rehab.toml")
    t = sched.times[sched.times <= 60.0]
    a = integ.run(segs, sched.x0, t)
    b = integ.run(segs, sched.x0, t, method="rk4", dt=1e-3)
    assert np.abs(a.y - b.y).max() <= 1e-6


def test_a_too_short_blend_is_refused_with_the_shortest_that_works(tmp_path):
    text = (EXPERIMENTS / "iiwa_rehab.toml").read_text().replace("blend = 5.0", "blend = 2.0")
    path = tmp_path / "short.toml"
    path.write_text(
        text.replace(
            '"../libraries/iiwa.h5"', repr(str(ROOT / "libraries" / "iiwa.h5")).replace("'", '"')
        )
    )
    sched = Schedule.load(path)
    report = validate(sched.library, sched)
    assert not report.ok
    bad = report.blends[~report.blends["ok"]]
    assert 3 in set(bad["segment"])
    shortest = float(bad[bad["segment"] == 3]["shortest"].iloc[0])
    assert 2.0 < shortest < 5.0
    # the shortest blend passes, 5 % less fails
    blend = Blend(IIWA["vertical_circle"], 7.0, IIWA["horizontal_circle"], 15.0, shortest)
    assert check_blend(blend, IIWA.limits).ok(False)
    assert not check_blend(dataclasses.replace(blend, duration=0.95 * shortest), IIWA.limits).ok(
        False
    )
    with pytest.raises(CpgtoolError) as err:
        Integrator(sched.library.limits, sched.gains, 8).run(sched.segments, sched.x0, sched.times)
    assert err.value.field == "segment[0].blend"  # the first blend that fails
    assert "the shortest blend that works is" in err.value.message
    result = invoke("simulate", "--schedule", path, "--out", tmp_path / "out")
    assert result.exit_code == 2
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith(f"error: {path}: segment[") and "shortest blend that works" in line
    assert not (tmp_path / "out").exists()


def test_schedule_switching_table_and_per_segment_override(tmp_path):
    base = (
        (EXPERIMENTS / "iiwa_rehab_instant.toml")
        .read_text()
        .replace(
            '"../libraries/iiwa.h5"', repr(str(ROOT / "libraries" / "iiwa.h5")).replace("'", '"')
        )
    )
    text = base.replace("[cpg]", "[switching]\nblend = 6.0\n\n[cpg]", 1).replace(
        "period = 7.0\n", "period = 7.0\nblend = 8.0\nalign = true\n", 1
    )
    path = tmp_path / "s.toml"
    path.write_text(text)
    segs = Schedule.load(path).segments
    assert [s.blend for s in segs] == [6.0, 8.0, 6.0, 6.0, 6.0]
    assert [s.align for s in segs] == [False, True, False, False, False]
    for table, field in (
        ("[switching]\nblend = -1.0\n", "switching.blend"),
        ("[switching]\nalign = 1\n", "switching.align"),
        ("[switching]\nblend = 30.0\n", "segment[0].blend"),
    ):
        p = tmp_path / "bad.toml"
        p.write_text(base.replace("[cpg]", table + "\n[cpg]", 1))
        with pytest.raises(CpgtoolError) as err:
            Schedule.load(p)
        assert err.value.field == field, err.value
    p = tmp_path / "unknown.toml"
    p.write_text(base.replace("[cpg]", "[switching]\nblnd = 1.0\n\n[cpg]", 1))
    with pytest.raises(CpgtoolError, match="unknown key 'blnd'"):
        Schedule.load(p)


MOTIONS = list(IIWA.names)


@settings(
    max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    st.sampled_from(MOTIONS),
    st.sampled_from(MOTIONS),
    st.floats(7.0, 20.0),
    st.floats(7.0, 20.0),
    st.floats(1.0, 8.0),
    st.floats(2.0, 6.0),
    st.lists(st.floats(-0.95, 0.95), min_size=7, max_size=7),
    st.booleans(),
)
def test_bounds_and_speed_limits_hold_strictly_during_blends(
    a, b, ta, tb, tau, t_switch, start, align
):
    """Random motions, periods, blend times, switch times and initial states: wherever a blend
    passes its check, the output stays strictly inside the bounds and under the speed limit
    at every sample of the blend, and y, ydot, yddot are continuous across its ends."""
    lim = IIWA.limits
    A, B = IIWA[a], IIWA[b]
    ta = None if A.is_constant else ta
    tb = None if B.is_constant else tb
    blend = Blend(A, ta, B, tb, tau)
    if not check_blend(blend, lim).ok(False):
        tau = shortest_blend(blend, lim, False)
        if tau is None or tau > 20:
            return
    segs = [Segment(0.0, A, ta), Segment(t_switch, B, tb, tau, align)]
    y0 = lim.center + np.asarray(start) * lim.half_range
    integ = Integrator(lim, GAINS, 8)
    x0 = state_from_robot(y0, np.zeros(7), lim, 0.0)
    t = np.arange(0, t_switch + tau + 1.0, 0.005)
    try:
        tr = integ.run(segs, x0, t)
    except CpgtoolError as err:
        # the entry phase chosen by align can make a blend fail its check: then it is refused
        assert align and err.field == "segment[1].blend", err
        assume(False)
    inside = (t >= t_switch) & (t <= t_switch + tau)
    y, v = tr.y[inside], tr.ydot[inside]
    assert np.all(y > lim.lower) and np.all(y < lim.upper)
    assert np.all(np.abs(v) < lim.velocity)
    acc = tr.yddot
    k = np.flatnonzero(inside)
    jumps = np.abs(np.diff(acc[k[0] - 1 : k[-1] + 2], axis=0)).max()
    assert jumps <= 0.05 * max(np.abs(acc).max(), 1e-3)


def test_online_blend_agrees_with_the_offline_integrator_and_is_prechecked():
    """OnlineCPG.switch(..., blend=tau) at 1 kHz against CVODES through the same blend: y to
    1e-6 rad and the acceleration step returns to 1e-5 rad/s^2; no step of yddot."""
    from cpgtool.engine.online import OnlineCPG

    A, B = IIWA["horizontal_circle"], IIWA["vertical_circle"]
    cpg = OnlineCPG(IIWA.limits, GAINS, A, 10.0, harmonics=8)
    cpg.precheck([(A, 10.0, B, 7.0)], blend=4.0)
    x0 = cpg.state
    dt, n = 1e-3, 9000
    ys, accs = np.empty((n, 7)), np.empty((n, 7))
    for k in range(n):
        if k == 3000:
            cpg.switch(B, 7.0, blend=4.0)
            assert cpg.in_blend
        ys[k], _, accs[k] = cpg.step(dt, acceleration=True)
    assert not cpg.in_blend
    t = np.arange(1, n + 1) * dt
    tr = Integrator(IIWA.limits, GAINS, 8).run(
        [Segment(0.0, A, 10.0), Segment(3.0, B, 7.0, 4.0)], x0, np.r_[0.0, t]
    )
    assert np.abs(ys - tr.y[1:]).max() <= 1e-6
    assert np.abs(accs - tr.yddot[1:]).max() <= 1e-5
    assert np.abs(np.diff(accs, axis=0)).max() <= 0.05
    with pytest.raises(CpgtoolError) as err:
        cpg.switch(A, 10.0, blend=0.5)  # too short: refused, named, with a hint
    assert err.value.field == "blend" and "shortest blend that works" in err.value.message
    with pytest.raises(CpgtoolError):
        cpg.switch(A, 10.0, blend=float("nan"))


def test_online_resync_takes_the_measured_state():
    from cpgtool.engine.online import OnlineCPG

    lim = IIWA.limits
    cpg = OnlineCPG(lim, GAINS, IIWA["horizontal_circle"], 10.0)
    for _ in range(100):
        cpg.step(1e-3)
    y = lim.center + 0.3 * lim.half_range
    v = 0.2 * lim.velocity
    phi = cpg.phi
    cpg.resync(y, v)
    assert cpg.phi == phi
    out = cpg._engine.outputs(cpg.state[None, :], cpg._params)[0]
    np.testing.assert_allclose(out[:7], y, atol=1e-12)
    np.testing.assert_allclose(out[7:14], v, atol=1e-12)


def test_a_sweep_of_blended_schedules_batched_agrees_with_the_single_engine(tmp_path):
    """The batched engine through blends (the iiwa's aligned and plain, the biped's stops and
    starts through standing) gives the single-run engine's rows: bound distance and speed
    within 1e-5, peak acceleration within 0.1 %, convergence within two samples."""
    from cpgtool.runs.sweep_batch import run_batch
    from cpgtool.runs.sweep_executors import run_single
    from cpgtool.runs.sweep_plan import plan_sweep

    grid = tmp_path / "grid.toml"
    for schedule, scales, dt in (
        (EXPERIMENTS / "iiwa_rehab.toml", "[1.0, 1.2]", 0.005),
        (EXPERIMENTS / "biped_walk.toml", "[1.0]", 0.001),
    ):
        # (the biped's stops are sized for its own strides: at 1.2 x they are refused)
        grid.write_text(
            f"batch = 3\ndt = {dt}\n[parameters]\ngamma = [0.0, 10.0]\nperiod_scale = {scales}\n"
        )
        plan = plan_sweep(schedule, grid)
        specs = plan.specs[:3]
        rows = run_batch(str(plan.schedule_path), plan.settings, specs)
        for row, spec in zip(rows, specs, strict=True):
            ref = run_single(str(plan.schedule_path), plan.settings, spec)
            assert row["finite"] and ref["finite"]
            for key, tol in (
                ("closest_bound_distance_rad", 1e-5),
                ("speed_margin_rad_s", 1e-5),
            ):
                assert row[key] == pytest.approx(ref[key], abs=tol), (schedule.name, key)
            assert row["peak_acceleration_rad_s2"] == pytest.approx(
                ref["peak_acceleration_rad_s2"], rel=1e-3
            )
            for i in range(len(Schedule.load(schedule).segments)):
                key = f"converge_time_s_{i}"
                assert row[key] == pytest.approx(ref[key], abs=0.02, nan_ok=True), key
    # a blend ending between output samples is refused for the batched engine
    text = (EXPERIMENTS / "iiwa_rehab.toml").read_text().replace("blend = 5.0", "blend = 5.003")
    odd = tmp_path / "odd.toml"
    odd.write_text(
        text.replace(
            '"../libraries/iiwa.h5"', repr(str(ROOT / "libraries" / "iiwa.h5")).replace("'", '"')
        )
    )
    with pytest.raises(CpgtoolError) as err:
        plan_sweep(odd, grid)
    assert err.value.field == "engine" and "between the schedule's output samples" in str(
        err.value.message
    )


def test_phase_alignment_enters_at_the_lowest_lyapunov_value():
    """align at an instantaneous switch enters the new circle at the phase of least V3 (the
    oscillator's own distance to its orbit) among 512: V3 just after each switch is no larger
    than at any of 64 other phases (the phase before the switch among them, to a sample)."""
    from cpgtool.engine.switches import lowest_lyapunov_phase

    sched, integ, segs = _run(EXPERIMENTS / "iiwa_rehab_instant.toml")
    aligned = integ.run([dataclasses.replace(s, align=True) for s in segs], sched.x0, sched.times)
    for i in (1, 2, 3):
        k = np.flatnonzero(aligned.segment == i)[0]
        seg = segs[i]
        p = integ.model.layout.pack(seg.motion, seg.period, IIWA.limits, sched.gains)
        x = aligned.x[k]
        phi = lowest_lyapunov_phase(integ.engine, p, x, seg.played_period)
        assert phi == pytest.approx(x[-1], abs=1e-12)
        X = np.tile(x, (64, 1))
        X[:, -1] = np.r_[
            np.linspace(0, seg.played_period, 63, endpoint=False), aligned.x[k - 1, -1]
        ]
        V = integ.engine.outputs(X, p)[:, integ.model.output_slices()["V"]][:, 0]
        assert aligned.V[k] <= V.min() + 1e-12


def test_the_biped_walks_table_iv_through_standing_without_sliding_a_foot():
    """The shipped run that changes gait through standing: the zero moment
    point inside the support polygon at every sample, both ways (eq. 21 and full inertia); in
    every transition (the start from rest, each stop where the gait passes closest to
    `stand`, each start from standing) no sole deeper than 2 mm, no standing foot sliding
    more than 2 mm, and the joint torques (RNEA) under 1.5 x the steady walking peak."""
    from cpgtool.runs.simulation import simulate
    from cpgtool.walking.figures.run_figures import zmp_table
    from cpgtool.walking.walks.walking_view import walking_view

    sched = Schedule.load(EXPERIMENTS / "biped_walk_through_standing.toml")
    result = simulate(sched)
    table = zmp_table(result, walking_view(result))
    steady = table["steady_peak_torque_Nm"].max()
    view = walking_view(result)
    assert view.margin.min() > 0.0 and view.full_margin.min() > 0.0  # every sample
    assert view.lowest_sole_point().min() >= -0.002
    for _, row in table.iterrows():  # every transition
        assert row["transition_min_margin_m"] > 0.0
        assert row["transition_min_full_margin_m"] > 0.0
        assert row["transition_lowest_sole_point_m"] >= -0.002
        assert row["transition_foot_slide_m"] <= 0.002
        assert row["transition_peak_torque_Nm"] <= 1.5 * steady
    stop = result.trajectory.blends[-1]
    assert stop["segment"] == len(sched.segments) - 1 and 0 < stop["shape_window"][0] < 0.8


def test_online_stop_into_a_posture_halts_where_the_motion_passes_closest():
    """OnlineCPG.switch(posture, blend=tau, align=True) from a circle: the circle slows to a
    halt at its closest approach to the posture (the phase stops there, to 1e-3 rad of its
    cycle), then the arm moves to the posture and rests there; the offline integrator does
    the same."""
    from cpgtool.core.blend_check import stop_angles
    from cpgtool.engine.online import OnlineCPG

    A, P = IIWA["horizontal_circle"], IIWA["vertical_circle_center"]
    cpg = OnlineCPG(IIWA.limits, GAINS, A, 10.0, harmonics=8)
    for _ in range(2000):
        cpg.step(1e-3)
    cpg.switch(P, blend=12.0, align=True)
    assert cpg.in_blend
    for _ in range(8000):
        cpg.step(1e-3)
    angle = np.mod(A.angular_frequency(10.0) * cpg.phi, 2 * np.pi)
    stops = stop_angles(A, 10.0, P.a0, IIWA.limits)
    assert np.min(np.abs(np.angle(np.exp(1j * (stops - angle))))) < 1e-3
    for _ in range(6000):
        y, ydot = cpg.step(1e-3)
    np.testing.assert_allclose(y, P.a0, atol=1e-4)
    assert np.abs(ydot).max() < 1e-4
