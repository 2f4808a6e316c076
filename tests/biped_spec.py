"""The seven-link biped from the spec's formulas alone (scenarios.md section B), with numpy:
joint points, link centres at mid-length, rod inertias m l^2 / 12 about the centres, and time
derivatives by central finite differences. An independent check of the pinocchio/CasADi model
and of the gaits built on it."""

from __future__ import annotations

import numpy as np

from cpgtool.walking.model import GEOMETRY, GRAVITY


def _u(a):
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def spec_angles(q, stance):
    """Absolute link directions (rad, counter-clockwise from +x), stance foot flat; q (..., 6)."""
    t1, t2, t3, t4, t5, t0 = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    if stance == 1:
        aF1 = np.zeros_like(t1)
        aS1 = t1 + aF1
        aT1 = np.pi - t2 + aS1
        aT2 = t3 + aT1
        aS2 = np.pi - t4 + aT2
        aF2 = aS2 + np.pi - t5
    else:
        aF2 = np.zeros_like(t1)
        aS2 = aF2 - np.pi + t5
        aT2 = aS2 - np.pi + t4
        aT1 = aT2 - t3
        aS1 = aT1 - np.pi + t2
        aF1 = aS1 - t1
    return {"F1": aF1, "S1": aS1, "T1": aT1, "T2": aT2, "S2": aS2, "F2": aF2, "torso": t0}


def spec_points(q, stance, x0):
    """Joint and foot points (..., 2) of the spec's formulas, stance ankle at (x0, 0)."""
    g = GEOMETRY
    a = spec_angles(q, stance)
    base = np.zeros(np.shape(a["S1"]) + (2,))
    base[..., 0] = x0
    if stance == 1:
        a1 = base
        k1 = a1 + g.shank * _u(a["S1"])
        hip = k1 + g.thigh * _u(a["T1"])
        k2 = hip + g.thigh * _u(a["T2"])
        a2 = k2 + g.shank * _u(a["S2"])
    else:
        a2 = base
        k2 = a2 - g.shank * _u(a["S2"])
        hip = k2 - g.thigh * _u(a["T2"])
        k1 = hip - g.thigh * _u(a["T1"])
        a1 = k1 - g.shank * _u(a["S1"])
    return {
        "ankle1": a1,
        "knee1": k1,
        "hip1": hip,
        "knee2": k2,
        "ankle2": a2,
        "heel1": a1 - g.heel * _u(a["F1"]),
        "toe1": a1 + g.toe * _u(a["F1"]),
        "heel2": a2 - g.heel * _u(a["F2"]),
        "toe2": a2 + g.toe * _u(a["F2"]),
        "head": hip + g.torso * _u(a["torso"]),
    }


def spec_bodies(q, stance, x0):
    """(mass, centre (..., 2), direction (...), rod inertia about the centre) of the links."""
    g = GEOMETRY
    p = spec_points(q, stance, x0)
    a = spec_angles(q, stance)
    foot = g.heel + g.toe

    def rod(m, length):
        return m * length**2 / 12

    return [
        (g.m_shank, (p["ankle1"] + p["knee1"]) / 2, a["S1"], rod(g.m_shank, g.shank)),
        (g.m_thigh, (p["knee1"] + p["hip1"]) / 2, a["T1"], rod(g.m_thigh, g.thigh)),
        (g.m_torso, p["hip1"] + g.torso_com * _u(a["torso"]), a["torso"], rod(g.m_torso, g.torso)),
        (g.m_thigh, (p["hip1"] + p["knee2"]) / 2, a["T2"], rod(g.m_thigh, g.thigh)),
        (g.m_shank, (p["knee2"] + p["ankle2"]) / 2, a["S2"], rod(g.m_shank, g.shank)),
        (g.m_foot, (p["heel1"] + p["toe1"]) / 2, a["F1"], rod(g.m_foot, foot)),
        (g.m_foot, (p["heel2"] + p["toe2"]) / 2, a["F2"], rod(g.m_foot, foot)),
    ]


def spec_zmp(q_of_t, t, stance, x0, h=1e-4):
    """zmp_x at times t both ways: eq. (21) (point masses) and with the rods' rotational
    inertia, x = [sum m (x (zdd + g) - z xdd) + sum I add] / sum m (zdd + g) (a the link's
    direction: its angular velocity about +y is -adot), by central differences of the spec's
    kinematics along q_of_t."""
    now, ahead, behind = (spec_bodies(q_of_t(t + s), stance, x0) for s in (0.0, h, -h))
    num = den = spin = 0.0
    for (m, c, a, inertia), (_, cp, ap, _), (_, cm, am, _) in zip(now, ahead, behind, strict=True):
        acc = (cp - 2 * c + cm) / h**2
        num = num + m * ((acc[..., 1] + GRAVITY) * c[..., 0] - acc[..., 0] * c[..., 1])
        den = den + m * (acc[..., 1] + GRAVITY)
        spin = spin + inertia * (ap - 2 * a + am) / h**2
    return num / den, (num + spin) / den


def spec_other_foot_motion(q_of_t, t, stance, h=1e-4):
    """The other foot's (ankle x, ankle z, sole angle) in the stance foot's frame (ankle at 0)
    and its first and second time derivatives, (..., 3) each, by central differences."""
    other = 3 - stance

    def pose(s):
        q = q_of_t(s)
        p = spec_points(q, stance, 0.0)
        angle = np.mod(spec_angles(q, stance)[f"F{other}"] + np.pi, 2 * np.pi) - np.pi
        return np.concatenate([p[f"ankle{other}"], angle[..., None]], axis=-1)

    now, ahead, behind = pose(t), pose(t + h), pose(t - h)
    return now, (ahead - behind) / (2 * h), (ahead - 2 * now + behind) / h**2
