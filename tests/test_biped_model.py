"""The biped model against the spec's formulas and independent computations."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from biped_spec import spec_other_foot_motion, spec_zmp
from biped_spec import spec_points as _spec_points

from cpgtool.walking.model import GEOMETRY, GRAVITY, biped_model, points

STAND = np.radians([90, 160, 180, 200, 90, 90])


def spec_points(q, stance, x0):
    """scenarios.md section B, written out with numpy only (one posture; the frames the URDF
    names)."""
    return {k: v for k, v in _spec_points(np.asarray(q), stance, x0).items() if k != "head"}


def test_total_mass_is_72_kg():
    bm = biped_model()
    assert bm.mass == pytest.approx(72.00, abs=1e-12)
    assert GEOMETRY.total_mass == pytest.approx(72.00, abs=1e-12)


@pytest.mark.parametrize("stance", [1, 2])
def test_pinocchio_frames_match_the_spec_formulas(stance):
    bm = biped_model()
    rng = np.random.default_rng(stance)
    data = bm.model.createData()
    for _ in range(30):
        q = STAND + rng.normal(size=6) * 0.3
        x0 = rng.uniform(-1, 1)
        expected = spec_points(q, stance, x0)
        qp, _, _ = bm.pinocchio_state(q, np.zeros(6), np.zeros(6), stance, x0)
        pin.framesForwardKinematics(bm.model, bm.data, qp)
        pin.framesForwardKinematics(bm.model, data, qp)
        for name, p in expected.items():
            got = data.oMf[bm.model.getFrameId(name)].translation[[0, 2]]
            np.testing.assert_allclose(got, p, atol=1e-12, err_msg=name)
        sym = points(q, stance, x0)
        np.testing.assert_allclose(np.asarray(sym["hip"]).ravel(), expected["hip1"], atol=1e-12)
        # the stance foot is flat on the ground at x0
        foot = f"{stance}"
        np.testing.assert_allclose(expected[f"heel{foot}"], [x0 - GEOMETRY.heel, 0], atol=1e-12)
        np.testing.assert_allclose(expected[f"toe{foot}"], [x0 + GEOMETRY.toe, 0], atol=1e-12)


def eq21_numpy(q_of_t, t, stance, h=1e-4):
    """eq. (21) from the spec's formulas, link centres at mid-length, finite differences."""
    g = GEOMETRY

    def centres(q):
        p = spec_points(q, stance, 0.0)
        head = p["hip1"] + g.torso_com * np.array([np.cos(q[5]), np.sin(q[5])])
        return [
            (g.m_shank, (p["ankle1"] + p["knee1"]) / 2),
            (g.m_thigh, (p["knee1"] + p["hip1"]) / 2),
            (g.m_torso, head),
            (g.m_thigh, (p["hip1"] + p["knee2"]) / 2),
            (g.m_shank, (p["knee2"] + p["ankle2"]) / 2),
            (g.m_foot, (p["heel1"] + p["toe1"]) / 2),
            (g.m_foot, (p["heel2"] + p["toe2"]) / 2),
        ]

    c0, cp, cm = centres(q_of_t(t)), centres(q_of_t(t + h)), centres(q_of_t(t - h))
    num = den = 0.0
    for (m, x), (_, xp), (_, xm) in zip(c0, cp, cm, strict=True):
        acc = (xp - 2 * x + xm) / h**2
        num += m * ((acc[1] + GRAVITY) * x[0] - acc[0] * x[1])
        den += m * (acc[1] + GRAVITY)
    return num / den


@pytest.mark.parametrize("stance", [1, 2])
def test_zmp_eq21_matches_an_independent_finite_difference_computation(stance):
    bm = biped_model()
    rng = np.random.default_rng(10 + stance)
    A, w, ph = rng.normal(size=6) * 0.2, rng.uniform(1, 4, 6), rng.uniform(0, 6, 6)

    def q_of_t(t):
        return STAND + A * np.sin(w * t + ph)

    t = np.linspace(0, 2, 7)
    q = np.array([q_of_t(s) for s in t])
    qd = A * w * np.cos(w * t[:, None] + ph)
    qdd = -A * w**2 * np.sin(w * t[:, None] + ph)
    zmp = bm.zmp_point_mass(q, qd, qdd, stance)
    expected = [eq21_numpy(q_of_t, s, stance) for s in t]
    np.testing.assert_allclose(zmp, expected, atol=2e-6)


