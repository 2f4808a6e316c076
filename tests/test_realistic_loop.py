"""The realistic closed loop (issue 24): explicit servo torques from measured signals that
are late and noisy, an unmodelled plant, pushes, and the robustness cases."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from test_closed_loop import _biped, _run
from test_closed_loop import walk_run as walk_run  # noqa: F401 (a fixture)

from cpgtool.closed_loop import robustness as rb
from cpgtool.closed_loop.run import closed_loop, prepare
from cpgtool.core.errors import CpgtoolError
from cpgtool.files.fields import Fields
from cpgtool.plant.measurement import SensorModel, Sensors
from cpgtool.plant.rollout import _push_forces
from cpgtool.plant.servo_gains import (
    GAIN_MARGIN,
    coupled_pd_radius,
    delay_stable_scale,
    delayed_pd_radius,
    least_inertia,
    swing_stable_scale,
)
from cpgtool.plant.settings import PlantSettings, Push
from cpgtool.walking.model import biped_model


def _settings(text: str) -> PlantSettings:
    import tomllib

    return PlantSettings.from_fields(Fields(tomllib.loads(text), "s.toml", "plant"), 6)


@pytest.mark.parametrize(
    "text, field",
    [
        ('servo = "implicit"\ndelay = 0.001', "plant.delay"),
        ('servo = "implicit"\njoint_noise = 0.001', "plant.joint_noise"),
        ('servo = "ideal"', "plant.servo"),
        ("delay = 0.0015", "plant.delay"),
        ("delay = 0.5", "plant.delay"),
        ("joint_noise = -1.0", "plant.joint_noise"),
        ("mass_scale = 0.01", "plant.mass_scale"),
        ("mass_scale = {torso = 20.0}", "plant.mass_scale.torso"),
        ("[[push]]\ntime = 1.0\nimpulse = 5.0\nwhere = 1", "plant.push[0].where"),
        ("[[push]]\nimpulse = 5.0", "plant.push[0].time"),
    ],
)
def test_bad_loop_settings_are_one_located_error(text, field):
    with pytest.raises(CpgtoolError) as err:
        _settings(text)
    assert err.value.field == field


def test_loop_settings_default_to_the_realistic_loop_and_read_back():
    d = _settings("")
    assert (d.servo, d.delay_steps, d.joint_noise) == ("explicit", 1, 0.0)
    s = _settings(
        "delay = 0.002\nmass_scale = {torso = 1.1}\n[[push]]\ntime = 2.0\nimpulse = -20.0\n"
    )
    assert s.delay_steps == 2 and s.link_scales() == {"torso": 1.1}
    assert s.push == (Push(2.0, -20.0, 0.1),)
    assert s.to_dict()["push"] == [{"time": 2.0, "impulse": -20.0, "duration": 0.1}]


def test_the_sensors_read_the_sample_delay_steps_old_with_seeded_noise():
    q_index, v_index = np.array([0, 1]), np.array([0, 1])
    feet = np.zeros((0, 3))
    late = Sensors(SensorModel(delay_steps=3), q_index, v_index)
    late.start(np.zeros(2), np.zeros(2), feet)
    seen = [late.read(np.full(2, k), np.full(2, -k), feet).qpos[0] for k in range(1, 9)]
    assert seen == [0, 0, 0, 1, 2, 3, 4, 5]
    noisy = [Sensors(SensorModel(0, 0.005, 0.0, seed=7), q_index, v_index) for _ in range(2)]
    draws = []
    for s in noisy:
        s.start(np.zeros(2), np.zeros(2), feet)
        draws.append(np.array([s.read(np.ones(2), np.zeros(2), feet).qpos for _ in range(20000)]))
    assert np.array_equal(draws[0], draws[1])  # reproducible
    assert np.std(draws[0] - 1.0) == pytest.approx(0.005, rel=0.03)
    assert abs(np.mean(draws[0] - 1.0)) < 1e-4


def test_a_push_delivers_its_impulse_over_whole_steps():
    force = _push_forces((Push(0.5, 12.0, 0.1), Push(0.55, -2.0, 0.02)), 0.001, 0, 1000)
    assert force.sum() * 0.001 == pytest.approx(10.0, abs=1e-12)
    assert np.flatnonzero(force)[[0, -1]].tolist() == [500, 599]
    # a window starting inside the push keeps the rest of it
    assert _push_forces((Push(0.5, 12.0, 0.1),), 0.001, 550, 1000).sum() * 0.001 == pytest.approx(
        6.0
    )


def _simulated_growth(kp, kd, M, dt, delay, steps=600) -> float:
    """The sampled loop M qdd = u stepped directly (exact zero-order hold, diagonal gains,
    torques from the state ``delay`` steps old): the per-step growth of its error over the
    last half."""
    M = np.atleast_2d(M)
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    rng = np.random.default_rng(1)
    q, v = [rng.normal(size=n) * 0.05] * (delay + 1), [np.zeros(n)] * (delay + 1)
    for _ in range(steps):
        a = Mi @ (-kp * q[-1 - delay] - kd * v[-1 - delay])
        q.append(q[-1] + v[-1] * dt + 0.5 * a * dt * dt)
        v.append(v[-1] + a * dt)
    e = np.array([np.abs(x).max() for x in q])
    half = steps // 2
    return float((e[-50:].max() / e[half - 50 : half].max()) ** (1 / (len(e) - half)))


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_the_delay_stability_limit_agrees_with_the_loop_stepped_directly(delay):
    """The spectral radius is the error's growth per step of the loop stepped directly, and
    the gains of :func:`delay_stable_scale` times the margin sit on the stability edge."""
    inertia, dt = 0.012, 1e-3
    kp, kd = np.array([1500.0]), np.array([20.0])  # a foot's ankle under stance gains
    c = delay_stable_scale(kp, kd, np.array([inertia]), dt, delay)[0]
    for scale in (0.8, 1.2):
        p, d = GAIN_MARGIN * c * scale * kp, GAIN_MARGIN * c * scale * kd
        radius = delayed_pd_radius(p[0], d[0], inertia, dt, delay)
        assert (radius < 1) == (scale < 1) or c == 1.0
        assert _simulated_growth(p, d, inertia, dt, delay) == pytest.approx(radius, abs=2e-3)


@pytest.mark.parametrize("scale", [0.5, 1.0, 2.0])
def test_the_coupled_loop_agrees_with_the_joints_stepped_together(scale):
    """Two coupled joints (an off-diagonal mass matrix, as a leg's or an arm's): the coupled
    radius is the growth of the loop stepped directly, and not the single joints' radius."""
    M = np.array([[0.5, 0.35], [0.35, 0.3]])
    kp, kd = scale * np.array([2500.0, 2500.0]), scale * np.array([150.0, 100.0])
    radius = coupled_pd_radius(kp, kd, M, 1e-3, 1)
    assert _simulated_growth(kp, kd, M, 1e-3, 1) == pytest.approx(radius, abs=3e-3)
    singles = max(delayed_pd_radius(kp[j], kd[j], M[j, j], 1e-3, 1) for j in (0, 1))
    assert abs(radius - singles) > 1e-3


