"""Fixed-interval stepping of one oscillator that never produces NaN, inf or a bound.

Near a bound the oscillator is stiff: ds1/dt = ydot / J_s1 with J_s1 = dy sech^2(s1) ~ twice
the distance to the bound, and the speed relaxes at a rate ~ (D/B) dv / J_s1. An explicit step
of fixed length overshoots there. :class:`GuardedStepper` advances by any interval dt:

1. one classical RK4 step of length dt (the step an online controller runs; at 1 kHz on the
   paper's robots it is always taken), kept when its embedded third-order error estimate is
   within :data:`cpgtool.engine.compiled_oscillator.STEP_TOLERANCE` and the new state is finite;
2. otherwise the interval is covered by adaptive substeps of the L-stable, stiffly accurate
   Rosenbrock method RODAS3 (linearly implicit, with the Jacobian of the right-hand side by
   automatic differentiation), step size controlled by its embedded second-order solution,
   with errors near a bound measured by their effect on y and ydot
   (:func:`cpgtool.engine.compiled_oscillator.substep_error`).

Every substep projects the state onto what float64 can follow
(:func:`cpgtool.engine.compiled_oscillator.braked_in_bound_layer`): a joint pressed into its
bound beyond |s1| = 15 is braked at once, as the exact flow brakes it within about
1e-13 dy / dv seconds; and every step keeps |s1|, |s2| <=
:data:`cpgtool.core.oscillator.STATE_LIMIT` (40: y within 3.6e-35 dy of its bound). Where the
substeps cannot complete the interval (more than ``max_substeps`` attempts: the online
stepper allows :data:`ONLINE_MAX_SUBSTEPS`, the offline ones :data:`OFFLINE_MAX_SUBSTEPS`),
or no substep is finite, the interval is
handed to CVODES (pivoting sparse LU, at most :data:`CVODES_MAX_STEPS`
steps). If that fails too the call raises :class:`CpgtoolError` and leaves the state as it
was: it never returns NaN.

Outputs are y and ydot at the end of the interval, from the model's output map, which rounds
inwards: they are at least one ulp strictly inside the bounds for every finite state.
"""

from __future__ import annotations

import math

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.oscillator import STATE_LIMIT
from cpgtool.engine.compiled_oscillator import CompiledOscillator

#: Substep attempts the online stepper allows in one interval (see module doc).
ONLINE_MAX_SUBSTEPS = 2000

#: Substep attempts the offline steppers (RK4, the batched fallback, an interval CVODES could
#: not do) allow in one interval: a bound on the time any interval can take (about 10 s at
#: 5 us an attempt) wherever the substeps cannot finish it, e.g. by cycling between states.
OFFLINE_MAX_SUBSTEPS = 2_000_000

#: Shortest substep, as a fraction of the interval, before the substeps give up (no step of
#: the oscillator is finite). Not float64's time resolution: a joint running into its bound
#: at full speed just short of the bound layer moves s1 at up to ~1e17 /s (dv / dy = 2e4,
#: |s1| = 15), so the substeps that take it into the layer last ~1e-17 s, a span the time
#: cannot resolve (done + h == done) but the state can. Reaching this takes 30 rejections.
SMALLEST_SUBSTEP = 1e-30

#: CVODES steps allowed when it covers an interval the substeps could not (see _cvodes).
CVODES_MAX_STEPS = 100_000


