"""A sweep planned before anything runs: the grid file read and checked (every cell: gains,
period scale, playability), its runs listed and keyed by the SHA-256 of their inputs, its cost
estimated."""

from __future__ import annotations

import hashlib
import itertools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cpgtool.core.conditions import require_playable
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.oscillator import uses_relaxed_psi, variant_for
from cpgtool.files.fields import Fields
from cpgtool.files.input_files import read_toml
from cpgtool.library.store import canonical_json
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.sweep_batch import scaled_timeline, spec_gains

PARAMETERS = ("B", "K", "D", "gamma", "p", "period_scale")
#: A sweep of more runs than this needs confirming (``--yes``, ``confirmed=True``).
CONFIRM_RUNS = 10_000
#: No sweep plans more runs than this (their inputs alone would fill gigabytes).
MAX_RUNS = 2_000_000
#: Measured cost of one batched RK4 step of one run (core-seconds, iiwa, 2 cores): the basis
#: of the time estimate shown before a large sweep (``benchmarks/sweep.py``).
BATCHED_STEP_SECONDS = 3.6e-6
#: Measured cost of one second of schedule of one single-engine (CVODES) run (core-seconds).
SINGLE_SECOND_SECONDS = 3.5e-4
MAX_WORKERS = 1024
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx", "inproc")
GRID_KEYS = {
    "seed",
    "runs",
    "samples",
    "initial_states",
    "initial_fraction",
    "batch",
    "dt",
    "convergence_tolerance",
    "parameters",
    "engine",
    "tolerance",
}
#: The sweep engines: batches of fixed-step RK4 columns, each run on CVODES at the schedule's
#: tolerances, or each run on the compiled Dormand-Prince engine at the grid's tolerance.
ENGINES = ("batched", "single", "adaptive")
#: Measured cost of one second of schedule of one adaptive (Dormand-Prince, tolerance 1e-6)
#: run with its outputs (core-seconds, iiwa).
ADAPTIVE_SECOND_SECONDS = 2.0e-4


@dataclass
class SweepSettings:
    seed: int = 0
    runs: str = "grid"
    samples: int = 10
    initial_states: int = 0
    initial_fraction: float = 0.95
    batch: int = 64
    dt: float = 0.005
    convergence_tolerance: float = 1e-3
    engine: str = "batched"
    #: rtol = atol of the adaptive engine
    tolerance: float = 1e-6


@dataclass
class SweepPlan:
    schedule_path: Path
    settings: SweepSettings
    specs: list[dict]
    inputs_sha256: str


def _values(f: Fields, key: str, mode: str, rng, n_points: int):
    if not f.has(key):
        return None
    v = f.vector(key, None)
    if v.size == 0:
        raise f.error("expected one or more values (leave the key out for the schedule's)", key)
    if mode == "random":
        if v.size == 1:
            return np.full(n_points, v[0])
        if v.size != 2 or v[1] < v[0]:
            raise f.error("random sampling needs [low, high] (or one fixed value)", key)
        return rng.uniform(v[0], v[1], n_points)
    return v


def check_workers(workers: int | None) -> int:
    """The number of local processes: ``workers`` or the cores; a located error if absurd."""
    if workers is None:
        return os.cpu_count() or 1
    if (
        isinstance(workers, bool)
        or not isinstance(workers, int)
        or not (1 <= workers <= MAX_WORKERS)
    ):
        raise CpgtoolError(
            f"must be a whole number from 1 to {MAX_WORKERS}, got {workers!r}", field="--workers"
        )
    return workers


def check_scheduler(address: str) -> str:
    """A Dask scheduler address ``SCHEME://HOST:PORT``; a located error otherwise."""
    from urllib.parse import urlsplit

    parts = urlsplit(address)
    try:
        port = parts.port
    except ValueError:
        port = None
    if (
        parts.scheme not in SCHEDULER_SCHEMES
        or not parts.hostname
        or (parts.scheme != "inproc" and port is None)
    ):
        raise CpgtoolError(
            f"expected SCHEME://HOST:PORT with SCHEME one of "
            f"{', '.join(SCHEDULER_SCHEMES)}, got {address!r}",
            field="--scheduler",
        )
    return address


