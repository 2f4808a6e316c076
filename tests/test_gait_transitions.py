"""Changing gait while walking: the library's transition steps, their placement on the
timeline, and the shipped Table IV run that walks through them without standing."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from biped_spec import spec_points, spec_zmp
from cli_runner import invoke

from cpgtool.core.motion import Motion
from cpgtool.core.reference_timeline import ReferenceTimeline
from cpgtool.engine.online import OnlineCPG
from cpgtool.engine.switches import STEP_IN, STEP_OUT
from cpgtool.library.store import MotionLibrary
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.simulation import simulate
from cpgtool.walking.design.transition_check import step_states
from cpgtool.walking.design.transition_nlp import TransitionDesign
from cpgtool.walking.gaits import mirror
from cpgtool.walking.model import GEOMETRY, biped_model
from cpgtool.walking.walks.walking_view import walking_view

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "libraries" / "biped.h5"
WALK = ROOT / "experiments" / "biped_walk.toml"
TABLE_IV_CHANGES = [
    ("walk_L50_T2", "walk_L50_T1"),
    ("walk_L50_T1", "walk_L80_T1.7"),
    ("walk_L80_T1.7", "walk_L50_T2"),
    ("walk_L50_T2", "walk_L20_T4"),
    ("walk_L20_T4", "walk_L10_T4"),
]


@pytest.fixture(scope="module")
def lib():
    return MotionLibrary.load(LIBRARY)


@pytest.fixture(scope="module")
def walk():
    """The shipped Table IV run on a 1 kHz output grid, and its walking view."""
    schedule = dataclasses.replace(Schedule.load(WALK), sample_rate=1000.0)
    result = simulate(schedule)
    return schedule, result, walking_view(result)


def _transitions(lib):
    return [m for m in lib if m.transition is not None]


def test_the_library_holds_each_table_iv_change_from_either_foot(lib):
    found = {
        (m.transition.source, m.transition.target, m.transition.source_phase)
        for m in lib
        if m.transition is not None
    }
    for a, b in TABLE_IV_CHANGES:
        T_a = lib[a].nominal_period / 2
        assert {(a, b, 0.0), (a, b, T_a)} <= found


@pytest.mark.parametrize("pair", TABLE_IV_CHANGES, ids=lambda p: f"{p[0]}->{p[1]}")
def test_a_transition_matches_both_gaits_to_the_second_derivative(lib, pair):
    """At the window's start the transition equals its source (at the source's entry phase)
    and at its end the target (at the target's entry phase), in q, qd and qdd: the CPG's
    target, and so y, ydot and yddot, are continuous through both switches. The mirrored
    copy is the mirror image of the other at every phase."""
    copies = [m for m in _transitions(lib) if (m.transition.source, m.transition.target) == pair]
    assert len(copies) == 2
    source, target = lib[pair[0]], lib[pair[1]]
    for m in copies:
        w = m.transition
        for here, there, phase in ((m, source, w.source_phase), (m, target, w.target_phase)):
            at = 0.0 if there is source else w.window
            mine = np.stack([v[0] for v in here.evaluate([at])])
            theirs = np.stack([v[0] for v in there.evaluate([phase])])
            np.testing.assert_allclose(mine, theirs, atol=1e-9)
    plain, mirrored = sorted(copies, key=lambda m: m.transition.source_phase)
    phases = np.linspace(0, plain.transition.window, 50)
    np.testing.assert_allclose(
        mirrored.evaluate(phases)[0], mirror(plain.evaluate(phases)[0]), atol=1e-12
    )


@pytest.mark.parametrize("pair", TABLE_IV_CHANGES, ids=lambda p: f"{p[0]}->{p[1]}")
def test_a_transition_is_balanced_by_the_spec_formulas(lib, pair):
    """Each step of each transition, seen from its stance foot, checked with the spec's own
    point-mass formulas (an independent computation from the NLP's pinocchio model): the
    zero moment point >= 1.5 cm inside the support polygon, the stance foot flat at x = 0,
    the rear foot L_j behind in double support, the swing foot >= 2 cm up at mid-swing."""
    m = next(
        m
        for m in _transitions(lib)
        if (m.transition.source, m.transition.target) == pair and m.transition.source_phase == 0.0
    )
    designs = [_gait_design(lib[name]) for name in pair]
    design = TransitionDesign(m.name, designs[0], designs[1], len(m.transition.stances))
    g = GEOMETRY
    d = designs[0].double_support
    for j, st in enumerate(step_states(m, design, 400)):

        def q_of_t(t, odd=j % 2 == 1):
            q = m.evaluate(np.atleast_1d(t))[0]
            return mirror(q) if odd else q

        ds = st["local"] <= d * st["T"]
        rear = np.where(ds, -st["rear"] - g.heel, -g.heel)
        for z in spec_zmp(q_of_t, st["t"], 1, 0.0):  # eq. (21) and with the rods' inertia
            assert np.minimum(z - rear, g.toe - z).min() >= 0.015
        p = spec_points(q_of_t(st["t"]), 1, 0.0)
        assert np.abs(p["heel1"] - [-g.heel, 0.0]).max() <= 1e-3  # standing still, flat
        assert np.abs(p["toe1"] - [g.toe, 0.0]).max() <= 1e-3
        assert np.abs(p["heel2"][ds] - [-st["rear"] - g.heel, 0.0]).max() <= 1e-3
        s = (st["local"] - d * st["T"]) / ((1 - d) * st["T"])
        mid = np.abs(s - 0.5) < 0.02
        assert np.minimum(p["heel2"][mid, 1], p["toe2"][mid, 1]).min() >= 0.02


def _gait_design(motion):
    from cpgtool.walking.gaits import GaitDesign

    return GaitDesign(**motion.metadata["design"])


def test_changes_are_placed_at_step_boundaries_and_walk_table_iv_in_80_s(walk):
    """Each change asked for at a Table IV time begins at the first step boundary of the
    running gait at or after it (at most one step later), and the gait after it is entered
    at the start of one of its steps; standing only at the end."""
    schedule, result, view = walk
    timeline = ReferenceTimeline(schedule.segments)
    asked = {
        12.0: "walk_L50_T1",
        23.0: "walk_L80_T1.7",
        37.0: "walk_L50_T2",
        48.0: "walk_L20_T4",
        58.0: "walk_L10_T4",
    }
    tr = result.trajectory
    assert schedule.duration == 80.0
    for k, seg in enumerate(timeline):
        if seg.switch is not STEP_IN:
            continue
        prev, window = timeline[k - 1], seg.motion.transition
        assert window.target in asked.values()
        when = next(t for t, name in asked.items() if name == window.target)
        step = prev.motion.nominal_period / 2
        assert when <= seg.start < when + step
        # the phase there is at one of the source's step boundaries (on the orbit)
        row = np.searchsorted(tr.t, seg.start - 1e-9) - 1
        phase = tr.phi[row] + tr.phidot[row] * (seg.start - tr.t[row])
        assert abs((phase - window.source_phase + step) % (2 * step) - step) < 1e-6
        assert timeline[k + 1].switch is STEP_OUT
        assert timeline[k + 1].start == pytest.approx(seg.start + window.window)
    walking = [s for s in timeline if not s.motion.is_constant]
    assert all(s.start < 68.0 for s in walking) and timeline[-1].motion.name == "stand"


def test_the_table_iv_run_keeps_balance_at_every_millisecond(walk):
    """The issue's acceptance on a 1 kHz grid: both zero moment points >= 1.5 cm inside the
    support polygon at every sample (in double support also in the other foot's frame); no
    standing foot slides more than 1 mm; no sole deeper than 0.5 mm; in every transition step
    peak joint torque <= 1.2 x and peak |yddot| <= 2 x the gaits' it connects; every gait on
    its orbit (1e-3 rad) from its switch on."""
    schedule, result, view = walk
    tr = result.trajectory
    bm = biped_model()
    margin = np.minimum(view.margin, view.full_margin)
    assert margin.min() >= 0.015
    ds = view.double_support
    for s in (1, 2):
        rows = np.flatnonzero(ds & (view.stance == s))
        other_x = view.frames[f"ankle{3 - s}"][rows, 0]
        for z in bm.zmps(view.q[rows], view.qd[rows], view.qdd[rows], 3 - s, other_x):
            assert np.minimum(z - view.rear[rows], view.front[rows] - z).min() >= 0.015
    assert view.other_foot_slide(np.arange(view.t.size)) <= 0.001
    assert view.lowest_sole_point().min() >= -0.0005
    tau = view.torques()
    segs = tr.segments
    for i, seg in enumerate(segs):
        if seg.motion.transition is None:
            continue
        rows = np.flatnonzero(tr.segment == i)
        gaits = [
            r[tr.t[r] >= segs[j].blend_end]
            for j in (i - 1, i + 1)
            for r in [np.flatnonzero(tr.segment == j)]
        ]
        assert np.abs(tau[rows]).max() <= 1.2 * max(np.abs(tau[r]).max() for r in gaits)
        assert np.abs(tr.yddot[rows]).max() <= 2.0 * max(np.abs(tr.yddot[r]).max() for r in gaits)
    f, _ = ReferenceTimeline(segs).desired(tr.phi, tr.segment)
    steady = ~ReferenceTimeline(segs).in_blend(tr.t)
    assert np.abs(tr.y - f)[steady].max() < 1e-3


def test_acceleration_is_continuous_through_every_transition(walk):
    """y, ydot and yddot have no step at the switches into and out of a transition: the jump
    of yddot over one 1 ms sample is no larger than the largest such change elsewhere."""
    schedule, result, view = walk
    tr = result.trajectory
    jumps = np.abs(np.diff(tr.yddot, axis=0)).max(axis=1)
    switches = [s.start for s in tr.segments if s.switch in (STEP_IN, STEP_OUT)]
    assert len(switches) == 10
    at = np.searchsorted(tr.t, switches)
    away = np.ones(jumps.size, dtype=bool)
    for k in at:
        away[max(k - 3, 0) : k + 3] = False
    assert jumps[np.r_[at - 1, at]].max() <= 1.01 * jumps[away].max()


def test_the_online_stepper_plays_the_changes_as_the_offline_run(walk, lib):
    """OnlineCPG at 1 kHz, told of each change at its Table IV time (``change_through`` with
    both copies of the transition), finds the step boundary from its own phase and agrees
    with the offline CVODES run to 5e-5 rad over the whole walk (measured: 9.2e-6, the
    RK4 step of 1 ms)."""
    schedule, result, _ = walk
    tr = result.trajectory
    first = schedule.segments[0]
    lim = lib.limits
    posture = Motion.constant("posture", lim.center + lim.half_range * np.tanh(schedule.x0[:6]))
    cpg = OnlineCPG(lim, schedule.gains, posture, state=schedule.x0)
    cpg.switch(first.motion, blend=first.blend)  # the start from rest, as the schedule's
    asked = [
        (12.0, "walk_L50_T1"),
        (23.0, "walk_L80_T1.7"),
        (37.0, "walk_L50_T2"),
        (48.0, "walk_L20_T4"),
        (58.0, "walk_L10_T4"),
    ]
    dt, worst, k = 1e-3, 0.0, 0
    for step in range(1, 68000):
        t = step * dt
        if k < len(asked) and t >= asked[k][0] - 1e-9:
            target = asked[k][1]
            copies = [
                m
                for m in _transitions(lib)
                if m.transition.source == cpg.motion.name and m.transition.target == target
            ]
            cpg.change_through(copies, lib[target])
            k += 1
        y, _ = cpg.step(dt)
        row = step  # the offline grid is 1 kHz too
        worst = max(worst, float(np.abs(y - tr.y[row]).max()))
        assert worst < 5e-5, (t, cpg.motion.name)


def test_bad_transition_requests_are_one_line_errors(tmp_path):
    """A transition the library lacks (walk_L10_T4 straight to walk_L80_T1.7: the recipe does
    not build it), one after a posture, one with a blend, and one whose window runs past the
    next switch: exit 2, one line naming the segment's field, nothing run."""
    text = WALK.read_text()
    lib = LIBRARY.resolve()
    cases = {
        "missing": text.replace('motion = "walk_L10_T4"', 'motion = "walk_L80_T1.7"'),
        "posture": text.replace(
            'motion = "walk_L50_T1"\ntransition = true', 'motion = "stand"\nblend = 5.0\n#'
        ),
        "blend": text.replace(
            'motion = "walk_L50_T1"\ntransition = true',
            'motion = "walk_L50_T1"\ntransition = true\nblend = 2.0',
        ),
        "past": text.replace("start = 23.0", "start = 13.0"),
    }
    expected = {
        "missing": "no transition from walk_L20_T4 to walk_L80_T1.7",
        "posture": "must be one",
        "blend": "no blend",
        "past": "past the next switch",
    }
    for name, body in cases.items():
        path = tmp_path / f"{name}.toml"
        path.write_text(body.replace('"../libraries/biped.h5"', f'"{lib}"'))
        code, out, err = invoke("validate", lib, "--schedule", path)
        assert code == 2, (name, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "transition" in lines[0] and expected[name] in lines[0], lines


def test_a_sweep_refuses_to_scale_the_periods_of_a_run_with_transitions(tmp_path):
    """A transition is designed for its gaits' nominal periods and placed at their step
    boundaries: a sweep's period_scale other than 1 is refused before any run, naming the grid
    field (a scale of 1 plans)."""
    from cpgtool.core.errors import CpgtoolError
    from cpgtool.runs.sweep_plan import plan_sweep

    grid = tmp_path / "grid.toml"
    grid.write_text("batch = 2\ndt = 0.001\n[parameters]\nperiod_scale = [1.0, 1.2]\n")
    with pytest.raises(CpgtoolError) as err:
        plan_sweep(WALK, grid)
    assert err.value.field == "parameters.period_scale" and "nominal periods" in err.value.message
    grid.write_text("batch = 2\ndt = 0.001\n[parameters]\ngamma = [0.0, 10.0]\n")
    assert len(plan_sweep(WALK, grid).specs) == 2


def test_a_refused_step_switch_leaves_the_online_stepper_as_it_was(lib):
    """OnlineCPG.switch(..., kind=STEP_IN) from a posture and kind=STEP_OUT from a motion that
    is not a transition are one-line refusals; the stepper (rebuilt for the transition's
    harmonics on the way) goes on exactly as one never asked."""
    from cpgtool.core.errors import CpgtoolError
    from cpgtool.core.gains import Gains

    gains = Gains(40.0, 30.0, 60.0, 10.0, n=6)
    cpg, ref = (OnlineCPG(lib.limits, gains, lib["stand"]) for _ in range(2))
    with pytest.raises(CpgtoolError, match="not a transition from a periodic motion"):
        cpg.switch(lib["walk_L50_T2_to_walk_L50_T1"], kind=STEP_IN)
    with pytest.raises(CpgtoolError, match="is not a transition"):
        cpg.switch(lib["walk_L50_T1"], kind=STEP_OUT)
    for _ in range(200):
        a, b = cpg.step(0.001), ref.step(0.001)
    assert cpg.motion.name == "stand" and np.abs(a[0] - b[0]).max() < 1e-12


@pytest.mark.parametrize("asked", np.round(np.linspace(3.0, 16.0, 27), 3))
def test_a_change_asked_at_any_time_begins_at_the_next_step_boundary(tmp_path, asked):
    """The first change of the Table IV run asked at any time after the start's blend: it
    begins at the first step boundary of walk_L50_T2 at or after that time (the start from
    rest advances the phase by a quarter of its 3 s blend, so the boundaries fall at
    2.25 + 2 k s), from the copy whose foot stands next, and walk_L50_T1 follows after the
    1.5 s window; a change asked too late for its window is refused."""
    text = WALK.read_text().replace("start = 12.0", f"start = {asked}")
    path = tmp_path / "walk.toml"
    path.write_text(text.replace('"../libraries/biped.h5"', f'"{LIBRARY.resolve()}"'))
    if asked + 2.0 + 1.5 > 23.0:  # the next change is asked at 23 s
        boundary = 2.25 + 2.0 * np.ceil((asked - 2.25) / 2.0 - 1e-9)
        if boundary + 1.5 >= 23.0:
            from cpgtool.core.errors import CpgtoolError

            with pytest.raises(CpgtoolError, match="past the next switch"):
                Schedule.load(path)
            return
    segs = Schedule.load(path).segments
    into = next(s for s in segs if s.switch is STEP_IN)
    step = into.start - asked
    assert -1e-9 <= step < 2.0
    assert abs((into.start - 2.25) / 2.0 - round((into.start - 2.25) / 2.0)) < 1e-9
    k = round((into.start - 2.25) / 2.0)  # the step: foot 1 stands in even ones
    assert into.motion.transition.source_phase == (0.0 if k % 2 == 0 else 2.0)
    out = segs[segs.index(into) + 1]
    assert out.switch is STEP_OUT and out.start == pytest.approx(into.start + 1.5)
