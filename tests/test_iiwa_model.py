"""The iiwa URDF against the spec's table, and CasADi kinematics against pinocchio."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.linalg import expm

from cpgtool.robots.kinematics import CasadiKinematics
from cpgtool.robots.shipped import load_model

# shared/spec/scenarios.md, section A
AXIS_POINTS = np.array(
    [
        [0, 0, 0.1525],
        [0, -0.0130, 0.3600],
        [0, 0, 0.5925],
        [0, 0.0110, 0.7800],
        [0, 0, 0.9925],
        [0, -0.0620, 1.1800],
        [0, 0, 1.2596],
    ]
)
AXES = np.array(
    [[0, 0, 1], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, 1], [0, 1, 0], [0, 0, 1]], dtype=float
)
FLANGE = np.array([0, 0, 1.306])
MASSES = [6.404, 7.89, 2.54, 4.82, 1.76, 2.5, 0.42]
COMS = np.array(
    [
        [0, -0.014, 0.2545],
        [0, 0.003, 0.424],
        [0, 0.019, 0.6905],
        [0, -0.009, 0.866],
        [0, -0.013, 1.0585],
        [0, -0.002, 1.196],
        [0, 0, 1.2706],
    ]
)
LIMITS_DEG = [170, 120, 170, 120, 170, 120, 170]


@pytest.fixture(scope="module")
def model():
    return load_model("iiwa14")


def test_zero_configuration_matches_the_spec(model):
    data = model.createData()
    pin.computeJointJacobians(model, data, np.zeros(7))
    pin.updateFramePlacements(model, data)
    np.testing.assert_allclose(data.oMf[model.getFrameId("flange")].translation, FLANGE, atol=1e-12)
    for i in range(7):
        M = data.oMi[i + 1]
        np.testing.assert_allclose(M.rotation, np.eye(3), atol=1e-12)
        axis_world = np.array(pin.getJointJacobian(model, data, i + 1, pin.WORLD))[3:, i]
        np.testing.assert_allclose(axis_world, AXES[i], atol=1e-12)
        # the spec's point lies on the joint axis through the joint origin
        d = AXIS_POINTS[i] - M.translation
        assert np.linalg.norm(np.cross(d, AXES[i])) < 1e-12
    np.testing.assert_allclose([model.inertias[i + 1].mass for i in range(7)], MASSES)
    for i in range(7):
        com = data.oMi[i + 1].act(model.inertias[i + 1].lever)
        np.testing.assert_allclose(com, COMS[i], atol=1e-12)
    np.testing.assert_allclose(model.upperPositionLimit, np.radians(LIMITS_DEG))
    np.testing.assert_allclose(model.lowerPositionLimit, -np.radians(LIMITS_DEG))


def _twist(axis, point):
    w = axis
    v = -np.cross(w, point)
    X = np.zeros((4, 4))
    X[:3, :3] = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    X[:3, 3] = v
    return X


def test_forward_kinematics_matches_product_of_exponentials(model):
    """T(q) = exp(xi_1 q_1) ... exp(xi_7 q_7) M, from the spec's table alone."""
    rng = np.random.default_rng(7)
    data = model.createData()
    fid = model.getFrameId("flange")
    M0 = np.eye(4)
    M0[:3, 3] = FLANGE
    for _ in range(50):
        q = rng.uniform(-np.radians(LIMITS_DEG), np.radians(LIMITS_DEG))
        T = np.eye(4)
        for i in range(7):
            T = T @ expm(_twist(AXES[i], AXIS_POINTS[i]) * q[i])
        T = T @ M0
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(data.oMf[fid].homogeneous, T, atol=1e-12)


def test_casadi_kinematics_agree_with_pinocchio(model):
    kin = CasadiKinematics(model)
    data = model.createData()
    rng = np.random.default_rng(3)
    for frame in ("flange", "iiwa_link_4"):
        fk, jac = kin.functions(frame)
        fid = model.getFrameId(frame)
        for _ in range(50):
            q = rng.uniform(-np.pi, np.pi, 7)
            p, R = (np.asarray(v) for v in fk(q))
            J = np.asarray(jac(q))
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            np.testing.assert_allclose(p.ravel(), data.oMf[fid].translation, atol=1e-9)
            np.testing.assert_allclose(R, data.oMf[fid].rotation, atol=1e-9)
            Jp = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(J, Jp, atol=1e-9)


