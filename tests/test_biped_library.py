"""The committed biped library: every gait's acceptance on a dense grid, with pinocchio."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from biped_spec import spec_other_foot_motion, spec_points, spec_zmp

from cpgtool import check_motion
from cpgtool.library.build import build_library_file
from cpgtool.library.store import MotionLibrary
from cpgtool.walking.gaits import GaitDesign, support_polygon
from cpgtool.walking.model import GEOMETRY, GRAVITY, biped_limits, biped_model

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "libraries" / "biped.h5"
RECIPE = ROOT / "libraries" / "biped.toml"
TABLE_IV = {
    "walk_L50_T2": (0.50, 2.0),
    "walk_L50_T1": (0.50, 1.0),
    "walk_L80_T1.7": (0.80, 1.7),
    "walk_L20_T4": (0.20, 4.0),
    "walk_L10_T4": (0.10, 4.0),
}
SAMPLES = 2000


@pytest.fixture(scope="module")
def lib():
    return MotionLibrary.load(LIBRARY)


def pinocchio_view(q, qd, qdd, stance, x0):
    """Frames (x, z) and eq. (21) zmp_x, by pinocchio alone (classical accelerations of the
    link centres), for one sample."""
    bm = biped_model()
    model = bm.model
    data = model.createData()
    qp, vp, ap = bm.pinocchio_state(q, qd, qdd, stance, x0)
    pin.forwardKinematics(model, data, qp, vp, ap)
    pin.updateFramePlacements(model, data)
    frames = {
        n: data.oMf[model.getFrameId(n)].translation[[0, 2]].copy()
        for n in ("heel1", "toe1", "heel2", "toe2")
    }
    num = den = 0.0
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        if inertia.mass == 0:
            continue
        M = data.oMi[i]
        r = M.rotation @ inertia.lever
        c = M.translation + r
        v = pin.getVelocity(model, data, i, pin.LOCAL_WORLD_ALIGNED)
        a = pin.getClassicalAcceleration(model, data, i, pin.LOCAL_WORLD_ALIGNED)
        w, alpha = v.angular, a.angular - np.cross(v.angular, np.zeros(3))
        acc = a.linear + np.cross(alpha, r) + np.cross(w, np.cross(w, r))
        num += inertia.mass * ((acc[2] + GRAVITY) * c[0] - acc[0] * c[2])
        den += inertia.mass * (acc[2] + GRAVITY)
    return frames, num / den


def test_library_holds_table_iv_and_the_paper_bounds(lib):
    order = ["walk_L50_T2", "walk_L50_T1", "walk_L80_T1.7", "walk_L50_T2", "walk_L20_T4"]
    changes = zip(order, [*order[1:], "walk_L10_T4"], strict=True)  # Table IV's changes
    transitions = [f"{a}_to_{b}{copy}" for a, b in changes for copy in ("", "_mirrored")]
    assert lib.names == [*TABLE_IV, "stand", *transitions]
    lim = biped_limits()
    np.testing.assert_allclose(lib.lower, lim.lower)
    np.testing.assert_allclose(lib.upper, lim.upper)
    np.testing.assert_allclose(lib.velocity_limit, np.radians(180))
    assert lib.joint_names == ["theta1", "theta2", "theta3", "theta4", "theta5", "theta0"]
    for name, (_, T) in TABLE_IV.items():
        assert lib[name].nominal_period == pytest.approx(2 * T)


@pytest.mark.parametrize("name", list(TABLE_IV))
def test_gait_acceptance_on_a_dense_grid(lib, name):
    L, T = TABLE_IV[name]
    motion = lib[name]
    d = motion.metadata["design"]["double_support"]
    design = GaitDesign(name, L, T, double_support=d)
    g = GEOMETRY
    t = np.arange(SAMPLES) * 2 * T / SAMPLES
    q, qd, qdd = motion.evaluate(t)
    rear, front = support_polygon(t, design)
    zmp_margin, clear_mid, lowest = np.inf, np.inf, np.inf
    for k in range(SAMPLES):
        second = t[k] >= T
        local = t[k] - T * second
        stance, x0 = (2, L) if second else (1, 0.0)
        frames, zmp = pinocchio_view(q[k], qd[k], qdd[k], stance, x0)
        zmp_margin = min(zmp_margin, zmp - rear[k], front[k] - zmp)
        other = 1 if second else 2
        heel, toe = frames[f"heel{other}"], frames[f"toe{other}"]
        if local <= d * T:
            # double support: the other foot flat and still where it belongs (1 mm, 0.5 deg)
            ankle_x = 0.0 if second else -L
            assert np.allclose(heel, [ankle_x - g.heel, 0.0], atol=1e-3)
            assert abs(toe[1]) < 1e-3
            assert abs(np.degrees(np.arctan2(toe[1] - heel[1], toe[0] - heel[0]))) < 0.5
            if second:
                # and, seen from foot 1, foot 2 landed L ahead of it (+- 1 mm)
                seen, _ = pinocchio_view(q[k], qd[k], qdd[k], 1, 0.0)
                assert np.allclose(seen["heel2"], [L - g.heel, 0.0], atol=1e-3)
                assert abs(seen["toe2"][1]) < 1e-3
        else:
            low = min(heel[1], toe[1])
            assert low > 0.0  # strictly above the ground
            lowest = min(lowest, low)
            s = (local - d * T) / ((1 - d) * T)
            if abs(s - 0.5) < 0.01:
                clear_mid = min(clear_mid, low)
    assert zmp_margin >= 0.02
    assert clear_mid >= 0.04
    lim = biped_limits()
    assert np.all(q > lim.lower) and np.all(q < lim.upper)
    assert np.degrees(np.minimum(q - lim.lower, lim.upper - q).min()) > 2.0
    assert np.degrees(np.abs(qd).max()) < 180.0
    flex1, flex2 = np.degrees(np.pi - q[:, 1]), np.degrees(q[:, 3] - np.pi)
    assert min(flex1.min(), flex2.min()) >= 5.0 and max(flex1.max(), flex2.max()) <= 100.0
    report = check_motion(motion, lim)
    assert report.condition16
    assert motion.metadata["acceptance_failures"] == []


@pytest.mark.parametrize("name", list(TABLE_IV))
def test_walkable_criteria_from_the_spec_formulas_with_rod_inertias(lib, name):
    """Issue 14's criteria, recomputed from the spec's kinematics alone (numpy, rod inertias,
    finite differences; tests/biped_spec.py) on 2000 samples per stride: the zero moment point
    both ways in the stance rule's frame >= 2 cm inside the polygon, and >= 1.5 cm in the other
    foot's frame during double support; the rear foot still in the front foot's frame (pose,
    velocity, acceleration); mid-swing clearance >= 4 cm and heel and toe >= 1 cm over the
    middle 60 % of the swing. The stored ``achieved`` values agree with this computation."""
    L, T = TABLE_IV[name]
    motion = lib[name]
    d = motion.metadata["design"]["double_support"]
    design = GaitDesign(name, L, T, double_support=d)

    def q_of_t(s):
        return motion.evaluate(np.atleast_1d(s))[0]

    t = np.arange(SAMPLES) * 2 * T / SAMPLES
    step1 = t < T  # by the step symmetry step 2 is the mirror image
    t1 = t[step1]
    rear, front = support_polygon(t1, design)
    ds = t1 <= d * T
    pm, full = spec_zmp(q_of_t, t1, 1, 0.0)
    pm_other, full_other = spec_zmp(q_of_t, t1[ds], 2, -L)
    margins = {
        "point mass": np.minimum(pm - rear, front - pm),
        "full": np.minimum(full - rear, front - full),
    }
    assert min(m.min() for m in margins.values()) >= 0.02
    other = [np.minimum(z - rear[ds], front[ds] - z) for z in (pm_other, full_other)]
    assert min(m.min() for m in other) >= 0.015
    pose, vel, acc = spec_other_foot_motion(q_of_t, t1[ds], 1)
    assert np.abs(pose[:, :2] - [-L, 0.0]).max() <= 5e-4
    assert np.degrees(np.abs(pose[:, 2]).max()) <= 0.05
    assert np.abs(vel).max() <= 5e-3 and np.abs(acc).max() <= 0.05
    assert np.abs(full[ds] - full_other).max() <= 0.01
    p = spec_points(q_of_t(t1[~ds]), 1, 0.0)
    low = np.minimum(p["heel2"][:, 1], p["toe2"][:, 1])
    s = (t1[~ds] - d * T) / ((1 - d) * T)
    assert low.min() > 0.0
    assert low[np.abs(s - 0.5) < 0.02].min() >= 0.04
    assert low[(s >= 0.2) & (s <= 0.8)].min() >= 0.01
    achieved = motion.metadata["achieved"]
    assert achieved["zmp_full_min_margin_m"] == pytest.approx(margins["full"].min(), abs=2e-4)
    assert achieved["zmp_full_double_support_other_frame_min_margin_m"] == pytest.approx(
        other[1].min(), abs=2e-4
    )
    assert achieved["swing_foot_mid_swing_clearance_m"] == pytest.approx(
        low[np.abs(s - 0.5) < 0.02].min(), abs=1e-6
    )


def test_stand_is_feet_together_with_the_zmp_over_the_feet(lib):
    stand = lib["stand"]
    assert stand.is_constant
    q = stand.a0
    zero = np.zeros(6)
    frames, zmp = pinocchio_view(q, zero, zero, 1, 0.0)
    np.testing.assert_allclose(frames["heel2"], [-GEOMETRY.heel, 0], atol=1e-9)
    np.testing.assert_allclose(frames["toe2"], [GEOMETRY.toe, 0], atol=1e-9)
    assert -GEOMETRY.heel + 0.02 <= zmp <= GEOMETRY.toe - 0.02
    assert 5.0 <= np.degrees(np.pi - q[1]) <= 100.0


@pytest.mark.slow
def test_rebuild_reproduces_the_committed_library(tmp_path, lib):
    """The committed recipe rebuilt: every gait, the posture and (to keep CI short: the other
    four take 100 s more, and each is checked against the spec's formulas in
    test_gait_transitions) the last of its transitions, both copies, equal the committed
    library's to 1e-8."""
    text = RECIPE.read_text()
    head, transitions = text.split("\n[[transition]]", 1)
    recipe = tmp_path / "biped.toml"
    recipe.write_text(head + "\n[[transition]]" + transitions.split("\n[[transition]]")[-1])
    built = build_library_file(recipe, tmp_path / "biped.h5", progress=lambda m: None)
    last = "walk_L20_T4_to_walk_L10_T4"
    assert built.names == [*lib.names[:6], last, f"{last}_mirrored"]
    for m in built:
        # the gaits are pinned by their NLP to 1e-11 on any machine; a transition's window is
        # not periodic, and its NLP leaves coefficients flat to IPOPT's tolerance: rebuilt
        # on another CPU (other BLAS kernels) its coefficients moved by 3.2e-8 and q(t) by
        # 4.5e-8 rad, so it is held to 1e-6 (its constraints are checked on their own)
        tol = 1e-6 if "transition" in m.metadata else 1e-8
        for key in ("a0", "a", "b"):
            np.testing.assert_allclose(
                getattr(m, key), getattr(lib[m.name], key), rtol=0, atol=tol, err_msg=m.name
            )