def estimated_seconds(runs: int, sched: Schedule, settings: SweepSettings, workers: int) -> float:
    """A rough wall time of ``runs`` runs on ``workers`` processes, from measured costs."""
    if settings.engine == "batched":
        per_run = sched.duration / settings.dt * BATCHED_STEP_SECONDS * sched.library.limits.n / 7
    elif settings.engine == "adaptive":
        per_run = sched.duration * ADAPTIVE_SECOND_SECONDS
    else:
        per_run = sched.duration * SINGLE_SECOND_SECONDS
    return runs * per_run / max(workers, 1)


def _duration_text(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def plan_sweep(
    schedule_path: str | Path,
    grid_path: str | Path,
    *,
    confirmed: bool = True,
    workers: int | None = None,
) -> SweepPlan:
    """Read the schedule and the grid; list every run's inputs (seeded, deterministic).

    A sweep of more than :data:`CONFIRM_RUNS` runs is refused unless ``confirmed`` (the error
    gives the run count and an estimated time); more than :data:`MAX_RUNS` always is."""
    schedule_path, grid_path = Path(schedule_path), Path(grid_path)
    sched = Schedule.load(schedule_path)
    table, _ = read_toml(grid_path)
    f = Fields(table, grid_path)
    f.reject_unknown(GRID_KEYS)
    s = SweepSettings(
        seed=f.integer("seed", 0, minimum=0),
        runs=f.string("runs", "grid"),
        samples=f.integer("samples", 10, minimum=1, maximum=MAX_RUNS),
        initial_states=f.integer("initial_states", 0, minimum=0, maximum=MAX_RUNS),
        initial_fraction=f.number("initial_fraction", 0.95, positive=True),
        batch=f.integer("batch", 64, minimum=1, maximum=4096),
        dt=f.number("dt", 0.005, minimum=1e-6, maximum=1.0),
        convergence_tolerance=f.number(
            "convergence_tolerance", sched.convergence_tolerance, positive=True, maximum=1.0
        ),
        engine=f.string("engine", "batched"),
        tolerance=f.number("tolerance", 1e-6, minimum=1e-12, maximum=1e-3),
    )
    if s.engine not in ENGINES:
        raise f.error(f"engine is {', '.join(ENGINES)}, got {s.engine!r}", "engine")
    if f.has("tolerance") and s.engine != "adaptive":
        raise f.error('only the adaptive engine has a tolerance (engine = "adaptive")', "tolerance")
    for i, seg in enumerate(sched.segments):
        ends = seg.blend_end * sched.sample_rate
        if s.engine == "batched" and seg.blend > 0 and abs(ends - round(ends)) > 1e-6:
            raise f.error(
                f"the blend of segment[{i}] ends at {seg.blend_end:g} s, between "
                f"the schedule's output samples: the batched engine switches on "
                f'them (set engine = "single")',
                "engine",
            )
    if s.runs not in ("grid", "random"):
        raise f.error(f"runs is grid or random, got {s.runs!r}", "runs")
    if s.initial_fraction >= 1:
        raise f.error("must be below 1 (states strictly inside the bounds)", "initial_fraction")
    steps = 1.0 / (sched.sample_rate * s.dt)
    if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
        raise f.error(f"dt must divide the output interval 1/{sched.sample_rate:g} s", "dt")
    rng = np.random.default_rng(s.seed)
    params = f.subtable("parameters", {})
    params.reject_unknown(set(PARAMETERS))
    g = sched.gains
    base = {**g.to_dict(), "period_scale": 1.0}
    points_count = (
        s.samples
        if s.runs == "random"
        else int(
            np.prod(
                [params.vector(k, None).size or 1 if params.has(k) else 1 for k in PARAMETERS],
                dtype=float,
            )
        )
    )
    count = points_count * max(s.initial_states, 1)
    if count > MAX_RUNS:
        raise f.error(
            f"{count} runs: more than the {MAX_RUNS} a sweep may plan",
            "samples" if s.runs == "random" else "runs",
        )
    if count > CONFIRM_RUNS and not confirmed:
        wall = estimated_seconds(count, sched, s, check_workers(workers))
        raise f.error(
            f"{count} runs, about {_duration_text(wall)} on "
            f"{check_workers(workers)} processes: pass --yes (confirmed=True) to run "
            "them",
            "runs",
        )
    axes = {k: _values(params, k, s.runs, rng, s.samples) for k in PARAMETERS}
    if s.runs == "grid":
        names = [k for k in PARAMETERS if axes[k] is not None]
        points = [
            dict(zip(names, map(float, combo), strict=True))
            for combo in itertools.product(*(axes[k] for k in names))
        ]
    else:
        points = [
            {k: float(axes[k][i]) for k in PARAMETERS if axes[k] is not None}
            for i in range(s.samples)
        ]
    lim = sched.library.limits
    specs = []
    relaxed_by_variant: dict[str, bool] = {}
    checked_cells: set[tuple] = set()
    for point in points:  # every cell checked before the first run
        spec = {**base, **point}
        if not (np.isfinite(spec["period_scale"]) and spec["period_scale"] > 0):
            raise CpgtoolError(
                f"must be positive, got {spec['period_scale']:g} (grid point {point})",
                file=str(grid_path),
                field="parameters.period_scale",
            )
        try:
            gains = spec_gains(spec, lim.n)
        except CpgtoolError as err:
            raise CpgtoolError(
                f"{err.message} (grid point {point})",
                file=str(grid_path),
                field=f"parameters.{(err.field or '').split('.')[-1]}",
            ) from None
        problems = gains.problems()
        if problems:
            field, message = problems[0]
            raise CpgtoolError(
                f"{message} (grid point {point})",
                file=str(grid_path),
                field=f"parameters.{field.split('.')[-1]}",
            )
        variant = variant_for(gains)
        if variant not in relaxed_by_variant:
            relaxed_by_variant[variant] = uses_relaxed_psi(variant)
        a_max = gains.for_joints(lim.n).a_max
        # the check depends on the motion, its period, the variant's psi and a_max only: a
        # sweep over gains checks each of them once, not once a cell
        cell = (
            spec["period_scale"],
            relaxed_by_variant[variant],
            None if a_max is None else tuple(np.asarray(a_max, dtype=float).ravel()),
        )
        try:  # the periods the cell plays: a timeline that refuses the scale, or a motion
            if cell not in checked_cells:
                for i, seg in enumerate(scaled_timeline(sched, spec["period_scale"]).segments):
                    require_playable(
                        seg.motion,
                        lim,
                        seg.period,
                        relaxed=relaxed_by_variant[variant],
                        field=f"segment[{i}]",
                        a_max=a_max,
                    )
                checked_cells.add(cell)
        except CpgtoolError as err:
            raise CpgtoolError(
                f"{err.message} (grid point {point})",
                file=str(grid_path),
                field="parameters.period_scale",
            ) from None
        states = (
            [None]
            if s.initial_states == 0
            else [
                (
                    lim.center + lim.half_range * rng.uniform(-1, 1, lim.n) * s.initial_fraction,
                    lim.velocity * rng.uniform(-1, 1, lim.n) * s.initial_fraction,
                )
                for _ in range(s.initial_states)
            ]
        )
        for st in states:
            run = dict(spec)
            if st is not None:
                run["y0"], run["ydot0"] = st[0].tolist(), st[1].tolist()
            specs.append(run)
    digest = hashlib.sha256()
    for h in sorted(sched.input_hashes().values()):
        digest.update(h.encode())
    inputs = digest.hexdigest()
    for i, run in enumerate(specs):
        run["run"] = i
        run["key"] = hashlib.sha256(
            canonical_json(
                {
                    "inputs": inputs,
                    "dt": s.dt,
                    "tol": s.convergence_tolerance,
                    # the batched and single engines agree to the stated tolerances and
                    # share their keys (as before the adaptive engine); its rows are its own
                    **(
                        {"engine": s.engine, "tolerance": s.tolerance}
                        if s.engine == "adaptive"
                        else {}
                    ),
                    **{k: v for k, v in run.items() if k != "run"},
                }
            ).encode()
        ).hexdigest()[:24]
    return SweepPlan(schedule_path.resolve(), s, specs, inputs)
