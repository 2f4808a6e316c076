"""``cpgtool closed-loop``: drive the robot of a written run with its CPG output in a physics
simulation (MuJoCo, from the robot's URDF), and say whether the robot can execute it.

The run's output (y, ydot, yddot on its output grid) is resampled onto the controller's clock
(:mod:`cpgtool.plant.reference`). What the robot is comes from the library's metadata:

* an arm whose library joints are its URDF joints: joint-space computed torque, judged on the
  flange error and torque saturation;
* a robot kind's own closed loop, its ``closed_loop`` hook (:mod:`cpgtool.library.
  robot_kinds`): for the planar biped (``biped_gaits``) :mod:`cpgtool.walking.closed_loop.
  walker`, where the walking view gives stance, double support and the reference's base and
  the walker controller drives it, judged on falls, the centre of pressure against the
  support polygon, foot slip and the distance walked.

Everything a robot does wrong (falls, loses contact, sinks into the floor, a non-finite
state) is a result with a time and a cause, never an exception.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from cpgtool.closed_loop import arm as closed_loop_arm
from cpgtool.closed_loop.result import ClosedLoopResult
from cpgtool.core.errors import CpgtoolError
from cpgtool.library.robot_kinds import kind_hook
from cpgtool.plant.rollout import run_plant
from cpgtool.plant.settings import CPG_MODES, PlantSettings
from cpgtool.runs.simulation import load_result


def closed_loop_module(kind: str):
    """The closed loop of a library of ``kind``: its robot kind's (``closed_loop`` hook), else
    the arm's (a library whose joints are its URDF's joints)."""
    return kind_hook(kind, "closed_loop") or closed_loop_arm


def prepare(
    run_dir: str | Path,
    engine: str | None = None,
    settings: PlantSettings | None = None,
    cpg: str | None = None,
):
    """(module, setup): the run read back and its plant, controller and reference built,
    under the schedule's ``[plant]`` settings or ``settings``; ``cpg`` (``planned`` or
    ``online``) overrides their ``cpg``."""
    result = load_result(run_dir)
    settings = settings or result.schedule.plant
    if cpg is not None:
        if cpg not in CPG_MODES:
            raise CpgtoolError(
                f"expected one of {', '.join(CPG_MODES)}, got {cpg!r}", field="--cpg"
            )
        settings = dataclasses.replace(settings, cpg=cpg)
    if engine is not None and engine != settings.engine:
        raise CpgtoolError(f"unknown plant {engine!r} (known: mujoco)", field="--plant")
    module = closed_loop_module(result.schedule.library.kind)
    try:
        return module, module.setup(result, settings)
    except CpgtoolError as err:
        raise err.located(file=str(result.schedule.path), field="plant") from None


def closed_loop(
    run_dir: str | Path,
    engine: str | None = None,
    progress: Callable[[str], None] | None = None,
    *,
    window: tuple[float, float] | None = None,
    prepared=None,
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
    kind = module.KIND
    if progress:
        for note in setup.plant.notes:
            progress(f"plant: {note}")
        progress(
            f"closed loop: {(n - 1) * settings.timestep:g} s of the {kind} at "
            f"{1 / settings.timestep:g} Hz ({n} steps)"
        )
    step = max(1, n // 10)

    def tick(k: int, total: int) -> None:
        if progress and k and k % step < max(1, total // 200):
            progress(
                f"closed loop: {k * settings.timestep:.1f} of "
                f"{(total - 1) * settings.timestep:.1f} s simulated"
            )

    t0 = time.perf_counter()
    rollout = run_plant(
        setup.controller,
        n,
        setup.new_checks(),
        tick,
        start=first,
        sensors=settings.sensors(),
        pushes=settings.push,
    )
    wall = time.perf_counter() - t0
    if rollout.interrupted:
        raise KeyboardInterrupt
    simulated = float(max(rollout.t.size - 1, 0) * settings.timestep)
    rollout.stats = {
        "wall_s": wall,
        "simulated_s": simulated,
        "real_time_factor": simulated / wall if wall > 0 else 0.0,
    }
    out = module.evaluate(setup, rollout, (first, last))
    out.plant_notes = list(setup.plant.notes)
    out.timing = {k: round(v, 3) for k, v in rollout.stats.items()}
    return out


def switch_survival(
    run_dir: str | Path,
    lead: float = 1.0,
    engine: str | None = None,
    progress: Callable[[str], None] | None = None,
    prepared=None,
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
        rows.append(
            {
                "switch": i,
                "time_s": segs[i].start,
                "from": segs[i - 1].motion.name,
                "to": segs[i].motion.name,
                "window_start_s": start,
                "window_end_s": stop,
                "survived": ro.failure is None,
                "failure_time_s": ro.failure_time if ro.failure else np.nan,
                "after_switch_s": (ro.failure_time - segs[i].start) if ro.failure else np.nan,
                "cause": ro.failure or "",
            }
        )
        if progress:
            progress(
                f"switch {i} at {segs[i].start:g} s into {segs[i].motion.name}: "
                + ("survived" if ro.failure is None else f"{ro.failure} at {ro.failure_time:.3f} s")
            )
    return pd.DataFrame(rows, columns=SWITCH_COLUMNS)


SWITCH_COLUMNS = [
    "switch",
    "time_s",
    "from",
    "to",
    "window_start_s",
    "window_end_s",
    "survived",
    "failure_time_s",
    "after_switch_s",
    "cause",
]
