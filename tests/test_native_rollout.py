"""The closed loop's compiled blocks (cpgtool.plant.native_rollout) against the same steps
stepped from Python, and the arm's generated reference rows against pinocchio."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from cpgtool.closed_loop.run import closed_loop, prepare
from cpgtool.plant.rollout import run_plant
from cpgtool.plant.settings import Push


@pytest.fixture(scope="module")
def arm_run(tmp_path_factory):
    from schedules import schedule_text, write_schedule
    from test_closed_loop import LIBS

    from cpgtool.runs.simulate_file import simulate_file

    folder = tmp_path_factory.mktemp("native_arm")
    text = schedule_text(
        LIBS / "iiwa.h5", 8.0, "vertical_circle_center", [(0.0, "horizontal_circle", None)]
    )
    sched = write_schedule(folder, "arm", text)
    simulate_file(sched, folder / "run")
    return folder / "run"


def _counted(apply):
    def counted(*args):
        counted.calls += 1
        return apply(*args)

    counted.calls = 0
    return counted


def _both_ways(run, settings):
    """The run's closed loop under ``settings`` in compiled blocks and stepped from Python:
    [(rollout, controller) compiled, (rollout, controller) from Python], the compiled one
    never calling the controller's ``apply``, the other once a step."""
    out = []
    for native in (True, False):
        _, setup = prepare(run, settings=settings)
        ctrl = setup.controller
        assert ctrl.tick_call.native  # the compiled blocks exist here
        ctrl.apply = _counted(ctrl.apply)
        ro = run_plant(
            ctrl,
            ctrl.reference.t.size,
            setup.new_checks(),
            sensors=settings.sensors(),
            pushes=settings.push,
            native=native,
        )
        assert ctrl.apply.calls == (0 if native else ro.t.size)
        out.append((ro, ctrl))
    return out


CASES = {
    "the default realistic loop": {},
    "3 ms of delay, encoder noise on angles and rates": dict(
        delay=0.003, joint_noise=0.001, joint_rate_noise=0.01, noise_seed=7
    ),
    "angle noise alone, a 2 kg payload, masses +20 %": dict(
        joint_noise=0.0005, payload=2.0, mass_scale=1.2
    ),
    "a push on the tool, no load estimate": dict(
        push=(Push(2.0, 15.0, 0.05),), load_estimation=False
    ),
    "the ideal loop (implicit servo)": dict(servo="implicit", delay=0.0),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_compiled_blocks_are_the_steps_python_takes(arm_run, case):
    """Every recorded sample (state, applied and asked torques) of the compiled rollout
    equals the Python loop's over the same controller tick, delay line, noise and pushes: to
    1e-12 (the same arithmetic; the order of a few sums may differ), and the load estimate
    it ends with too."""
    base = prepare(arm_run)[1].settings
    settings = dataclasses.replace(base, **CASES[case])
    (fast, fast_ctrl), (slow, slow_ctrl) = _both_ways(arm_run, settings)
    load_fast, load_slow = fast_ctrl.load, slow_ctrl.load
    assert fast.t.size == slow.t.size == fast_ctrl.reference.t.size
    for name in ("qpos", "qvel", "force", "demand"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=0, atol=1e-9)
        assert np.abs(getattr(fast, name) - getattr(slow, name)).max() <= 1e-12 * max(
            1.0, np.abs(getattr(slow, name)).max()
        )
    np.testing.assert_allclose(load_fast, load_slow, rtol=0, atol=1e-12)
    if settings.load_estimation and settings.servo == "explicit" and settings.payload:
        assert load_fast[0] > 1.0  # the estimate has moved: the test compares a live loop


def test_the_arm_reference_rows_are_pinocchio_s(arm_run):
    """The feedforward computed ahead in generated code (inverse dynamics and the URDF's
    losses), a unit tool mass's torque J^T (a - g) and its share of each joint's inertia
    (J^T J)_jj / M_jj, against pinocchio's RNEA, frame Jacobian, classical acceleration and
    CRBA at every 97th sample: 1e-9."""
    from cpgtool.plant.arm_control import joint_loss_torques

    _, setup = prepare(arm_run)
    ctrl, model = setup.controller, setup.model
    data = model.createData()
    ref = ctrl.reference
    tool = model.getFrameId(setup.frame)
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for k in range(0, ref.t.size, 97):
        q, v, a = ref.q[k], ref.qd[k], ref.qdd[k]
        rnea = pin.rnea(model, data, q, v, a)
        losses = joint_loss_torques(model, v[None, :])[0]
        np.testing.assert_allclose(ctrl.feedforward[k], rnea + losses, rtol=0, atol=1e-9)
        pin.forwardKinematics(model, data, q, v, a)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, tool, world)[:3]
        acc = pin.getFrameClassicalAcceleration(model, data, tool, world).linear
        per_mass = J.T @ (acc - model.gravity.linear)
        np.testing.assert_allclose(ctrl._per_load[k, :, 0], per_mass, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ctrl._per_load[k, :, 1], rnea, rtol=0, atol=1e-9)
        M = pin.crba(model, data, q)
        share = np.einsum("ij,ij->j", J, J) / np.diag(M)
        np.testing.assert_allclose(ctrl._unit_mass_inertia[k], share, rtol=1e-9, atol=1e-12)


