"""The CPG in the walker's loop (issue 24, part 3: ``[plant] cpg = "online"``): the run's
schedule played by OnlineCPG one control step at a time, hearing the robot's touchdowns
(phase resetting), its torso (phase correction) and its capture point (tempo adaptation)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from test_closed_loop import arm_run as arm_run  # noqa: F401 (a fixture)
from test_closed_loop import walk_run as walk_run  # noqa: F401 (a fixture)

from cpgtool.closed_loop.run import closed_loop, prepare
from cpgtool.core.errors import CpgtoolError
from cpgtool.engine.switches import STEP_IN
from cpgtool.plant.settings import Push
from cpgtool.runs.simulate_file import simulate_file
from cpgtool.runs.simulation import load_result

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def table_iv(tmp_path_factory):
    """The shipped Table IV run (transitions while walking, a stop at the end)."""
    out = tmp_path_factory.mktemp("table_iv") / "walk"
    simulate_file(ROOT / "experiments" / "biped_walk.toml", out)
    return out


def _online(run, **changes):
    settings = dataclasses.replace(load_result(run).schedule.plant, cpg="online", **changes)
    return prepare(run, settings=settings)


def _unheard(run):
    return _online(run, phase_reset_gain=0.0, phase_correction=0.0, tempo_feedback=0.0)


def test_unheard_the_cpg_in_the_loop_plays_the_planned_reference(table_iv):
    """With no feedback, the oscillator stepped in the loop (RK4 at 1 kHz, the schedule's
    switches made online, each transition found from the phase) gives the controller the
    tables the planned run gives it (CVODES on the output grid, Hermite-resampled): the
    reference to 1e-3 rad, the same stance foot and double support on all but a few
    boundary samples, the same transition entries, load shares to 0.05."""
    _, plan = prepare(table_iv)
    _, online = _unheard(table_iv)
    src = online.controller.source
    N = plan.reference.t.size
    src.start(N - 1)
    assert np.abs(src.reference.q - plan.reference.q).max() < 1e-3
    assert np.mean(src.stance != plan.view.stance) < 5e-4
    assert np.mean(src.double_support != plan.view.double_support) < 5e-4
    assert np.abs(online.controller.shares - plan.controller.shares).max() < 0.05
    # every switch of the plan is made online, at the same time to a sample
    segs = plan.result.trajectory.segments
    starts = [np.flatnonzero(src.segment == i)[0] for i in range(len(segs))]
    planned = [np.flatnonzero(plan.clock.segment == i)[0] for i in range(len(segs))]
    assert len(set(src.segment)) == len(segs)
    assert np.abs(np.array(starts) - np.array(planned)).max() <= 2
    assert sum(s.switch is STEP_IN for s in segs) == 5


def test_feedback_keeps_the_reference_inside_the_bounds_and_speed_limits(walk_run):
    """A 20 N s push forward at mid single support, the ankles without their capture point
    feedback and the swinging foot not held (so that the push throws the torso), a strong
    torso phase correction (20
    1/s): the phase moves off the unheard oscillator's by more than 20 ms, and every
    reference sample stays strictly inside the joint bounds and under the speed limits
    (the oscillator's theorem: the feedback moves only the target)."""
    run = walk_run
    lim = load_result(run).schedule.library.limits
    prepared = _online(
        run,
        push=(Push(5.0, 20.0, 0.1),),
        phase_correction=20.0,
        cop_feedback=0.0,
        swing_feedback=0.0,
        step_feedback=0.0,
    )
    setup = prepared[1]
    res = closed_loop(run, prepared=prepared)
    src = setup.controller.source
    made = res.rollout.rows
    y, yd = src.y[made, 0], src.y[made, 1]
    assert np.all((y > lim.lower) & (y < lim.upper))
    assert np.all(np.abs(yd) < lim.velocity)
    # the phase moved against the unheard oscillator's
    _, unheard = _unheard(run)
    unheard.controller.source.start(made[-1])
    assert np.abs(src.phi[made] - unheard.controller.source.phi[made]).max() > 0.02


def test_undisturbed_the_touchdowns_teach_their_lag_and_then_barely_reset(walk_run):
    """Walking undisturbed, the measured touchdown comes a fixed lag after the planned step
    boundary (the loop's delay and the force's rise); once learned, the resets aim at it and
    stay within a few milliseconds."""
    prepared = _online(walk_run, phase_correction=0.0)
    setup = prepared[1]
    res = closed_loop(walk_run, prepared=prepared)
    src = setup.controller.source
    assert res.holds
    assert src.lags and all(0.005 < lag < 0.1 for lag, _ in src.lags.values())
    assert all(abs(s) < 0.005 for _, s in src.resets)


def test_the_torso_phase_correction_catches_a_push_the_planned_reference_falls_to(table_iv):
    """walk_L20_T4 pushed 20 N s forward at mid single support (over its segment, the
    robot starting on the reference 1 s before it), without the capture point feedback of
    the ankles and the swing foot hold (which catch it either way): the planned reference
    falls; the CPG hearing the torso walks on."""
    result = load_result(table_iv)
    segs = result.trajectory.segments
    i = next(k for k, s in enumerate(segs) if s.motion.name == "walk_L20_T4")
    push = (Push(58.449, 20.0, 0.1),)
    window = (segs[i].start - 1.0, segs[i + 1].start)
    base = dataclasses.replace(
        result.schedule.plant, cop_feedback=0.0, swing_feedback=0.0, step_feedback=0.0
    )
    planned = closed_loop(
        table_iv,
        window=window,
        prepared=prepare(table_iv, settings=dataclasses.replace(base, push=push)),
    )
    heard = closed_loop(
        table_iv,
        window=window,
        prepared=_online(
            table_iv,
            push=push,
            cop_feedback=0.0,
            swing_feedback=0.0,
            step_feedback=0.0,
            tempo_feedback=0.0,
        ),
    )
    assert planned.rollout.failure is not None and "fell" in planned.rollout.failure
    assert heard.rollout.failure is None


@pytest.mark.slow
def test_tempo_adaptation_steps_sooner_and_catches_a_forward_push_into_a_slow_gait(table_iv):
    """The transition step into walk_L20_T4 pushed 20 N s forward at mid single support,
    the default loop but the step adjustment (which catches this push on its own too), the
    robot starting on the reference 1 s before the push: the reference's own centre of
    pressure reaches the stance toe at the end of this step, so the ankles have no room
    left. The planned reference falls, and so does the CPG hearing the touchdowns and the
    torso without its tempo; with the tempo adaptation the step ends (its touchdown, the
    switch into walk_L20_T4) sooner than planned and the robot walks on."""
    result = load_result(table_iv)
    segs = result.trajectory.segments
    i = next(k for k, s in enumerate(segs) if s.motion.name == "walk_L50_T2_to_walk_L20_T4")
    push = (Push(50.799, 20.0, 0.1),)
    window = (49.799, segs[i + 2].start)
    base = dataclasses.replace(result.schedule.plant, push=push, step_feedback=0.0)
    planned = closed_loop(table_iv, window=window, prepared=prepare(table_iv, settings=base))
    untimed = closed_loop(
        table_iv,
        window=window,
        prepared=_online(table_iv, push=push, tempo_feedback=0.0, step_feedback=0.0),
    )
    prepared = _online(table_iv, push=push, step_feedback=0.0)
    timed = closed_loop(table_iv, window=window, prepared=prepared)
    assert planned.rollout.failure is not None and "fell" in planned.rollout.failure
    assert untimed.rollout.failure is not None and "fell" in untimed.rollout.failure
    assert timed.rollout.failure is None
    src, dt = prepared[1].controller.source, result.schedule.plant.timestep
    landed = np.flatnonzero(src.segment[timed.rollout.rows] == i + 1)[0]
    sooner = segs[i + 1].start - timed.rollout.rows[landed] * dt
    assert 0.1 < sooner < 1.0, sooner


@pytest.mark.parametrize("text", ['cpg = "bogus"'])
def test_a_bad_cpg_setting_is_one_located_error(text):
    import tomllib

    from cpgtool.files.fields import Fields
    from cpgtool.plant.settings import PlantSettings

    with pytest.raises(CpgtoolError) as err:
        PlantSettings.from_fields(Fields(tomllib.loads(text), "s.toml", "plant"), 6)
    assert err.value.field == "plant.cpg"
    with pytest.raises(CpgtoolError) as err:
        PlantSettings.from_fields(
            Fields(tomllib.loads("phase_correction = -1.0"), "s.toml", "plant"), 6
        )
    assert err.value.field == "plant.phase_correction"


def test_an_arm_refuses_the_cpg_in_the_loop(arm_run):
    """The CPG in the loop is the walker's: an arm's closed loop with --cpg online is one
    line naming the field, nothing run."""
    from cli_runner import invoke

    code, out, err = invoke("closed-loop", arm_run, "--cpg", "online", "--no-switches")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "plant.cpg" in err and "walkers" in err
    code, _, err = invoke("closed-loop", arm_run, "--cpg", "sideways", "--no-switches")
    assert code == 2 and "--cpg" in err and "planned, online" in err


@pytest.mark.slow
def test_a_sooner_and_longer_step_catches_a_forward_push_into_the_slowest_gait(table_iv):
    """The transition step into walk_L10_T4 (0.1 m steps) pushed 20 N s forward at mid
    single support, the CPG in the loop: the sooner step alone (the default) lands the front
    foot with the capture point beyond its toe and the robot falls; with the step
    adjustment too (``step_feedback = 1``) the foot lands further ahead and the robot walks
    on. The planned reference, with no tempo to bring the step sooner, falls with the step
    adjustment too."""
    result = load_result(table_iv)
    segs = result.trajectory.segments
    i = next(
        k for k, s in enumerate(segs) if s.motion.name == "walk_L20_T4_to_walk_L10_T4_mirrored"
    )
    push = (Push(62.449, 20.0, 0.1),)
    window = (61.449, segs[i + 2].start)
    assert result.schedule.plant.step_feedback == 0.0
    shorter = closed_loop(table_iv, window=window, prepared=_online(table_iv, push=push))
    longer = closed_loop(
        table_iv, window=window, prepared=_online(table_iv, push=push, step_feedback=1.0)
    )
    base = dataclasses.replace(result.schedule.plant, push=push, step_feedback=1.0)
    planned = closed_loop(table_iv, window=window, prepared=prepare(table_iv, settings=base))
    assert shorter.rollout.failure is not None and "fell" in shorter.rollout.failure
    assert longer.rollout.failure is None
    assert planned.rollout.failure is not None and "fell" in planned.rollout.failure
