"""One error boundary: every command turns a failure its inputs cause into one line
``error: FILE: FIELD: message`` and exit status 2, with no traceback and no output written.

Each case below is one class of the adversarial findings of issue 10 (files that are not UTF-8,
extreme numbers, damaged HDF5 and run files, damaged provenance, bad output paths, bad CLI
options, deep TOML, sizes with no sanity check), run in-process through the CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from cli_runner import invoke

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "libraries" / "iiwa.h5"
SCHEDULE_TEXT = (ROOT / "experiments" / "iiwa_rehab_instant.toml").read_text()
GRID_TEXT = (ROOT / "experiments" / "iiwa_gamma_sweep.toml").read_text()
RECIPE_TEXT = (ROOT / "libraries" / "iiwa.toml").read_text()


def assert_input_error(result, file, out: Path | None = None, field: str | None = None):
    """Exit 2, the last stderr line ``error: FILE: ...`` (the only error line), no traceback,
    nothing written at ``out``."""
    stderr = result.stderr
    assert result.exit_code == 2, (result.exit_code, stderr)
    assert "Traceback" not in stderr
    errors = [line for line in stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, stderr
    assert stderr.strip().splitlines()[-1] == errors[0]
    assert errors[0].startswith(f"error: {file}"), errors[0]
    if field:
        assert f": {field}" in errors[0], errors[0]
    if out is not None:
        assert not out.exists() or not any(out.iterdir()), sorted(out.iterdir())


@pytest.fixture
def work(tmp_path):
    shutil.copy(LIBRARY, tmp_path / "iiwa.h5")
    (tmp_path / "schedule.toml").write_text(
        SCHEDULE_TEXT.replace("../libraries/iiwa.h5", "iiwa.h5")
    )
    (tmp_path / "grid.toml").write_text(GRID_TEXT)
    (tmp_path / "recipe.toml").write_text(RECIPE_TEXT)
    return tmp_path


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A real run folder (simulate of a 30 s schedule) to damage."""
    base = tmp_path_factory.mktemp("run")
    shutil.copy(LIBRARY, base / "iiwa.h5")
    text = SCHEDULE_TEXT.replace("../libraries/iiwa.h5", "iiwa.h5")
    text = text.replace("duration = 120.0", "duration = 30.0")
    text = text.split("[[segment]]\nstart = 48.0")[0]
    (base / "schedule.toml").write_text(text)
    result = invoke("simulate", "--schedule", base / "schedule.toml", "--out", base / "run")
    assert result.exit_code == 0, result.stderr
    return base / "run"


def damaged_run(run_dir, tmp_path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    return copy


# -- files that are not UTF-8 ------------------------------------------------------------


@pytest.mark.parametrize("which", ["schedule", "grid", "recipe"])
def test_files_that_are_not_utf8(work, which):
    path = work / f"{which}.toml"
    path.write_bytes(path.read_bytes()[:40] + b"\xff\xfe\x00bad" + path.read_bytes()[40:])
    out = work / "out"
    args = {
        "schedule": ("simulate", "--schedule", path, "--out", out),
        "grid": ("sweep", "--schedule", work / "schedule.toml", "--grid", path, "--out", out),
        "recipe": ("build-library", path, "--out", out / "lib.h5"),
    }[which]
    assert_input_error(invoke(*args), path, out)


def test_provenance_that_is_not_utf8(run_dir, tmp_path):
    run = damaged_run(run_dir, tmp_path)
    (run / "provenance.json").write_bytes(b"\xff" + (run / "provenance.json").read_bytes())
    assert_input_error(
        invoke("report", run, "--out", tmp_path / "rep"), run / "provenance.json", tmp_path / "rep"
    )


# -- extreme numbers ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("duration = 120.0", "duration = 1e9", "duration"),
        ("sample_rate = 100.0", "sample_rate = 1e300", "sample_rate"),
        ("B = 15.0", "B = 1e300", "cpg.B"),
        ("K = 10.0", "K = 1e-300", "cpg.K"),
        ("gamma = 10.0", "gamma = 1e300", "cpg.gamma"),
        ("duration = 120.0", "duration = 120.0\nrtol = 1e-300", "rtol"),
        ("duration = 120.0", "duration = 120.0\natol = 1e300", "atol"),
        ("duration = 120.0", "duration = 120.0\nstep_rate = 1e300", "step_rate"),
        (
            "duration = 120.0",
            "duration = 120.0\nconvergence_tolerance = 1e300",
            "convergence_tolerance",
        ),
    ],
)
def test_extreme_numbers_in_a_schedule(work, old, new, field):
    path = work / "schedule.toml"
    assert old in SCHEDULE_TEXT
    path.write_text(path.read_text().replace(old, new, 1))
    out = work / "out"
    assert_input_error(invoke("simulate", "--schedule", path, "--out", out), path, out, field)


