"""A recorded joint motion (CSV) as a periodic Fourier motion: ``type = "joint_samples"``.

The CSV has a time column and one column per library joint (degrees or radians, as the
entry states). The period is the entry's, or estimated: the first peak of the recording's
autocorrelation, refined by minimising the least-squares residual of the fit over the
period. The fit is least squares over every sample of every cycle (times need not be
uniform); its largest residual is reported, and refused above ``fit_tolerance_deg``.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.fields import Fields
from cpgtool.core.input_files import read_bytes
from cpgtool.core.motion import Motion

KEYS = {"name", "type", "description", "csv", "units", "period", "time_column", "fit_tolerance_deg"}


def _design(t: np.ndarray, w: float, harmonics: int) -> np.ndarray:
    k = np.arange(1, harmonics + 1)
    ang = np.outer(t, k * w)
    return np.hstack([np.ones((t.size, 1)), np.cos(ang), np.sin(ang)])


def fit_periodic(
    t: np.ndarray, q: np.ndarray, period: float, harmonics: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """(a0, a, b, max |residual|, sum of squared residuals) of the least-squares series of
    period ``period``."""
    A = _design(t, 2 * np.pi / period, harmonics)
    coef, *_ = np.linalg.lstsq(A, q, rcond=None)
    r = A @ coef - q
    return (
        coef[0],
        coef[1 : harmonics + 1].T,
        coef[harmonics + 1 :].T,
        float(np.abs(r).max()),
        float(np.sum(r * r)),
    )


def estimate_period(t: np.ndarray, q: np.ndarray, harmonics: int) -> float:
    """The period of a recording: autocorrelation peak, refined on the fit residual."""
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1], dt)
    x = np.stack([np.interp(grid, t, qj) for qj in q.T], axis=1)
    x = x - x.mean(axis=0)
    n = grid.size
    spec = np.fft.rfft(x, 2 * n, axis=0)
    ac = np.fft.irfft(np.abs(spec) ** 2, axis=0)[:n].sum(axis=1)
    ac = ac / (n - np.arange(n))  # unbiased: a longer lag overlaps fewer samples
    ac = ac / ac[0]
    below = np.flatnonzero(ac < 0)
    if below.size == 0:
        raise CpgtoolError(
            "the recording does not repeat (its autocorrelation never "
            "turns negative): give its period",
            field="period",
        )
    start = below[0]
    lag = start + int(np.argmax(ac[start : (3 * n) // 4]))
    T0 = lag * dt
    if T0 > t[-1] - t[0]:
        raise CpgtoolError("the recording is shorter than one period", field="period")

    def residual(T):
        return fit_periodic(t, q, T, harmonics)[4]

    res = minimize_scalar(
        residual, bounds=(0.95 * T0, 1.05 * T0), method="bounded", options={"xatol": 1e-10 * T0}
    )
    return float(res.x)


def motion_from_recording(f: Fields, base: Path, joint_names: list[str], harmonics: int) -> Motion:
    import pandas as pd

    f.reject_unknown(KEYS)
    name = f.name("name")
    path = Path(f.string("csv"))
    path = path if path.is_absolute() else base / path
    units = f.string("units")
    if units not in ("deg", "rad"):
        raise f.error('expected "deg" or "rad"', "units")
    time_col = f.string("time_column", "t")
    tol = np.radians(f.number("fit_tolerance_deg", 0.5, positive=True, maximum=90.0))
    try:
        table = pd.read_csv(io.BytesIO(read_bytes(path, "csv")))
    except CpgtoolError as err:
        raise f.error(err.one_line(), "csv") from None
    except (OSError, ValueError) as err:
        raise f.error(f"cannot read {path} ({' '.join(str(err).split())})", "csv") from None
    expected = [time_col, *joint_names]
    extra = [c for c in table.columns if c not in expected]
    missing = [c for c in expected if c not in table.columns]
    if missing or extra:
        what = f"no column {missing[0]!r}" if missing else f"unknown column {extra[0]!r}"
        raise f.error(f"{path.name}: {what} (expected {', '.join(expected)})", "csv")
    try:
        t = table[time_col].to_numpy(dtype=float)
        q = table[joint_names].to_numpy(dtype=float)
    except ValueError:
        raise f.error(f"{path.name}: every value must be a number", "csv") from None
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise f.error(f"{path.name}: contains NaN or inf", "csv")
    if t.size <= 2 * harmonics + 1 or np.any(np.diff(t) <= 0):
        raise f.error(
            f"{path.name}: needs more than {2 * harmonics + 1} samples at increasing times", "csv"
        )
    if units == "deg":
        q = np.radians(q)
    if f.has("period"):
        period = f.number("period", positive=True)
        if period > t[-1] - t[0]:
            raise f.error("longer than the recording", "period")
    else:
        try:
            period = estimate_period(t, q, harmonics)
        except CpgtoolError as err:
            raise f.error(err.message, "period") from None
    a0, a, b, resid, _ = fit_periodic(t, q, period, harmonics)
    if resid > tol:
        raise f.error(
            f"{harmonics} harmonics of period {period:.6g} s miss the recording by "
            f"{np.degrees(resid):.3g} deg (tolerance {np.degrees(tol):g} deg): more "
            "harmonics, or a recording of the same motion repeated",
            "csv",
        )
    meta = {
        "method": "least-squares Fourier fit of a recording over all its cycles",
        "task": {
            "type": "joint_samples",
            "csv": str(path),
            "units": units,
            "period_estimated": not f.has("period"),
            "samples": int(t.size),
            "cycles": float((t[-1] - t[0]) / period),
        },
        "harmonics": harmonics,
        "achieved": {"max_fit_error_deg": float(np.degrees(resid))},
    }
    return Motion.fourier(name, period, a0, a, b, meta)
