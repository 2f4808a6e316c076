"""The instantaneous capture point of a walker, measured against its reference's.

xi = x_c + xdot_c / omega, omega = sqrt(g / h): where the linear inverted pendulum of the
centre of mass (x_c, height h above the feet) comes to rest if its centre of pressure is
put there. Both the measured and the reference's are taken relative to the feet that carry
the robot, each ankle weighted by its load share (the stance ankle in single support), so
the error is what a push or a model error did to the balance, not the slow drift of the
walked distance from the plan's. Centre of mass and ankles from pinocchio on the model's
configuration (a walker's planar root and joints).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

#: m: the least height of the centre of mass above the ankles the pendulum is taken with
MIN_HEIGHT = 0.1


class CapturePoint:
    """``feet``: the foot frames (the ankles), in the order of the load shares."""

    def __init__(self, model: pin.Model, feet: tuple[str, ...]):
        self.model, self.data = model, model.createData()
        self._feet = [model.getFrameId(f) for f in feet]
        self._g = float(np.linalg.norm(model.gravity.linear))

    def relative(self, shares: np.ndarray, q: np.ndarray, v: np.ndarray) -> tuple[float, float]:
        """(xi, omega): the capture point's x relative to the share-weighted ankles, at the
        configuration q and rate v."""
        m, d = self.model, self.data
        com = pin.centerOfMass(m, d, q, v)
        ankle = np.zeros(3)
        for share, f in zip(shares, self._feet, strict=True):
            pin.updateFramePlacement(m, d, f)
            ankle += share * d.oMf[f].translation
        omega = math.sqrt(self._g / max(float(com[2] - ankle[2]), MIN_HEIGHT))
        return float(com[0] - ankle[0] + d.vcom[0][0] / omega), omega

    def error(
        self, shares: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, q: np.ndarray, v: np.ndarray
    ) -> float:
        """The measured capture point (q, v) less the reference's (q_ref, v_ref), m, relative
        to the loaded ankles."""
        reference, _ = self.relative(shares, q_ref, v_ref)
        measured, _ = self.relative(shares, q, v)
        return measured - reference
