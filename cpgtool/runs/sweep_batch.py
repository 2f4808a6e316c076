"""One batch of a sweep: up to ``batch`` runs of one schedule (one variant), integrated
together by :class:`cpgtool.engine.batch.BatchIntegrator`, reduced to one metrics row per run
(the same row :func:`cpgtool.runs.sweep.run_single` computes with the single-run engine)."""

from __future__ import annotations

import json

import numpy as np

from cpgtool.core.conditions import require_playable
from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import state_from_robot
from cpgtool.core.oscillator import harmonics_bucket, uses_relaxed_psi, variant_for
from cpgtool.core.reference_timeline import ReferenceTimeline
from cpgtool.engine.batch import BatchIntegrator
from cpgtool.engine.integrator import Integrator
from cpgtool.runs.convergence import time_to_converge
from cpgtool.runs.schedule import Schedule


def scaled_timeline(sched: Schedule, scale: float) -> ReferenceTimeline:
    """The schedule's timeline with every period multiplied by ``scale``."""
    return ReferenceTimeline(sched.segments).with_periods_scaled(scale)


def spec_gains(spec: dict, n: int) -> Gains:
    return Gains.from_dict({k: spec[k] for k in Gains.FIELDS}, n)


def gain_cells(spec: dict) -> dict:
    """The run's gains as table cells: a number, or a JSON list where joints differ."""
    cells = {k: json.dumps(spec[k]) if isinstance(spec[k], list) else spec[k]
             for k in ("B", "K", "D", "gamma")}
    cells["p"] = np.nan if spec["p"] is None else spec["p"]
    return cells


class SegmentParameters:
    """The packed parameter columns of every run for each segment, built (and the segment's
    motion checked playable at each run's period) the first time the segment is needed."""

    def __init__(self, layout, sched: Schedule, specs: list[dict], gains: list[Gains],
                 columns: int, relaxed: bool):
        self._layout, self._limits = layout, sched.library.limits
        self._timelines = [scaled_timeline(sched, r["period_scale"]) for r in specs]
        self._gains, self._columns, self._relaxed = gains, columns, relaxed
        self._cache: dict[int, np.ndarray] = {}

    def __getitem__(self, i: int) -> np.ndarray:
        if i not in self._cache:
            packed = []
            for g, timeline in zip(self._gains, self._timelines, strict=True):
                seg = timeline[i]
                require_playable(seg.motion, self._limits, seg.period, self._relaxed,
                                 f"segment[{i}]")
                packed.append(self._layout.pack(seg.motion, seg.period, self._limits, g))
            packed += [packed[-1]] * (self._columns - len(packed))   # padding columns
            self._cache[i] = np.array(packed)
        return self._cache[i]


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
        o, sl = outputs[:self._runs], self._sl
        self.finite &= np.all(np.isfinite(o), axis=1)
        self.bound = np.minimum(self.bound, o[:, sl["bound_distance"]].min(axis=1))
        self.speed_over = np.maximum(
            self.speed_over, (np.abs(o[:, sl["ydot"]]) - self._velocity).max(axis=1))
        self.accel = np.maximum(self.accel, np.abs(o[:, sl["yddot"]]).max(axis=1))
        self.error[k] = np.abs(o[:, sl["y"]] - o[:, sl["f"]]).max(axis=1)


class BlendWindows:
    """The blend windows of a batch: the blended model over the same columns, each run's
    blend built as the single-run integrator builds it (from its own state, gains and
    periods: :meth:`cpgtool.engine.integrator.Integrator.blend_into`)."""

    def __init__(self, sched: Schedule, specs, gains, settings, plain: BatchIntegrator):
        lim = sched.library.limits
        self._plain, self._dt, self._runs = plain, settings.dt, len(specs)
        self._limits, self._gains = lim, gains
        self._timelines = [scaled_timeline(sched, r["period_scale"]) for r in specs]
        self._single = [Integrator(lim, g, sched.library.max_harmonics) for g in gains]
        n, h, variant = plain.model.n, plain.model.harmonics, plain.model.variant
        self._batch = BatchIntegrator(n, h, variant, plain.columns, plain.steps, blended=True)

    def enter(self, i: int, X: np.ndarray) -> np.ndarray:
        """Start segment i's blend from the plain states X (columns, 2n+1); outputs there."""
        layout = self._batch.model.layout
        Xb, P = [], []
        for c in range(X.shape[0]):
            r = min(c, self._runs - 1)                   # padding columns repeat the last run
            blend, _ = self._single[r].blend_into(self._timelines[r], i, X[c])
            P.append(layout.pack_blend(blend, self._limits, self._gains[r]))
            Xb.append(np.r_[X[c, :-1], blend.entry_phase(X[c, -1]), 0.0])
        self._batch.set_state(np.array(Xb))
        self._batch.set_parameters(np.array(P))
        return np.asarray(self._batch.model.outputs(np.array(Xb).T, np.array(P).T)).T

    def advance(self) -> np.ndarray:
        return self._batch.advance(self._dt)

    def leave(self) -> np.ndarray:
        """The plain states (s1, s2, phi) the blend hands over."""
        return self._batch.state[:, :-1]


