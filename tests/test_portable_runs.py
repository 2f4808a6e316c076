"""A run folder moved with its inputs (issue 41): ``provenance.json`` and ``closed_loop.json``
record every input by its absolute path, its path relative to the folder and its SHA-256, and
a library built from a URDF records that URDF relative to the library file; so ``report``,
``export ros2`` and ``closed-loop`` work on a project folder that was moved or copied, and
refuse one whose inputs changed."""

from __future__ import annotations

import json
import shutil

from cli_runner import invoke
from planar_arm import planar_recipe, planar_urdf

SCHEDULE = """library = "../libraries/arm.h5"
duration = 3.0
[cpg]
B = 15.0
K = 10.0
D = 25.0
gamma = 10.0
[initial]
motion = "circle"
[[segment]]
start = 0.0
motion = "circle"
"""


def test_a_moved_project_folder_still_reports_exports_and_runs_closed_loop(tmp_path):
    project = tmp_path / "project"
    (project / "libraries").mkdir(parents=True)
    (project / "experiments").mkdir()
    planar_urdf(project / "libraries" / "arm.urdf")
    recipe = planar_recipe("arm.urdf", ik="samples = 32\nharmonics = 4", radius=0.05)
    (project / "libraries" / "arm.toml").write_text(recipe)
    library = project / "libraries" / "arm.h5"
    assert (
        invoke("-q", "build-library", project / "libraries" / "arm.toml", "--out", library)[0] == 0
    )
    (project / "experiments" / "run.toml").write_text(SCHEDULE)
    run = project / "results" / "run"
    assert (
        invoke("-q", "simulate", "--schedule", project / "experiments" / "run.toml", "--out", run)[
            0
        ]
        == 0
    )
    prov = json.loads((run / "provenance.json").read_text())
    assert prov["inputs"]["schedule"]["relative"] == "../../experiments/run.toml"
    assert prov["inputs"]["library"]["relative"] == "../../libraries/arm.h5"

    moved = tmp_path / "elsewhere" / "project"
    moved.parent.mkdir()
    shutil.move(project, moved)
    run = moved / "results" / "run"
    for command in (
        ("report", run),
        ("export", "ros2", run, "--out", moved / "run.yaml"),
        ("closed-loop", run, "--no-switches"),
    ):
        result = invoke("-q", *command)
        assert result.exit_code in (0, 1), (command, result.stderr)
    loop = json.loads((run / "closed_loop.json").read_text())
    assert loop["inputs"]["schedule"]["relative"] == "../../experiments/run.toml"
    assert (run / "fig07_joints.png").is_file() and (moved / "run.yaml").is_file()

    # the inputs found by their relative paths must still be the ones the run was made from
    schedule = moved / "experiments" / "run.toml"
    schedule.write_text(schedule.read_text().replace("gamma = 10.0", "gamma = 5.0"))
    result = invoke("report", run)
    assert result.exit_code == 2 and "changed since the run" in result.stderr, result.stderr
