"""Sweep benchmark: runs per second for 1000 runs of the iiwa schedule (120 s each), from
random initial states, printed as a table (run: python benchmarks/sweep.py [RUNS]).

Rows: the serial single-run engine (CVODES, one run after the other, on a subset and scaled),
the batched RK4 integrator in local processes (all cores), single CVODES runs and the adaptive
engine (compiled Dormand-Prince, tolerance 1e-6) in local processes, and the batches on a Dask
LocalCluster on the loopback interface. Each row is a whole ``run_sweep``: planning, the runs,
the table and the figure.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from cpgtool.runs.sweep import run_sweep
from cpgtool.runs.sweep_executors import run_single
from cpgtool.runs.sweep_plan import plan_sweep

ROOT = Path(__file__).resolve().parents[1]
SCHEDULE = ROOT / "experiments" / "iiwa_rehab_instant.toml"


def grid_file(folder: Path, runs: int, engine: str = "batched") -> Path:
    path = folder / f"grid_{engine}.toml"
    path.write_text(f"""
engine = "{engine}"
seed = 11
runs = "random"
samples = {runs}
initial_states = 1
initial_fraction = 0.95
batch = 50
dt = 0.005
[parameters]
gamma = [0.0, 20.0]
""")
    return path


def main():
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    serial_subset = min(runs, 40)
    cores = os.cpu_count() or 1
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        grid = grid_file(tmp, runs)
        plan = plan_sweep(SCHEDULE, grid)
        run_single(str(plan.schedule_path), plan.settings, plan.specs[0])  # compile / load
        t0 = time.perf_counter()
        for spec in plan.specs[:serial_subset]:
            run_single(str(plan.schedule_path), plan.settings, spec)
        serial = (time.perf_counter() - t0) / serial_subset
        rows.append(
            (
                f"serial single-run engine (CVODES; {serial_subset} runs timed)",
                runs * serial,
                1 / serial,
            )
        )
        warm = tmp / "warm"
        warm.mkdir()
        run_sweep(SCHEDULE, grid_file(warm, 2), warm / "out", workers=1)  # compile the batch
        t0 = time.perf_counter()
        run_sweep(SCHEDULE, grid, tmp / "local", workers=cores)
        local = time.perf_counter() - t0
        rows.append((f"batched RK4, {cores} local processes", local, runs / local))
        t0 = time.perf_counter()
        run_sweep(SCHEDULE, grid_file(tmp, runs, "single"), tmp / "single", workers=cores)
        single = time.perf_counter() - t0
        rows.append((f"single-run CVODES, {cores} local processes", single, runs / single))
        warm_adaptive = tmp / "warm_adaptive"
        warm_adaptive.mkdir()
        run_sweep(  # compile the adaptive engine's row outputs
            SCHEDULE, grid_file(warm_adaptive, 2, "adaptive"), warm_adaptive / "out", workers=1
        )
        t0 = time.perf_counter()
        run_sweep(SCHEDULE, grid_file(tmp, runs, "adaptive"), tmp / "adaptive", workers=cores)
        adaptive = time.perf_counter() - t0
        rows.append(
            (
                f"adaptive (compiled dopri5, 1e-6), {cores} local processes",
                adaptive,
                runs / adaptive,
            )
        )
        from distributed import LocalCluster

        with LocalCluster(
            n_workers=cores, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
        ) as cluster:
            t0 = time.perf_counter()
            run_sweep(SCHEDULE, grid, tmp / "dask", scheduler=cluster.scheduler_address)
            dask = time.perf_counter() - t0
        rows.append((f"batched RK4, Dask LocalCluster ({cores} workers)", dask, runs / dask))
    print(
        f"sweep benchmark: {runs} runs of {SCHEDULE.name} (120 s each, 100 Hz output), "
        f"{cores} cores"
    )
    head = f"{'engine':<58}{'time for all (s)':>17}{'runs/s':>9}"
    print(head)
    print("-" * len(head))
    for name, total, rate in rows:
        print(f"{name:<58}{total:>17.1f}{rate:>9.1f}")


if __name__ == "__main__":
    main()
