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
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from cpgtool.core.oscillator import STATE_LIMIT, OscillatorModel, oscillator_model, sech2
from cpgtool.engine.adaptive_run import AdaptiveRun, driver_source
from cpgtool.engine.compiled import CFunction, VMFunction, compile_functions

#: Absolute local error (in s1, s2 and phi) a guarded step may commit. An ordinary RK4 step
#: at 1 kHz errs by about 1e-12, so the guard only acts where the step would be unstable:
#: near a bound, where the oscillator is stiff, or at a dt too long for the gains.
STEP_TOLERANCE = 1e-4

#: |s1| beyond which a joint is braked at once (see braked_in_bound_layer).
BOUND_LAYER = 15.0

#: |s1| up to which a substep's error in s1 counts in full; beyond, weighted by its effect
#: on y, sech^2(s1) / sech^2(ACCURATE_S1) (y is then within 5e-3 dy of its bound).
ACCURATE_S1 = 3.0

#: The most a substep may move s1 and s2 at the rates it starts from (see substep_error).
MAX_MOVE_S1 = 0.5
MAX_MOVE_S2 = 1.0

#: RODAS3 (Sandu et al., 1997): 4 stages, order 3 with an embedded order-2 solution,
#: L-stable and stiffly accurate. gamma, the strictly lower a_ij and c_ij (rows of stages 2-4),
#: the weights m_j of the solution; the embedded solution drops the last stage.
RODAS3_GAMMA = 0.5
RODAS3_A = ((0.0,), (2.0, 0.0), (2.0, 0.0, 1.0))
RODAS3_C = ((4.0,), (1.0, -1.0), (1.0, -1.0, -8.0 / 3.0))
RODAS3_M = (2.0, 0.0, 1.0, 1.0)

#: Order of the substep's error estimate: the step size controller (GuardedStepper and the
#: exported C) scales dt by 0.9 / cbrt(err).
SUBSTEP_ERROR_ORDER = 3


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
    s = ca.fmin(ca.fmax(x[: 2 * n], -STATE_LIMIT), STATE_LIMIT)
    return ca.vertcat(s, x[2 * n :])


def braked_in_bound_layer(model: OscillatorModel, x, p):
    """x with every joint in the bound layer braked (docs/oscillator.md, "In float64").

    c = s2 + (D/B) s1 has no term in 1 / J_s1 (it is slow), and at fixed c the fast flow takes
    s1 monotonically to s1* = c / (D/B), where s2 = 0. A joint with s1 and s1* both beyond
    BOUND_LAYER on the same side (y within 2 dy exp(-2 BOUND_LAYER) = 1.9e-13 dy of its bound
    all the way) gets there within about J_s1(BOUND_LAYER) / dv (1 / |tanh s2| + B / D) =
    3.7e-13 dy / dv (1 / |tanh s2| + B / D) seconds, and is set there: s1 <- s1*, s2 <- 0.
    (RK4 needs no brake: from such a state its step is refused by its error estimate.)
    The bounded-acceleration variant has no such layer (its speed towards a bound is at most
    lam d, so s1 moves towards it at most lam / 2) and is never braked: a brake would step
    its acceleration."""
    n = model.n
    if not model.bounded or n == 0 or model.variant == "accel":
        return x
    s1, s2 = x[:n], x[n : 2 * n]
    sl = model.layout.slices
    s1_star = s1 + s2 * p[sl["B"]] / p[sl["D"]]
    into = ca.logic_and(ca.fabs(s1) >= BOUND_LAYER, s1_star * ca.sign(s1) >= BOUND_LAYER)
    return ca.vertcat(ca.if_else(into, s1_star, s1), ca.if_else(into, 0, s2), x[2 * n :])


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