@pytest.mark.parametrize("delay", [1, 5])
def test_the_swing_gains_keep_each_leg_stable_with_its_joints_together(delay):
    """The biped's swing gains at 1 and 5 ms of delay: each leg's joints together, on the
    inertia they meet with every other dof free, are stable with the gains doubled and on
    the edge (unstable with them 2.2 times); the single-joint rule alone is not enough (its
    doubled gains make the coupled leg unstable somewhere along the postures)."""
    model = biped_model().model
    dt, n_root = 1e-3, 3
    legs = [np.array([0, 1, 2]), np.array([3, 4, 5])]
    kp = np.array([1750.0, 1750.0, 1050.0] * 2)  # the biped's stance gains
    kd = np.array([100.0, 100.0, 10.0] * 2)
    rng = np.random.default_rng(3)
    q0 = pin.neutral(model)
    postures = np.array([q0 + np.r_[0, 0, 0, rng.uniform(-0.6, 0.6, 6)] for _ in range(12)])
    scale = swing_stable_scale(kp, kd, model, postures, legs, n_root, dt, delay)
    single = delay_stable_scale(
        kp, kd, least_inertia(model, postures, np.arange(n_root, model.nv)), dt, delay
    )
    assert np.all(scale <= single + 1e-12)
    for leg in legs:
        idx = n_root + leg
        blocks = []
        for q in postures:
            Minv = pin.computeMinverse(model, model.createData(), q)  # ABA's, not CRBA's
            blocks.append(np.linalg.inv(Minv[np.ix_(idx, idx)]))

        def worst(p, d, blocks=blocks):
            return max(coupled_pd_radius(p, d, M, dt, delay) for M in blocks)

        p, d = (kp * scale)[leg], (kd * scale)[leg]
        assert worst(GAIN_MARGIN * p, GAIN_MARGIN * d) < 1
        assert worst(2.2 * p, 2.2 * d) > 1
        p1, d1 = (kp * single)[leg], (kd * single)[leg]
        assert worst(GAIN_MARGIN * p1, GAIN_MARGIN * d1) > 1


