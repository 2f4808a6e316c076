"""Hostile input, round 3 (issue 40): each class of the issue's hostile pass, tried as a new
user would, through the command line. Every case is refused at its source in one line
``error: FILE: FIELD: message`` naming the file and the key (or dataset, joint, link), exit
status 2, with nothing written; each of these tests fails on the code before the issue."""

from __future__ import annotations

import json
import os
import shutil
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest
from cli_runner import invoke
from planar_arm import planar_recipe, planar_urdf

from cpgtool import CpgtoolError
from cpgtool.core.errors import printable
from cpgtool.files.hdf5_integrity import seal
from cpgtool.library.store import MAX_HARMONICS, MotionLibrary

ROOT = Path(__file__).resolve().parents[1]
IIWA = ROOT / "libraries" / "iiwa.h5"


def one_error_line(result, file) -> str:
    assert result.exit_code == 2, (result.exit_code, result.stdout[-300:], result.stderr)
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"error: {file}"), lines[0]
    return lines[0]


def edited_library(tmp_path: Path, name: str, edit) -> Path:
    """The iiwa library with ``edit(h5)`` applied and sealed again (a file whose checksum
    vouches for it: only the reader's own checks can refuse it)."""
    path = tmp_path / f"{name}.h5"
    shutil.copy(IIWA, path)
    with h5py.File(path, "a") as h5:
        edit(h5)
    seal(path)
    return path


def _empty(h5):
    for key in list(h5["motions"]):
        del h5["motions"][key]


def _harmonics(h5):
    g = h5["motions/horizontal_circle"]
    for key in ("a", "b"):
        del g[key]
        g[key] = np.zeros((7, 200_000))


def _newline(h5):
    h5.move("motions/horizontal_circle", "motions/horiz\nontal")


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (_empty, "/motions: holds no motions"),
        (
            _harmonics,
            f"/motions/horizontal_circle/a: 200000 harmonics, more than the {MAX_HARMONICS}",
        ),
        (_newline, "/motions/horiz\\nontal: character 5"),
    ],
    ids=["empty", "harmonics", "newline"],
)
def test_sealed_libraries_with_no_motions_huge_series_or_control_characters(tmp_path, edit, field):
    lib = edited_library(tmp_path, edit.__name__, edit)
    out = tmp_path / "c"
    for command in (("validate", lib), ("export", "c", lib, "--out", out)):
        line = one_error_line(invoke(*command), lib)
        assert field in line, line
        assert "\n" not in line
    assert not out.exists()


def test_a_library_is_made_with_one_motion_at_least():
    lib = MotionLibrary.load(IIWA)
    with pytest.raises(CpgtoolError, match="holds no motions"):
        MotionLibrary(lib.name, lib.robot, lib.limits, [], recipe=lib.recipe)


def test_every_error_is_one_line_with_names_and_paths_escaped():
    err = CpgtoolError("unknown motion 'a\nb'\x1b[2J", file="x\ny.toml", field="motions/a\u202eb")
    text = err.one_line()
    assert "\n" not in text and "\x1b" not in text and "\u202e" not in text
    assert text == "x\\ny.toml: motions/a\\u202eb: unknown motion 'a b'\\x1b[2J"
    assert printable("plain é 日本 text") == "plain é 日本 text"


# -- URDFs --------------------------------------------------------------------------------
def _recipe(tmp_path: Path, urdf: str, joints: str = "") -> Path:
    path = tmp_path / "recipe.toml"
    path.write_text(planar_recipe(urdf, joints))
    return path


def _arm(tmp_path: Path, name: str, edit=None, types=("revolute",) * 3) -> Path:
    urdf = planar_urdf(tmp_path / f"{name}.urdf", types)
    if edit is not None:
        urdf.write_text(edit(urdf.read_text()))
    return urdf


