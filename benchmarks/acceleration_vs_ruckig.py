"""Bounded acceleration, side by side with Ruckig (issue 27): prints a table.

    python benchmarks/acceleration_vs_ruckig.py      (needs: pip install 'cpgtool[bench]')

The same task for every generator, at 1 kHz for 40 s: from rest at the centre, track a
circle (period 8 s), then from t = 20 s a figure eight (period 8 s), on 2 and on 7 joints,
with the same limits on every joint: position in [-1.2, 1.2] rad, speed 1 rad/s,
acceleration 1 rad/s^2 (and for Ruckig, which needs one, jerk 20 rad/s^3). Rows:
- cpgtool, eq. 11 (the baseline: bounded position and speed, acceleration unbounded);
- cpgtool, bounded acceleration (a_max = 1 rad/s^2, gamma = 0 so that its phase is time);
- Ruckig, tracking the same reference through its input target (position, velocity and
  acceleration of the reference at the next cycle, re-planned every cycle; the position
  limits given as min_position / max_position).
Columns: peak speed / limit, peak acceleration / limit, peak jerk (finite difference of the
acceleration), time to the new orbit after the switch (|y - f| < 1e-3 rad from then on),
the largest tracking error over the last 10 s, whether every sample stays inside the
position limits, and microseconds per step (the median over the run, from Python for all
three).
"""

from __future__ import annotations

import platform
import time

import numpy as np

from cpgtool import Gains, JointLimits, Motion, OnlineCPG

DT, DURATION, SWITCH, PERIOD = 1e-3, 40.0, 20.0, 8.0
BOUND, SPEED, ACCELERATION, JERK = 1.2, 1.0, 1.0, 20.0
AMPLITUDE = 0.6
TOLERANCE = 1e-3


def reference(n: int) -> tuple[Motion, Motion]:
    """A circle and a figure eight on n joints (n = 2: the plane's; more: phase-shifted)."""
    shift = 2 * np.pi * np.arange(n) / n if n > 2 else np.array([0.0, np.pi / 2])
    a = np.zeros((n, 2))
    b = np.zeros((n, 2))
    a[:, 0], b[:, 0] = AMPLITUDE * np.sin(shift), AMPLITUDE * np.cos(shift)
    circle = Motion.fourier("circle", PERIOD, np.zeros(n), a, b)
    a8, b8 = np.zeros((n, 2)), np.zeros((n, 2))
    even = np.arange(n) % 2 == 0
    # even joints: sin(w t + shift); odd joints: 0.5 sin(2 w t + shift)
    a8[even, 0], b8[even, 0] = AMPLITUDE * np.sin(shift[even]), AMPLITUDE * np.cos(shift[even])
    a8[~even, 1] = 0.5 * AMPLITUDE * np.sin(shift[~even])
    b8[~even, 1] = 0.5 * AMPLITUDE * np.cos(shift[~even])
    return circle, Motion.fourier("eight", PERIOD, np.zeros(n), a8, b8)


def target(t: float, circle: Motion, eight: Motion):
    motion = circle if t < SWITCH else eight
    f, df, ddf = motion.evaluate([t], PERIOD)
    return f[0], df[0], ddf[0]


def run_cpgtool(n: int, a_max: float | None):
    lim = JointLimits(-BOUND * np.ones(n), BOUND * np.ones(n), SPEED * np.ones(n))
    circle, eight = reference(n)
    gains = Gains(15.0, 10.0, 25.0, 0.0, a_max=a_max, n=n)
    cpg = OnlineCPG(lim, gains, circle, PERIOD, y0=np.zeros(n), ydot0=np.zeros(n))
    steps = int(round(DURATION / DT))
    Y, V, A, cost = np.empty((steps, n)), np.empty((steps, n)), np.empty((steps, n)), []
    for k in range(steps):
        if k == int(round(SWITCH / DT)):
            cpg.switch(eight, PERIOD)
        t0 = time.perf_counter()
        Y[k], V[k], A[k] = cpg.step(DT, acceleration=True)
        cost.append(time.perf_counter() - t0)
    return Y, V, A, cost


