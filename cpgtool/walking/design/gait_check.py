"""A stored gait checked on a fine grid, independently of the NLP's samples: its frames, zero
moment points (both models) and support polygon over a stride, and the acceptance margins
(:data:`ACCEPTANCE`) a gait must keep to enter a library."""

from __future__ import annotations

import numpy as np

from cpgtool.core.motion import Motion
from cpgtool.walking.gaits import GaitDesign, support_polygon
from cpgtool.walking.model import GEOMETRY, LOWER, SPEED_LIMIT, UPPER, biped_model


def stride_kinematics(motion: Motion, design: GaitDesign, samples: int = 2000) -> dict:
    """Frames, zero moment points and the support polygon over one stride, in the stance
    rule's frame (foot 1 flat at x = 0 in step 1, foot 2 at x = L in step 2) and, for the
    double-support checks, in the other foot's frame (foot 2 at x = -L in step 1, foot 1 at
    x = 0 in step 2), where it is computed as if that foot were the one fixed to the floor."""
    bm = biped_model()
    T, L = design.step_time, design.step_length
    t = np.arange(samples) * design.stride / samples
    q, qd, qdd = motion.evaluate(t)
    second = t >= T
    out = {"t": t, "q": q, "qd": qd, "qdd": qdd, "second_step": second}
    frames: dict[str, np.ndarray] = {}
    zmp = {
        key: np.empty(samples)
        for key in ("point_mass", "full", "point_mass_other", "full_other", "centroidal")
    }
    foot = np.empty((samples, 3, 3))
    for stance, mask, x0, other_x0 in ((1, ~second, 0.0, -L), (2, second, L, 0.0)):
        other = 3 - stance
        fr = bm.frames(q[mask], stance, x0)
        for name, v in fr.items():
            frames.setdefault(name, np.empty((samples, 2)))[mask] = v
        args = (q[mask], qd[mask], qdd[mask])
        zmp["point_mass"][mask], zmp["full"][mask] = bm.zmps(*args, stance, x0)
        zmp["centroidal"][mask] = bm.zmp_centroidal(*args, stance, x0)
        zmp["point_mass_other"][mask], zmp["full_other"][mask] = bm.zmps(*args, other, other_x0)
        pose = bm.foot_motion(*args, stance, x0)
        pose[:, 0, 0] -= other_x0  # deviation from where the other foot belongs
        foot[mask] = pose
    out["frames"], out["zmp"], out["foot_motion"] = frames, zmp, foot
    out["polygon"] = support_polygon(t, design)
    return out