@pytest.mark.parametrize(
    ("types", "edit", "where", "what"),
    [
        (("floating", "revolute", "revolute"), None, "joint 'j1'", "a floating joint"),
        (("revolute", "planar", "revolute"), None, "joint 'j2'", "a planar joint"),
        (None, lambda t: t.replace('value="1.0"', 'value="-1.0"', 1), "link 'l1'", "mass -1"),
        (
            None,
            lambda t: t.replace('ixx="0.001"', 'ixx="-0.5"', 1),
            "link 'l1'",
            "negative principal moment",
        ),
        (
            None,
            lambda t: t.replace('lower="-2.6" upper="2.6"', 'lower="2.6" upper="-2.6"', 1),
            "joint 'j1'",
            "its <limit> gives [2.6, -2.6] rad",
        ),
    ],
    ids=["floating", "planar", "negative_mass", "negative_inertia", "inverted_limit"],
)
def test_urdf_faults_are_named_in_the_urdf_before_any_solve(tmp_path, types, edit, where, what):
    urdf = _arm(tmp_path, "arm", edit, types or ("revolute",) * 3)
    out = tmp_path / "lib.h5"
    line = one_error_line(invoke("build-library", _recipe(tmp_path, urdf.name), "--out", out), urdf)
    assert f"{urdf}: {where}: " in line and what in line, line
    assert "N m" not in line  # never a torque of a negative mass
    assert not out.exists()


def test_the_urdf_checks_keep_massless_frames(tmp_path):
    urdf = _arm(tmp_path, "arm", lambda t: t.replace('<mass value="1.0"/>', '<mass value="0"/>', 1))
    recipe = _recipe(tmp_path, urdf.name)
    assert invoke("-q", "build-library", recipe, "--out", tmp_path / "lib.h5").exit_code == 0


@pytest.mark.parametrize(
    ("joints", "field"),
    [
        ('[joints]\nnames = ["j1", "j2"]\nhold = {j3 = "x"}', "joints.hold.j3: expected a number"),
        ('[joints]\nnames = ["j1", "j2"]\nhold = {j9 = 0.1}', "joints.hold.j9: 'j9' is not a held"),
        ('[joints]\nnames = ["j1", "j2"]\nhold = {j1 = 0.1}', "joints.hold.j1: 'j1' is not a held"),
        ('[joints]\nnames = ["j1", "j9"]', "joints.names: no joint 'j9'"),
        (
            "[joints]\nupper_deg = -200",
            "joints.upper_deg: joint j1: [-2.6, -3.49066] rad, not a finite",
        ),
    ],
    ids=["hold_value", "hold_unknown", "hold_driven", "names", "recipe_bound"],
)
def test_joint_keys_are_named_as_the_recipe_wrote_them(tmp_path, joints, field):
    urdf = _arm(tmp_path, "arm")
    recipe = _recipe(tmp_path, urdf.name, joints)
    line = one_error_line(invoke("build-library", recipe, "--out", tmp_path / "l.h5"), recipe)
    assert f"{recipe}: {field}" in line, line


LIMITS = """
joint_limits:
  j1:
    has_position_limits: true
    min_position: {min_position}
    max_position: 2.0
"""


@pytest.mark.parametrize(
    ("value", "problem"),
    [
        ("true", "expected a number, got True"),
        ("null", "expected a number, got None"),
        ('"-1.0"', "expected a number, got '-1.0'"),
        ("-1.0\n    min_position: -1.5", "given twice in one mapping (lines 5 and 6)"),
    ],
    ids=["boolean", "null", "string", "duplicate"],
)
def test_limits_files_take_numbers_and_each_key_once(tmp_path, value, problem):
    urdf = _arm(tmp_path, "arm")
    limits = tmp_path / "limits.yaml"
    limits.write_text(LIMITS.format(min_position=value))
    recipe = _recipe(tmp_path, urdf.name, '[joints]\nlimits_file = "limits.yaml"')
    line = one_error_line(invoke("build-library", recipe, "--out", tmp_path / "l.h5"), limits)
    assert "min_position: " + problem in line, line


