"""Many oscillators of one shape integrated together: fixed-step RK4 over N columns at once,
in generated C (CasADi ``map`` of the single-run step), with the outputs at every sample.

Each column has its own parameters (motion coefficients, gains, bounds), so a batch can hold a
sweep over gains, gamma, p, periods and initial states. Results per column are bit-identical
whatever the batch they are computed in (the same compiled code runs column by column).
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from .compiled import CFunction, VMFunction, compile_functions
from .engine import rk4_update
from .oscillator import oscillator_model


@functools.lru_cache(maxsize=16)
def batch_function(n: int, harmonics: int, variant: str, columns: int, steps: int):
    """(X, P, dt) -> (X after `steps` RK4 steps, outputs at the new X), N = columns."""
    model = oscillator_model(n, harmonics, variant)
    x, p, dt = model.x, model.p, ca.SX.sym("dt")
    step = ca.Function("rk4_one", [x, p, dt], [rk4_update(model.rhs, x, p, dt)])
    X = ca.MX.sym("X", x.shape[0])
    P = ca.MX.sym("P", p.shape[0])
    DT = ca.MX.sym("DT")
    Y = X
    for _ in range(steps):
        Y = step(Y, P, DT)
    out = model.outputs(Y, P)
    tag = f"batch_{variant}_n{n}_h{harmonics}_c{columns}_s{steps}"
    single = ca.Function(f"{tag}_col", [X, P, DT], [Y, out])
    mapped = single.map(tag, "serial", columns, [2], [])
    library = compile_functions(tag, [mapped])
    return (CFunction(library, mapped) if library is not None else VMFunction(mapped)), model


class BatchIntegrator:
    """Advance N states by fixed RK4 steps and return the model outputs at each sample."""

    def __init__(self, n: int, harmonics: int, variant: str, columns: int, steps: int):
        self.fn, self.model = batch_function(n, harmonics, variant, columns, steps)
        self.columns, self.steps = columns, steps
        self.nx = self.model.state_size
        self.np_ = self.model.layout.size
        self.n_out = self.fn.outputs[1].size // columns

    def set_state(self, X: np.ndarray) -> None:
        self.fn.inputs[0][:] = np.asarray(X, dtype=float).ravel()

    def set_parameters(self, P: np.ndarray) -> None:
        self.fn.inputs[1][:] = np.asarray(P, dtype=float).ravel()

    def advance(self, dt: float) -> np.ndarray:
        """`steps` RK4 steps of dt; returns the outputs (columns, n_out) at the new state."""
        self.fn.inputs[2][0] = dt
        self.fn()
        self.fn.inputs[0][:] = self.fn.outputs[0]
        return self.fn.outputs[1].reshape(self.columns, self.n_out)

    @property
    def state(self) -> np.ndarray:
        return self.fn.inputs[0].reshape(self.columns, self.nx).copy()
