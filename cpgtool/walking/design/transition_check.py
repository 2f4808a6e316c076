"""A stored transition checked on a fine grid, independently of its NLP's samples: each step
seen from its stance foot (foot 1 flat at x = 0, the rear foot L_j behind in double support),
both zero moment points against the support polygon (in double support also in the rear
foot's frame), the feet on the floor, the swing clearance, and the joint torques and
accelerations against the two gaits it connects (:data:`TRANSITION_ACCEPTANCE`)."""

from __future__ import annotations

import numpy as np

from cpgtool.core.motion import Motion
from cpgtool.walking.design.transition_nlp import TransitionDesign, mirrored_motion
from cpgtool.walking.gaits import MIRROR_P, GaitDesign, mirror
from cpgtool.walking.model import GEOMETRY, LOWER, SPEED_LIMIT, UPPER, biped_model

#: what a transition must keep to enter a library (the zero moment point, sliding, sinking
#: and clearance figures of the walking acceptance; torques and accelerations against the
#: steady gaits it connects)
TRANSITION_ACCEPTANCE = {
    "zmp_min_margin_m": (">=", 0.015),
    "zmp_double_support_other_frame_min_margin_m": (">=", 0.015),
    "stance_foot_still_max_deviation_m": ("<=", 0.001),
    "sole_min_height_m": (">=", -0.0005),
    "swing_foot_mid_swing_clearance_m": (">=", 0.02),
    "bound_min_margin_deg": (">", 0.0),
    "max_speed_deg_s": ("<", 180.0),
    "condition16_min_margin": (">=", 0.0),
    "torque_peak_ratio": ("<=", 1.2),
    "acceleration_peak_ratio": ("<=", 2.0),
}


def step_states(motion: Motion, design: TransitionDesign, samples: int) -> list[dict]:
    """Per step: its times, the motion's (q, qd, qdd) there and the same seen from the
    stance foot (odd steps mirrored), its rear foot's distance and its time."""
    out, t0 = [], 0.0
    for j, T in enumerate(design.step_times):
        t = t0 + np.arange(samples) * T / samples
        q, qd, qdd = motion.evaluate(t)
        seen = (q, qd, qdd)
        if j % 2:
            seen = (mirror(q), qd @ MIRROR_P, qdd @ MIRROR_P)
        out.append(
            {
                "t": t,
                "local": t - t0,
                "q": q,
                "qd": qd,
                "qdd": qdd,
                "seen": seen,
                "rear": float(design.step_lengths[j]),
                "T": float(T),
            }
        )
        t0 += T
    return out


def gait_peaks(motion: Motion, design: GaitDesign, samples: int = 2000) -> tuple[float, float]:
    """The largest joint torque (N m, RNEA) and |qdd| (rad/s^2) of a gait over a stride."""
    bm = biped_model()
    t = np.arange(samples) * design.stride / samples
    q, qd, qdd = motion.evaluate(t)
    first = t < design.step_time
    tau = np.concatenate(
        [
            bm.joint_torques(q[first], qd[first], qdd[first], 1),
            bm.joint_torques(q[~first], qd[~first], qdd[~first], 2, design.step_length),
        ]
    )
    return float(np.abs(tau).max()), float(np.abs(qdd).max())


