"""Many oscillators of one shape integrated together: fixed-step RK4 over N columns at once,
in generated C (CasADi ``map`` of the guarded single-run step), with the outputs at every
sample.

Each column has its own parameters (motion coefficients, gains, bounds), so a batch can hold a
sweep over gains, gamma, p, periods and initial states. Every RK4 step carries the embedded
error estimate of :func:`cpgtool.engine.compiled_oscillator.rk4_step_function`; a column
whose steps over a sample were not all within tolerance (or not finite) is recomputed over that
sample by the single-run
:class:`cpgtool.engine.guarded_stepper.GuardedStepper` (RK4, else L-stable RODAS3 substeps), so no
column ever goes NaN or leaves its bounds. Results per column are bit-identical whatever the
batch they are computed in (the same compiled code runs column by column).
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from cpgtool.core.oscillator import oscillator_model
from cpgtool.engine.compiled import compiled_callables
from cpgtool.engine.compiled_oscillator import compiled_oscillator, rk4_step_function
from cpgtool.engine.guarded_stepper import GuardedStepper


@functools.lru_cache(maxsize=16)
def batch_functions(
    n: int, harmonics: int, variant: str, columns: int, steps: int, blended: bool = False
):
    """The mapped step (Z, P, dt) -> (Z after `steps` RK4 steps, outputs there, the largest
    scaled error of the steps), Z = (x, rhs(x)) per column, and the mapped right-hand side
    (X, P) -> rhs, which refills the rhs part of Z after a change of state or parameters;
    of the plain model, or of the blended one (a blend window of a sweep)."""
    model = oscillator_model(n, harmonics, variant, blended)
    nx = model.state_size
    step = rk4_step_function(model, "rk4_guarded", with_outputs=False)
    Z0 = ca.MX.sym("Z0", 2 * nx)
    P = ca.MX.sym("P", model.layout.size)
    DT = ca.MX.sym("DT")
    Zs, err = Z0, ca.MX(0)
    for _ in range(steps):
        Zs, e = step(Zs, P, DT)
        err = ca.fmax(err, e)  # e is never NaN (inf where not finite)
    tag = f"batch_{variant}{'_blend' if blended else ''}_n{n}_h{harmonics}_c{columns}_s{steps}"
    single = ca.Function(f"{tag}_col", [Z0, P, DT], [Zs, model.outputs(Zs[:nx], P), err])
    mapped = single.map(tag, "serial", columns, [2], [])
    rhs = ca.Function(f"{tag}_rhs1", [model.x, model.p], [model.xdot])
    rhs_mapped = rhs.map(f"{tag}_rhs", "serial", columns, [], [])
    fn, rhs_fn = compiled_callables(tag, [mapped, rhs_mapped])
    return fn, rhs_fn, model


class BatchIntegrator:
    """Advance N states by fixed RK4 steps and return the model outputs at each sample."""

    def __init__(
        self, n: int, harmonics: int, variant: str, columns: int, steps: int, blended: bool = False
    ):
        self.fn, self._rhs, self.model = batch_functions(
            n, harmonics, variant, columns, steps, blended
        )
        self.columns, self.steps = columns, steps
        self.nx = self.model.state_size
        self.np_ = self.model.layout.size
        self.n_out = self.fn.outputs[1].size // columns
        self._Z = self.fn.inputs[0].reshape(columns, 2 * self.nx)
        self._P = self.fn.inputs[1].reshape(columns, self.np_)
        self._shape = (n, harmonics, variant, blended)
        self._stepper: GuardedStepper | None = None  # built at the first fallback
        #: columns and samples recomputed by the guarded single-run stepper
        self.fallbacks = 0

    def set_state(self, X: np.ndarray) -> None:
        self._Z[:, : self.nx] = np.asarray(X, dtype=float).reshape(self.columns, self.nx)
        self._refresh_rhs()

    def set_parameters(self, P: np.ndarray) -> None:
        self._P[:] = np.asarray(P, dtype=float).reshape(self.columns, self.np_)
        self._refresh_rhs()

    def _refresh_rhs(self) -> None:
        self._rhs.inputs[0][:] = self._Z[:, : self.nx].ravel()
        self._rhs.inputs[1][:] = self._P.ravel()
        self._rhs()
        self._Z[:, self.nx :] = self._rhs.outputs[0].reshape(self.columns, self.nx)

    def advance(self, dt: float) -> np.ndarray:
        """`steps` RK4 steps of dt; returns the outputs (columns, n_out) at the new state."""
        self.fn.inputs[2][0] = dt
        self.fn()
        out = self.fn.outputs[1].reshape(self.columns, self.n_out)
        err = self.fn.outputs[2]
        redone = []
        if not (err <= 1.0).all():  # the input buffer still holds the old states
            for c in np.flatnonzero(~(err <= 1.0)):
                redone.append((c, self._guarded(self._Z[c, : self.nx], self._P[c], dt)))
        self.fn.inputs[0][:] = self.fn.outputs[0]
        for c, z in redone:
            self._Z[c] = z
            assert self._stepper is not None  # built by _guarded
            out[c] = self._stepper.engine.outputs(self._Z[c : c + 1, : self.nx], self._P[c])[0]
            self.fallbacks += 1
        return out

    def _guarded(self, x: np.ndarray, p: np.ndarray, dt: float) -> np.ndarray:
        """One sample of one column by the guarded stepper: the new (x, rhs(x))."""
        if self._stepper is None:
            self._stepper = GuardedStepper(compiled_oscillator(*self._shape))
        st = self._stepper
        st.set_parameters(p)
        st.set_state(x)
        for _ in range(self.steps):
            st.advance(dt)
        return st.z.copy()

    @property
    def state(self) -> np.ndarray:
        return self._Z[:, : self.nx].copy()
