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
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cpgtool.core.atomic_files import atomic_path
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.fields import Fields, read_toml
from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import state_from_robot
from cpgtool.core.oscillator import harmonics_bucket, variant_for
from cpgtool.core.tables import write_table
from cpgtool.engine.integrator import Segment
from cpgtool.library.store import canonical_json
from cpgtool.runs.schedule import Schedule

PARAMETERS = ("B", "K", "D", "gamma", "p", "period_scale")
COLUMNS = ("run", "key", "B", "K", "D", "gamma", "p", "period_scale", "variant", "y0", "ydot0",
           "finite", "closest_bound_distance_rad", "peak_speed_over_limit_rad_s",
           "peak_acceleration_rad_s2", "final_phi_minus_t", "method", "dt", "rk4_steps",
           "batch_columns", "cvodes_steps")
GRID_KEYS = {"seed", "runs", "samples", "initial_states", "initial_fraction", "batch", "dt",
             "convergence_tolerance", "parameters", "engine"}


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


def plan_sweep(schedule_path: str | Path, grid_path: str | Path) -> SweepPlan:
    """Read the schedule and the grid; list every run's inputs (seeded, deterministic)."""
    schedule_path, grid_path = Path(schedule_path), Path(grid_path)
    sched = Schedule.load(schedule_path)
    table, _ = read_toml(grid_path)
    f = Fields(table, grid_path)
    f.reject_unknown(GRID_KEYS)
    s = SweepSettings(
        seed=f.integer("seed", 0), runs=f.string("runs", "grid"),
        samples=f.integer("samples", 10, minimum=1),
        initial_states=f.integer("initial_states", 0, minimum=0),
        initial_fraction=f.number("initial_fraction", 0.95, positive=True),
        batch=f.integer("batch", 64, minimum=1), dt=f.number("dt", 0.005, positive=True),
        convergence_tolerance=f.number("convergence_tolerance",
                                       sched.convergence_tolerance, positive=True),
        engine=f.string("engine", "batched"))
    if s.engine not in ("batched", "single"):
        raise f.error(f"engine is batched or single, got {s.engine!r}", "engine")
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
    axes = {k: _values(params, k, s.runs, rng, s.samples) for k in PARAMETERS}
    if s.runs == "grid":
        names = [k for k in PARAMETERS if axes[k] is not None]
        points = [dict(zip(names, map(float, combo), strict=True))
                  for combo in itertools.product(*(axes[k] for k in names))]
    else:
        points = [{k: float(axes[k][i]) for k in PARAMETERS if axes[k] is not None}
                  for i in range(s.samples)]
    lim = sched.library.limits
    specs = []
    for point in points:
        spec = {**base, **point}
        gains = _gains(spec, lim.n)
        problems = gains.problems()
        if problems:
            field, message = problems[0]
            raise CpgtoolError(f"{message} (grid point {point})", file=str(grid_path),
                               field=f"parameters.{field.split('.')[-1]}")
        states = [None] if s.initial_states == 0 else [
            (lim.center + lim.half_range * rng.uniform(-1, 1, lim.n) * s.initial_fraction,
             lim.velocity * rng.uniform(-1, 1, lim.n) * s.initial_fraction)
            for _ in range(s.initial_states)]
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
        run["key"] = hashlib.sha256(canonical_json(
            {"inputs": inputs, "dt": s.dt, "tol": s.convergence_tolerance,
             **{k: v for k, v in run.items() if k != "run"}}).encode()).hexdigest()[:24]
    return SweepPlan(schedule_path.resolve(), s, specs, inputs)


def _gains(spec: dict, n: int) -> Gains:
    return Gains.from_dict({k: spec[k] for k in Gains.FIELDS}, n)


def _gain_cells(spec: dict) -> dict:
    """The run's gains as table cells: a number, or a JSON list where joints differ."""
    cells = {k: json.dumps(spec[k]) if isinstance(spec[k], list) else spec[k]
             for k in ("B", "K", "D", "gamma")}
    cells["p"] = np.nan if spec["p"] is None else spec["p"]
    return cells


def _segments(sched: Schedule, scale: float) -> list[Segment]:
    return [Segment(s.start, s.motion, None if s.motion.is_constant else
                    s.motion.period(s.period) * scale) for s in sched.segments]


