"""``cpgtool closed-loop``: drive the robot of a written run with its CPG output in a physics
simulation (MuJoCo, from the robot's URDF), and say whether the robot can execute it.

The run's output (y, ydot, yddot on its output grid) is resampled onto the controller's clock
(:mod:`cpgtool.plant.reference`). What the robot is comes from the library's metadata:

* an arm whose library joints are its URDF joints: joint-space computed torque, judged on the
  flange error and torque saturation;
* the planar biped, whose library coordinates are the paper's (``biped_gaits``): the walking
  view gives stance, double support and the reference's base; the walker controller
  (:mod:`cpgtool.plant.walker_control`) drives it, judged on falls, the centre of pressure
  against the support polygon, foot slip and the distance walked.

Everything a robot does wrong (falls, loses contact, sinks into the floor, a non-finite
state) is a result with a time and a cause, never an exception.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from cpgtool.core.atomic_files import write_text
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.tables import write_table
from cpgtool.library.store import canonical_json, software_versions
from cpgtool.plant.reference import JointReference
from cpgtool.plant.rollout import Rollout, run_plant
from cpgtool.plant.settings import PlantSettings
from cpgtool.runs.simulation import TRANSITION_TAIL, SimulationResult, load_result

#: Below this normal force (N) a foot does not count as on the floor.
CONTACT_FORCE = 5.0


@dataclass
class ClosedLoopResult:
    """A closed-loop run: per controller sample ``table`` (t, errors, torques, contacts...),
    per segment and switch ``summary``, the headline ``figures`` and the ``verdict``."""

    kind: str                               # "arm" or "walker"
    run: SimulationResult
    settings: PlantSettings
    rollout: Rollout
    table: pd.DataFrame
    summary: pd.DataFrame
    headline: dict
    holds: bool
    verdict: str
    extras: dict = field(default_factory=dict)   # arrays the figures draw

    def provenance(self) -> dict:
        s = self.run.schedule
        return {"software": software_versions(), "inputs_sha256": s.input_hashes(),
                "schedule": str(s.path) if s.path else None, "plant": self.settings.to_dict(),
                "kind": self.kind, "headline": self.headline, "verdict": self.verdict,
                "holds": self.holds, "failure": self.rollout.failure,
                "failure_time_s": self.rollout.failure_time}

    def write(self, out: str | Path, every: int | None = None) -> list[Path]:
        """closed_loop.csv (every ``every``-th controller sample: by default the run's output
        grid), closed_loop_summary.csv and closed_loop.json (provenance and verdict)."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if every is None:
            every = max(1, int(round(1.0 / (self.run.schedule.sample_rate *
                                            self.settings.timestep))))
        paths = [write_table(self.table.iloc[::every], out / "closed_loop.csv"),
                 write_table(self.summary, out / "closed_loop_summary.csv")]
        write_text(out / "closed_loop.json", json.dumps(json.loads(canonical_json(
            self.provenance())), indent=2, sort_keys=True) + "\n")
        return [*paths, out / "closed_loop.json"]


@dataclass
class ControllerClock:
    """The run resampled onto the controller's clock."""

    reference: JointReference      # library coordinates
    phi: np.ndarray
    segment: np.ndarray
    blend_progress: np.ndarray     # NaN outside blends
    grid_index: np.ndarray         # per sample, the run's grid interval

    @classmethod
    def of(cls, result: SimulationResult, dt: float) -> ControllerClock:
        tr = result.trajectory
        ref, k = JointReference(tr.t, tr.y, tr.ydot, tr.yddot).resampled(dt)
        phase = JointReference(tr.t, tr.phi[:, None], tr.phidot[:, None],
                               np.zeros((tr.t.size, 1))).resampled(dt)[0].q[:, 0]
        sigma = tr.blend_progress
        if sigma is None:
            sigma1 = np.full(ref.t.size, np.nan)
        else:
            nxt = np.minimum(k + 1, tr.t.size - 1)
            frac = (ref.t - tr.t[k]) / (tr.t[nxt] - tr.t[k] + (nxt == k))
            inside = np.isfinite(sigma[k]) & np.isfinite(sigma[nxt])
            sigma1 = np.where(inside, sigma[k] + (sigma[nxt] - sigma[k]) * frac, sigma[k])
        return cls(ref, phase, tr.segment[k], sigma1, k)


def prepare(run_dir: str | Path, engine: str | None = None):
    """(module, setup): the run read back and its plant, controller and reference built."""
    result = load_result(run_dir)
    settings = result.schedule.plant
    if engine is not None and engine != settings.engine:
        raise CpgtoolError(f"unknown plant {engine!r} (known: mujoco)", field="--plant")
    lib = result.schedule.library
    from cpgtool.runs import closed_loop_arm, closed_loop_walker

    module = closed_loop_walker if lib.metadata.get("builder") == "biped_gaits" else \
        closed_loop_arm
    try:
        return module, module.setup(result, settings)
    except CpgtoolError as err:
        raise err.located(file=str(result.schedule.path), field="plant") from None


