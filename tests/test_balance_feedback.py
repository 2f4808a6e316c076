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
from cpgtool.plant.capture_point import CapturePoint
from cpgtool.plant.settings import Push
from cpgtool.robots.biped_model import biped_model
from cpgtool.runs.simulation import load_result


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
    robot starting on the reference 1 s before: without the feedback it falls within 2.5 s;
    with it (the default) it walks on, its centre of pressure inside the soles on at least
    97 % of the 4.5 s window (the push itself tips the stance foot onto its edge for a
    while)."""
    base = load_result(table_iv).schedule.plant
    assert base.cop_feedback == 2.0
    for impulse in (20.0, -20.0):
        outcomes = {}
        for gain in (0.0, base.cop_feedback):
            settings = dataclasses.replace(base, push=(Push(7.549, impulse),), cop_feedback=gain)
            res = closed_loop(
                table_iv, window=(6.549, 11.0), prepared=prepare(table_iv, settings=settings)
            )
            outcomes[gain] = res
        without, with_it = outcomes[0.0], outcomes[base.cop_feedback]
        assert without.rollout.failure is not None and "fell" in without.rollout.failure
        assert without.rollout.failure_time < 7.549 + 2.5
        assert with_it.rollout.failure is None
        assert with_it.headline["cop_inside_fraction"] > 0.97
