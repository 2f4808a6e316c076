"""Capture point feedback in the walker's loop (issue 24, part 2): the instantaneous capture
point measured against the reference's, and the stance ankles moving the centre of pressure
by it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
from test_cpg_in_the_loop import table_iv as table_iv  # noqa: F401 (a fixture)

from cpgtool.closed_loop.run import closed_loop, prepare
from cpgtool.plant.settings import Push
from cpgtool.runs.simulation import load_result
from cpgtool.walking.control.capture_point import CapturePoint
from cpgtool.walking.control.swing_foot import SwingFootHold
from cpgtool.walking.model import biped_model


def test_the_capture_point_is_the_pendulum_s_and_nothing_on_the_reference(table_iv):  # noqa: F811
    """xi = x_c - x_a + xdot_c / omega against the centre of mass differenced along the
    rate (an independent computation), at samples of the Table IV reference; the error of
    the reference against itself is 0."""
    _, setup = prepare(table_iv)
    model = biped_model().model
    data = model.createData()
    cp = CapturePoint(model, ("foot1", "foot2"))
    ref, shares = setup.controller.reference, setup.controller.shares
    g = float(np.linalg.norm(model.gravity.linear))
    for k in range(2000, ref.t.size, 7919):
        q, v, s = ref.q[k], ref.qd[k], shares[k]
        h = 1e-6
        com = [
            pin.centerOfMass(model, data, pin.integrate(model, q, sign * h * v)) for sign in (-1, 1)
        ]
        rate = (com[1][0] - com[0][0]) / (2 * h)
        c = pin.centerOfMass(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        ankle = sum(s[i] * data.oMf[model.getFrameId(f"foot{i + 1}")].translation for i in (0, 1))
        omega = math.sqrt(g / (c[2] - ankle[2]))
        xi, w = cp.relative(s, q, v)
        assert abs(w - omega) < 1e-12
        assert abs(xi - (c[0] - ankle[0] + rate / omega)) < 1e-7
        assert cp.error(s, q, v, q, v) == 0.0


def test_capture_point_feedback_catches_a_push_the_loop_without_it_falls_to(table_iv):  # noqa: F811
    """walk_L50_T2 pushed 20 N s forward and backward at mid single support (7.549 s), the
    robot starting on the reference 1 s before: without the feedback it fails within 2.5 s;
    with it (the default) it walks on, its centre of pressure inside the soles on at least
    97 % of the 4.5 s window (the push itself tips the stance foot onto its edge for a
    while). The swing foot hold is off in both (with it, one of the two pushes is caught
    without the capture point too)."""
    base = load_result(table_iv).schedule.plant
    assert base.cop_feedback == 2.0
    for impulse in (20.0, -20.0):
        outcomes = {}
        for gain in (0.0, base.cop_feedback):
            settings = dataclasses.replace(
                base,
                push=(Push(7.549, impulse),),
                cop_feedback=gain,
                swing_feedback=0.0,
                step_feedback=0.0,
            )
            res = closed_loop(
                table_iv, window=(6.549, 11.0), prepared=prepare(table_iv, settings=settings)
            )
            outcomes[gain] = res
        without, with_it = outcomes[0.0], outcomes[base.cop_feedback]
        assert without.rollout.failure is not None  # a fall, or both feet off the floor
        assert without.rollout.failure_time < 7.549 + 2.5
        assert with_it.rollout.failure is None
        assert with_it.headline["cop_inside_fraction"] > 0.97


def _height_and_pitch(model, data, q, frame):
    pin.framesForwardKinematics(model, data, q)
    placement = data.oMf[frame]
    return np.array([placement.translation[2], pin.log3(placement.rotation)[1]])


def test_the_swing_foot_hold_puts_the_swinging_foot_back_where_the_reference_has_it(table_iv):  # noqa: F811
    """A body tilted by 0.05 rad and lowered by 1 cm under the reference's joint angles: with
    the leg joints the hold sets, the swinging foot's height and pitch in the world are the
    reference's again (within 1e-4; before: 8-14 mm and 0.05 rad off); the stance leg is
    left alone, and on the reference itself the setpoint is the reference."""
    _, setup = prepare(table_iv)
    model = biped_model().model
    data = model.createData()
    legs = [np.array([3, 4, 5]), np.array([6, 7, 8])]  # hip, knee, ankle of each leg
    hold = SwingFootHold(model, ("foot1", "foot2"), legs, 1.0)
    ref, shares = setup.controller.reference, setup.controller.shares
    for t in (27.90, 28.15, 51.30):  # mid swings of walk_L80_T1.7 and walk_L20_T4
        k = int(round(t / setup.plant.timestep))
        q, s = ref.q[k], shares[k]
        swing = int(np.argmin(s))
        assert s[swing] == 0.0
        assert np.array_equal(hold.setpoint(q, q), q)
        tilted = q.copy()
        tilted[1] -= 0.01
        tilted[2] += 0.05
        setpoint = hold.setpoint(q, tilted)
        frame = model.getFrameId(f"foot{swing + 1}")
        goal = _height_and_pitch(model, data, q, frame)
        before = _height_and_pitch(model, data, tilted, frame)
        moved = tilted.copy()
        moved[legs[swing]] = setpoint[legs[swing]]
        after = _height_and_pitch(model, data, moved, frame)
        assert np.all(np.abs(before - goal) > [0.005, 0.04])
        assert np.all(np.abs(after - goal) < 1e-4)
        assert np.array_equal(setpoint[legs[1 - swing]], q[legs[1 - swing]])


def test_the_step_adjustment_moves_the_swinging_foot_along_the_floor_alone(table_iv):  # noqa: F811
    """Asked to move the swinging foot 5 cm forward or back (the step adjustment), the hold's
    setpoint does, to 2 % (one damped least-squares step; checked with pinocchio's
    kinematics), and keeps the foot's height (0.5 mm) and pitch (0.005 rad) and the stance
    leg; a foot asked nothing is where it was."""
    _, setup = prepare(table_iv)
    model = biped_model().model
    data = model.createData()
    legs = [np.array([3, 4, 5]), np.array([6, 7, 8])]
    hold = SwingFootHold(model, ("foot1", "foot2"), legs, 1.0)
    ref, shares = setup.controller.reference, setup.controller.shares
    for t in (27.90, 28.15, 51.30, 62.45):
        k = int(round(t / setup.plant.timestep))
        q, s = ref.q[k], shares[k]
        swing = int(np.argmin(s))
        frame = model.getFrameId(f"foot{swing + 1}")
        pin.framesForwardKinematics(model, data, q)
        x0 = data.oMf[frame].translation[0]
        for d in (0.05, -0.05):
            shift = np.zeros(2)
            shift[swing] = d
            setpoint = hold.setpoint(q, q, shift)
            pin.framesForwardKinematics(model, data, setpoint)
            assert abs(data.oMf[frame].translation[0] - x0 - d) < 0.02 * abs(d)
            zp = _height_and_pitch(model, data, setpoint, frame)
            assert np.all(np.abs(zp - _height_and_pitch(model, data, q, frame)) < [5e-4, 5e-3])
            assert np.array_equal(setpoint[legs[1 - swing]], q[legs[1 - swing]])


def test_the_swing_foot_hold_keeps_a_pushed_fast_gait_from_striking_early(table_iv):  # noqa: F811
    """walk_L80_T1.7 pushed 20 N s forward at mid single support (27.904 s): without the
    hold the swinging foot, 3-4 cm above the floor, strikes it 0.5 s early and the robot
    falls backwards; with it (the default) the robot walks on."""
    base = load_result(table_iv).schedule.plant
    assert base.swing_feedback == 1.0
    for gain in (0.0, base.swing_feedback):
        settings = dataclasses.replace(
            base, push=(Push(27.904, 20.0),), swing_feedback=gain, step_feedback=0.0
        )
        res = closed_loop(
            table_iv, window=(26.904, 30.5), prepared=prepare(table_iv, settings=settings)
        )
        if gain == 0.0:
            assert res.rollout.failure is not None and "fell" in res.rollout.failure
        else:
            assert res.rollout.failure is None
            assert res.headline["cop_inside_fraction"] > 0.95
