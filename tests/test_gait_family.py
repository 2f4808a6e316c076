"""The gait family (issue 23, part 4): any (L, T) in its range on command, offline and online.

The committed family library (libraries/biped_family.h5) is read, not rebuilt (a small rebuild
is at the end). Balance is recomputed along the played samples by the walking view (stance
rule, world frames, support polygon), not by the builder's check.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.library.store import MotionLibrary
from cpgtool.walking.gait_family import GaitFamily
from cpgtool.walking.walks.commanded_walk import balance_figures, random_commands, walk_commands

FAMILY_LIBRARY = Path(__file__).resolve().parents[1] / "libraries" / "biped_family.h5"
GAINS = Gains(B=40.0, K=30.0, D=60.0, gamma=10.0)


@pytest.fixture(scope="module")
def library():
    return MotionLibrary.load(FAMILY_LIBRARY)


@pytest.fixture(scope="module")
def family(library):
    return GaitFamily.from_library(library)


def _coefficients(motion):
    return np.hstack([motion.a0[:, None], motion.a, motion.b])


def test_a_member_at_a_node_is_that_gait_exactly(library, family):
    for i, row in enumerate(family.node_names):
        for j, name in enumerate(row):
            if name is None:
                continue
            node = library[name]
            L, T = family.step_lengths[i], 1.0 / family.step_frequencies[j]
            if not family.walks(L, T):  # a node whose only cell failed the check
                continue
            member = family.gait(L, T)
            assert np.array_equal(_coefficients(member), _coefficients(node))
            assert member.nominal_period == pytest.approx(node.nominal_period, rel=1e-12)


def test_the_range_covers_the_documented_one_and_refuses_outside(family):
    assert family.step_length_range == (0.1, 0.8)
    assert family.step_time_range == pytest.approx((1.0, 4.0))
    for L, T in ((0.1, 1.0), (0.8, 4.0), (0.5, 1.0), (0.8, 2.0), (0.35, 2.7)):
        assert family.walks(L, T)
    for L, T in ((0.05, 2.0), (0.85, 2.0), (0.5, 0.9), (0.5, 4.5), (0.8, 1.1), (0.8, 1.7)):
        assert not family.walks(L, T)
        with pytest.raises(CpgtoolError, match="outside") as err:
            family.gait(L, T)
        assert "\n" not in str(err.value)


def test_random_members_keep_their_balance_along_a_stride(family, library):
    """Members between the nodes (and between the builder's check points), played for two
    strides on their orbit: both zero moment points inside the polygon by 1.5 cm, the
    standing foot still within 1 mm, no sole deeper than 0.5 mm."""
    from cpgtool.core.reference_timeline import Segment
    from cpgtool.walking.walks.walking_view import view_of

    rng = np.random.default_rng(7)
    checked = 0
    while checked < 12:
        L, T = rng.uniform(0.1, 0.8), rng.uniform(1.0, 4.0)
        if not family.walks(L, T):
            continue
        checked += 1
        m = family.gait(L, T)
        t = np.linspace(0.0, 4 * T, 4001)
        q, qd, qdd = m.evaluate(t)
        view = view_of(t, q, qd, qdd, t, np.zeros(t.size, int), [Segment(0.0, m, None)])
        assert view.margin.min() >= 0.015, (L, T)
        assert view.full_margin.min() >= 0.015, (L, T)
        assert view.other_foot_slide(np.arange(t.size)) <= 1e-3, (L, T)
        assert view.lowest_sole_point().min() >= -5e-4, (L, T)
        assert np.all(q > library.lower) and np.all(q < library.upper)
        assert np.all(np.abs(qd) < library.velocity_limit)


def test_next_toward_moves_at_most_the_largest_change_a_step(family):
    current, command = (0.8, 4.0), (0.4, 1.0)
    steps = family.steps_to(current, command)
    for _ in range(steps):
        nxt = family.next_toward(current, command)
        length = min(
            family.max_step_length_change, family.step_length_change_per_s2 * current[1] ** 2
        )
        assert abs(nxt[0] - current[0]) <= length + 1e-12
        assert abs(1 / nxt[1] - 1 / current[1]) <= family.max_step_frequency_change + 1e-12
        current = nxt
    assert current == command


def test_commanded_gaits_online_keep_balance_continuity_and_the_stance_rule(family, library):
    """A walk online at 1 kHz through random commands (held 1-3 strides): the references
    strictly inside the bounds and speed limits, yddot continuous (no step larger than the
    motions' own rate of change allows), each swing blend starting in single support and
    ending at a touchdown, the commands reached, and the balance figures at every sample."""
    commands = random_commands(family, 6, seed=3)
    walk = walk_commands(family, library.limits, GAINS, commands)
    assert np.all(walk.y > library.lower) and np.all(walk.y < library.upper)
    assert np.all(np.abs(walk.ydot) < library.velocity_limit)
    jumps = np.abs(np.diff(walk.yddot, axis=0)).max()
    assert jumps < 1.0  # rad/s^2 a ms: continuous (an instantaneous switch steps by ~10)
    assert len(walk.segments) > len(commands)
    figures = balance_figures(walk)
    assert figures["zmp_min_margin_m"] >= 0.015
    assert figures["zmp_full_min_margin_m"] >= 0.015
    assert figures["zmp_other_frame_min_margin_m"] >= 0.015
    assert figures["double_support_slide_max_m"] <= 1e-3
    assert figures["sole_depth_max_m"] <= 5e-4
    assert figures["mid_swing_clearance_min_m"] >= 0.02
    # the last command is reached if it was held long enough for its steps
    for (L, T), seg in zip(walk.reached, walk.segments[1:], strict=True):
        assert family.walks(L, T)
        assert seg.blend > 0


def test_a_command_outside_the_range_is_refused_in_one_line(family, library):
    from cpgtool.engine.online import OnlineCPG

    m = family.gait(0.5, 2.0)
    q0, qd0, _ = (v[0] for v in m.evaluate([0.0]))
    cpg = OnlineCPG(library.limits, GAINS, m, y0=q0, ydot0=qd0)
    with pytest.raises(CpgtoolError, match="outside") as err:
        cpg.command_gait(family, 0.8, 1.0)
    assert err.value.field == "command"
    assert "\n" not in str(err.value)


COMMANDED = Path(__file__).resolve().parents[1] / "experiments" / "biped_walk_commanded.toml"


def _commanded_schedule(tmp_path, body_changes: dict[str, str], name: str = "s.toml") -> Path:
    text = COMMANDED.read_text().replace('"../libraries/biped_family.h5"', f'"{FAMILY_LIBRARY}"')
    for old, new in body_changes.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_commanded_gait_in_a_schedule_is_reached_by_swing_blends_in_balance(tmp_path, family):
    """Offline (RK4 at 1 kHz): walk_L50_T2, then L = 0.6 m, T = 1.5 s from 12 s. The segment
    becomes swing blends, each starting in single support at a lift-off and ending at the
    touchdown (the stance foot the same at both ends), at most max_change a step; balance by
    the walking view at every sample from 12 s."""
    from cpgtool.runs.schedule import Schedule
    from cpgtool.runs.simulation import simulate
    from cpgtool.walking.walks.walking_view import walking_view

    path = _commanded_schedule(
        tmp_path,
        {
            "duration = 165.0": "duration = 30.0",
            "sample_rate = 200.0": 'sample_rate = 1000.0\nmethod = "rk4"',
            "[[segment]]\nstart = 36.0": "[[skip]]\nstart = 36.0",
        },
    )
    text = path.read_text()
    path.write_text(text[: text.index("[[skip]]")])
    schedule = Schedule.load(path)
    segs = schedule.segments
    members = segs[1:]
    assert [s.motion.metadata["family"]["step_length"] for s in members][-1] == 0.6
    assert members[-1].motion.metadata["family"]["step_time"] == 1.5
    assert len(members) == family.steps_to((0.5, 2.0), (0.6, 1.5)) > 1
    result = simulate(schedule)
    view = walking_view(result)
    tr = result.trajectory
    for k, seg in enumerate(segs[1:], 1):
        rows = np.flatnonzero(tr.segment == k)
        start, end = rows[0], np.flatnonzero(tr.t <= seg.blend_end + 1e-9)[-1]
        assert not view.double_support[start] and not view.double_support[end - 2]
        assert view.stance[start] == view.stance[end - 2]
        assert view.double_support[end + 2]  # the touchdown
        assert view.stance[end + 2] != view.stance[start]
    after = tr.t >= 12.0
    assert np.minimum(view.margin, view.full_margin)[after].min() >= 0.015
    assert view.other_foot_slide(np.flatnonzero(after)) <= 1e-3
    assert view.lowest_sole_point()[after].min() >= -5e-4
    assert np.abs(np.diff(tr.yddot[after], axis=0)).max() < 1.0


def test_validate_refuses_a_commanded_gait_outside_the_range_in_one_line(tmp_path):
    from cli_runner import invoke

    asked = "motion = { step_length = 0.6, step_time = 1.5 }"
    cases = {
        "outside": (
            {asked: "motion = { step_length = 0.8, step_time = 1.0 }"},
            "segment[1].motion",
            "outside",
        ),
        "unknown": (
            {asked: "motion = { step_length = 0.6, step_time = 1.5, speed = 1 }"},
            "segment[1].motion",
            "speed",
        ),
        "past": ({"start = 36.0": "start = 14.0"}, "segment[1].motion", "past the next switch"),
        "blend": ({asked: asked + "\nblend = 2.0"}, "segment[1].blend", "swing blends"),
    }
    for name, (changes, field, words) in cases.items():
        path = _commanded_schedule(tmp_path, changes, f"{name}.toml")
        code, out, err = invoke("validate", FAMILY_LIBRARY, "--schedule", path)
        lines = err.strip().splitlines()
        assert code == 2, (name, err)
        assert len(lines) == 1 and field in lines[0] and words in lines[0], (name, lines)


FAMILY_RECIPE = Path(__file__).resolve().parents[1] / "libraries" / "biped_family.toml"


def _small_recipe(tmp_path, changes: dict[str, str], name: str = "family.toml") -> Path:
    text = FAMILY_RECIPE.read_text()
    for old, new in changes.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


SMALL = {
    "step_lengths = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]": "step_lengths = [0.4, 0.5]",
    "step_times = [4.0, 2.6666666666666665, 2.0, 1.6, 1.3333333333333333, 1.1428571428571428, "
    "1.0]": "step_times = [2.0, 1.6]",
}


@pytest.mark.slow
def test_a_small_family_rebuilds_with_its_record_and_members_in_balance(tmp_path):
    """A 2 x 2 family (four nodes, two workers): every node made, the record complete, the
    check run on the 3 x 3 grid, and members between the check points balanced by the
    walking view (not the builder's check)."""
    from cpgtool.core.reference_timeline import Segment
    from cpgtool.library.build import build_library_file
    from cpgtool.walking.walks.walking_view import view_of

    recipe = _small_recipe(tmp_path, SMALL)
    build_library_file(recipe, tmp_path / "family.h5", progress=lambda m: None)
    lib = MotionLibrary.load(tmp_path / "family.h5")
    family = GaitFamily.from_library(lib)
    record = lib.metadata["families"]["walk"]
    assert record["left_out"] == [] and record["check"]["points"] == 9
    assert [[n is not None for n in row] for row in record["nodes"]] == [[True, True]] * 2
    assert family.step_time_range == pytest.approx((1.6, 2.0))
    assert record["check"]["worst"]["zmp_min_margin_m"]["value"] >= 0.015
    rng = np.random.default_rng(1)
    for _ in range(4):
        L, T = rng.uniform(0.4, 0.5), rng.uniform(1.6, 2.0)
        m = family.gait(L, T)
        t = np.linspace(0.0, 4 * T, 2001)
        q, qd, qdd = m.evaluate(t)
        view = view_of(t, q, qd, qdd, t, np.zeros(t.size, int), [Segment(0.0, m, None)])
        assert min(view.margin.min(), view.full_margin.min()) >= 0.015
        assert view.other_foot_slide(np.arange(t.size)) <= 1e-3
        assert view.lowest_sole_point().min() >= -5e-4


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"workers = 2 ": "colour = 1\nworkers = 2 "}, "family.colour"),
        ({"step_lengths = [0.1, 0.2,": "step_lengths = [0.2, 0.2,"}, "family.step_lengths"),
        (
            {"step_lengths = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]": "step_lengths = [0.4]"},
            "family.step_lengths",
        ),
        ({"step_frequency = 0.03": "step_period = 0.03"}, "family.max_change.step_period"),
        ({"max_speed = 0.5": "max_speed = -1.0"}, "family.max_speed"),
        ({"samples = 48": "samples = 4"}, "family.samples"),
    ],
)
def test_a_bad_family_table_is_refused_before_any_solve(tmp_path, changes, field):
    from cli_runner import invoke

    recipe = _small_recipe(tmp_path, changes)
    code, out, err = invoke("build-library", recipe, "--out", tmp_path / "x.h5")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and field in lines[0], lines
    assert "solving" not in out
    assert not (tmp_path / "x.h5").exists()


