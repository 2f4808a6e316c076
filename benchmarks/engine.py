"""Engine benchmark: prints a table (run: python benchmarks/engine.py).

A 7-joint motion set with the iiwa limits and gains runs for 120 s through 5 segments, sampled
at 100 Hz. Rows: the compiled CVODES engine, the online RK4 stepper at 1 kHz (offline loop),
the compiled Dormand-Prince engine (one C call a segment), and a naive SciPy solve_ivp
(DOP853) on a NumPy right-hand side, at tolerances chosen so its error against the tight
reference is no larger than the engine's. Each row is a whole ``Integrator.run``: the outputs
on the grid included. Plus the cost of one
``OnlineCPG.step`` from Python, and its per-call cost (median and worst) from a start just
inside a bound, where the guard takes RODAS3 substeps. Times are the best of several repeats,
after compilation.
"""

from __future__ import annotations

import platform
import sys
import time
import timeit
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from cpgtool import Integrator, OnlineCPG, state_from_robot

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test oracles
from reference_numpy import bounded_rhs  # noqa: E402
from synthetic import IIWA_GAINS, IIWA_LIMITS, table2_like_segments  # noqa: E402

DURATION = 120.0


def best_of(fn, repeats):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def naive_run(segs, x0, t, rtol, atol):
    """solve_ivp per segment on the hand-written NumPy right-hand side."""
    X = np.empty((t.size, x0.size))
    starts = [s.start for s in segs] + [np.inf]
    x = x0
    for i, s in enumerate(segs):
        end = min(starts[i + 1], t[-1])
        mask = (t >= s.start) & (t < starts[i + 1])
        t_eval = np.append(t[mask], end) if end > t[mask][-1] else t[mask]
        rhs = bounded_rhs(s.motion, s.period, IIWA_LIMITS, IIWA_GAINS)
        sol = solve_ivp(
            rhs, (s.start, end), x, method="DOP853", t_eval=t_eval, rtol=rtol, atol=atol
        )
        X[mask] = sol.y.T[: mask.sum()]
        x = sol.y[:, -1]
    return X


def main():
    segs = table2_like_segments()
    x0 = state_from_robot(np.zeros(7), np.zeros(7), IIWA_LIMITS)
    t = np.linspace(0.0, DURATION, int(DURATION * 100) + 1)
    integ = Integrator(IIWA_LIMITS, IIWA_GAINS, max(s.motion.n_harmonics for s in segs))
    t0 = time.perf_counter()
    integ.run(segs, x0, t)  # compiles (or loads the cache)
    first = time.perf_counter() - t0
    ref = integ.run(segs, x0, t, rtol=1e-13, atol=1e-13)

    def err(X):
        y = IIWA_LIMITS.center + IIWA_LIMITS.half_range * np.tanh(X[:, :7])
        return float(np.abs(y - ref.y).max())

    rows = []
    for tol in (1e-8, 1e-10):
        dt_, tr = best_of(lambda tol=tol: integ.run(segs, x0, t, rtol=tol, atol=tol), 5)
        rows.append((f"cpgtool CVODES rtol={tol:g}", dt_, err(tr.x), tr.stats["steps"]))
    dt_, tr = best_of(lambda: integ.run(segs, x0, t, method="rk4", dt=1e-3), 3)
    rows.append(("cpgtool RK4 dt=1ms", dt_, err(tr.x), tr.stats["steps"]))
    for tol in (1e-6, 1e-8):
        dt_, tr = best_of(
            lambda tol=tol: integ.run(segs, x0, t, method="dopri5", rtol=tol, atol=tol), 5
        )
        rows.append((f"cpgtool dopri5 rtol={tol:g}", dt_, err(tr.x), tr.stats["steps"]))
    baseline = {}
    for label, target in (("1e-8", rows[0][2]), ("1e-10", rows[1][2])):
        for tol in (1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12):
            dt_, X = best_of(lambda tol=tol: naive_run(segs, x0, t, tol, tol), 1)
            if err(X) <= target:
                break
        baseline[label] = (tol, dt_, err(X))
        rows.append((f"SciPy DOP853 naive rtol={tol:g}", dt_, err(X), None))

    cpg = OnlineCPG(IIWA_LIMITS, IIWA_GAINS, segs[0].motion, segs[0].period, state=x0)
    n_steps = 100_000
    step_us = min(timeit.repeat(lambda: cpg.step(1e-3), number=n_steps, repeat=3)) / n_steps * 1e6

    print(f"cpgtool engine benchmark: 7 joints, {DURATION:g} s, 5 segments, 100 Hz output")
    print(
        f"machine: {platform.processor() or platform.machine()}, Python "
        f"{platform.python_version()}, compiled={integ.engine.compiled}, first run "
        f"(compile or cache load) {first:.2f} s\n"
    )
    head = f"{'method':<32}{'time (ms)':>11}{'real-time x':>13}{'max |dy| (rad)':>16}{'steps':>9}"
    print(head)
    print("-" * len(head))
    for name, sec, e, steps in rows:
        print(
            f"{name:<32}{sec * 1e3:>11.1f}{DURATION / sec:>13.0f}{e:>16.2e}"
            f"{'' if steps is None else steps:>9}"
        )
    print()
    for (label, (tol, sec, e)), row in zip(baseline.items(), rows[:2], strict=True):
        print(
            f"speed-up over naive SciPy at equal accuracy (engine rtol={label}): "
            f"{sec / row[1]:.0f}x (baseline rtol={tol:g}, errors {row[2]:.1e} vs {e:.1e})"
        )
    print(f"online step (OnlineCPG.step at 1 kHz, from Python): {step_us:.2f} us")
    for gap in (1e-5, 1e-12):
        calls, worst, substeps = stiff_start_costs(gap)
        print(
            f"online step from rest {gap:g} rad inside both upper bounds (README example, "
            f"60 s at 1 kHz): median {np.median(calls) * 1e6:.2f} us, worst call "
            f"{calls.max() * 1e6:.0f} us, {substeps} RODAS3 substeps in all, "
            f"{worst} in the worst call"
        )


def stiff_start_costs(gap: float):
    """Per-call cost of OnlineCPG.step for the README's two-joint example started at rest
    `gap` rad inside both upper bounds: each call timed, 60,000 calls of 1 ms."""
    from cpgtool import Gains, JointLimits, Motion

    lim = JointLimits(lower=[-1.0, -0.5], upper=[1.0, 1.5], velocity=[1.2, 1.2])
    circle = Motion.fourier("circle", 10.0, a0=[0.0, 0.5], a=[[0.5], [0.0]], b=[[0.0], [0.5]])
    cpg = OnlineCPG(
        lim, Gains(B=15, K=10, D=25, gamma=10), circle, period=10.0, y0=[1.0 - gap, 1.5 - gap]
    )
    calls = np.empty(60_000)
    worst = 0
    clock = time.perf_counter
    for k in range(calls.size):
        before = cpg.stats["substeps"]
        t0 = clock()
        cpg.step(1e-3)
        calls[k] = clock() - t0
        worst = max(worst, cpg.stats["substeps"] - before)
    return calls, worst, cpg.stats["substeps"]


if __name__ == "__main__":
    main()