def verify_transition(
    motion: Motion,
    design: TransitionDesign,
    source: Motion,
    target: Motion,
    samples: int = 2000,
) -> dict[str, float]:
    """The acceptance figures of a transition on ``samples`` points per step: distances in m,
    angles in deg; torque and acceleration peaks as ratios to the larger of the two gaits'."""
    bm = biped_model()
    g = GEOMETRY
    d = design.source.double_support
    zmp, other, still, lowest, clear, tau, qdd_peak = [], [], [], [], [], [], []
    worst_time, worst_margin = 0.0, np.inf
    for st in step_states(motion, design, samples):
        q, qd, qdd = st["seen"]
        L, T, local = st["rear"], st["T"], st["local"]
        ds = local <= d * T
        rear = np.where(ds, -L - g.heel, -g.heel)
        for z in bm.zmps(q, qd, qdd, 1, 0.0):
            margin = np.minimum(z - rear, g.toe - z)
            zmp.append(margin.min())
            if margin.min() < worst_margin:
                worst_margin, worst_time = float(margin.min()), float(st["t"][margin.argmin()])
        for z in bm.zmps(q[ds], qd[ds], qdd[ds], 2, -L):
            other.append(np.minimum(z - rear[ds], g.toe - z).min())
        fr = bm.frames(q, 1, 0.0)
        dev_stance = np.abs(np.c_[fr["heel1"] - [-g.heel, 0.0], fr["toe1"][:, 1]]).max()
        dev_rear = np.abs(np.c_[fr["heel2"][ds] - [-L - g.heel, 0.0], fr["toe2"][ds, 1]]).max()
        still.append(max(dev_stance, dev_rear))
        lowest.append(min(fr[k][:, 1].min() for k in ("heel1", "toe1", "heel2", "toe2")))
        s = (local - d * T) / ((1 - d) * T)
        mid = np.abs(s - 0.5) < 0.02
        clear.append(np.minimum(fr["heel2"][mid, 1], fr["toe2"][mid, 1]).min())
        tau.append(np.abs(bm.joint_torques(q, qd, qdd, 1)).max())
        qdd_peak.append(np.abs(st["qdd"]).max())
    window = np.arange(samples * design.steps) * design.duration / (samples * design.steps)
    q, qd, _ = motion.evaluate(np.r_[window, design.duration + window])
    center, half = (LOWER + UPPER) / 2, (UPPER - LOWER) / 2
    m16 = 1 - ((q - center) / half) ** 2 - np.abs(qd) / SPEED_LIMIT
    peaks = [gait_peaks(source, design.source), gait_peaks(target, design.target)]
    return {
        "samples_per_step": samples,
        "zmp_min_margin_m": float(min(zmp)),
        "zmp_min_margin_time_s": worst_time,
        "zmp_double_support_other_frame_min_margin_m": float(min(other)),
        "stance_foot_still_max_deviation_m": float(max(still)),
        "sole_min_height_m": float(min(lowest)),
        "swing_foot_mid_swing_clearance_m": float(min(clear)),
        "bound_min_margin_deg": float(np.degrees(np.minimum(q - LOWER, UPPER - q).min())),
        "max_speed_deg_s": float(np.degrees(np.abs(qd).max())),
        "condition16_min_margin": float(m16.min()),
        "torque_peak_nm": float(max(tau)),
        "torque_peak_ratio": float(max(tau) / max(p[0] for p in peaks)),
        "acceleration_peak_rad_s2": float(max(qdd_peak)),
        "acceleration_peak_ratio": float(max(qdd_peak) / max(p[1] for p in peaks)),
    }


def transition_failures(report: dict[str, float]) -> list[str]:
    """The acceptance criteria a transition's report does not meet (the zero moment point's
    with the time of its worst sample in the window)."""
    ops = {"<=": np.less_equal, "<": np.less, ">=": np.greater_equal, ">": np.greater}
    out = []
    for key, (op, limit) in TRANSITION_ACCEPTANCE.items():
        if not ops[op](report[key], limit):
            at = (
                f" at t = {report['zmp_min_margin_time_s']:.3f} s of the window"
                if key == "zmp_min_margin_m" and "zmp_min_margin_time_s" in report
                else ""
            )
            out.append(f"{key} = {report[key]:.4g}{at} (needs {op} {limit:g})")
    return out


def stored_transition_report(motions: dict[str, Motion], motion: Motion) -> dict[str, float]:
    """:func:`verify_transition` of a library's transition (either copy: the mirror image
    has the same figures), its designs read back from the gaits' and its own metadata."""
    window = motion.transition
    if window is None:
        raise ValueError(f"{motion.name} is not a transition")
    source, target = motions[window.source], motions[window.target]
    designs = [
        GaitDesign(**{k: v for k, v in m.metadata["design"].items()}) for m in (source, target)
    ]
    design = TransitionDesign(motion.name, designs[0], designs[1], len(window.stances))
    seen = motion
    if window.stances and window.stances[0] == 2:  # the mirrored copy: check its original
        seen = mirrored_motion(motion, motion.name)
    return verify_transition(seen, design, source, target)
