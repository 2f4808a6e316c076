"""The instantaneous capture point of a walker, measured against its reference's.

xi = x_c + xdot_c / omega, omega = sqrt(g / h): where the linear inverted pendulum of the
centre of mass (x_c, height h above the feet) comes to rest if its centre of pressure is
put there. Both the measured and the reference's are taken relative to the feet that carry
the robot, each ankle weighted by its load share (the stance ankle in single support), so
the error is what a push or a model error did to the balance, not the slow drift of the
walked distance from the plan's. Centre of mass and ankles of the model's configuration (a
walker's planar root and joints), generated from the pinocchio model.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

from cpgtool.engine.compiled import compiled_callables
from cpgtool.robots.dynamics import CasadiDynamics

#: m: the least height of the centre of mass above the ankles the pendulum is taken with
MIN_HEIGHT = 0.1


class CapturePoint:
    """``feet``: the foot frames (the ankles), in the order of the load shares. Generated
    code (:class:`~cpgtool.robots.dynamics.CasadiDynamics`: the centre of mass held to
    pinocchio's by a test), compiled once per model and called on fixed buffers."""

    def __init__(self, model: pin.Model, feet: tuple[str, ...]):
        g = float(np.linalg.norm(model.gravity.linear))
        shares = ca.SX.sym("shares", len(feet))
        q = ca.SX.sym("q", model.nq)
        v = ca.SX.sym("v", model.nv)
        q_ref = ca.SX.sym("q_ref", model.nq)
        v_ref = ca.SX.sym("v_ref", model.nv)
        dyn = CasadiDynamics(model)
        xi, omega = _relative(dyn, feet, g, shares, q, v)
        xi_ref, _ = _relative(dyn, feet, g, shares, q_ref, v_ref)
        self._functions = [
            ca.Function("capture_point_relative", [shares, q, v], [xi, omega]),
            ca.Function("capture_point_error", [shares, q_ref, v_ref, q, v], [xi - xi_ref]),
        ]
        #: (shares, q_ref, v_ref, q, v) -> the error (a walker's controller tick inlines it)
        self.error_function = self._functions[1]
        self._compiled: list | None = None

    @property
    def _relative(self):
        return self._callables()[0]

    @property
    def _error(self):
        return self._callables()[1]

    def _callables(self) -> list:
        """The two functions compiled, at the first call from Python."""
        if self._compiled is None:
            self._compiled = compiled_callables("capture_point", self._functions)
        return self._compiled

    def relative(self, shares: np.ndarray, q: np.ndarray, v: np.ndarray) -> tuple[float, float]:
        """(xi, omega): the capture point's x relative to the share-weighted ankles, at the
        configuration q and rate v."""
        fn = self._relative
        fn.inputs[0][:], fn.inputs[1][:], fn.inputs[2][:] = shares, q, v
        fn()
        return float(fn.outputs[0][0]), float(fn.outputs[1][0])

    def error(
        self, shares: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, q: np.ndarray, v: np.ndarray
    ) -> float:
        """The measured capture point (q, v) less the reference's (q_ref, v_ref), m, relative
        to the loaded ankles."""
        fn = self._error
        fn.inputs[0][:], fn.inputs[1][:], fn.inputs[2][:] = shares, q_ref, v_ref
        fn.inputs[3][:], fn.inputs[4][:] = q, v
        fn()
        return float(fn.outputs[0][0])


def _relative(dyn: CasadiDynamics, feet, g: float, shares, q, v):
    """Symbolic (xi, omega) of the model at (q, v), relative to the share-weighted ankles."""
    com = dyn.center_of_mass(q)
    vcom = ca.jacobian(com, q) @ v
    ankle = ca.SX.zeros(3)
    for i, f in enumerate(feet):
        ankle += shares[i] * dyn.kinematics.placement(q, f)[1]
    omega = ca.sqrt(g / ca.fmax(com[2] - ankle[2], MIN_HEIGHT))
    return com[0] - ankle[0] + vcom[0] / omega, omega