def test_a_change_of_whole_steps_takes_exactly_that_many_blends(family):
    """At T = 3 s the step length may change 0.1 m a step (0.015 T^2 = 0.135 m, capped):
    0.75 -> 0.15 m is six steps: six blends, the last onto the command exactly (a rounding
    must not add a seventh of nothing)."""
    source = family.gait(0.75, 3.0)
    blends = family.swing_blends(source, None, (0.15, 3.0))
    assert len(blends) == 6 == family.steps_to((0.75, 3.0), (0.15, 3.0))
    last = blends[-1].target.metadata["family"]
    assert (last["step_length"], last["step_time"]) == (0.15, 3.0)


def test_a_path_that_would_leave_the_range_goes_round_it(family):
    """From short fast steps to long slow ones the straight line in (L, 1/T) crosses walking
    speeds the family does not reach; the path changes the tempo first and stays inside."""
    current, command = (0.2, 1.0), (0.8, 2.0)
    points = family.path(current, command)
    assert points[-1] == command
    assert all(family.walks(*p) for p in points)
    straight, here = [], current
    while here != command:
        here = family.next_toward(here, command)
        straight.append(here)
    assert not all(family.walks(*p) for p in straight)


def test_validate_checks_the_commanded_members_of_a_schedule():
    """The members a schedule's commands make are not library motions: validate checks them
    at their periods like the library's (it once looked them up in the library and failed)."""
    from cli_runner import invoke

    code, out, err = invoke("validate", FAMILY_LIBRARY, "--schedule", COMMANDED)
    assert code == 0, err
    assert "walk_L0.6_T1.5" in out and "walk_L0.15_T3.5" in out
    assert "all checks hold" in out