@pytest.fixture(scope="module")
def standing(tmp_path_factory):
    return _run(
        tmp_path_factory.mktemp("realistic"),
        "stand",
        _biped(8.0, '[initial]\nmotion = "stand"\n[[segment]]\nstart = 0.0\nmotion = "stand"'),
    )


def test_the_plant_is_heavier_than_the_model_and_the_walker_measures_by_how_much(standing):
    """All masses x1.2 in MuJoCo only: the controller's estimated weight converges to 1.2 of
    its model's (0.5 % ), and the robot stands with 2 ms of delay."""
    base = prepare(standing)[1].settings
    settings = dataclasses.replace(base, mass_scale=1.2, delay=0.002)
    module, setup = prepare(standing, settings=settings)
    total = setup.plant.model.body_mass.sum()
    assert total == pytest.approx(1.2 * biped_model().mass, rel=1e-9)
    res = closed_loop(standing, prepared=(module, setup))
    assert res.holds
    assert setup.controller.weight_ratio == pytest.approx(1.2, rel=5e-3)


def test_the_walker_tells_a_heavier_torso_from_heavier_legs(walk_run):  # noqa: F811
    """The body's and the limbs' mass scales estimated from the feet's measured forces:
    on the model (1, 1) to 1e-3; with the torso x1.15 in MuJoCo only, (1.15, 1) to 1 %,
    and with the legs x0.85, (1, 0.85), where one weight ratio could not tell which part
    is off. The two parts' inverse dynamics add up to the model's."""
    import pinocchio as pin

    from cpgtool.walking.control.walker_control import body_and_limbs

    base = prepare(walk_run)[1].settings
    model = biped_model().model
    q, v, a = (np.random.default_rng(3).standard_normal(model.nv) for _ in range(3))
    parts = [pin.rnea(m, m.createData(), q, v, a) for m in body_and_limbs(model, "root_pitch")]
    np.testing.assert_allclose(sum(parts), pin.rnea(model, model.createData(), q, v, a), atol=1e-9)
    legs = tuple((n, 0.85) for n in ("thigh1", "shank1", "foot1", "thigh2", "shank2", "foot2"))
    for changes, expected, tol in (
        ({}, (1.0, 1.0), 1e-3),
        ({"link_mass_scale": (("torso", 1.15),)}, (1.15, 1.0), 0.01),
        ({"link_mass_scale": legs}, (1.0, 0.85), 0.01),
    ):
        module, setup = prepare(walk_run, settings=dataclasses.replace(base, **changes))
        res = closed_loop(walk_run, prepared=(module, setup))
        assert res.holds, (changes, res.verdict)
        np.testing.assert_allclose(setup.controller.mass_scale, expected, rtol=tol)


