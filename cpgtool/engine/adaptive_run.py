"""A segment of the oscillator in one compiled call: Dormand-Prince 5(4) with dense output.

``dopri5.c`` (next to this file) is compiled into each model's library with the generated
right-hand side (:class:`cpgtool.engine.compiled_oscillator.CompiledOscillator`), and
:class:`AdaptiveRun` calls it through ctypes: one call integrates from a state through a row
of output times, writing the state at each by the method's fourth-order continuous extension,
with no Python between steps. The call returns early where an explicit method should not go
on (a step below ``h_min``: the oscillator is stiff, next to a bound) and the caller covers
that stretch with the guarded stepper (:mod:`cpgtool.engine.guarded_stepper`), which keeps the
float64 guarantee there as everywhere; see :meth:`cpgtool.engine.integrator.Integrator.run`.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import casadi as ca
import numpy as np

from cpgtool.core.oscillator import STATE_LIMIT

SOURCE = Path(__file__).resolve().parent / "dopri5.c"

#: what a call of the driver ended on (dopri5.c's enum)
DONE, STIFF, MAX_STEPS, RHS_FAILED = 0, 1, 2, 3


def driver_source(rhs_name: str, run_name: str) -> str:
    """dopri5.c bound to the generated right-hand side ``rhs_name``, exported as
    ``run_name``."""
    return (
        f"#define DOPRI_RHS {rhs_name}\n#define DOPRI_RUN {run_name}\n"
        f"#define DOPRI_STATE_LIMIT {STATE_LIMIT!r}\n" + SOURCE.read_text()
    )


_double_p = ctypes.POINTER(ctypes.c_double)


class AdaptiveRun:
    """The compiled driver of one model; one object per thread (it owns work buffers)."""

    def __init__(self, library: Path, rhs: ca.Function, run_name: str, n: int):
        self._lib = ctypes.CDLL(str(library))
        self._fn = getattr(self._lib, run_name)
        self.nx, self.n = rhs.numel_in(0), n
        self._iw = np.zeros(max(rhs.sz_iw(), 1), dtype=np.int64)
        self._w = np.zeros(max(rhs.sz_w(), 1))
        self._counts = np.zeros(3, dtype=np.int64)  # accepted, rejected, evaluations
        self._t = ctypes.c_double()
        self._h = ctypes.c_double()
        self._written = ctypes.c_int()
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [
            ctypes.c_int,
            ctypes.c_int,
            _double_p,
            ctypes.c_double,
            _double_p,
            ctypes.c_int,
            _double_p,
            _double_p,
            ctypes.c_double,
            ctypes.c_double,
            ctypes.c_double,
            ctypes.c_long,
            ctypes.POINTER(ctypes.c_double),
            ctypes.POINTER(ctypes.c_double),
            ctypes.POINTER(ctypes.c_int),
            ctypes.POINTER(ctypes.c_long),
            ctypes.POINTER(ctypes.c_longlong),
            _double_p,
        ]

    @property
    def counts(self) -> dict[str, int]:
        """Accepted and rejected steps and right-hand side evaluations, over every call."""
        steps, rejected, evaluations = (int(v) for v in self._counts)
        return {"steps": steps, "rejected_steps": rejected, "rhs_evaluations": evaluations}

    def integrate(
        self,
        x: np.ndarray,
        p: np.ndarray,
        t0: float,
        times: np.ndarray,
        out: np.ndarray,
        *,
        rtol: float,
        atol: float,
        h_min: float,
        max_steps: int,
        h: float = 0.0,
    ) -> tuple[int, float, int, float]:
        """From the state ``x`` (overwritten: on return the state at the time reached) at
        ``t0`` through ``times`` (> t0, increasing), the states there written to the rows of
        ``out`` (C-contiguous, (len(times), nx)). Returns (status, time reached, rows
        written, the next step to try)."""
        assert x.flags.c_contiguous and out.flags.c_contiguous and times.flags.c_contiguous
        self._h.value = h
        status = self._fn(
            self.nx,
            self.n,
            p.ctypes.data_as(_double_p),
            t0,
            x.ctypes.data_as(_double_p),
            times.size,
            times.ctypes.data_as(_double_p),
            out.ctypes.data_as(_double_p),
            rtol,
            atol,
            h_min,
            max_steps,
            ctypes.byref(self._h),
            ctypes.byref(self._t),
            ctypes.byref(self._written),
            self._counts.ctypes.data_as(ctypes.POINTER(ctypes.c_long)),
            self._iw.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
            self._w.ctypes.data_as(_double_p),
        )
        return status, self._t.value, self._written.value, self._h.value