def test_a_compiled_run_stops_cleanly_where_the_simulation_diverges(arm_run):
    """A command that is not finite (a NaN in the reference's row at 4 s): the compiled
    rollout ends at the step MuJoCo warns of, with the cause and its time, as the Python
    loop does."""
    out = {}
    for native in (True, False):
        _, setup = prepare(arm_run)
        ctrl = setup.controller
        ctrl._tick.table[4000, 0] = np.nan
        out[native] = run_plant(ctrl, ctrl.reference.t.size, native=native)
    fast, slow = out[True], out[False]
    assert fast.failure == "the simulation diverged (non-finite actuator command)"
    assert fast.failure_time == pytest.approx(4.0)
    assert (fast.failure, fast.failure_time, fast.t.size) == (
        slow.failure,
        slow.failure_time,
        slow.t.size,
    )


def test_the_closed_loop_says_its_progress_from_the_compiled_blocks(arm_run):
    lines = []
    res = closed_loop(arm_run, progress=lines.append)
    said = [ln for ln in lines if "s simulated" in ln]
    assert res.rollout.completed and len(said) >= 5


def test_without_a_compiler_the_same_tick_runs_on_casadi_s_virtual_machine(arm_run, monkeypatch):
    """CPGTOOL_COMPILE=0 (as on a machine without a C compiler): no compiled blocks, the tick
    on CasADi's virtual machine stepped from Python, and the same states as compiled, over
    the first 2 s with 3 ms of delay and encoder noise (1e-12 rad)."""
    base = prepare(arm_run)[1].settings
    settings = dataclasses.replace(base, delay=0.003, joint_noise=0.001, noise_seed=3)
    runs = {}
    for compiled in ("1", "0"):
        monkeypatch.setenv("CPGTOOL_COMPILE", compiled)
        _, setup = prepare(arm_run, settings=settings)
        ctrl = setup.controller
        assert ctrl.native_tick.native == (compiled == "1")
        runs[compiled] = run_plant(ctrl, 2001, sensors=settings.sensors())
    np.testing.assert_allclose(runs["0"].qpos, runs["1"].qpos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(runs["0"].force, runs["1"].force, rtol=0, atol=1e-9)


WALKER_CASES = {
    "the default realistic loop": {},
    "a 20 N s push, 3 ms of delay, encoder noise, masses +10 %": dict(
        push=(Push(3.0, 20.0, 0.1),), delay=0.003, joint_noise=0.001, mass_scale=1.1
    ),
    "the step adjustment, no swing hold, no ankle limit": dict(
        step_feedback=0.5, swing_feedback=0.0, ankle_limit=False
    ),
    "a 150 N s push that fells it": dict(push=(Push(2.0, 150.0, 0.1),)),
    "the ideal loop": dict(servo="implicit", delay=0.0),
}


@pytest.fixture(scope="module")
def walker_run(tmp_path_factory):
    from test_closed_loop import _biped, _run

    return _run(
        tmp_path_factory.mktemp("native_walk"),
        "walk",
        _biped(
            6.0,
            """
[initial]
motion = "walk_L50_T2"
phase = 0.0
[[segment]]
start = 0.0
motion = "walk_L50_T2"
""",
        ),
    )


@pytest.mark.parametrize("case", list(WALKER_CASES))
def test_the_walker_s_compiled_blocks_are_the_steps_python_takes(walker_run, case):
    """The walker's whole controller as one tick in compiled blocks against the same tick
    stepped from Python, the fall and floor checks watched in the blocks and scanned after
    them: every sample to 1e-12 (states) and 1e-9 N m (torques), the same failure, at the
    same step, with the same cause, and the same estimates at the end."""
    base = prepare(walker_run)[1].settings
    settings = dataclasses.replace(base, **WALKER_CASES[case])
    (fast, fast_ctrl), (slow, slow_ctrl) = _both_ways(walker_run, settings)
    assert (fast.failure, fast.failure_time, fast.t.size) == (
        slow.failure,
        slow.failure_time,
        slow.t.size,
    )
    if "fells" in case:
        assert fast.failure and fast.failure.startswith("fell")
    else:
        assert fast.failure is None
    np.testing.assert_allclose(fast.qpos, slow.qpos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.qvel, slow.qvel, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.force, slow.force, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.feet, slow.feet, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast_ctrl.mass_scale, slow_ctrl.mass_scale, rtol=0, atol=1e-12)
    assert fast_ctrl.capture_error == pytest.approx(slow_ctrl.capture_error, abs=1e-12)