def rk4_step_function(
    model: OscillatorModel, name: str = "rk4_step", *, with_outputs: bool = True
) -> ca.Function:
    """:func:`rk4_guarded_update` as a Function (z, p, dt) -> (z_next, y, ydot, err), with y
    and ydot at x_next; without them (the batched integrator) (z, p, dt) -> (z_next, err)."""
    z, p, dt = ca.SX.sym("z", 2 * model.state_size), model.p, ca.SX.sym("dt")
    z_next, err = rk4_guarded_update(model, z, p, dt)
    if not with_outputs:
        return ca.Function(
            name, [z, p, dt], ca.cse([z_next, err]), ["z", "p", "dt"], ["z_next", "err"]
        )
    n = model.n
    out = model.outputs(z_next[: model.state_size], p)
    return ca.Function(
        name,
        [z, p, dt],
        ca.cse([z_next, out[:n], out[n : 2 * n], err]),
        ["z", "p", "dt"],
        ["z_next", "y", "ydot", "err"],
    )


def substep_error(model: OscillatorModel, x, p, dt, xdot, x_next, x_first, growth):
    """The substep's error estimate as the step control measures it: entries that must be at
    most STEP_TOLERANCE, from the step's start x (where xdot = rhs(x)), its result x_next and
    the embedded lower-order result x_first.

    Away from the bounds this is x_next - x_first. Near a bound s1 is fast and only its
    effect on y matters:
    - s1's entry is the smaller of |e_s1| and |tanh s1 - tanh s1'| / sech^2(ACCURATE_S1)
      (the error in y / dy, not linearized, so a large error in ydot or y is never hidden);
    - s2's entry is the larger of the same for s2 (ydot / dv) and w |e_s2| (w below): a
      saturated speed is not fast (the rate of s2 is linear in s2 there), and where s2
      counted only by its effect on ydot its error came back as a late turn of the speed
      (1.9 dv in one interval of a hostile case), so s2 counts in full unless s1 is near
      a bound, where the slow c takes over;
    - the slow c = s2 + (D/B) s1 (no term in 1 / J_s1: the fast flow moves s2 by -(D/B) ds1)
      gets its own entry with the weight 1 - w, w = min(1, sech^2 s1 / sech^2 ACCURATE_S1),
      so it counts where the error in s1 does not;
    - the linearly implicit step is only accurate while the state moves little at the rates
      it starts from, so no substep moves s1 by more than MAX_MOVE_S1 or s2 by more than
      MAX_MOVE_S2 at them (entries that scale like the estimate, with dt^3);
    - nor lets a growing mode grow by more than O(1): dt max(J_ii, 0) <= 1 with J_ii the
      diagonal of the Jacobian (``growth``); with dt J_ii >> 1 a linearly implicit step damps
      a growing mode and moves the state the wrong way (seen on an unstable phase mode)."""
    error = x_next - x_first
    n = model.n
    if not model.bounded or n == 0:
        return error
    sl = model.layout.slices
    s1 = x[:n]
    far = 1 / sech2(ACCURATE_S1)

    def output_error(i):
        rows = slice(i * n, (i + 1) * n)
        return ca.fmin(
            ca.fabs(error[rows]), far * ca.fabs(ca.tanh(x_next[rows]) - ca.tanh(x_first[rows]))
        )

    weight = ca.fmin(1, sech2(s1) * far)
    slow = (1 - weight) * (error[n : 2 * n] + p[sl["D"]] / p[sl["B"]] * error[:n])
    speed = ca.fmax(output_error(1), weight * ca.fabs(error[n : 2 * n]))
    move = ca.vertcat(dt * xdot[:n] / MAX_MOVE_S1, dt * xdot[n : 2 * n] / MAX_MOVE_S2)
    grow = dt * ca.fmax(growth, 0)
    return ca.vertcat(
        output_error(0),
        speed,
        slow,
        error[2 * n :],
        STEP_TOLERANCE * ca.fabs(move) ** SUBSTEP_ERROR_ORDER,
        STEP_TOLERANCE * grow**SUBSTEP_ERROR_ORDER,
    )