def closed_loop(run_dir: str | Path, engine: str | None = None,
                progress: Callable[[str], None] | None = None, *,
                window: tuple[float, float] | None = None, prepared=None
                ) -> ClosedLoopResult:
    """Simulate the robot of the run in ``run_dir`` under its ``[plant]`` settings, over the
    whole run or over ``window`` = (start, stop) s, starting on the reference there."""
    module, setup = prepared or prepare(run_dir, engine)
    settings = setup.settings
    n_all = setup.controller.reference.t.size
    first, last = 0, n_all - 1
    if window is not None:
        first = int(np.clip(round(window[0] / settings.timestep), 0, n_all - 1))
        last = int(np.clip(round(window[1] / settings.timestep), first, n_all - 1))
    n = last - first + 1
    kind = "walker" if module.__name__.endswith("walker") else "arm"
    if progress:
        progress(f"closed loop: {(n - 1) * settings.timestep:g} s of the {kind} at "
                 f"{1 / settings.timestep:g} Hz ({n} steps)")
    step = max(1, n // 10)

    def tick(k: int, total: int) -> None:
        if progress and k and k % step < max(1, total // 200):
            progress(f"closed loop: {k * settings.timestep:.1f} of "
                     f"{(total - 1) * settings.timestep:.1f} s simulated")

    t0 = time.perf_counter()
    rollout = run_plant(setup.controller, n, setup.new_checks(), tick, start=first)
    wall = time.perf_counter() - t0
    if rollout.interrupted:
        raise KeyboardInterrupt
    simulated = float(rollout.t.size * settings.timestep)
    rollout.stats = {"wall_s": wall, "simulated_s": simulated,
                     "real_time_factor": simulated / wall if wall > 0 else 0.0}
    out = module.evaluate(setup, rollout, (first, last))
    out.headline.update({k: round(v, 3) for k, v in rollout.stats.items()})
    return out


def switch_survival(run_dir: str | Path, lead: float = 1.0, engine: str | None = None,
                    progress: Callable[[str], None] | None = None, prepared=None
                    ) -> pd.DataFrame:
    """Each switch on its own: the robot starts on the reference ``lead`` s before the switch
    and runs to the next switch (or the end). One row per switch: survived, or when and why
    not."""
    module, setup = prepared or prepare(run_dir, engine)
    segs = setup.result.trajectory.segments
    rows = []
    for i in range(1, len(segs)):
        stop = segs[i + 1].start if i + 1 < len(segs) else setup.result.schedule.duration
        start = max(0.0, segs[i].start - lead)
        res = closed_loop(run_dir, window=(start, stop), prepared=(module, setup))
        ro = res.rollout
        rows.append({"switch": i, "time_s": segs[i].start, "from": segs[i - 1].motion.name,
                     "to": segs[i].motion.name, "window_start_s": start, "window_end_s": stop,
                     "survived": ro.failure is None,
                     "failure_time_s": ro.failure_time if ro.failure else np.nan,
                     "after_switch_s": (ro.failure_time - segs[i].start) if ro.failure
                     else np.nan,
                     "cause": ro.failure or ""})
        if progress:
            progress(f"switch {i} at {segs[i].start:g} s into {segs[i].motion.name}: "
                     + ("survived" if ro.failure is None else
                        f"{ro.failure} at {ro.failure_time:.3f} s"))
    return pd.DataFrame(rows)


def segment_windows(result: SimulationResult, t_start: float, t_end: float) -> list[dict]:
    """Per segment [start, end) and per switch the transition (blend and TRANSITION_TAIL s
    after it), those that overlap [t_start, t_end] (what the closed loop covered)."""
    segs = result.trajectory.segments
    rows = []
    for i, seg in enumerate(segs):
        end = segs[i + 1].start if i + 1 < len(segs) else result.schedule.duration
        rows.append({"window": "segment", "index": i, "motion": seg.motion.name,
                     "start_s": seg.start, "end_s": end})
        if i > 0:
            rows.append({"window": "switch", "index": i, "motion": seg.motion.name,
                         "start_s": seg.start,
                         "end_s": min(end, seg.blend_end + TRANSITION_TAIL)})
    return [r for r in rows if r["start_s"] <= t_end and r["end_s"] > t_start]


def verdict_line(holds: bool, parts: list[str], failure: str | None,
                 when: float | None) -> str:
    head = "closed loop: holds" if holds else "closed loop: falls short"
    if failure:
        parts = [f"{failure} at {when:.3f} s", *parts]
    return f"{head} ({'; '.join(parts)})"
