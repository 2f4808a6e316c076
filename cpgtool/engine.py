"""The compiled hot path of one oscillator model: CVODES right-hand side and the RK4 step.

:func:`compiled_oscillator` returns a :class:`CompiledOscillator` per (shape, variant), built
once per process and compiled once per machine (see :mod:`cpgtool.compiled`).
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from .compiled import CFunction, VMFunction, compile_functions
from .oscillator import OscillatorModel, oscillator_model


def rk4_update(rhs: ca.Function, x, p, dt):
    """One classical Runge-Kutta step of ``rhs(x, p)`` of length dt, symbolically."""
    k1 = rhs(x, p)
    k2 = rhs(x + dt / 2 * k1, p)
    k3 = rhs(x + dt / 2 * k2, p)
    k4 = rhs(x + dt * k3, p)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_step_function(model: OscillatorModel, name: str = "rk4_step") -> ca.Function:
    """x_next = one classical RK4 step of length dt, with the outputs y, ydot at x_next."""
    x, p, dt = model.x, model.p, ca.SX.sym("dt")
    x_next = rk4_update(model.rhs, x, p, dt)
    out = model.outputs(x_next, p)
    n = model.n
    return ca.Function(name, [x, p, dt], [x_next, out[:n], out[n:2 * n]],
                       ["x", "p", "dt"], ["x_next", "y", "ydot"])


OUTPUT_CHUNK = 256


class CompiledOscillator:
    """CVODES-ready DAE, an RK4 stepper and the outputs of one model, compiled where possible."""

    def __init__(self, model: OscillatorModel):
        self.model = model
        t = ca.SX.sym("t")
        empty = ca.SX.sym("z", 0)
        none = ca.SX(0, 1)
        tag = f"cpg_{model.variant}_n{model.n}_h{model.harmonics}"
        dae = ca.Function(f"{tag}_dae", [t, model.x, empty, model.p, ca.SX.sym("u", 0)],
                          [model.xdot, none, none, none], ca.dyn_in(), ca.dyn_out())
        step = rk4_step_function(model, f"{tag}_step")
        outputs = ca.Function(f"{tag}_out", [model.x, model.p],
                              [model.outputs(model.x, model.p)], ["x", "p"], ["out"])
        chunk = outputs.map(f"{tag}_outmap", "serial", OUTPUT_CHUNK, [1], [])
        self.library = compile_functions(tag, [dae, step, chunk], jacobians=(dae.name(),))
        self.compiled = self.library is not None
        self.dae = ca.external(dae.name(), str(self.library)) if self.compiled else dae
        self._outputs = outputs
        self._chunk = CFunction(self.library, chunk) if self.compiled else None
        self._step_fn = step

    def outputs(self, X: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Model outputs (rows of OUTPUT_NAMES stacked) at the states X (N, 2n+1): (N, m)."""
        X = np.asarray(X, dtype=float)
        if self._chunk is None:
            return np.asarray(self._outputs(X.T, p)).T
        nx, N = X.shape[1], X.shape[0]
        m = self._chunk.outputs[0].size // OUTPUT_CHUNK
        res = np.empty((N, m))
        xin, pin, out = self._chunk.inputs[0], self._chunk.inputs[1], self._chunk.outputs[0]
        pin[:] = p
        for i in range(0, N, OUTPUT_CHUNK):
            k = min(OUTPUT_CHUNK, N - i)
            xin[:k * nx] = X[i:i + k].ravel()
            if k < OUTPUT_CHUNK:
                xin[k * nx:] = np.tile(X[i + k - 1], OUTPUT_CHUNK - k)
            self._chunk()
            res[i:i + k] = out.reshape(OUTPUT_CHUNK, m)[:k]
        return res

    def stepper(self) -> CFunction | VMFunction:
        """A fresh RK4 stepper with its own buffers: inputs (x, p, dt), outputs (x, y, ydot)."""
        if self.compiled:
            return CFunction(self.library, self._step_fn)
        return VMFunction(self._step_fn)


@functools.lru_cache(maxsize=64)
def compiled_oscillator(n_joints: int, n_harmonics: int, variant: str) -> CompiledOscillator:
    return CompiledOscillator(oscillator_model(n_joints, n_harmonics, variant))
