"""``cpgtool robustness RUN``: the closed loop of a written run under a documented set of
perturbations, one closed-loop run per case, in parallel (local processes or a Dask
cluster) and resumable (each finished case is appended to a journal in the output folder,
keyed by a hash of the run's inputs and the case).

A case is a name and the ``[plant]`` settings it changes (:func:`default_cases`): the loop's
delay, the plant's masses (all links, or a link group), joint noise, an arm's payload, and
the cases of the library's robot kind (its ``robustness_cases`` hook; for walkers the floor's
friction and pushes on the torso at mid single support of each gait,
:mod:`cpgtool.walking.robustness_cases`). A kind with a ``push_ladder`` hook also gets the
ladder's cases, each run over its own window, and its ``ladder_summary`` (for walkers: the
largest push survived per gait and direction).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from cpgtool.closed_loop.run import closed_loop, prepare
from cpgtool.library.robot_kinds import kind_hook
from cpgtool.library.store import canonical_json
from cpgtool.plant.settings import PlantSettings, Push
from cpgtool.runs.simulation import load_result
from cpgtool.runs.sweep_executors import execute_calls

JOURNAL = "robustness.partial.jsonl"
#: link groups of the mass cases, by the links' names in the URDF
LINK_GROUPS = {"torso": ("torso",), "legs": ("thigh", "shank", "foot")}


def default_cases(setup, links: tuple[str, ...]) -> list[dict]:
    """The documented cases (``docs/closed_loop.md``): a name and the settings they change."""
    cases: list[dict] = [{"case": "nominal", "changes": {}}]
    for delay in (0.002, 0.005):
        cases.append({"case": f"delay {1e3 * delay:g} ms", "changes": {"delay": delay}})
    for scale in (0.9, 1.1):
        cases.append({"case": f"masses x{scale:g}", "changes": {"mass_scale": scale}})
    for group, stems in LINK_GROUPS.items():
        named = [n for n in links if any(n.startswith(s) for s in stems)]
        if not named:
            continue
        for scale in (0.9, 1.1):
            cases.append(
                {
                    "case": f"{group} mass x{scale:g}",
                    "changes": {"link_mass_scale": [[n, scale] for n in named]},
                }
            )
    for noise in (0.002, 0.005):
        cases.append({"case": f"joint noise {noise:g} rad", "changes": {"joint_noise": noise}})
    own = kind_hook(setup.result.schedule.library.kind, "robustness_cases")
    if own is not None:  # the robot kind's cases (a walker: friction, pushes, combined)
        cases += own(setup)
    else:  # an arm
        cases.append({"case": "payload 2 kg", "changes": {"payload": 2.0}})
    return cases


def settings_of(base: PlantSettings, changes: dict) -> PlantSettings:
    """``base`` with a case's changes (JSON-shaped: pushes as [time, impulse, duration])."""
    kw = dict(changes)
    if "push" in kw:
        kw["push"] = tuple(Push(*p) for p in kw["push"])
    if "link_mass_scale" in kw:
        kw["link_mass_scale"] = tuple((str(n), float(f)) for n, f in kw["link_mass_scale"])
    return dataclasses.replace(base, **kw)


def run_case(run_dir: str, case: dict) -> dict:
    """One case's row: its closed loop under the changed settings (in a worker)."""
    base = load_result(run_dir).schedule.plant
    settings = settings_of(base, {**case.get("base", {}), **case["changes"]})
    prepared = prepare(run_dir, settings=settings)
    window = tuple(case["window"]) if "window" in case else None
    res = closed_loop(run_dir, window=window, prepared=prepared)
    h = res.headline
    row = {
        "key": case["key"],
        "case": case["case"],
        "changes": json.dumps(case["changes"], sort_keys=True),
        "holds": bool(res.holds),
        "fell": res.rollout.failure is not None,
        "failure": res.rollout.failure or "",
        "failure_time_s": res.rollout.failure_time if res.rollout.failure else float("nan"),
    }
    for k in (
        "cop_inside_fraction",
        "distance_error",
        "max_slip_per_step_mm",
        "max_flange_error_mm",
    ):
        if k in h:
            row[k] = float(h[k])
    for k in ("gait", "push_time_s", "impulse"):
        if k in case:
            row[k] = case[k]
    return row


