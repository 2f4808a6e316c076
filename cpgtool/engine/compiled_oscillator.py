"""The compiled hot path of one oscillator model: the CVODES right-hand side, the guarded
fixed-step RK4 step and the L-stable Rosenbrock substep it falls back on.

:func:`compiled_oscillator` returns a :class:`CompiledOscillator` per (shape, variant), built
once per process and compiled once per machine (see :mod:`cpgtool.engine.compiled`).

Every step function also returns ``err``, a scaled local error estimate: a step is acceptable
when ``err <= 1``. ``err`` is ``inf`` where the trial state is not finite, so a NaN can never
be accepted (NaN compares false). Steps keep |s1|, |s2| <= :data:`STATE_LIMIT`.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from cpgtool.core.oscillator import STATE_LIMIT, OscillatorModel, oscillator_model
from cpgtool.engine.compiled import CFunction, VMFunction, compile_functions

#: Absolute local error (in s1, s2 and phi) a guarded step may commit. An ordinary RK4 step
#: at 1 kHz errs by about 1e-12, so the guard only acts where the step would be unstable:
#: near a bound, where the oscillator is stiff, or at a dt too long for the gains.
STEP_TOLERANCE = 1e-4

#: gamma of the L-stable two-stage Rosenbrock method ROS2 (Verwer et al., 1999).
ROS2_GAMMA = 1.0 + 1.0 / np.sqrt(2.0)


def error_norm(error, x_next):
    """max |error| / STEP_TOLERANCE, or inf where x_next or the error is not finite. NaN is
    tested by a sum: fmax, and so mmax, would ignore it."""
    total = ca.sum1(ca.fabs(x_next)) + ca.sum1(ca.fabs(error))
    return ca.if_else(total < np.inf, ca.mmax(ca.fabs(error)) / STEP_TOLERANCE, np.inf)


def in_state_range(model: OscillatorModel, x):
    """x with s1 and s2 clipped to [-STATE_LIMIT, STATE_LIMIT] (phi untouched): at the limit
    y is within 3.6e-35 dy of its bound and ydot within 3.6e-35 dv of its limit."""
    n = model.n
    if not model.bounded or n == 0:
        return x
    s = ca.fmin(ca.fmax(x[:2 * n], -STATE_LIMIT), STATE_LIMIT)
    return ca.vertcat(s, x[2 * n:])


def rk4_guarded_update(model: OscillatorModel, z, p, dt):
    """One classical RK4 step of length dt from z = (x, k1), k1 = rhs(x) (first same as last),
    symbolically: returns z_next = (x_next, rhs(x_next)) and err, the scaled difference to the
    embedded third-order solution (weights 1/6, 1/3, 1/3, 0, 1/6 on k1, k2, k3, k4,
    rhs(x_next)): err = |dt/6 (k4 - rhs(x_next))| / STEP_TOLERANCE. x and k1 share one
    buffer so that a step is followed by a single copy."""
    nx = model.state_size
    x, k1 = z[:nx], z[nx:]
    k2 = model.rhs(x + dt / 2 * k1, p)
    k3 = model.rhs(x + dt / 2 * k2, p)
    k4 = model.rhs(x + dt * k3, p)
    x_next = in_state_range(model, x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
    k_next = model.rhs(x_next, p)
    return ca.vertcat(x_next, k_next), error_norm(dt / 6 * (k4 - k_next), x_next)


def rk4_step_function(model: OscillatorModel, name: str = "rk4_step", *,
                      with_outputs: bool = True) -> ca.Function:
    """:func:`rk4_guarded_update` as a Function (z, p, dt) -> (z_next, y, ydot, err), with y
    and ydot at x_next; without them (the batched integrator) (z, p, dt) -> (z_next, err)."""
    z, p, dt = ca.SX.sym("z", 2 * model.state_size), model.p, ca.SX.sym("dt")
    z_next, err = rk4_guarded_update(model, z, p, dt)
    if not with_outputs:
        return ca.Function(name, [z, p, dt], ca.cse([z_next, err]), ["z", "p", "dt"],
                           ["z_next", "err"])
    n = model.n
    out = model.outputs(z_next[:model.state_size], p)
    return ca.Function(name, [z, p, dt], ca.cse([z_next, out[:n], out[n:2 * n], err]),
                       ["z", "p", "dt"], ["z_next", "y", "ydot", "err"])


def rosenbrock_step_function(model: OscillatorModel, name: str = "ros2_step") -> ca.Function:
    """One step of the L-stable Rosenbrock method ROS2 with the Jacobian of the right-hand side
    by automatic differentiation (M = I - gamma dt J):

        M k1 = f(x),   M k2 = f(x + dt k1) - 2 k1,   x_next = x + 3/2 dt k1 + 1/2 dt k2,

    and err from the embedded first-order solution x + dt k1. Returns x_next, y, ydot, err."""
    x, p, dt = model.x, model.p, ca.SX.sym("dt")
    J = ca.jacobian(model.xdot, x)
    M = ca.SX.eye(x.shape[0]) - ROS2_GAMMA * dt * J
    k1 = ca.solve(M, model.xdot)
    k2 = ca.solve(M, model.rhs(x + dt * k1, p) - 2 * k1)
    x_next = in_state_range(model, x + 1.5 * dt * k1 + 0.5 * dt * k2)
    err = error_norm(0.5 * dt * (k1 + k2), x_next)
    n = model.n
    out = model.outputs(x_next, p)
    x_next, y, ydot, err = ca.cse([x_next, out[:n], out[n:2 * n], err])
    return ca.Function(name, [x, p, dt], [x_next, y, ydot, err],
                       ["x", "p", "dt"], ["x_next", "y", "ydot", "err"])


OUTPUT_CHUNK = 256


class CompiledOscillator:
    """CVODES-ready DAE, an RK4 stepper and the outputs of one model, compiled where possible."""

    def __init__(self, model: OscillatorModel):
        self.model = model
        t = ca.SX.sym("t")
        empty = ca.SX.sym("z", 0)
        none = ca.SX(0, 1)
        tag = (f"cpg_{model.variant}{'_blend' if model.blended else ''}_n{model.n}"
               f"_h{model.harmonics}")
        dae = ca.Function(f"{tag}_dae", [t, model.x, empty, model.p, ca.SX.sym("u", 0)],
                          [model.xdot, none, none, none], ca.dyn_in(), ca.dyn_out())
        step = rk4_step_function(model, f"{tag}_step")
        ros = rosenbrock_step_function(model, f"{tag}_ros2")
        rhs = ca.Function(f"{tag}_rhs", [model.x, model.p], [model.xdot], ["x", "p"], ["xdot"])
        outputs = ca.Function(f"{tag}_out", [model.x, model.p],
                              [model.outputs(model.x, model.p)], ["x", "p"], ["out"])
        chunk = outputs.map(f"{tag}_outmap", "serial", OUTPUT_CHUNK, [1], [])
        self.library = compile_functions(tag, [dae, step, ros, rhs, chunk],
                                         jacobians=(dae.name(),))
        self.compiled = self.library is not None
        self.dae = ca.external(dae.name(), str(self.library)) if self.compiled else dae
        self._outputs = outputs
        self._chunk = CFunction(self.library, chunk) if self.compiled else None
        self._step_fn, self._ros_fn, self._rhs_fn = step, ros, rhs

    def cvodes(self, x0, p, t0: float, times, *, rtol: float, atol: float,
               max_steps: int) -> tuple[np.ndarray | None, dict[str, int]]:
        """States at ``times`` (> t0) by CVODES (BDF up to order 5, Newton with the generated
        Jacobian and a pivoting sparse LU); where that fails, again limited to BDF2 (A-stable:
        fast oscillating modes can make orders 3-5 unstable). Returns (X of shape
        (len(times), 2n+1), or None where both fail; counts of failures, steps, evaluations).
        """
        opts = {"abstol": atol, "reltol": rtol, "max_num_steps": max_steps,
                "linear_solver": "csparse", "disable_internal_warnings": True,
                "show_eval_warnings": False}
        stats = {"cvodes_failures": 0, "steps": 0, "rhs_evaluations": 0}
        for extra in ({}, {"max_order": 2}):
            try:
                integ = ca.integrator("cpg", "cvodes", self.dae, t0, times, {**opts, **extra})
                X = np.asarray(integ(x0=x0, p=p)["xf"]).T
            except RuntimeError:
                stats["cvodes_failures"] += 1
                continue
            st = integ.stats()
            stats["steps"] += st.get("nsteps", 0)
            stats["rhs_evaluations"] += st.get("nfevals", 0)
            return X, stats
        return None, stats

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

    def _callable(self, fn: ca.Function) -> CFunction | VMFunction:
        return CFunction(self.library, fn) if self.compiled else VMFunction(fn)

    def step_functions(self) -> tuple[CFunction | VMFunction, ...]:
        """Fresh callables with their own buffers: the RK4 step ((x, k1), p, dt) -> ((x_next,
        k_next), y, ydot, err), the ROS2 substep (x, p, dt) -> (x_next, y, ydot, err) and the
        right-hand side (x, p) -> xdot. See
        :class:`cpgtool.engine.guarded_stepper.GuardedStepper`."""
        return (self._callable(self._step_fn), self._callable(self._ros_fn),
                self._callable(self._rhs_fn))


@functools.lru_cache(maxsize=64)
def compiled_oscillator(n_joints: int, n_harmonics: int, variant: str,
                        blended: bool = False) -> CompiledOscillator:
    return CompiledOscillator(oscillator_model(n_joints, n_harmonics, variant, blended))