def test_static_zmp_both_ways_is_the_centre_of_mass_and_torques_balance_gravity():
    bm = biped_model()
    rng = np.random.default_rng(4)
    zero = np.zeros((1, 6))
    for _ in range(10):
        q = (STAND + rng.normal(size=6) * 0.2)[None, :]
        qp, _, _ = bm.pinocchio_state(q[0], zero[0], zero[0], 1)
        com = pin.centerOfMass(bm.model, bm.data, qp)
        assert bm.zmp_point_mass(q, zero, zero, 1)[0] == pytest.approx(com[0], abs=1e-12)
        assert bm.zmp_centroidal(q, zero, zero, 1)[0] == pytest.approx(com[0], abs=1e-12)
        tau = bm.joint_torques(q, zero, zero, 1)[0]
        # the stance ankle (at x = 0) carries the moment of everything above it: all the
        # weight but the stance foot's own, whose centre is (b2 - b1)/2 ahead of the ankle
        foot = GEOMETRY.m_foot * (GEOMETRY.toe - GEOMETRY.heel) / 2
        assert abs(tau[2]) == pytest.approx(GRAVITY * abs(bm.mass * com[0] - foot), rel=1e-9)


def test_centroidal_and_point_mass_zmp_differ_only_by_rotational_inertia():
    """With the link inertias removed, pinocchio's centroidal ZMP equals eq. (21)."""
    bm = biped_model()
    model = bm.model.copy()
    for i in range(1, model.njoints):
        I = model.inertias[i]
        model.inertias[i] = pin.Inertia(I.mass, I.lever, np.zeros((3, 3)))
    data = model.createData()
    rng = np.random.default_rng(5)
    for _ in range(5):
        q, qd, qdd = STAND + rng.normal(size=6) * 0.2, rng.normal(size=6), rng.normal(size=6)
        qp, vp, ap = bm.pinocchio_state(q, qd, qdd, 1)
        pin.computeCentroidalMomentumTimeVariation(model, data, qp, vp, ap)
        pin.centerOfMass(model, data, qp, vp, ap)
        c, M = data.com[0], bm.mass
        F = M * data.acom[0] + M * np.array([0, 0, GRAVITY])
        zmp = c[0] - (data.dhg.angular[1] + c[2] * F[0]) / F[2]
        ref = bm.zmp_point_mass(q[None], qd[None], qdd[None], 1)[0]
        assert zmp == pytest.approx(ref, abs=1e-10)


def _sinusoid(stance_seed):
    rng = np.random.default_rng(stance_seed)
    A, w, ph = rng.normal(size=6) * 0.2, rng.uniform(1, 4, 6), rng.uniform(0, 6, 6)

    def q_of_t(t):
        t = np.asarray(t, dtype=float)[..., None]
        return STAND + A * np.sin(w * t + ph)

    def rates(t):
        t = np.asarray(t, dtype=float)[..., None]
        return A * w * np.cos(w * t + ph), -A * w**2 * np.sin(w * t + ph)

    return q_of_t, rates


@pytest.mark.parametrize("stance", [1, 2])
def test_full_inertia_zmp_matches_pinocchio_and_the_spec_rods(stance):
    """The CasADi zero moment point with rotational inertia (AD of R I R^T omega) against
    pinocchio's centroidal momentum rate (to 1e-9 m) and against the spec's kinematics with
    rod inertias m l^2 / 12 and finite differences (to 1e-6 m)."""
    bm = biped_model()
    q_of_t, rates = _sinusoid(20 + stance)
    t = np.linspace(0, 2, 9)
    q = q_of_t(t)
    qd, qdd = rates(t)
    x0 = 0.3
    full = bm.zmp_full(q, qd, qdd, stance, x0)
    np.testing.assert_allclose(full, bm.zmp_centroidal(q, qd, qdd, stance, x0), atol=1e-9)
    point_mass, rods = spec_zmp(q_of_t, t, stance, x0)
    np.testing.assert_allclose(full, rods, atol=1e-6)
    np.testing.assert_allclose(bm.zmp_point_mass(q, qd, qdd, stance, x0), point_mass, atol=1e-6)
    assert np.abs(full - point_mass).max() > 1e-3  # the rotational terms matter here
    terms = np.asarray(bm._zmp_terms[stance](q.T, qd.T, qdd.T, x0))
    np.testing.assert_allclose((terms[0] - terms[1]) / terms[2], full, atol=1e-12)


@pytest.mark.parametrize("stance", [1, 2])
def test_other_foot_motion_matches_the_spec_by_finite_differences(stance):
    bm = biped_model()
    q_of_t, rates = _sinusoid(30 + stance)
    t = np.linspace(0, 2, 9)
    q = q_of_t(t)
    qd, qdd = rates(t)
    got = bm.foot_motion(q, qd, qdd, stance, 0.0)  # (N, 3 quantities, 3 orders)
    for order, expected in enumerate(spec_other_foot_motion(q_of_t, t, stance)):
        np.testing.assert_allclose(got[:, :, order], expected, atol=2e-6, err_msg=str(order))