def test_recipe_margin_larger_than_a_half_range(work):
    path = work / "recipe.toml"
    path.write_text(RECIPE_TEXT.replace("joint_margin_deg = 10", "joint_margin_deg = 500"))
    out = work / "out"
    assert_input_error(
        invoke("build-library", path, "--out", out / "lib.h5"), path, out, "ik.joint_margin_deg"
    )


# -- damaged HDF5 libraries and run files -----------------------------------------------------


def _flip_bytes(path: Path, fraction: float):
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(7)
    start = int(len(data) * fraction)
    for i in rng.integers(start, min(start + 4096, len(data)), 64):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "damage",
    ["bit_flips", "missing_group", "soft_link_loop", "external_link", "truncated", "nan_data"],
)
def test_damaged_libraries(work, damage):
    lib = work / "iiwa.h5"
    if damage == "bit_flips":
        _flip_bytes(lib, 0.5)
    elif damage == "truncated":
        lib.write_bytes(lib.read_bytes()[: lib.stat().st_size // 2])
    else:
        with h5py.File(lib, "r+") as h5:
            if damage == "missing_group":
                del h5["joints"]
            elif damage == "soft_link_loop":
                name = next(iter(h5["motions"]))
                del h5["motions"][name]["a"]
                h5["motions"][name]["a"] = h5py.SoftLink(f"/motions/{name}/loop")
                h5["motions"][name]["loop"] = h5py.SoftLink(f"/motions/{name}/a")
            elif damage == "external_link":
                name = next(iter(h5["motions"]))
                del h5["motions"][name]["b"]
                h5["motions"][name]["b"] = h5py.ExternalLink("/etc/passwd", "/x")
            elif damage == "nan_data":
                name = next(iter(h5["motions"]))
                h5["motions"][name]["a"][0, 0] = np.nan
    out = work / "out"
    result = invoke("simulate", "--schedule", work / "schedule.toml", "--out", out)
    assert_input_error(result, work / "schedule.toml", out, "library")
    assert_input_error(invoke("validate", lib), lib)


@pytest.mark.parametrize("damage", ["truncated", "missing_dataset", "nan_data", "bit_flips"])
def test_damaged_run_files(run_dir, tmp_path, damage):
    run = damaged_run(run_dir, tmp_path)
    h5 = run / "run.h5"
    if damage == "truncated":
        h5.write_bytes(h5.read_bytes()[: h5.stat().st_size // 3])
    elif damage == "bit_flips":
        _flip_bytes(h5, 0.3)
    else:
        with h5py.File(h5, "r+") as f:
            if damage == "missing_dataset":
                del f["x"]
            else:
                f["y"][3, 0] = np.nan
    out = tmp_path / "rep"
    assert_input_error(invoke("report", run, "--out", out), h5, out)


# -- damaged provenance.json -----------------------------------------------------------------


@pytest.mark.parametrize(
    "text,field",
    [
        ("{not json", None),
        ("[1, 2, 3]", None),
        ("drop gains", "gains"),
        ("gains as a string", "gains"),
        ("schedule as a number", "schedule"),
    ],
)
def test_damaged_provenance(run_dir, tmp_path, text, field):
    run = damaged_run(run_dir, tmp_path)
    prov_path = run / "provenance.json"
    prov = json.loads(prov_path.read_text())
    if text == "drop gains":
        del prov["gains"]
        text = json.dumps(prov)
    elif text == "gains as a string":
        prov["gains"] = "fast"
        text = json.dumps(prov)
    elif text == "schedule as a number":
        prov["schedule"] = 3
        text = json.dumps(prov)
    prov_path.write_text(text)
    out = tmp_path / "rep"
    assert_input_error(invoke("report", run, "--out", out), prov_path, out, field)


# -- output paths ----------------------------------------------------------------------------


def test_output_folder_that_is_a_file(work):
    out = work / "out"
    out.write_text("in the way")
    assert_input_error(invoke("simulate", "--schedule", work / "schedule.toml", "--out", out), out)
    assert out.read_text() == "in the way"


def test_output_file_that_is_a_directory(work):
    out = work / "lib.h5"
    out.mkdir()
    assert_input_error(invoke("build-library", work / "recipe.toml", "--out", out), out)


def test_output_name_too_long(work):
    out = work / ("x" * 300)
    assert_input_error(invoke("simulate", "--schedule", work / "schedule.toml", "--out", out), out)


def test_output_folder_below_a_file(work):
    (work / "afile").write_text("")
    out = work / "afile" / "run"
    assert_input_error(invoke("simulate", "--schedule", work / "schedule.toml", "--out", out), out)


# -- CLI options, deep TOML ------------------------------------------------------------------


@pytest.mark.parametrize(
    "option,value", [("--workers", "-1"), ("--workers", "0"), ("--scheduler", "not a url")]
)
def test_bad_sweep_options(work, option, value):
    out = work / "out"
    result = invoke(
        "sweep",
        "--schedule",
        work / "schedule.toml",
        "--grid",
        work / "grid.toml",
        "--out",
        out,
        option,
        value,
    )
    assert_input_error(result, option, out)


def test_negative_seed_in_a_grid(work):
    path = work / "grid.toml"
    path.write_text(GRID_TEXT.replace("seed = 1", "seed = -4"))
    out = work / "out"
    result = invoke("sweep", "--schedule", work / "schedule.toml", "--grid", path, "--out", out)
    assert_input_error(result, path, out, "seed")


def test_deeply_nested_toml(work):
    path = work / "schedule.toml"
    path.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    out = work / "out"
    assert_input_error(invoke("simulate", "--schedule", path, "--out", out), path, out)


# -- sizes with no sanity check --------------------------------------------------------------


def test_a_huge_grid_needs_yes(work):
    path = work / "grid.toml"
    path.write_text(
        GRID_TEXT.replace(
            "gamma = [0.0, 2.0, 5.0, 10.0, 20.0]",
            "gamma = [" + ", ".join(str(0.01 * i) for i in range(500)) + "]",
        ).replace("initial_states = 4", "initial_states = 4000")
    )
    out = work / "out"
    result = invoke("sweep", "--schedule", work / "schedule.toml", "--grid", path, "--out", out)
    assert_input_error(result, path, out, "runs")
    assert "2000000 runs" in result.stderr and "--yes" in result.stderr


def test_a_billion_random_samples_are_refused(work):
    path = work / "grid.toml"
    path.write_text(
        GRID_TEXT.replace('runs = "grid"', 'runs = "random"\nsamples = 1000000000').replace(
            "gamma = [0.0, 2.0, 5.0, 10.0, 20.0]", "gamma = [0.0, 20.0]"
        )
    )
    out = work / "out"
    result = invoke("sweep", "--schedule", work / "schedule.toml", "--grid", path, "--out", out)
    assert_input_error(result, path, out, "samples")


def test_a_300_harmonic_recipe_is_refused(work):
    path = work / "recipe.toml"
    path.write_text(RECIPE_TEXT.replace("harmonics = 8 ", "harmonics = 300 "))
    out = work / "out"
    assert_input_error(
        invoke("build-library", path, "--out", out / "lib.h5"), path, out, "ik.harmonics"
    )