def case_key(inputs: dict, case: dict) -> str:
    body = canonical_json(
        {"inputs": inputs, "case": {k: case[k] for k in sorted(case) if k != "key"}}
    )
    return hashlib.sha256(body.encode()).hexdigest()[:20]


def robustness(
    run_dir: str | Path,
    journal_dir: Path,
    *,
    ladder: bool = True,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[str], None] | None = None,
    prepared=None,
) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """(cases, largest pushes): every case of :func:`default_cases` (and, for walkers with
    ``ladder``, the push ladder) run, resuming the finished rows of ``journal_dir``."""
    run_dir = str(run_dir)
    module, setup = prepared or prepare(run_dir)
    links = tuple(
        n for n in (setup.plant.model.body(i).name for i in range(setup.plant.model.nbody))
    )
    cases = default_cases(setup, links)
    kind = setup.result.schedule.library.kind
    push_ladder, ladder_summary = kind_hook(kind, "push_ladder"), kind_hook(kind, "ladder_summary")
    steps = push_ladder(setup) if ladder and push_ladder is not None else []
    inputs = {**setup.result.schedule.input_hashes(), "plant": setup.settings.to_dict()}
    todo_all = cases + steps
    for c in todo_all:
        if setup.settings.cpg != "planned":  # the setting the run was prepared with
            c["base"] = {"cpg": setup.settings.cpg}
        c["key"] = case_key(inputs, c)
    journal = journal_dir / JOURNAL
    done = _journal_rows(journal, {c["key"] for c in todo_all})
    todo = [c for c in todo_all if c["key"] not in done]
    if progress:
        progress(
            f"robustness: {len(todo_all)} cases ({len(steps)} of the push ladder), "
            f"{len(todo_all) - len(todo)} already done"
        )
    if todo:
        journal_dir.mkdir(parents=True, exist_ok=True)
        started, finished = time.perf_counter(), 0
        with open(journal, "a", encoding="utf-8") as log:
            for row in execute_calls(run_case, [(run_dir, c) for c in todo], scheduler, workers):
                done[row["key"]] = row
                finished += 1
                log.write(json.dumps(row, sort_keys=True) + "\n")
                log.flush()
                if progress:
                    verdict = (
                        "holds"
                        if row["holds"]
                        else (
                            f"falls at {row['failure_time_s']:.2f} s"
                            if row["fell"]
                            else "falls short"
                        )
                    )
                    left = (time.perf_counter() - started) / finished * (len(todo) - finished)
                    progress(
                        f"  {len(done)}/{len(todo_all)} {row['case']}: {verdict} "
                        f"(about {_duration(left)} left)"
                    )
    table = pd.DataFrame([done[c["key"]] for c in cases]).drop(columns="key")
    pushes = ladder_summary(pd.DataFrame([done[c["key"]] for c in steps])) if steps else None
    return table, pushes


def _duration(seconds: float) -> str:
    """A time left in words: ``45 s``, ``3 min 20 s``, ``1 h 05 min``."""
    seconds = max(0, int(round(seconds)))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def _journal_rows(journal: Path, keys: set[str]) -> dict[str, dict]:
    """The whole rows of an earlier run's journal that belong to these cases."""
    done: dict[str, dict] = {}
    if not journal.is_file():
        return done
    for line in journal.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            row = json.loads(line)
        except (json.JSONDecodeError, RecursionError):
            continue
        if isinstance(row, dict) and row.get("key") in keys and isinstance(row.get("holds"), bool):
            done[row["key"]] = row
    return done
