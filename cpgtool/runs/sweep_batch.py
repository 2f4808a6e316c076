"""One batch of a sweep: up to ``batch`` runs of one schedule (one variant), integrated
together by :class:`cpgtool.engine.batch.BatchIntegrator`, reduced to one metrics row per run
(the row :func:`cpgtool.runs.sweep_executors.run_single` computes with the single-run engine)."""

from __future__ import annotations

import json

import numpy as np

from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import state_from_robot
from cpgtool.core.oscillator import harmonics_bucket, variant_for
from cpgtool.core.reference_timeline import ReferenceTimeline
from cpgtool.engine.batch import BatchIntegrator
from cpgtool.engine.integrator import Integrator
from cpgtool.engine.switches import leave_blend, switch_of
from cpgtool.runs.convergence import time_to_converge
from cpgtool.runs.schedule import Schedule


def scaled_timeline(sched: Schedule, scale: float) -> ReferenceTimeline:
    """The schedule's timeline with every period multiplied by ``scale``."""
    return ReferenceTimeline(sched.segments).with_periods_scaled(scale)


def spec_gains(spec: dict, n: int | None) -> Gains:
    return Gains.from_dict({k: spec[k] for k in Gains.FIELDS if k in spec}, n)


def gain_cells(spec: dict) -> dict:
    """The run's gains as table cells: a number, or a JSON list where joints differ."""
    cells = {
        k: json.dumps(spec[k]) if isinstance(spec[k], list) else spec[k]
        for k in ("B", "K", "D", "gamma")
    }
    cells["p"] = np.nan if spec["p"] is None else spec["p"]
    return cells


class BatchMetrics:
    """Running per-run extremes of the outputs, and the tracking error on every sample."""

    def __init__(self, slices: dict, velocity: np.ndarray, runs: int, samples: int):
        self._sl, self._velocity, self._runs = slices, velocity, runs
        self.finite = np.ones(runs, dtype=bool)
        self.bound = np.full(runs, np.inf)
        self.speed_over = np.full(runs, -np.inf)
        self.accel = np.zeros(runs)
        self.error = np.zeros((samples, runs))

    def observe(self, k: int, outputs: np.ndarray) -> None:
        o, sl = outputs[: self._runs], self._sl
        self.finite &= np.all(np.isfinite(o), axis=1)
        self.bound = np.minimum(self.bound, o[:, sl["bound_distance"]].min(axis=1))
        self.speed_over = np.maximum(
            self.speed_over, (np.abs(o[:, sl["ydot"]]) - self._velocity).max(axis=1)
        )
        self.accel = np.maximum(self.accel, np.abs(o[:, sl["yddot"]]).max(axis=1))
        self.error[k] = np.abs(o[:, sl["y"]] - o[:, sl["f"]]).max(axis=1)


class Columns:
    """The runs of a batch as the switches see them: each column's own gains (an
    :class:`~cpgtool.engine.integrator.Integrator`, the switch context of a single run) and
    its own timeline (its periods scaled); padding columns repeat the last run."""

    def __init__(self, sched: Schedule, specs: list[dict], gains: list[Gains], columns: int):
        lim, h = sched.library.limits, sched.library.max_harmonics
        self._runs = len(specs)
        self._contexts = [Integrator(lim, g, h) for g in gains]
        self._timelines = [scaled_timeline(sched, r["period_scale"]) for r in specs]
        self._columns = columns
        self._plain: dict[int, np.ndarray] = {}

    def _run(self, c: int) -> int:
        return min(c, self._runs - 1)

    def enter(self, i: int, X: np.ndarray) -> tuple[bool, np.ndarray, np.ndarray]:
        """Every column's entry into segment i from the states X (columns, 2n+1): whether it
        runs on the blended model, the parameters (columns, .) and the states."""
        entries = []
        for c in range(self._columns):
            r = self._run(c)
            timeline = self._timelines[r]
            entries.append(switch_of(timeline[i], i).enter(self._contexts[r], timeline, i, X[c]))
        return (
            entries[0].blended,
            np.array([e.parameters for e in entries]),
            np.array([e.state for e in entries]),
        )

    def parameters(self, i: int) -> np.ndarray:
        """Every column's plain parameters of segment i (after its blend window)."""
        if i not in self._plain:
            self._plain[i] = np.array(
                [
                    self._contexts[self._run(c)].parameters(self._timelines[self._run(c)][i], i)
                    for c in range(self._columns)
                ]
            )
        return self._plain[i]