def random_chain(seed: int) -> pin.Model:
    """A tree of revolute (aligned and unaligned) and prismatic joints with random placements."""
    rng = np.random.default_rng(seed)
    model = pin.Model()
    parent = 0
    for i in range(6):
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.3)
        kind = i % 3
        if kind == 0:
            joint = pin.JointModelRevoluteUnaligned(*(rng.normal(size=3)))
        elif kind == 1:
            joint = pin.JointModelRY()
        else:
            joint = pin.JointModelPrismaticUnaligned(*(rng.normal(size=3)))
        jid = model.addJoint(parent if i != 4 else 2, joint, placement, f"j{i}")
        model.appendBodyToJoint(jid, pin.Inertia.Random(), pin.SE3.Identity())
        model.addFrame(
            pin.Frame(
                f"tip{i}",
                jid,
                pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3)),
                pin.FrameType.OP_FRAME,
            )
        )
        parent = jid
    return model


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_casadi_kinematics_agree_with_pinocchio_on_random_trees(seed):
    model = random_chain(seed)
    kin = CasadiKinematics(model)
    data = model.createData()
    rng = np.random.default_rng(seed + 10)
    for frame in ("tip5", "tip3"):
        fk, jac = kin.functions(frame)
        fid = model.getFrameId(frame)
        for _ in range(20):
            q = rng.uniform(-np.pi, np.pi, model.nq)
            p, R = (np.asarray(v) for v in fk(q))
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            np.testing.assert_allclose(p.ravel(), data.oMf[fid].translation, atol=1e-9)
            np.testing.assert_allclose(R, data.oMf[fid].rotation, atol=1e-9)
            np.testing.assert_allclose(
                np.asarray(jac(q)),
                pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED),
                atol=1e-9,
            )


def _models_for_dynamics():
    from cpgtool.walking.control.walker_control import body_and_limbs
    from cpgtool.walking.model import biped_model

    biped = biped_model().model
    yield "iiwa14", load_model("iiwa14")
    yield "biped7", biped
    for name, part in zip(("body", "limbs"), body_and_limbs(biped, "root_pitch"), strict=True):
        yield f"biped7 {name}", part
    for seed in (0, 1, 2):
        yield f"random tree {seed}", random_chain(seed)


@pytest.mark.parametrize("name", [n for n, _ in _models_for_dynamics()])
def test_casadi_inverse_dynamics_and_centre_of_mass_agree_with_pinocchio(name):
    """The generated controller code's dynamics (cpgtool.robots.dynamics: Newton-Euler of each
    body projected by its Jacobians, accelerations by automatic differentiation) against
    pinocchio's RNEA and centre of mass, an independent recursion, at random states: 1e-9."""
    import casadi as ca

    from cpgtool.robots.dynamics import CasadiDynamics

    model = dict(_models_for_dynamics())[name]
    dyn = CasadiDynamics(model)
    q, v, a = (ca.SX.sym(s, n) for s, n in (("q", model.nq), ("v", model.nv), ("a", model.nv)))
    f = ca.Function("f", [q, v, a], [dyn.inverse_dynamics(q, v, a), dyn.center_of_mass(q)])
    data = model.createData()
    rng = np.random.default_rng(7)
    for _ in range(30):
        qs, vs, as_ = (
            rng.uniform(-2, 2, model.nq),
            rng.normal(size=model.nv),
            rng.normal(size=model.nv),
        )
        tau, com = (np.asarray(x).ravel() for x in f(qs, vs, as_))
        np.testing.assert_allclose(tau, pin.rnea(model, data, qs, vs, as_), atol=1e-9, rtol=0)
        np.testing.assert_allclose(com, pin.centerOfMass(model, data, qs), atol=1e-9, rtol=0)
