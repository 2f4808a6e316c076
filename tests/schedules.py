"""Schedules written by tests: one place for the TOML every test run starts from."""

from __future__ import annotations

from pathlib import Path

from cpgtool.runs.simulate_file import simulate_file

#: Table II's gains (the arms) and Table IV's (the biped)
ARM_GAINS = {"B": 15.0, "K": 10.0, "D": 25.0, "gamma": 10.0}
BIPED_GAINS = {"B": 40.0, "K": 30.0, "D": 60.0, "gamma": 10.0}


def schedule_text(
    library: Path,
    duration: float,
    initial: str,
    segments: list[tuple[float, str, float | None]],
    *,
    sample_rate: float = 100.0,
    blend: float | None = None,
    gains: dict = ARM_GAINS,
    extra: str = "",
) -> str:
    """A schedule: ``segments`` as (start, motion, period or None), ``initial`` the motion
    the run starts at rest on, ``blend`` the [switching] blend, ``extra`` more TOML (a
    [plant] table, per-segment keys are not needed by the tests)."""
    lines = [f'library = "{library}"', f"duration = {duration}", f"sample_rate = {sample_rate}"]
    if blend is not None:
        lines += ["[switching]", f"blend = {blend}"]
    lines += [
        "[cpg]",
        *(f"{k} = {v}" for k, v in gains.items()),
        extra,
        "[initial]",
        f'motion = "{initial}"',
    ]
    for start, motion, period in segments:
        lines += ["[[segment]]", f"start = {start}", f'motion = "{motion}"']
        if period is not None:
            lines.append(f"period = {period}")
    return "\n".join(lines) + "\n"


def write_schedule(folder: Path, name: str, text: str) -> Path:
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def simulated(folder: Path, name: str, text: str) -> Path:
    """The run folder of the schedule ``text`` (written as ``folder/name.toml``)."""
    out = folder / name
    simulate_file(write_schedule(folder, name, text), out)
    return out