def run_batch(schedule_path: str, settings, specs: list[dict]) -> list[dict]:
    """Integrate one batch of runs (same variant) and return a metrics row per run."""
    return run_schedule_batch(Schedule.load(schedule_path), settings, specs)


def run_schedule_batch(sched: Schedule, settings, specs: list[dict]) -> list[dict]:
    """:func:`run_batch` on a loaded schedule."""
    lim = sched.library.limits
    gains = [spec_gains(r, lim.n) for r in specs]
    variant = variant_for(gains[0])
    steps = int(round(1.0 / (sched.sample_rate * settings.dt)))
    h = harmonics_bucket(sched.library.max_harmonics)
    plain = BatchIntegrator(lim.n, h, variant, settings.batch, steps)
    timeline = ReferenceTimeline(sched.segments)
    blended = (
        BatchIntegrator(lim.n, h, variant, settings.batch, steps, blended=True)
        if timeline.blended
        else None
    )
    cols = Columns(sched, specs, gains, settings.batch)
    x0 = [
        state_from_robot(r["y0"], r["ydot0"], lim, a_max=sched.gains.a_max)
        if "y0" in r
        else sched.x0
        for r in specs
    ]
    X0 = np.array(x0 + [x0[-1]] * (settings.batch - len(specs)))
    t = sched.times
    seg_of = timeline.index_at(t)
    metrics = BatchMetrics(plain.model.output_slices(), lim.velocity, len(specs), t.size)
    in_blend = timeline.in_blend(t)

    def enter(i: int, X: np.ndarray) -> tuple[BatchIntegrator, np.ndarray]:
        """Switch every column into segment i (the kinds of cpgtool.engine.switches); the
        integrator that runs it and the outputs at the switch."""
        is_blend, P, states = cols.enter(i, X)
        if is_blend and blended is None:
            raise RuntimeError("a blended switch where the timeline has no blend time")
        active = blended if is_blend and blended is not None else plain
        active.set_state(states)
        active.set_parameters(P)
        return active, np.asarray(active.model.outputs(states.T, P.T)).T

    active, out = enter(0, X0)
    metrics.observe(0, out)
    for k in range(1, t.size):
        i, j = int(seg_of[k - 1]), int(seg_of[k])
        out = active.advance(settings.dt)
        if active is blended and not (in_blend[k] and j == i):
            # the blend ends on this sample (its end, or a switch): hand its state over
            plain.set_state(leave_blend(blended.state))
            plain.set_parameters(cols.parameters(i))
            active = plain
        if j != i:
            # a sample on a switch belongs to the new segment: evaluate it with its motion
            active, out = enter(j, active.state)
        metrics.observe(k, out)
    final = leave_blend(active.state) if active is blended else active.state
    phi_minus_t = final[: len(specs), -1] - t[-1]
    rows = []
    for c, r in enumerate(specs):
        row = {
            "run": r["run"],
            "key": r["key"],
            **gain_cells(r),
            "period_scale": r["period_scale"],
            "variant": variant,
            "y0": json.dumps(r.get("y0")),
            "ydot0": json.dumps(r.get("ydot0")),
            "finite": bool(metrics.finite[c]),
            "closest_bound_distance_rad": float(metrics.bound[c]),
            "speed_margin_rad_s": -float(metrics.speed_over[c]),
            "peak_acceleration_rad_s2": float(metrics.accel[c]),
            "final_phi_minus_t": float(phi_minus_t[c]),
            "method": "batched RK4",
            "dt": settings.dt,
            "rk4_steps": int((t.size - 1) * steps),
            "batch_columns": settings.batch,
            "cvodes_steps": 0,
            "dopri5_steps": 0,
        }
        for i, start in enumerate(timeline.starts):
            idx = np.flatnonzero(seg_of == i)
            row[f"converge_time_s_{i}"] = time_to_converge(
                t[idx], metrics.error[idx, c], settings.convergence_tolerance, start
            )
        rows.append(row)
    return rows