def rosenbrock_step_function(model: OscillatorModel, name: str = "rodas3_step") -> ca.Function:
    """One step of the L-stable Rosenbrock method RODAS3 from the state braked and clipped
    (:func:`braked_in_bound_layer`, :func:`in_state_range`; so is the result), with the
    Jacobian J of the right-hand side f by automatic differentiation, M = I - gamma dt J:

        M K_i = gamma (dt f(x + sum_j a_ij K_j) + sum_j c_ij K_j),   i = 1..4,
        x_next = x + sum_i m_i K_i,   embedded: x_next - K_4,

    (f is evaluated three times: stage 2 reuses f(x)). err compares the two solutions (see
    :func:`substep_error`). Returns x_next, y, ydot, err."""
    x_in, p, dt = model.x, model.p, ca.SX.sym("dt")
    x = in_state_range(model, braked_in_bound_layer(model, x_in, p))
    xdot = model.rhs(x, p)
    jacobian = ca.Function("jacobian", [model.x, model.p], [ca.jacobian(model.xdot, model.x)])
    J = jacobian(x, p)
    M = ca.SX.eye(x.shape[0]) - RODAS3_GAMMA * dt * J
    K = [ca.solve(M, RODAS3_GAMMA * dt * xdot)]
    for a, c in zip(RODAS3_A, RODAS3_C, strict=True):
        shift = [a_j * K_j for a_j, K_j in zip(a, K, strict=True) if a_j]
        f = model.rhs(x + sum(shift), p) if shift else xdot
        coupling = sum(c_j * K_j for c_j, K_j in zip(c, K, strict=True))
        K.append(ca.solve(M, RODAS3_GAMMA * (dt * f + coupling)))
    x_step = x + sum(m * K_i for m, K_i in zip(RODAS3_M, K, strict=True) if m)
    x_next = in_state_range(model, braked_in_bound_layer(model, x_step, p))
    err = error_norm(
        substep_error(model, x, p, dt, xdot, x_step, x_step - K[-1], ca.diag(J)), x_next
    )
    n = model.n
    out = model.outputs(x_next, p)
    x_next, y, ydot, err = ca.cse([x_next, out[:n], out[n : 2 * n], err])
    return ca.Function(
        name,
        [x_in, p, dt],
        [x_next, y, ydot, err],
        ["x", "p", "dt"],
        ["x_next", "y", "ydot", "err"],
    )


OUTPUT_CHUNK = 256

#: States per thread below which the outputs are not split over threads.
PARALLEL_ROWS = 2048


def output_threads() -> int:
    """Threads the output maps of many states use: ``$CPGTOOL_THREADS``, else the processors
    this process may run on (a sweep's worker processes set 1)."""
    setting = os.environ.get("CPGTOOL_THREADS", "")
    if setting.isdigit() and int(setting) >= 1:
        return int(setting)
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


_pools: dict[tuple[int, int], ThreadPoolExecutor] = {}


def _output_pool(threads: int) -> ThreadPoolExecutor:
    """This process's pool of ``threads`` threads. Keyed by the process id too: a forked
    child (a sweep's or benchmark's worker) inherits the parent's pool object without its
    threads, and work submitted to it would wait forever."""
    key = (os.getpid(), threads)
    pool = _pools.get(key)
    if pool is None:
        pool = _pools[key] = ThreadPoolExecutor(threads, thread_name_prefix="cpgtool-outputs")
    return pool