def run_batch(schedule_path: str, settings: SweepSettings, specs: list[dict]) -> list[dict]:
    """Integrate one batch of runs (same variant) and return a metrics row per run."""
    from cpgtool.core.conditions import require_playable
    from cpgtool.engine.batch import BatchIntegrator

    sched = Schedule.load(schedule_path)
    lib = sched.library
    lim = lib.limits
    n = lim.n
    C = settings.batch
    gains = [_gains(r, n) for r in specs]
    variant = variant_for(gains[0])
    steps = int(round(1.0 / (sched.sample_rate * settings.dt)))
    integ = BatchIntegrator(n, harmonics_bucket(lib.max_harmonics), variant, C, steps)
    layout = integ.model.layout
    sl = integ.model.output_slices()
    seg_lists = [_segments(sched, r["period_scale"]) for r in specs]
    pad = C - len(specs)
    X = []
    for r in specs:
        if "y0" in r:
            X.append(state_from_robot(r["y0"], r["ydot0"], lim))
        else:
            X.append(sched.x0)
    X = np.array(X + [X[-1]] * pad)
    integ.set_state(X)
    t = sched.times
    starts = np.array([s.start for s in sched.segments])
    nseg = starts.size
    seg_of = np.searchsorted(starts, t, side="right") - 1
    tol = settings.convergence_tolerance
    k_runs = len(specs)
    bound = np.full(k_runs, np.inf)
    speed_over = np.full(k_runs, -np.inf)
    accel = np.zeros(k_runs)
    last_bad = np.full((nseg, k_runs), -1)
    finite = np.ones(k_runs, dtype=bool)

    checked = set()

    def params_for(i):
        P = []
        for g, segs in zip(gains, seg_lists, strict=True):
            seg = segs[i]
            if (i, seg.period) not in checked:
                require_playable(seg.motion, lim, seg.period, variant == "eq17",
                                 f"segment[{i}]")
                checked.add((i, seg.period))
            P.append(layout.pack(seg.motion, seg.period, lim, g))
        return np.array(P + [P[-1]] * pad)

    cache = {}

    def observe(k, out):
        nonlocal bound, speed_over, accel
        o = out[:k_runs]
        y, ydot = o[:, sl["y"]], o[:, sl["ydot"]]
        finite[:] &= np.all(np.isfinite(o), axis=1)
        bound = np.minimum(bound, o[:, sl["bound_distance"]].min(axis=1))
        speed_over = np.maximum(speed_over, (np.abs(ydot) - lim.velocity).max(axis=1))
        accel = np.maximum(accel, np.abs(o[:, sl["yddot"]]).max(axis=1))
        err = np.abs(y - o[:, sl["f"]]).max(axis=1)
        last_bad[seg_of[k], err >= tol] = k

    model_out = integ.model.outputs
    P0 = params_for(0)
    cache[0] = P0
    out0 = np.asarray(model_out(X.T, P0.T)).T
    observe(0, out0)
    integ.set_parameters(P0)
    current = 0
    phi_t = np.zeros(k_runs)
    for k in range(1, t.size):
        i = int(seg_of[k - 1])
        if i != current:
            if i not in cache:
                cache[i] = params_for(i)
            integ.set_parameters(cache[i])
            current = i
        out = integ.advance(settings.dt)
        if seg_of[k] != i:
            # a sample on a switch belongs to the new segment: evaluate it with its motion
            if seg_of[k] not in cache:
                cache[seg_of[k]] = params_for(int(seg_of[k]))
            out = np.asarray(model_out(integ.state.T, cache[seg_of[k]].T)).T
        observe(k, out)
        if k == t.size - 1:
            phi_t = integ.state[:k_runs, -1] - t[k]
    rows = []
    for c, r in enumerate(specs):
        row = {"run": r["run"], "key": r["key"], **_gain_cells(r),
               "period_scale": r["period_scale"], "variant": variant,
               "y0": json.dumps(r.get("y0")), "ydot0": json.dumps(r.get("ydot0")),
               "finite": bool(finite[c]),
               "closest_bound_distance_rad": float(bound[c]),
               "peak_speed_over_limit_rad_s": float(speed_over[c]),
               "peak_acceleration_rad_s2": float(accel[c]),
               "final_phi_minus_t": float(phi_t[c]),
               "method": "batched RK4", "dt": settings.dt, "rk4_steps": int(
                   (t.size - 1) * steps), "batch_columns": C, "cvodes_steps": 0}
        for i in range(nseg):
            idx = np.flatnonzero(seg_of == i)
            lb = last_bad[i, c]
            if lb < 0:
                conv = 0.0
            elif lb == idx[-1]:
                conv = np.nan
            else:
                conv = float(t[lb + 1] - starts[i])
            row[f"converge_time_s_{i}"] = conv
        rows.append(row)
    return rows


