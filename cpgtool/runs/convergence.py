"""Time to converge: the one definition every run, sweep and comparison reports."""

from __future__ import annotations

import numpy as np


def time_to_converge(t: np.ndarray, err: np.ndarray, tol: float, start: float) -> float:
    """Time after ``start`` from which ``err`` stays under ``tol`` over the samples ``t``:
    0 if it never reaches tol, NaN if it is still at or over tol on the last sample."""
    above = np.flatnonzero(err >= tol)
    if above.size == 0:
        return 0.0
    if above[-1] == err.size - 1:
        return float("nan")
    return float(t[above[-1] + 1] - start)
