"""docs/results.md's commanded walk (``experiments/biped_walk_commanded.toml``: four commands
to a gait family, walked by swing blends) is what the run and its closed loop give: each
number formatted from the written run and found in the page (issue 41: a number a run
produces cannot drift from the docs)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_documented_commanded_walk_is_what_the_run_gives(tmp_path):
    from cpgtool.reports.closed_loop_report import closed_loop_report
    from cpgtool.runs.simulate_file import simulate_file
    from cpgtool.runs.simulation import load_result
    from cpgtool.walking.walks.walking_view import walking_view

    run = tmp_path / "commanded"
    simulate_file(ROOT / "experiments" / "biped_walk_commanded.toml", run)
    result = load_result(run)
    view = walking_view(result)
    every = np.arange(result.t.size)
    blends = sum("family" in seg.motion.metadata for seg in result.trajectory.segments)
    closed_loop_report(run, run, progress=lambda m: None)
    loop = json.loads((run / "closed_loop.json").read_text())
    head = loop["headline"]
    assert loop["holds"]
    fragments = [
        f"`biped_walk_commanded` (165 s, four commands, {blends} swing blends) keeps both zero "
        f"moment points >= {100 * np.minimum(view.margin, view.full_margin).min():.2f} cm "
        "inside at every sample",
        f"no sole deeper than {-1e3 * view.lowest_sole_point().min():.2f} mm",
        f"no standing foot sliding more than {1e3 * view.other_foot_slide(every):.2f} mm",
        f"centre of pressure inside on {100 * head['cop_inside_fraction']:.2f} % of samples, "
        f"slip <= {head['max_slip_per_step_mm']:.2f} mm per step, {head['walked_m']:.3f} m of "
        f"{head['reference_walked_m']:.3f} m",
    ]
    text = " ".join((ROOT / "docs" / "results.md").read_text().split())
    missing = [f for f in fragments if f not in text]
    assert not missing, missing
