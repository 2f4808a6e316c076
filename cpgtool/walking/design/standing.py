"""The standing posture of a gait library: feet flat side by side, the centre of mass over the
middle of the feet, closest to a reference posture (IPOPT)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from cpgtool.walking.gaits import DEG, KNEE_FLEXION_NLP
from cpgtool.walking.model import GEOMETRY, LOWER, UPPER, biped_model


def standing_posture(
    reference: np.ndarray, com_x: float | None = None, solver_options: dict | None = None
) -> tuple[np.ndarray, dict]:
    """Both feet flat side by side, the centre of mass over the middle of the feet, knees bent
    (flexion in the design range), as close as possible to ``reference`` (IPOPT)."""
    bm = biped_model()
    g = GEOMETRY
    target = (g.toe - g.heel) / 2 if com_x is None else com_x
    q = ca.SX.sym("q", 6)
    zero = ca.SX.zeros(6)
    cons = ca.vertcat(
        q[2] - np.pi,
        q[3] - (2 * np.pi - q[1]),
        q[4] - q[0],
        bm.zmp_expression(q, zero, zero, 1, 0.0) - target,
    )
    lo = LOWER + 3 * DEG
    hi = UPPER - 3 * DEG
    lo[1], hi[1] = np.pi - KNEE_FLEXION_NLP[1], np.pi - KNEE_FLEXION_NLP[0]
    lo[3], hi[3] = np.pi + KNEE_FLEXION_NLP[0], np.pi + KNEE_FLEXION_NLP[1]
    solver = ca.nlpsol(
        "stand",
        "ipopt",
        {"x": q, "f": ca.sumsqr(q - reference), "g": cons},
        {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": 1e-12,
            **(solver_options or {}),
        },
    )
    res = solver(x0=np.clip(reference, lo, hi), lbx=lo, ubx=hi, lbg=0, ubg=0)
    st = solver.stats()
    return np.asarray(res["x"]).ravel(), {
        "solver_status": st["return_status"],
        "iterations": st["iter_count"],
        "success": bool(st["success"]),
    }