def test_a_forward_push_moves_the_standing_robot_forward_and_it_stands(standing):
    base = prepare(standing)[1].settings
    pushed = dataclasses.replace(base, push=(Push(2.0, 15.0, 0.1),))
    res = closed_loop(standing, prepared=prepare(standing, settings=pushed))
    x = res.table["base_x_m"].to_numpy() - res.table["ref_base_x_m"].to_numpy()
    t = res.table["t"].to_numpy() if "t" in res.table else res.rollout.t
    assert res.holds and x[(t > 2.0) & (t < 2.5)].max() > 1e-3  # forward
    assert abs(x[-1]) < 0.01  # it stays where the push left it, within a centimetre


def test_an_unknown_link_in_mass_scale_is_refused_with_its_field(standing):
    base = prepare(standing)[1].settings
    bad = dataclasses.replace(base, link_mass_scale=(("tail", 1.1),))
    with pytest.raises(CpgtoolError) as err:
        prepare(standing, settings=bad)
    assert err.value.field == "plant.mass_scale.tail"


@pytest.mark.slow
def test_robustness_runs_every_case_once_and_resumes(standing, tmp_path, monkeypatch):
    cases, pushes = rb.robustness(standing, tmp_path, ladder=False, workers=2)
    names = list(cases["case"])
    assert pushes is None and names[0] == "nominal"
    assert {"delay 2 ms", "masses x1.1", "torso mass x0.9", "legs mass x1.1"} <= set(names)
    assert cases.set_index("case").loc["nominal", "holds"]
    assert cases.set_index("case").loc["masses x1.1", "holds"]

    def never(*_):
        raise AssertionError("a finished case ran again")

    monkeypatch.setattr(rb, "run_case", never)
    again, _ = rb.robustness(standing, tmp_path, ladder=False, workers=1)
    assert list(again["case"]) == names and list(again["holds"]) == list(cases["holds"])
    assert np.array_equal(again["cop_inside_fraction"], cases["cop_inside_fraction"])


@pytest.fixture(scope="module")
def arm_circle(tmp_path_factory):
    from schedules import schedule_text
    from test_closed_loop import LIBS

    return _run(
        tmp_path_factory.mktemp("arm_load"),
        "arm",
        schedule_text(
            LIBS / "iiwa.h5", 12.0, "vertical_circle_center", [(0.0, "horizontal_circle", 10.0)]
        ),
    )


def test_the_arm_estimates_the_payload_it_carries_and_tracks_with_it(arm_circle):
    """A 2 kg payload at the iiwa's flange that the controller's model does not have, one
    sample of delay: the load estimate converges to 2 kg (3 %) and the flange stays within
    1 mm of the reference; without the estimate it is tens of millimetres off."""
    base = prepare(arm_circle)[1].settings
    loaded = dataclasses.replace(base, payload=2.0)
    module, setup = prepare(arm_circle, settings=loaded)
    assert any("2 kg payload" in n for n in setup.plant.notes)
    res = closed_loop(arm_circle, prepared=(module, setup))
    assert res.holds, res.verdict
    assert setup.controller.load[0] == pytest.approx(2.0, rel=0.03)
    assert abs(setup.controller.load[1]) < 0.02  # no inertia scale where there is none
    blind = dataclasses.replace(loaded, load_estimation=False)
    res = closed_loop(arm_circle, prepared=prepare(arm_circle, settings=blind))
    assert res.headline["max_flange_error_mm"] > 10.0


