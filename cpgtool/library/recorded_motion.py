"""A recorded joint motion (CSV) as a periodic Fourier motion: ``type = "joint_samples"``.

The CSV has a time column and one column per library joint (degrees or radians, as the
entry states; other columns are ignored, with a note). The period is the entry's, or
estimated (:func:`estimate_period`): the first deep dip of the recording's difference
function, refined by minimising the least-squares residual of the fit. The fit is least
squares over every sample of every cycle (times need not be uniform); its RMS residual per
joint is held to ``fit_tolerance_deg`` (the largest residual is reported too).
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.motion import Motion
from cpgtool.files.fields import Fields
from cpgtool.files.input_files import read_bytes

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


#: Recordings shorter than this many cycles cannot be trusted for a period.
MIN_CYCLES = 1.2


def _difference_function(x: np.ndarray) -> np.ndarray:
    """d(lag) = the mean over the overlap of |x(t) - x(t + lag)|^2, summed over joints, and
    divided by twice the recording's variance: 0 where the recording repeats exactly, about
    1 where it is unrelated to itself (YIN's difference function, by FFT)."""
    n = x.shape[0]
    spec = np.fft.rfft(x, 2 * n, axis=0)
    r = np.fft.irfft(np.abs(spec) ** 2, axis=0)[:n].sum(axis=1)  # sum x_t x_{t+lag}
    e = np.cumsum(np.r_[0.0, (x * x).sum(axis=1)])
    lags = np.arange(n)
    energy = (e[n - lags] - e[0]) + (e[n] - e[lags])  # sum of x_t^2 and x_{t+lag}^2
    d = (energy - 2 * r) / (n - lags)
    scale = 2 * (x * x).sum(axis=1).mean()
    return d / scale if scale > 0 else np.zeros(n)


def estimate_period(t: np.ndarray, q: np.ndarray, harmonics: int) -> float:
    """The period of a recording (any spacing, gaps, noise): the first deep dip of the
    difference function (:func:`_difference_function` on the recording resampled at its
    median spacing): the first lag, after the recording has once turned unlike itself,
    whose dip is within twice (and 0.05) of the deepest, so whole-cycle recordings give
    the period, not a multiple (a period T/k would have dipped first); refined to the
    period of least fit residual within 2 % of it."""
    dt = float(np.median(np.diff(t)))
    span = float(t[-1] - t[0])
    grid = np.arange(t[0], t[-1], dt)
    x = np.stack([np.interp(grid, t, qj) for qj in q.T], axis=1)
    x = x - x.mean(axis=0)
    n = grid.size
    d = _difference_function(x)
    last = int(n * (1 - (MIN_CYCLES - 1) / MIN_CYCLES))  # the overlap is a fifth of a cycle
    unlike = np.flatnonzero(d[:last] > 0.5)
    if unlike.size == 0:
        raise CpgtoolError(
            "the recording does not repeat within it (it never turns unlike itself): give "
            f"its period, or record at least {MIN_CYCLES:g} cycles",
            field="period",
        )
    lags = np.arange(unlike[0], last - 1)
    dips = lags[(d[lags] <= d[lags - 1]) & (d[lags] <= d[lags + 1])]
    if dips.size == 0:
        raise CpgtoolError(
            f"the recording is shorter than {MIN_CYCLES:g} periods: give its period",
            field="period",
        )
    deepest = float(d[dips].min())
    lag = int(dips[np.flatnonzero(d[dips] <= max(2 * deepest, deepest + 0.05))[0]])
    lo, mid, hi = d[lag - 1], d[lag], d[lag + 1]
    curv = lo - 2 * mid + hi
    T0 = (lag + (0.5 * (lo - hi) / curv if curv > 0 else 0.0)) * dt

    width = max(2 * dt, 0.02 * T0)
    res = minimize_scalar(
        lambda P: fit_periodic(t, q, P, harmonics)[4],
        bounds=(T0 - width, min(T0 + width, span)),
        method="bounded",
        options={"xatol": 1e-9 * T0},
    )
    return float(res.x)


def fit_error(t: np.ndarray, q: np.ndarray, period: float, harmonics: int) -> np.ndarray:
    """The RMS residual per joint of the series of ``period`` (rad): the measure the
    tolerance holds, robust to a few outlying samples where the largest residual is not."""
    A = _design(t, 2 * np.pi / period, harmonics)
    coef, *_ = np.linalg.lstsq(A, q, rcond=None)
    return np.sqrt(np.mean((A @ coef - q) ** 2, axis=0))


def motion_from_recording(
    f: Fields,
    base: Path,
    joint_names: list[str],
    harmonics: int,
    progress: Callable[[str], None] = print,
) -> Motion:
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
    missing = [c for c in expected if c not in table.columns]
    if missing:
        raise f.error(
            f"{path.name}: no column {missing[0]!r} (expected {', '.join(expected)})", "csv"
        )
    extra = [str(c) for c in table.columns if c not in expected]
    if extra:
        progress(
            f"  {name}: {path.name}: columns {', '.join(extra)} are not library joints: ignored"
        )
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
    rms = fit_error(t, q, period, harmonics)
    if rms.max() > tol:
        j = int(np.argmax(rms))
        more = fit_error(t, q, period, 2 * harmonics)[j]
        why = (
            f"more harmonics fit it closer ({2 * harmonics}: {np.degrees(more):.3g} deg)"
            if more < 0.7 * rms[j]
            else f"{2 * harmonics} harmonics do no better ({np.degrees(more):.3g} deg), so it is "
            "noise or a motion that does not repeat: filter the recording, or raise "
            "fit_tolerance_deg"
        )
        raise f.error(
            f"{harmonics} harmonics of period {period:.6g} s miss joint {joint_names[j]} of "
            f"the recording by {np.degrees(rms[j]):.3g} deg RMS (fit_tolerance_deg = "
            f"{np.degrees(tol):g}): {why}",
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
        "achieved": {
            "max_fit_error_deg": float(np.degrees(resid)),
            "rms_fit_error_deg": float(np.degrees(rms.max())),
        },
    }
    return Motion.fourier(name, period, a0, a, b, meta)