def run_ruckig(n: int):
    from ruckig import InputParameter, OutputParameter, Result, Ruckig

    circle, eight = reference(n)
    otg, inp, out = Ruckig(n, DT), InputParameter(n), OutputParameter(n)
    inp.current_position, inp.current_velocity = np.zeros(n), np.zeros(n)
    inp.current_acceleration = np.zeros(n)
    inp.max_velocity = SPEED * np.ones(n)
    inp.max_acceleration = ACCELERATION * np.ones(n)
    inp.max_jerk = JERK * np.ones(n)
    inp.min_position, inp.max_position = -BOUND * np.ones(n), BOUND * np.ones(n)
    steps = int(round(DURATION / DT))
    Y, V, A, cost = np.empty((steps, n)), np.empty((steps, n)), np.empty((steps, n)), []
    for k in range(steps):
        f, df, ddf = target((k + 1) * DT, circle, eight)
        inp.target_position, inp.target_velocity, inp.target_acceleration = f, df, ddf
        t0 = time.perf_counter()
        result = otg.update(inp, out)
        cost.append(time.perf_counter() - t0)
        if result not in (Result.Working, Result.Finished):
            raise RuntimeError(f"Ruckig: {result} at step {k}")
        Y[k], V[k], A[k] = out.new_position, out.new_velocity, out.new_acceleration
        out.pass_to_input(inp)
    return Y, V, A, cost


def figures(n: int, Y, V, A, cost):
    circle, eight = reference(n)
    t = DT * np.arange(1, Y.shape[0] + 1)
    ref = np.vstack([target(tk, circle, eight)[0] for tk in t])
    err = np.abs(Y - ref).max(axis=1)
    after = t >= SWITCH
    off = np.where(after & (err >= TOLERANCE))[0]
    if off.size == 0:
        orbit = "0.0 s"
    elif off[-1] + 1 < t.size:
        orbit = f"{t[off[-1] + 1] - SWITCH:.2f} s"
    else:
        orbit = f"not within {DURATION - SWITCH:g} s"
    jerk = np.abs(np.diff(A, axis=0)).max() / DT
    inside = bool(np.all(np.abs(Y) < BOUND))
    return (
        np.abs(V).max() / SPEED,
        np.abs(A).max() / ACCELERATION,
        jerk,
        orbit,
        float(err[t >= DURATION - 10.0].max()),
        "yes" if inside else "no",
        1e6 * float(np.median(cost)),
    )


def main():
    try:
        import ruckig
    except ImportError:
        raise SystemExit("this benchmark needs Ruckig: pip install 'cpgtool[bench]'") from None
    print(
        f"circle then figure eight at {SWITCH:g} s, 1 kHz for {DURATION:g} s; limits: "
        f"|y| < {BOUND} rad, |ydot| < {SPEED} rad/s, |yddot| < {ACCELERATION} rad/s^2 "
        f"(Ruckig {ruckig.__version__}: jerk {JERK} rad/s^3); "
        f"{platform.processor() or platform.machine()}"
    )
    print(
        "| joints | generator | peak speed / limit | peak acceleration / limit | "
        "peak jerk (rad/s^3) | time to the new orbit | error, last 10 s (rad) | "
        "position limits held | us per step |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for n in (2, 7):
        for label, run in (
            ("cpgtool eq. 11 (baseline)", lambda n=n: run_cpgtool(n, None)),
            ("cpgtool bounded acceleration", lambda n=n: run_cpgtool(n, ACCELERATION)),
            ("Ruckig", lambda n=n: run_ruckig(n)),
        ):
            speed, acc, jerk, orbit, late, inside, us = figures(n, *run())
            print(
                f"| {n} | {label} | {speed:.3f} | {acc:.3f} | {jerk:.1f} | {orbit} | "
                f"{late:.2e} | {inside} | {us:.1f} |"
            )


if __name__ == "__main__":
    main()