def test_the_payload_sits_at_the_tool_frame_and_the_gains_follow_its_inertia(arm_circle):
    """The plant's unmodelled payload is where the settings say: the welded link's mass and
    centre of mass in MuJoCo are pinocchio's link plus 2 kg at the flange (to 1e-9 m). And
    the controller's gain factor at the estimated load is each joint's diagonal inertia
    with the payload over without it, from pinocchio's mass matrix of the model with the
    2 kg added to the flange's body (an independent computation)."""
    import mujoco
    import pinocchio as pin

    base = prepare(arm_circle)[1].settings
    _, setup = prepare(arm_circle, settings=dataclasses.replace(base, payload=2.0))
    model, frame_id = setup.model, setup.model.getFrameId(setup.frame)
    frame = model.frames[frame_id]
    q = setup.controller.reference.q[3000]
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    link = data.oMi[frame.parentJoint]
    own = model.inertias[frame.parentJoint]
    flange = data.oMf[frame_id].translation
    expected = (own.mass * link.act(own.lever) + 2.0 * flange) / (own.mass + 2.0)
    plant = setup.plant
    qpos, qvel = plant.full_state(q, np.zeros_like(q))
    md = mujoco.MjData(plant.model)
    md.qpos[:] = qpos
    mujoco.mj_forward(plant.model, md)
    body = plant.push_body  # the tool's link, the payload welded (fused) to it
    assert plant.model.body_mass[body] == pytest.approx(own.mass + 2.0, abs=1e-12)
    np.testing.assert_allclose(md.xipos[body], expected, atol=1e-9)

    loaded = pin.Model(model)
    point = pin.Inertia(2.0, frame.placement.translation, np.zeros((3, 3)))
    loaded.appendBodyToJoint(frame.parentJoint, point, pin.SE3.Identity())
    ctrl = setup.controller
    ctrl.load[:] = (2.0, 0.0)
    M = pin.crba(model, model.createData(), q)
    M_loaded = pin.crba(loaded, loaded.createData(), q)
    np.testing.assert_allclose(ctrl.gain_factor(3000), np.diag(M_loaded) / np.diag(M), rtol=1e-9)


def test_robustness_of_a_folder_that_is_not_a_run_writes_nothing(tmp_path):
    from cli_runner import invoke

    folder = tmp_path / "not_a_run"
    folder.mkdir()
    result = invoke("robustness", folder)
    assert result.exit_code == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert list(folder.iterdir()) == []


