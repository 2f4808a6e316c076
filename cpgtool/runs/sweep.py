"""``cpgtool sweep``: parameter sweeps of one schedule, batched, parallel, resumable.

A grid file (TOML, see ``docs/sweep_format.md``) spans gains, gamma, p, a period scale and
random initial states. Every run is keyed by a hash of its inputs (schedule and library
hashes, parameters, initial state, step); finished runs are appended to
``DIR/runs.partial.jsonl`` as they complete, so an interrupted sweep resumes where it stopped
and computes no run twice. At the end ``DIR/runs.parquet`` and ``DIR/runs.csv`` hold one tidy
row per run, in run order, with summary figures beside them.

Runs are integrated in batches of N columns by :class:`cpgtool.engine.batch.BatchIntegrator` (fixed
step RK4 in generated C), batches spread over local processes (all cores by default) or over a
Dask distributed cluster (``scheduler=ADDRESS``).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import shutil
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cpgtool.core.atomic_files import atomic_path, storage_error
from cpgtool.core.conditions import require_playable
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.fields import Fields
from cpgtool.core.initial_state import state_from_robot
from cpgtool.core.input_files import check_input_file, read_text, read_toml
from cpgtool.core.oscillator import uses_relaxed_psi, variant_for
from cpgtool.core.output_paths import MARKER, check_output_folder, claim_folder, output_lock
from cpgtool.core.tables import write_table
from cpgtool.library.store import canonical_json
from cpgtool.runs.convergence import time_to_converge
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.sweep_batch import gain_cells, run_batch, scaled_timeline, spec_gains

PARAMETERS = ("B", "K", "D", "gamma", "p", "period_scale")
COLUMNS = (
    "run",
    "key",
    "B",
    "K",
    "D",
    "gamma",
    "p",
    "period_scale",
    "variant",
    "y0",
    "ydot0",
    "finite",
    "closest_bound_distance_rad",
    "peak_speed_over_limit_rad_s",
    "peak_acceleration_rad_s2",
    "final_phi_minus_t",
    "method",
    "dt",
    "rk4_steps",
    "batch_columns",
    "cvodes_steps",
)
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
}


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
        return None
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
    )
    if s.engine not in ("batched", "single"):
        raise f.error(f"engine is batched or single, got {s.engine!r}", "engine")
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
        for i, seg in enumerate(scaled_timeline(sched, spec["period_scale"]).segments):
            try:
                require_playable(
                    seg.motion,
                    lim,
                    seg.period,
                    relaxed=relaxed_by_variant[variant],
                    field=f"segment[{i}]",
                )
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
                    **{k: v for k, v in run.items() if k != "run"},
                }
            ).encode()
        ).hexdigest()[:24]
    return SweepPlan(schedule_path.resolve(), s, specs, inputs)


def _batches(specs: list[dict], size: int) -> list[list[dict]]:
    groups: dict[str, list[dict]] = {}
    for r in specs:
        groups.setdefault(variant_for(spec_gains(r, None)), []).append(r)
    out = []
    for group in groups.values():
        out += [group[i : i + size] for i in range(0, len(group), size)]
    return out


def run_sweep(
    schedule_path: str | Path,
    grid_path: str | Path,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    confirmed: bool = False,
    progress: Callable[[str], None] | None = None,
) -> pd.DataFrame:
    """Plan, run what is not done yet, and write runs.parquet and runs.csv (the figures are
    :func:`cpgtool.reports.sweep_report.sweep_report`'s). One sweep writes in ``out`` at a
    time (a lock); a run whose output is not finite has no convergence time."""
    workers = check_workers(workers)
    if scheduler is not None:
        check_scheduler(scheduler)
    out = check_output_folder(out)
    plan = plan_sweep(schedule_path, grid_path, confirmed=confirmed, workers=workers)
    created = not os.path.lexists(out)
    with output_lock(out):
        try:
            claim_folder(out, "sweep")
            return _run_plan(plan, out, scheduler, workers, progress)
        except BaseException as err:
            if created:  # a folder of this sweep with no finished run in it
                _remove_if_nothing_done(out)
            located = storage_error(err, out) if isinstance(err, OSError) else None
            if located is None:
                raise
            raise located from None


def _remove_if_nothing_done(out: Path) -> None:
    """Remove the folder this sweep made when it holds nothing but the marker and an empty
    journal (a full disk or Ctrl-C before the first batch finished): nothing to resume."""
    journal = out / "runs.partial.jsonl"
    try:
        names = set(os.listdir(out))
        empty = not journal.exists() or journal.stat().st_size == 0
    except OSError:
        return
    if empty and names <= {MARKER, f".{MARKER}.part", journal.name}:
        shutil.rmtree(out, ignore_errors=True)


def _finished_rows(out: Path) -> list[dict]:
    """The rows of a finished sweep's ``runs.parquet`` (as the journal holds them), or none
    where there is no readable one."""
    path = out / "runs.parquet"
    if not path.is_file():
        return []
    try:
        check_input_file(path, "parquet")
        table = pd.read_parquet(path)
    except (CpgtoolError, OSError, ValueError, TypeError, KeyError):
        return []
    return [
        {k: (v.item() if isinstance(v, np.generic) else v) for k, v in row.items()}
        for row in table.to_dict("records")
    ]


def _resumed_rows(out: Path, plan: SweepPlan) -> tuple[dict[str, dict], int]:
    """The rows of an earlier sweep into ``out`` that belong to this plan and are whole: those
    of its ``runs.parquet`` (a finished sweep) and of ``runs.partial.jsonl`` (an interrupted
    one). A row cut by an interruption, damaged, or of other inputs is dropped and its run
    computed again."""
    keys = {r["key"] for r in plan.specs}
    nseg = None
    done: dict[str, dict] = {}
    dropped = 0
    partial = out / "runs.partial.jsonl"
    lines: list[str | dict] = []
    try:
        if partial.is_file():
            lines += read_text(partial, "jsonl").splitlines()
    except CpgtoolError:
        pass
    for line in [*_finished_rows(out), *lines]:
        if isinstance(line, dict):
            row = line
        else:
            try:
                row = json.loads(line)
            except (json.JSONDecodeError, RecursionError):
                dropped += 1
                continue
        if not _whole_row(row, keys):
            dropped += 1
            continue
        conv = sorted(k for k in row if k.startswith("converge_time_s_"))
        if nseg is None:
            nseg = len(conv)
        if len(conv) != nseg:
            dropped += 1
            continue
        done[row["key"]] = row
    if partial.is_file():
        with atomic_path(partial) as tmp:
            tmp.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in done.values()))
    return done, dropped


def _whole_row(row, keys: set[str]) -> bool:
    if not isinstance(row, dict) or row.get("key") not in keys:
        return False
    if any(c not in row for c in COLUMNS):
        return False
    if not isinstance(row["finite"], bool) or not isinstance(row["run"], int):
        return False
    numeric = (
        "closest_bound_distance_rad",
        "peak_speed_over_limit_rad_s",
        "peak_acceleration_rad_s2",
        "final_phi_minus_t",
    )
    return all(isinstance(row[c], int | float) and not isinstance(row[c], bool) for c in numeric)


def _run_plan(plan: SweepPlan, out: Path, scheduler, workers, progress) -> pd.DataFrame:
    partial = out / "runs.partial.jsonl"
    done, dropped = _resumed_rows(out, plan)
    todo = [r for r in plan.specs if r["key"] not in done]
    if progress:
        progress(
            f"{len(plan.specs)} runs, {len(plan.specs) - len(todo)} already done, "
            f"{len(todo)} to run"
        )
        if dropped:
            progress(f"  ({dropped} cut, damaged or foreign lines of {partial.name} dropped)")
    batches = _batches(todo, plan.settings.batch)
    total = len(todo)
    finished = 0
    with open(partial, "a", encoding="utf-8") if todo else open(os.devnull, "w") as log:
        for rows in _execute(plan, batches, scheduler, workers):
            for row in rows:
                log.write(json.dumps(row, sort_keys=True) + "\n")
                done[row["key"]] = row
            log.flush()
            os.fsync(log.fileno())
            finished += len(rows)
            if progress:
                progress(f"  {finished}/{total} runs")
    table = pd.DataFrame([done[r["key"]] for r in plan.specs]).sort_values("run")
    conv = sorted(
        (c for c in table.columns if c.startswith("converge_time_s_")),
        key=lambda c: int(c.rsplit("_", 1)[1]),
    )
    table = table[[c for c in COLUMNS if c in table.columns] + conv].reset_index(drop=True)
    table.loc[~table["finite"].astype(bool), conv] = np.nan
    with atomic_path(out / "runs.parquet") as tmp:
        table.to_parquet(tmp, index=False)
    write_table(table, out / "runs.csv")
    partial.unlink(missing_ok=True)  # every row is in runs.parquet now: the journal is done
    return table


def run_specs(schedule_path: str, settings: SweepSettings, specs: list[dict]) -> list[dict]:
    """One unit of work: a batch (``engine = "batched"``) or single adaptive runs."""
    if settings.engine == "single":
        return [run_single(schedule_path, settings, spec) for spec in specs]
    return run_batch(schedule_path, settings, specs)


def _execute(plan: SweepPlan, batches, scheduler, workers):
    args = [(str(plan.schedule_path), plan.settings, b) for b in batches]
    if not args:
        return
    if scheduler:
        try:
            from distributed import Client
            from distributed import as_completed as dask_completed
        except ImportError:
            raise CpgtoolError(
                "the Dask scheduler needs the 'distributed' package (pip install cpgtool[cluster])",
                field="--scheduler",
            ) from None
        try:
            client = Client(scheduler, timeout=10)
        except OSError as err:
            raise CpgtoolError(
                f"cannot reach the Dask scheduler ({err})", field="--scheduler"
            ) from None
        with client:
            futures = [client.submit(run_specs, *a, pure=False) for a in args]
            for fut in dask_completed(futures):
                yield fut.result()
        return
    if workers == 1 or len(args) == 1:
        for a in args:
            yield run_specs(*a)
        return
    pool = ProcessPoolExecutor(max_workers=min(workers, len(args)), initializer=_end_with_parent)
    try:
        for fut in as_completed([pool.submit(run_specs, *a) for a in args]):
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
    sweep leaves no orphan computing; Ctrl-C is the parent's to handle."""
    import signal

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
    lim = lib.limits
    g = spec_gains(spec, lim.n)
    x0 = state_from_robot(spec["y0"], spec["ydot0"], lim) if "y0" in spec else sched.x0
    integ = Integrator(lim, g, lib.max_harmonics)
    tr = integ.run(
        scaled_timeline(sched, spec["period_scale"]),
        x0,
        sched.times,
        rtol=sched.rtol,
        atol=sched.atol,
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
        "peak_speed_over_limit_rad_s": float((np.abs(tr.ydot) - lim.velocity).max()),
        "peak_acceleration_rad_s2": float(np.abs(tr.yddot).max()),
        "final_phi_minus_t": float(tr.phi[-1] - tr.t[-1]),
        "method": "cvodes",
        "dt": np.nan,
        "rk4_steps": 0,
        "batch_columns": 1,
        "cvodes_steps": int(tr.stats["steps"]),
    }
    tol = settings.convergence_tolerance
    for i, seg in enumerate(tr.segments):
        idx = np.flatnonzero(tr.segment == i)
        row[f"converge_time_s_{i}"] = time_to_converge(tr.t[idx], err[idx], tol, seg.start)
    return row