def verify_gait(
    motion: Motion, design: GaitDesign, samples: int = 2000, kinematics: dict | None = None
) -> dict[str, float]:
    """The acceptance margins of a stored gait on ``samples`` points per stride: distances in
    m, angles in deg, rates in m/s (rad/s) and m/s^2 (rad/s^2); ``kinematics``: its
    :func:`stride_kinematics` on those samples, when already computed."""
    g = GEOMETRY
    T, L, d = design.step_time, design.step_length, design.double_support
    k = stride_kinematics(motion, design, samples) if kinematics is None else kinematics
    t, fr = k["t"], k["frames"]
    local = np.mod(t, T)
    second = k["second_step"]

    def foot(i):
        heel, toe = fr[f"heel{i}"], fr[f"toe{i}"]
        angle = np.degrees(np.arctan2(toe[:, 1] - heel[:, 1], toe[:, 0] - heel[:, 0]))
        return heel, toe, angle

    h1, t1, ang1 = foot(1)
    h2, t2, ang2 = foot(2)
    # foot 1 is down from its landing (t = 0) until it lifts (t = T + d T); foot 2 lands at T
    down1 = (~second) | (local <= d * T)
    dev1 = np.max(np.abs(np.c_[h1[down1] - [-g.heel, 0.0], t1[down1, 1]]))
    down2_ds = (~second) & (local <= d * T)
    dev2 = np.max(np.abs(np.c_[h2[down2_ds] - [-L - g.heel, 0.0], t2[down2_ds, 1]]))
    still = max(dev1, dev2)
    flat = max(np.abs(ang1[down1]).max(), np.abs(ang2[down2_ds]).max())
    swing = (~second) & (local > d * T)
    lowest = np.minimum(h2[swing, 1], t2[swing, 1])
    s = (local[swing] - d * T) / ((1 - d) * T)
    mid = np.abs(s - 0.5) < 0.02
    middle = (s >= 0.2) & (s <= 0.8)
    # landing, seen from foot 1 (the frame before the switch of reference foot)
    landing = second & (local <= d * T)
    seen = biped_model().frames(k["q"][landing], 1, 0.0)
    landing_error = np.max(np.abs(np.c_[seen["heel2"] - [L - g.heel, 0.0], seen["toe2"][:, 1]]))
    rear, front = k["polygon"]
    z = k["zmp"]

    def margin(x):
        return np.minimum(x - rear, front - x)

    ds = local <= d * T
    zmp_margin = margin(z["point_mass"])
    fm = k["foot_motion"][ds]
    q, qd = k["q"], k["qd"]
    bound_margin = np.degrees(np.minimum(q - LOWER, UPPER - q).min())
    flex1 = np.degrees(np.pi - q[:, 1])
    flex2 = np.degrees(q[:, 3] - np.pi)
    center, half = (LOWER + UPPER) / 2, (UPPER - LOWER) / 2
    m16 = 1 - ((q - center) / half) ** 2 - np.abs(qd) / SPEED_LIMIT
    imin = int(np.argmin(zmp_margin))
    return {
        "samples": samples,
        "stance_foot_still_max_deviation_m": float(still),
        "stance_foot_flat_max_angle_deg": float(flat),
        "swing_foot_min_height_m": float(lowest.min()),
        "swing_foot_min_height_interior_m": float(lowest[(s > 0.02) & (s < 0.98)].min()),
        "swing_foot_mid_swing_clearance_m": float(lowest[mid].min()),
        "swing_heel_toe_min_height_middle_60_m": float(lowest[middle].min()),
        "landing_error_m": float(landing_error),
        "zmp_min_margin_m": float(zmp_margin.min()),
        "zmp_min_margin_time_s": float(t[imin]),
        "zmp_full_min_margin_m": float(margin(z["full"]).min()),
        "zmp_double_support_other_frame_min_margin_m": float(
            margin(z["point_mass_other"])[ds].min()
        ),
        "zmp_full_double_support_other_frame_min_margin_m": float(
            margin(z["full_other"])[ds].min()
        ),
        "zmp_double_support_frame_difference_max_m": float(
            max(
                np.abs(z["point_mass"] - z["point_mass_other"])[ds].max(),
                np.abs(z["full"] - z["full_other"])[ds].max(),
            )
        ),
        "zmp_point_mass_vs_centroidal_max_m": float(
            np.abs(z["point_mass"] - z["centroidal"]).max()
        ),
        "zmp_full_vs_pinocchio_centroidal_max_m": float(np.abs(z["full"] - z["centroidal"]).max()),
        "double_support_foot_offset_max_m": float(np.abs(fm[:, :2, 0]).max()),
        "double_support_foot_angle_max_deg": float(np.degrees(np.abs(fm[:, 2, 0]).max())),
        "double_support_foot_speed_max_m_s": float(np.abs(fm[:, :2, 1]).max()),
        "double_support_foot_angular_speed_max_rad_s": float(np.abs(fm[:, 2, 1]).max()),
        "double_support_foot_acceleration_max_m_s2": float(np.abs(fm[:, :2, 2]).max()),
        "double_support_foot_angular_acceleration_max_rad_s2": float(np.abs(fm[:, 2, 2]).max()),
        "bound_min_margin_deg": float(bound_margin),
        "max_speed_deg_s": float(np.degrees(np.abs(qd).max())),
        "knee_flexion_min_deg": float(min(flex1.min(), flex2.min())),
        "knee_flexion_max_deg": float(max(flex1.max(), flex2.max())),
        "condition16_min_margin": float(m16.min()),
    }


ACCEPTANCE = {
    "stance_foot_still_max_deviation_m": ("<=", 0.001),
    "stance_foot_flat_max_angle_deg": ("<=", 0.5),
    "swing_foot_min_height_m": (">", 0.0),
    "swing_foot_mid_swing_clearance_m": (">=", 0.04),
    "swing_heel_toe_min_height_middle_60_m": (">=", 0.01),
    "landing_error_m": ("<=", 0.001),
    "zmp_min_margin_m": (">=", 0.02),
    "zmp_full_min_margin_m": (">=", 0.02),
    "zmp_double_support_other_frame_min_margin_m": (">=", 0.015),
    "zmp_full_double_support_other_frame_min_margin_m": (">=", 0.015),
    "bound_min_margin_deg": (">", 0.0),
    "max_speed_deg_s": ("<", 180.0),
    "knee_flexion_min_deg": (">=", 5.0),
    "knee_flexion_max_deg": ("<=", 100.0),
    "condition16_min_margin": (">=", 0.0),
}


def acceptance_failures(report: dict[str, float], criteria: dict | None = None) -> list[str]:
    """The acceptance criteria of a gait (``criteria``: another table of the same form) that
    its verification report does not meet."""
    ops = {"<=": np.less_equal, "<": np.less, ">=": np.greater_equal, ">": np.greater}
    return [
        f"{key} = {report[key]:.4g} (needs {op} {limit:g})"
        for key, (op, limit) in (ACCEPTANCE if criteria is None else criteria).items()
        if not ops[op](report[key], limit)
    ]