def test_the_compiled_mass_estimate_step_is_pinocchio_s_least_squares():
    """The walker's mass estimate as one generated call per tick against the same least
    squares written with pinocchio (RNEA of the body and limb parts, the foot frames'
    Jacobians and placements) at random states and foot forces, one foot unloaded (its
    centre of pressure NaN): the information, the vector and the estimate agree to 1e-9
    (relative), so the fast loop is the loop it replaced."""
    from cpgtool.plant.measurement import Measured
    from cpgtool.walking.control import walker_control as wc
    from cpgtool.walking.model import biped_model

    model = biped_model().model
    parts = wc.body_and_limbs(model, "root_pitch")
    feet, n_root, dt = ("foot1", "foot2"), 3, 1e-3
    est = wc.MassEstimate(parts, feet, n_root, dt)
    weights = np.array([1.0, 1.0, 1.0 / wc.MOMENT_ARM])
    forget = 1.0 - dt / wc.MASS_MEMORY
    info, vector = est._prior.copy(), est._prior @ np.ones(2)
    data = model.createData()
    rng = np.random.default_rng(5)
    q0, v0 = None, None
    for k in range(40):
        q = rng.uniform(-0.5, 0.5, model.nq)
        v = rng.normal(size=model.nv)
        forces = np.array(
            [
                [rng.normal(50), rng.uniform(100, 400), rng.uniform(-0.1, 0.2)],
                [0.0, 0.0, np.nan]
                if k % 3 == 0
                else [rng.normal(30), rng.uniform(50, 300), rng.uniform(0.2, 0.6)],
            ]
        )
        est.update(Measured(qpos=q, qvel=v, feet=forces))
        if q0 is not None:
            a = (v - v0) / dt
            X = np.stack([pin.rnea(m, m.createData(), q0, v0, a)[:n_root] for m in parts], -1)
            pin.computeJointJacobians(model, data, q0)
            pin.updateFramePlacements(model, data)
            y = np.zeros(n_root)
            for i, f in enumerate(feet):
                fx, fz, x = forces[i]
                if not (fz > 1e-9 and np.isfinite(x)):
                    continue
                fid = model.getFrameId(f)
                J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
                ox, oz = data.oMf[fid].translation[[0, 2]]
                y += (J[0, :n_root] - oz * J[4, :n_root]) * fx
                y += (J[2, :n_root] - (x - ox) * J[4, :n_root]) * fz
            X, y = X * weights[:, None], y * weights
            info = forget * info + X.T @ X + (1 - forget) * est._prior
            vector = forget * vector + X.T @ y + (1 - forget) * est._prior @ np.ones(2)
            estimate = np.linalg.solve(info, vector)
            np.testing.assert_allclose(
                est._step.outputs[0].reshape(2, 2, order="F"), info, rtol=1e-9
            )
            np.testing.assert_allclose(est._step.outputs[1], vector, rtol=1e-9)
            np.testing.assert_allclose(est._step.outputs[2], estimate, rtol=1e-9)
            lo, hi = wc.MASS_SCALE_RANGE
            np.testing.assert_allclose(est.scale, np.clip(estimate, lo, hi), rtol=1e-9)
        q0, v0 = q, v


def test_the_compiled_arm_load_step_is_pinocchio_s_least_squares():
    """The arm's load estimate as one generated call against the same recursive least
    squares with pinocchio (RNEA, the URDF's losses, the tool frame's Jacobian and classical
    acceleration) at random states of the iiwa: 1e-9 (relative)."""
    from cpgtool.plant import arm_control as ac
    from cpgtool.robots.shipped import load_model

    model = load_model("iiwa14")
    data = model.createData()
    dt, tool = 1e-3, "flange"
    from cpgtool.engine.compiled import compiled_callables

    (step,) = compiled_callables("arm_load_estimate", [ac._load_step_function(model, tool, dt)])
    fid = model.getFrameId(tool)
    rng = np.random.default_rng(11)
    for _ in range(20):
        q0, qd0, qd = rng.uniform(-2, 2, 7), rng.normal(size=7), rng.normal(size=7)
        applied, load = rng.normal(scale=20, size=7), np.array([rng.uniform(0, 3), 0.1])
        info = np.array([[50.0, 3.0], [3.0, 80.0]])
        qdd = (qd - qd0) / dt
        model_tau = pin.rnea(model, data, q0, qd0, qdd) + ac.joint_loss_torques(model, qd0)
        pin.forwardKinematics(model, data, q0, qd0, qdd)
        pin.computeJointJacobians(model, data, q0)
        pin.updateFramePlacements(model, data)
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        J = pin.getFrameJacobian(model, data, fid, frame)[:3]
        a = pin.getFrameClassicalAcceleration(model, data, fid, frame).linear
        X = np.stack([J.T @ (a - model.gravity.linear), model_tau], axis=-1)
        R = (1.0 - dt / ac.LOAD_MEMORY) * info + X.T @ X
        expected = load + np.linalg.solve(R, X.T @ (applied - model_tau - X @ load))
        for i, value in enumerate((q0, qd0, qd, applied, info.ravel(order="F"), load)):
            step.inputs[i][:] = value
        step()
        np.testing.assert_allclose(step.outputs[0].reshape(2, 2, order="F"), R, rtol=1e-9)
        np.testing.assert_allclose(step.outputs[1], expected, rtol=1e-9)