def run_batch(schedule_path: str, settings, specs: list[dict]) -> list[dict]:
    """Integrate one batch of runs (same variant) and return a metrics row per run."""
    sched = Schedule.load(schedule_path)
    lim = sched.library.limits
    gains = [spec_gains(r, lim.n) for r in specs]
    variant = variant_for(gains[0])
    steps = int(round(1.0 / (sched.sample_rate * settings.dt)))
    integ = BatchIntegrator(lim.n, harmonics_bucket(sched.library.max_harmonics), variant,
                            settings.batch, steps)
    params = SegmentParameters(integ.model.layout, sched, specs, gains, settings.batch,
                               uses_relaxed_psi(variant))
    x0 = [state_from_robot(r["y0"], r["ydot0"], lim) if "y0" in r else sched.x0
          for r in specs]
    integ.set_state(np.array(x0 + [x0[-1]] * (settings.batch - len(specs))))
    t = sched.times
    timeline = ReferenceTimeline(sched.segments)
    seg_of = timeline.index_at(t)
    metrics = BatchMetrics(integ.model.output_slices(), lim.velocity, len(specs), t.size)
    outputs = integ.model.outputs
    blends = BlendWindows(sched, specs, gains, settings, integ) if timeline.blended else None
    in_blend = timeline.in_blend(t)
    if in_blend[0]:
        out = blends.enter(0, integ.state)
    else:
        out = np.asarray(outputs(integ.state.T, params[0].T)).T
    metrics.observe(0, out)
    integ.set_parameters(params[0])
    current = 0
    for k in range(1, t.size):
        i, j = int(seg_of[k - 1]), int(seg_of[k])
        if in_blend[k - 1]:
            out = blends.advance()
            if not (in_blend[k] and j == i):
                # the blend ends on this sample (its end, or a switch): hand its state over
                integ.set_state(blends.leave())
                current = -1                 # the plain parameters are set at the next step
        else:
            if i != current:
                integ.set_parameters(params[i])
                current = i
            out = integ.advance(settings.dt)
        if j != i:
            # a sample on a switch belongs to the new segment: evaluate it with its motion
            out = (blends.enter(j, integ.state) if in_blend[k] else
                   np.asarray(outputs(integ.state.T, params[j].T)).T)
        metrics.observe(k, out)
    phi_minus_t = integ.state[:len(specs), -1] - t[-1]
    rows = []
    for c, r in enumerate(specs):
        row = {"run": r["run"], "key": r["key"], **gain_cells(r),
               "period_scale": r["period_scale"], "variant": variant,
               "y0": json.dumps(r.get("y0")), "ydot0": json.dumps(r.get("ydot0")),
               "finite": bool(metrics.finite[c]),
               "closest_bound_distance_rad": float(metrics.bound[c]),
               "peak_speed_over_limit_rad_s": float(metrics.speed_over[c]),
               "peak_acceleration_rad_s2": float(metrics.accel[c]),
               "final_phi_minus_t": float(phi_minus_t[c]),
               "method": "batched RK4", "dt": settings.dt, "rk4_steps": int(
                   (t.size - 1) * steps), "batch_columns": settings.batch, "cvodes_steps": 0}
        for i, start in enumerate(timeline.starts):
            idx = np.flatnonzero(seg_of == i)
            row[f"converge_time_s_{i}"] = time_to_converge(
                t[idx], metrics.error[idx, c], settings.convergence_tolerance, start)
        rows.append(row)
    return rows