class CompiledOscillator:
    """CVODES-ready DAE, an RK4 stepper and the outputs of one model, compiled where possible."""

    def __init__(self, model: OscillatorModel):
        self.model = model
        t = ca.SX.sym("t")
        empty = ca.SX.sym("z", 0)
        none = ca.SX(0, 1)
        tag = (
            f"cpg_{model.variant}{'_blend' if model.blended else ''}_n{model.n}_h{model.harmonics}"
        )
        dae = ca.Function(
            f"{tag}_dae",
            [t, model.x, empty, model.p, ca.SX.sym("u", 0)],
            [model.xdot, none, none, none],
            ca.dyn_in(),
            ca.dyn_out(),
        )
        step = rk4_step_function(model, f"{tag}_step")
        ros = rosenbrock_step_function(model, f"{tag}_rodas3")
        rhs = ca.Function(f"{tag}_rhs", [model.x, model.p], [model.xdot], ["x", "p"], ["xdot"])
        outputs = ca.Function(
            f"{tag}_out", [model.x, model.p], [model.outputs(model.x, model.p)], ["x", "p"], ["out"]
        )
        chunk = outputs.map(f"{tag}_outmap", "serial", OUTPUT_CHUNK, [1], [])
        functions = [dae, step, ros, rhs, chunk]
        # the bounded-acceleration variant's yddot is an output of its own (not dv sech^2(s2)
        # s2dot of the kept rate): one evaluation for OnlineCPG.step(acceleration=True)
        self._acc_fn: ca.Function | None = None
        if model.variant == "accel":
            rows = model.output_slices()["yddot"]
            out = model.outputs(model.x, model.p)
            self._acc_fn = ca.Function(
                f"{tag}_acc",
                [model.x, model.p],
                [out[rows.start : rows.stop]],
                ["x", "p"],
                ["yddot"],
            )
            functions.append(self._acc_fn)
        self._run_name = f"{tag}_dopri5"
        self.library = compile_functions(
            tag,
            functions,
            jacobians=(dae.name(),),
            rarely_run=(ros.name(),),  # the guard's fallback substep
            written_units=(driver_source(rhs.name(), self._run_name),),
        )
        self.compiled = self.library is not None
        self.dae = ca.external(dae.name(), str(self.library)) if self.compiled else dae
        self._outputs = outputs
        self._tag = tag
        self._subsets: dict[tuple[str, ...], tuple[Path | None, ca.Function]] = {}
        self._chunk_fn = chunk
        self._per_thread = threading.local()
        self._step_fn, self._ros_fn, self._rhs_fn = step, ros, rhs

    def cvodes(
        self, x0, p, t0: float, times, *, rtol: float, atol: float, max_steps: int
    ) -> tuple[np.ndarray | None, dict[str, int]]:
        """States at ``times`` (> t0) by CVODES (BDF up to order 5, Newton with the generated
        Jacobian and a pivoting sparse LU); where that fails, again limited to BDF2 (A-stable:
        fast oscillating modes can make orders 3-5 unstable). Returns (X of shape
        (len(times), 2n+1), or None where both fail; counts of failures, steps, evaluations).
        """
        opts = {
            "abstol": atol,
            "reltol": rtol,
            "max_num_steps": max_steps,
            "linear_solver": "csparse",
            "disable_internal_warnings": True,
            "show_eval_warnings": False,
        }
        stats = {"cvodes_failures": 0, "steps": 0, "rhs_evaluations": 0}
        for extra in ({}, {"max_order": 2}):
            try:
                options: dict[str, Any] = {**opts, **extra}
                integ = ca.integrator("cpg", "cvodes", self.dae, t0, times, options)
                X = np.asarray(integ(x0=x0, p=p)["xf"]).T
            except RuntimeError:
                stats["cvodes_failures"] += 1
                continue
            st = integ.stats()
            stats["steps"] += st.get("nsteps", 0)
            stats["rhs_evaluations"] += st.get("nfevals", 0)
            return X, stats
        return None, stats

    def output_slices(self, names: tuple[str, ...] | None = None) -> dict[str, slice]:
        """Where each output is in the rows :meth:`outputs` returns: all of OUTPUT_NAMES, or
        ``names`` only, in that order."""
        full = self.model.output_slices()
        if names is None:
            return full
        out, i = {}, 0
        for name in names:
            size = full[name].stop - full[name].start
            out[name] = slice(i, i + size)
            i += size
        return out

    def _output_map(self, names: tuple[str, ...] | None) -> tuple[Path | None, ca.Function]:
        """The chunked output map (OUTPUT_CHUNK states a call) of every output, or of
        ``names`` only, compiled on first use (a sweep needs five of the thirteen outputs,
        and the others, V's and W's rates, cost most); with its library (None: the VM)."""
        if names is None:
            return self.library, self._chunk_fn
        found = self._subsets.get(names)
        if found is None:
            full = self.model.output_slices()
            x, p = self.model.x, self.model.p
            out = self.model.outputs(x, p)
            rows = ca.vertcat(*(out[full[k].start : full[k].stop] for k in names))
            tag = f"{self._tag}_out_{'_'.join(names)}"
            one = ca.Function(f"{tag}1", [x, p], [rows], ["x", "p"], ["out"])
            mapped = one.map(tag, "serial", OUTPUT_CHUNK, [1], [])
            found = (compile_functions(tag, [mapped]), mapped)
            self._subsets[names] = found
        return found

    def _output_callable(self, names: tuple[str, ...] | None) -> CFunction | VMFunction:
        """This thread's own callable of the output map (its own buffers)."""
        mine = self._per_thread.__dict__.setdefault("maps", {})
        chunk = mine.get(names)
        if chunk is None:
            library, fn = self._output_map(names)
            chunk = CFunction(library, fn) if library is not None else VMFunction(fn)
            mine[names] = chunk
        return chunk

    def outputs(
        self, X: np.ndarray, p: np.ndarray, names: tuple[str, ...] | None = None
    ) -> np.ndarray:
        """Model outputs at the states X (N, 2n+1): (N, m), the rows of :meth:`output_slices`
        (all of OUTPUT_NAMES stacked, or ``names`` only). Many states are split over
        :func:`output_threads` threads (the generated code runs without the GIL); the rows
        are the same whatever the split (each state is evaluated alone)."""
        X = np.asarray(X, dtype=float)
        names = None if names is None else tuple(names)
        if names is None and self.library is None:
            return np.asarray(self._outputs(X.T, p)).T
        N = X.shape[0]
        m = self._output_map(names)[1].numel_out(0) // OUTPUT_CHUNK
        res = np.empty((N, m))
        threads = 1 if N < 2 * PARALLEL_ROWS else output_threads()  # no syscall for a few
        if threads < 2:
            self._outputs_into(res, X, p, names, 0, N)
            return res
        edges = np.linspace(0, N, min(threads, N // PARALLEL_ROWS) + 1).astype(int)
        pool = _output_pool(threads)
        jobs = [
            pool.submit(self._outputs_into, res, X, p, names, int(a), int(b))
            for a, b in zip(edges[:-1], edges[1:], strict=True)
        ]
        for job in jobs:
            job.result()
        return res

    def _outputs_into(self, res, X, p, names, first: int, stop: int) -> None:
        chunk = self._output_callable(names)
        nx, m = X.shape[1], res.shape[1]
        xin, pin, out = chunk.inputs[0], chunk.inputs[1], chunk.outputs[0]
        pin[:] = p
        for i in range(first, stop, OUTPUT_CHUNK):
            k = min(OUTPUT_CHUNK, stop - i)
            xin[: k * nx] = X[i : i + k].ravel()
            if k < OUTPUT_CHUNK:
                xin[k * nx :] = np.tile(X[i + k - 1], OUTPUT_CHUNK - k)
            chunk()
            res[i : i + k] = out.reshape(OUTPUT_CHUNK, m)[:k]

    def acceleration_function(self) -> CFunction | VMFunction | None:
        """A fresh callable (x, p) -> yddot for the bounded-acceleration variant, else None
        (eq. 8's yddot is dv sech^2(s2) s2dot of the rate a stepper keeps)."""
        return None if self._acc_fn is None else self._callable(self._acc_fn)

    def adaptive_run(self) -> AdaptiveRun | None:
        """A fresh Dormand-Prince driver of this model (its own work buffers), or None where
        the model runs in CasADi's virtual machine (no compiler)."""
        if self.library is None:
            return None
        return AdaptiveRun(self.library, self._rhs_fn, self._run_name, self.model.n)

    def _callable(self, fn: ca.Function) -> CFunction | VMFunction:
        return CFunction(self.library, fn) if self.library is not None else VMFunction(fn)

    def step_functions(self) -> tuple[CFunction | VMFunction, ...]:
        """Fresh callables with their own buffers: the RK4 step ((x, k1), p, dt) -> ((x_next,
        k_next), y, ydot, err), the RODAS3 substep (x, p, dt) -> (x_next, y, ydot, err) and the
        right-hand side (x, p) -> xdot. See
        :class:`cpgtool.engine.guarded_stepper.GuardedStepper`."""
        return (
            self._callable(self._step_fn),
            self._callable(self._ros_fn),
            self._callable(self._rhs_fn),
        )


@functools.lru_cache(maxsize=64)
def compiled_oscillator(
    n_joints: int, n_harmonics: int, variant: str, blended: bool = False
) -> CompiledOscillator:
    return CompiledOscillator(oscillator_model(n_joints, n_harmonics, variant, blended))
