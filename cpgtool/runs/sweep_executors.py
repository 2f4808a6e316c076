"""Where a sweep's batches run: in this process, in local worker processes (ended with their
parent), or on a Dask cluster; and the single-run reference engine (:func:`run_single`)."""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.initial_state import state_from_robot
from cpgtool.core.oscillator import variant_for
from cpgtool.runs.convergence import time_to_converge
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.sweep_batch import gain_cells, run_batch, scaled_timeline, spec_gains
from cpgtool.runs.sweep_plan import SweepPlan, SweepSettings

#: The outputs a metrics row reads (the others, V's and W's rates above all, cost most).
ROW_OUTPUTS = ("y", "ydot", "yddot", "bound_distance", "f")


def batches_of(specs: list[dict], size: int) -> list[list[dict]]:
    groups: dict[str, list[dict]] = {}
    for r in specs:
        groups.setdefault(variant_for(spec_gains(r, None)), []).append(r)
    out = []
    for group in groups.values():
        out += [group[i : i + size] for i in range(0, len(group), size)]
    return out


def run_specs(schedule_path: str, settings: SweepSettings, specs: list[dict]) -> list[dict]:
    """One unit of work: a batch (``engine = "batched"``), or runs one after the other on
    CVODES (``"single"``) or the compiled Dormand-Prince engine (``"adaptive"``)."""
    if settings.engine == "single":
        return [run_single(schedule_path, settings, spec) for spec in specs]
    if settings.engine == "adaptive":
        return run_adaptive(schedule_path, settings, specs)
    return run_batch(schedule_path, settings, specs)


def execute(plan: SweepPlan, batches, scheduler, workers):
    args = [(str(plan.schedule_path), plan.settings, b) for b in batches]
    yield from execute_calls(run_specs, args, scheduler, workers)


def execute_calls(function, args: list[tuple], scheduler, workers):
    """Yield ``function(*a)`` for each ``a`` of ``args`` as they finish: here, in ``workers``
    local processes, or on the Dask cluster at ``scheduler``. Ctrl-C stops every worker at
    once."""
    if not args:
        return
    if scheduler:
        try:
            from distributed import Client
            from distributed import as_completed as dask_completed
        except ImportError:
            raise CpgtoolError(
                "the Dask scheduler needs the 'distributed' package (pip install 'cpgtool[sweep]')",
                field="--scheduler",
            ) from None
        try:
            client = Client(scheduler, timeout=10)
        except OSError as err:
            raise CpgtoolError(
                f"cannot reach the Dask scheduler ({err})", field="--scheduler"
            ) from None
        with client:
            futures = [client.submit(function, *a, pure=False) for a in args]
            for fut in dask_completed(futures):
                yield fut.result()
        return
    if workers == 1 or len(args) == 1:
        for a in args:
            yield function(*a)
        return
    pool = ProcessPoolExecutor(max_workers=min(workers, len(args)), initializer=_end_with_parent)
    try:
        for fut in as_completed([pool.submit(function, *a) for a in args]):
            yield fut.result()
    except BaseException:
        # Ctrl-C or a failed batch: stop every worker now, not after the running batches
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _end_with_parent() -> None:
    """In a worker: receive SIGTERM when the parent process dies (Linux), so that a killed
    sweep leaves no orphan computing; Ctrl-C is the parent's to handle. The workers already
    take every core: each computes its outputs in one thread (CPGTOOL_THREADS)."""
    import os
    import signal

    os.environ["CPGTOOL_THREADS"] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_single(schedule_path: str, settings: SweepSettings, spec: dict) -> dict:
    """The same metrics row as :func:`run_batch`, from one run of the single-run engine
    (adaptive CVODES on the schedule's output grid): the reference the batches are held to."""
    from cpgtool.engine.integrator import Integrator

    sched = Schedule.load(schedule_path)
    lib = sched.library
    integ = Integrator(lib.limits, spec_gains(spec, lib.limits.n), lib.max_harmonics)
    return _row(sched, integ, settings, spec, "cvodes", sched.rtol, sched.atol)


def run_adaptive(schedule_path: str, settings: SweepSettings, specs: list[dict]) -> list[dict]:
    """Metrics rows of runs one after the other on the compiled Dormand-Prince engine at the
    grid's tolerance: the schedule loaded once, each motion checked playable once."""
    from cpgtool.engine.integrator import Integrator

    sched = Schedule.load(schedule_path)
    lib = sched.library
    base = Integrator(lib.limits, sched.gains, lib.max_harmonics)
    tol = settings.tolerance
    rows = []
    for spec in specs:
        integ = base.with_gains(spec_gains(spec, lib.limits.n))
        rows.append(_row(sched, integ, settings, spec, "dopri5", tol, tol))
    return rows


def _row(sched, integ, settings, spec, method: str, rtol: float, atol: float) -> dict:
    """One run's metrics row: on ``integ`` (its gains the spec's) by ``method``."""
    lim = sched.library.limits
    x0 = (
        state_from_robot(spec["y0"], spec["ydot0"], lim, a_max=sched.gains.a_max)
        if "y0" in spec
        else sched.x0
    )
    tr = integ.run(
        scaled_timeline(sched, spec["period_scale"]),
        x0,
        sched.times,
        method=method,
        rtol=rtol,
        atol=atol,
        dt=1.0 / sched.step_rate,  # dopri5's guarded stretches step as the schedule says
        outputs=ROW_OUTPUTS,
    )
    err = np.abs(tr.y - tr.f).max(axis=1)
    row = {
        "run": spec["run"],
        "key": spec["key"],
        "variant": tr.variant,
        "finite": bool(np.all(np.isfinite(tr.y))),
        **gain_cells(spec),
        "period_scale": spec["period_scale"],
        "y0": json.dumps(spec.get("y0")),
        "ydot0": json.dumps(spec.get("ydot0")),
        "closest_bound_distance_rad": float(tr.bound_distance.min()),
        "speed_margin_rad_s": float((lim.velocity - np.abs(tr.ydot)).min()),
        "peak_acceleration_rad_s2": float(np.abs(tr.yddot).max()),
        "final_phi_minus_t": float(tr.phi[-1] - tr.t[-1]),
        "method": method,
        "dt": np.nan,
        "rk4_steps": 0,
        "batch_columns": 1,
        "cvodes_steps": int(tr.stats["steps"]) if method == "cvodes" else 0,
        "dopri5_steps": int(tr.stats["steps"]) if method == "dopri5" else 0,
    }
    tol = settings.convergence_tolerance
    for i, seg in enumerate(tr.segments):
        idx = np.flatnonzero(tr.segment == i)
        row[f"converge_time_s_{i}"] = time_to_converge(tr.t[idx], err[idx], tol, seg.start)
    return row