class GuardedStepper:
    """The state (s1, s2, phi) of one oscillator and the guarded step over an interval."""

    def __init__(self, engine: CompiledOscillator, max_substeps: int = OFFLINE_MAX_SUBSTEPS):
        self.engine = engine
        self._rk4, self._ros, self._rhs = engine.step_functions()
        #: substep attempts allowed in one interval; past it, CVODES, else CpgtoolError
        self.max_substeps = max_substeps
        nx = engine.model.state_size
        self._z = self._rk4.inputs[0]  # (x, k1)
        self._x, self._k1 = self._z[:nx], self._z[nx:]
        # the fast path touches these only (attribute look-ups cost as much as the checks)
        self._dt, self._err = self._rk4.inputs[2], self._rk4.outputs[3]
        self._z_next, self._y, self._ydot = self._rk4.outputs[:3]
        self._rk4_status = self._rk4.call_status
        self._h = math.inf  # last accepted substep length, reused
        self.stats = {"rk4_rejected": 0, "substeps": 0, "substep_rejections": 0}

    # -- state and parameters --------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """The state buffer (s1, s2, phi); read it, do not keep it (use :meth:`set_state`)."""
        return self._x

    @property
    def z(self) -> np.ndarray:
        """The buffer (x, rhs(x)) the RK4 step starts from (the batched integrator's layout)."""
        return self._z

    def set_state(self, x) -> None:
        self._x[:] = x
        self._first_stage()

    @property
    def parameters(self) -> np.ndarray:
        """The parameter vector the steps use (a view)."""
        return self._rhs.inputs[1]

    def set_parameters(self, p) -> None:
        for fn in (self._rk4, self._ros, self._rhs):
            fn.inputs[1][:] = p
        self._first_stage()

    def _first_stage(self) -> None:
        """k1 = rhs(x), kept beside x (the RK4 step returns the next one)."""
        rhs = self._rhs
        rhs.inputs[0][:] = self._x
        rhs()
        self._k1[:] = rhs.outputs[0]

    # -- stepping ----------------------------------------------------------------------------
    def advance(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance by dt > 0 (not checked here: callers validate) and return (y, ydot) at the
        new state, as views of internal buffers valid until the next call."""
        self._dt[0] = dt
        if self._rk4_status():
            raise FloatingPointError("the generated RK4 step reported an error")
        if self._err[0] <= 1.0:  # False for NaN too
            self._z[:] = self._z_next
            return self._y, self._ydot
        self.stats["rk4_rejected"] += 1
        return self._substeps(dt)

    def _substeps(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        try:
            return self._rosenbrock_substeps(dt)
        except CpgtoolError as err:
            x = self._cvodes(dt)
            if x is None:
                raise err from None
        self.stats["cvodes_intervals"] = self.stats.get("cvodes_intervals", 0) + 1
        self._x[:] = x
        self._first_stage()
        out = self.engine.outputs(x[None, :], self._rhs.inputs[1])[0]
        n = self.engine.model.n
        return out[:n], out[n : 2 * n]

    def _cvodes(self, dt: float) -> np.ndarray | None:
        """The interval by CVODES (BDF, Newton with a pivoting sparse LU), the last resort
        where the Rosenbrock substeps cannot complete the interval. None if it fails."""
        X, _ = self.engine.cvodes(
            self._x,
            self._rhs.inputs[1],
            0.0,
            [dt],
            rtol=1e-10,
            atol=1e-10,
            max_steps=CVODES_MAX_STEPS,
        )
        if X is None:
            return None
        x = X[0]
        n = self.engine.model.n
        x[: 2 * n] = np.clip(x[: 2 * n], -STATE_LIMIT, STATE_LIMIT)
        return x if np.all(np.isfinite(x)) else None

    def _rosenbrock_substeps(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        ros, stats = self._ros, self.stats
        x, y, ydot = ros.inputs[0], None, None
        x[:] = self._x
        done, h, attempts = 0.0, min(self._h, dt), 0
        while True:
            last = h >= (dt - done) * (1.0 - 1e-12)
            if last:
                h = dt - done
            ros.inputs[2][0] = h
            ros()
            err = float(ros.outputs[3][0])
            attempts += 1
            if attempts > self.max_substeps:
                raise CpgtoolError(
                    f"the step of {dt:.6g} s needs more than {self.max_substeps} substeps "
                    f"from the state {np.array2string(self._x, precision=6)}",
                    field="dt",
                )
            if err <= 1.0:
                x[:] = ros.outputs[0]
                y, ydot = ros.outputs[1].copy(), ros.outputs[2].copy()
                stats["substeps"] += 1
                self._h = h
                if last:
                    break
                done += h
                h *= min(5.0, 0.9 / math.cbrt(max(err, 1e-10)))
            else:
                stats["substep_rejections"] += 1
                h *= max(0.1, 0.9 / math.cbrt(err))
                if h < dt * SMALLEST_SUBSTEP:
                    raise CpgtoolError(
                        "no step of the oscillator is finite from the state "
                        f"{np.array2string(x, precision=6)} (float64 cannot resolve it)",
                        field="state",
                    )
        self._x[:] = x
        self._first_stage()
        return y, ydot