def _batches(specs: list[dict], size: int) -> list[list[dict]]:
    groups: dict[str, list[dict]] = {}
    for r in specs:
        groups.setdefault("eq17" if r["p"] is not None else "eq11", []).append(r)
    out = []
    for group in groups.values():
        out += [group[i:i + size] for i in range(0, len(group), size)]
    return out


def run_sweep(schedule_path: str | Path, grid_path: str | Path, out: str | Path, *,
              scheduler: str | None = None, workers: int | None = None,
              progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Plan, run what is not done yet, and write runs.parquet and runs.csv (the figures are
    :func:`cpgtool.reports.sweep_report.sweep_report`'s)."""
    plan = plan_sweep(schedule_path, grid_path)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    partial = out / "runs.partial.jsonl"
    done: dict[str, dict] = {}
    if partial.is_file():
        for line in partial.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue                       # a line cut by an interruption
            done[row["key"]] = row
        # keep only whole lines, so that appending starts on a fresh one
        with atomic_path(partial) as tmp:
            tmp.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in done.values()))
    todo = [r for r in plan.specs if r["key"] not in done]
    if progress:
        progress(f"{len(plan.specs)} runs, {len(plan.specs) - len(todo)} already done, "
                 f"{len(todo)} to run")
    batches = _batches(todo, plan.settings.batch)
    total = len(todo)
    finished = 0
    with open(partial, "a", encoding="utf-8") as log:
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
    conv = sorted((c for c in table.columns if c.startswith("converge_time_s_")),
                  key=lambda c: int(c.rsplit("_", 1)[1]))
    table = table[[c for c in COLUMNS if c in table.columns] + conv].reset_index(drop=True)
    with atomic_path(out / "runs.parquet") as tmp:
        table.to_parquet(tmp, index=False)
    write_table(table, out / "runs.csv")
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
            raise CpgtoolError("the Dask scheduler needs the 'distributed' package "
                               "(pip install cpgtool[cluster])", field="--scheduler") from None
        try:
            client = Client(scheduler, timeout=10)
        except OSError as err:
            raise CpgtoolError(f"cannot reach the Dask scheduler ({err})",
                               field="--scheduler") from None
        with client:
            futures = [client.submit(run_specs, *a, pure=False) for a in args]
            for fut in dask_completed(futures):
                yield fut.result()
        return
    workers = workers or os.cpu_count() or 1
    if workers == 1 or len(args) == 1:
        for a in args:
            yield run_specs(*a)
        return
    with ProcessPoolExecutor(max_workers=min(workers, len(args))) as pool:
        for fut in as_completed([pool.submit(run_specs, *a) for a in args]):
            yield fut.result()


def run_single(schedule_path: str, settings: SweepSettings, spec: dict) -> dict:
    """The same metrics row as :func:`run_batch`, from one run of the single-run engine
    (adaptive CVODES on the schedule's output grid): the reference the batches are held to."""
    from cpgtool.engine.integrator import Integrator
    from cpgtool.runs.simulation import time_to_converge

    sched = Schedule.load(schedule_path)
    lib = sched.library
    lim = lib.limits
    g = _gains(spec, lim.n)
    x0 = state_from_robot(spec["y0"], spec["ydot0"], lim) if "y0" in spec else sched.x0
    integ = Integrator(lim, g, lib.max_harmonics)
    tr = integ.run(_segments(sched, spec["period_scale"]), x0, sched.times,
                   rtol=sched.rtol, atol=sched.atol)
    err = np.abs(tr.y - tr.f).max(axis=1)
    row = {"run": spec["run"], "key": spec["key"], "variant": tr.variant,
           "finite": bool(np.all(np.isfinite(tr.y))),
           **_gain_cells(spec), "period_scale": spec["period_scale"],
           "y0": json.dumps(spec.get("y0")), "ydot0": json.dumps(spec.get("ydot0")),
           "closest_bound_distance_rad": float(tr.bound_distance.min()),
           "peak_speed_over_limit_rad_s": float((np.abs(tr.ydot) - lim.velocity).max()),
           "peak_acceleration_rad_s2": float(np.abs(tr.yddot).max()),
           "final_phi_minus_t": float(tr.phi[-1] - tr.t[-1]), "method": "cvodes",
           "dt": np.nan, "rk4_steps": 0, "batch_columns": 1,
           "cvodes_steps": int(tr.stats["steps"])}
    tol = settings.convergence_tolerance
    for i, seg in enumerate(tr.segments):
        idx = np.flatnonzero(tr.segment == i)
        row[f"converge_time_s_{i}"] = time_to_converge(tr.t[idx], err[idx], tol, seg.start)
    return row