def test_a_toml_key_given_twice_is_named(tmp_path):
    schedule = tmp_path / "twice.toml"
    schedule.write_text(f'library = "{IIWA}"\nduration = 1.0\n[cpg]\nB = 1.0\nK = 2.0\nB = 3.0\n')
    line = one_error_line(invoke("validate", IIWA, "--schedule", schedule), schedule)
    assert "cpg.B: given twice (the second time at line 6)" in line, line


# -- runs whose inputs moved ------------------------------------------------------------------
@pytest.fixture(scope="module")
def arm_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("arm_run")
    urdf = _arm(tmp, "planar3")
    assert invoke("-q", "build-library", _recipe(tmp, urdf.name), "--out", tmp / "arm.h5")[0] == 0
    (tmp / "run.toml").write_text(
        'library = "arm.h5"\nduration = 4.0\n[cpg]\nB = 15.0\nK = 10.0\nD = 25.0\ngamma = 10.0\n'
        '[initial]\nmotion = "circle"\n[[segment]]\nstart = 0.0\nmotion = "circle"\n'
    )
    assert invoke("-q", "simulate", "--schedule", tmp / "run.toml", "--out", tmp / "run")[0] == 0
    return tmp


def test_a_run_whose_schedule_path_is_a_folder_names_its_provenance(arm_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(arm_run / "run", run)
    prov = json.loads((run / "provenance.json").read_text())
    (run / "provenance.json").write_text(json.dumps({**prov, "schedule": "/"}))
    for command in (("report", run), ("export", "ros2", run, "--out", tmp_path / "r.yaml")):
        line = one_error_line(invoke(*command), run / "provenance.json")
        assert "schedule: the run's schedule / is a folder" in line, line


def test_a_run_whose_urdf_is_gone_names_the_library(arm_run, tmp_path):
    urdf, hidden = arm_run / "planar3.urdf", arm_run / "planar3.urdf.away"
    os.replace(urdf, hidden)
    try:
        for command in (
            ("report", arm_run / "run", "--out", tmp_path / "rep"),
            ("export", "ros2", arm_run / "run", "--out", tmp_path / "r.yaml"),
            ("closed-loop", arm_run / "run", "--out", tmp_path / "cl"),
        ):
            line = one_error_line(invoke(*command), arm_run / "arm.h5")
            assert f"/@robot: the robot's URDF {urdf} is gone" in line, line
    finally:
        os.replace(hidden, urdf)
    assert not any((tmp_path / name).exists() for name in ("rep", "r.yaml", "cl"))


# -- schedules and outputs --------------------------------------------------------------------
def test_clip_margin_is_named_with_its_range(arm_run):
    text = (arm_run / "run.toml").read_text()
    bad = arm_run / "clip.toml"
    bad.write_text("clip_margin = 1.5\n" + text)
    line = one_error_line(invoke("validate", arm_run / "arm.h5", "--schedule", bad), bad)
    assert "clip_margin: must be below 1, got 1.5" in line


@pytest.mark.parametrize(
    "comparison",
    ["window = -1", "window = nan", 'match_effort = "x"', "bogus = 1", "window = 100"],
)
def test_validate_reads_comparison_as_simulate_does(tmp_path, comparison):
    schedule = tmp_path / "cmp.toml"
    schedule.write_text(
        f'library = "{ROOT / "libraries" / "biped.h5"}"\nduration = 12.0\n'
        "[cpg]\nB = 40.0\nK = 30.0\nD = 60.0\ngamma = 10.0\n"
        '[initial]\nmotion = "stand"\n[[segment]]\nstart = 0.0\nmotion = "walk_L50_T2"\n'
        f"[comparison]\n{comparison}\n"
    )
    lines = {
        one_error_line(invoke(*command), schedule)
        for command in (
            ("validate", ROOT / "libraries" / "biped.h5", "--schedule", schedule),
            ("simulate", "--schedule", schedule, "--out", tmp_path / "out"),
        )
    }
    assert len(lines) == 1 and "comparison." in lines.pop()
    assert not (tmp_path / "out").exists()


def test_an_empty_output_path_is_refused_and_dot_follows_the_policy(arm_run, tmp_path):
    cwd = os.getcwd()
    work = tmp_path / "work"
    work.mkdir()
    (work / "mine.txt").write_text("a file of the user's")
    try:
        os.chdir(work)
        schedule = arm_run / "run.toml"
        for command in (
            ("simulate", "--schedule", schedule, "--out", ""),
            ("simulate", "--schedule", schedule, "--out="),
            ("export", "c", arm_run / "arm.h5", "--out", ""),
        ):
            result = invoke(*command)
            assert result.exit_code == 2 and result.stderr.startswith("error: --out: cannot be")
        line = one_error_line(invoke("simulate", "--schedule", schedule, "--out", "."), work)
        assert "was not made by cpgtool" in line
        assert sorted(os.listdir(work)) == ["mine.txt"]
        (work / "mine.txt").unlink()  # an empty working folder is an empty folder: accepted
        assert invoke("-q", "simulate", "--schedule", schedule, "--out", ".").exit_code == 0
        assert (work / "provenance.json").is_file()
    finally:
        os.chdir(cwd)


# -- sweeps -----------------------------------------------------------------------------------
GRID = "seed = 1\nruns = 'grid'\ninitial_states = 1\nbatch = 2\ndt = 0.005\n[parameters]\n"


def test_a_sweep_journal_that_is_a_folder_is_refused_even_with_force(arm_run, tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID + "gamma = [0.0, 5.0]\n")
    out = tmp_path / "sweep"
    (out / "runs.partial.jsonl").mkdir(parents=True)
    result = invoke(
        "--force", "sweep", "--schedule", arm_run / "run.toml", "--grid", grid, "--out", out
    )
    line = one_error_line(result, out / "runs.partial.jsonl")
    assert "is a folder, not a sweep journal" in line
    assert os.listdir(out) == ["runs.partial.jsonl"]  # no marker written


def test_a_sweep_journal_without_its_marker_is_resumed(arm_run, tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID + "gamma = [0.0, 5.0]\n")
    first = tmp_path / "first"
    schedule = arm_run / "run.toml"
    assert invoke("-q", "sweep", "--schedule", schedule, "--grid", grid, "--out", first)[0] == 0
    import pandas as pd

    rows = pd.read_parquet(first / "runs.parquet").to_dict("records")
    journal = tmp_path / "second" / "runs.partial.jsonl"
    journal.parent.mkdir()
    journal.write_text(
        json.dumps({k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in rows[0].items()})
        + "\n"
    )
    result = invoke("sweep", "--schedule", schedule, "--grid", grid, "--out", journal.parent)
    assert result.exit_code == 0, result.stderr
    assert "1 already done, 1 to run" in result.stderr
    again = pd.read_parquet(journal.parent / "runs.parquet")
    assert again.equals(pd.read_parquet(first / "runs.parquet"))


def test_a_journal_line_of_another_file_does_not_make_a_folder_cpgtools(tmp_path):
    from cpgtool.files.output_paths import check_output_folder

    folder = tmp_path / "foreign"
    folder.mkdir()
    (folder / "runs.partial.jsonl").write_text(textwrap.dedent('{"user": "cpgtool fan"}\n'))
    with pytest.raises(CpgtoolError, match="was not made by cpgtool"):
        check_output_folder(folder)


def test_an_empty_grid_list_is_refused_not_read_as_absent(arm_run, tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID + "B = []\n")
    out = tmp_path / "sweep"
    result = invoke("sweep", "--schedule", arm_run / "run.toml", "--grid", grid, "--out", out)
    assert "parameters.B: expected one or more values" in one_error_line(result, grid)
    assert not out.exists()
