"""Fuzz test of the error boundary: random mutations of valid schedules, recipes, grids,
libraries and run folders (bytes flipped, keys dropped or renamed, values replaced by NaN, inf,
huge, negative, zero or a wrong type; HDF5 datasets and groups deleted or overwritten), fed to
every command in-process through ``cpgtool.cli.run``.

Every outcome must be one the README documents: success (0), a failed check (1, validate), or
one line ``error: FILE: ...`` naming the damaged file with exit status 2 and no output written.
An internal error (3) or an exception escaping the boundary fails the test. Derandomized, so CI
runs the same cases every time (``CPGTOOL_FUZZ_EXAMPLES`` sets the count per input kind)."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from cli_runner import invoke
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cpgtool.core.hdf5_integrity import seal

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = int(os.environ.get("CPGTOOL_FUZZ_EXAMPLES", "40"))
FUZZ = settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
                suppress_health_check=list(HealthCheck))

SCHEDULE = """title = "fuzz"
library = "iiwa.h5"
duration = 12.0
sample_rate = 50.0
method = "cvodes"
rtol = 1e-8
atol = 1e-8
convergence_tolerance = 0.001

[cpg]
B = 15.0
K = [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
D = 25.0
gamma = 10.0

[initial]
motion = "vertical_circle_center"
phase = 0.0

[[segment]]
start = 0.0
motion = "horizontal_circle"
period = 10.0

[[segment]]
start = 6.0
motion = "vertical_circle_center"
"""

GRID = """seed = 1
runs = "grid"
initial_states = 1
initial_fraction = 0.9
batch = 2
dt = 0.005
convergence_tolerance = 0.001

[parameters]
gamma = [0.0, 10.0]
B = [15.0]
"""

RECIPE = """[library]
name = "fuzz"
builder = "arm_circles"
robot = "iiwa14"
description = "one small circle and its centre"

[joints]
names = ["A1", "A2", "A3", "A4", "A5", "A6", "A7"]
position_limit_deg = [170, 120, 170, 120, 170, 120, 170]
velocity_limit_deg = 40

[ik]
frame = "flange"
orientation_rpy_deg = [0, 180, 0]
reference_posture_deg = [0, 40, 0, -80, 0, 60, 0]
joint_margin_deg = 10
samples = 24
harmonics = 3
smoothness_weight = 1.0

[[motion]]
name = "circle"
type = "circle"
center = [0.55, 0.0, 0.60]
normal = [0.0, 0.0, 1.0]
start = [1.0, 0.0, 0.0]
radius = 0.05
nominal_period = 10.0

[[motion]]
name = "centre"
type = "posture"
center_of = "circle"
"""

VALUES = ["nan", "inf", "-inf", "1e300", "-1e300", "1e-300", "-1", "0", '"text"', "[]",
          "{}", "true", "[1, 2, 3]", "1000000000000000000000000000000", '"../../etc/passwd"',
          "[nan, 1]", "-0.0", "2.5"]


def check_outcome(result, out: Path | None, files: list[Path]):
    code, stderr = result.exit_code, result.stderr
    assert code in (0, 1, 2), (code, stderr)
    assert "Traceback" not in stderr
    if code == 2:
        errors = [line for line in stderr.splitlines() if line.startswith("error:")]
        assert len(errors) == 1, stderr
        assert any(errors[0].startswith(f"error: {f}") for f in files), (errors[0], files)
        if out is not None:
            assert not out.exists() or not any(out.iterdir()), sorted(out.iterdir())


@st.composite
def text_mutations(draw, text: str) -> bytes:
    """A TOML text with 1-3 mutations: a value replaced, a line dropped, a key renamed, a
    line duplicated, or bytes flipped."""
    lines = text.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["value", "value", "drop", "rename", "duplicate", "bytes"]))
        i = draw(st.integers(0, len(lines) - 1))
        if kind == "value" and "=" in lines[i]:
            key = lines[i].split("=", 1)[0]
            lines[i] = f"{key}= {draw(st.sampled_from(VALUES))}"
        elif kind == "drop":
            del lines[i]
        elif kind == "rename" and "=" in lines[i]:
            key, value = lines[i].split("=", 1)
            lines[i] = f"{key.strip()}_x ={value}"
        elif kind == "duplicate":
            lines.insert(i, lines[i])
        if not lines:
            lines = [""]
    data = bytearray("\n".join(lines).encode())
    if draw(st.integers(0, 4)) == 0 and data:
        for _ in range(draw(st.integers(1, 8))):
            j = draw(st.integers(0, len(data) - 1))
            data[j] = draw(st.integers(0, 255))
    return bytes(data)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """Valid inputs (checked valid) and one real run folder."""
    d = tmp_path_factory.mktemp("fuzz_base")
    shutil.copy(ROOT / "libraries" / "iiwa.h5", d / "iiwa.h5")
    (d / "schedule.toml").write_text(SCHEDULE)
    (d / "grid.toml").write_text(GRID)
    (d / "recipe.toml").write_text(RECIPE)
    code, _, err = invoke("simulate", "--schedule", d / "schedule.toml", "--out", d / "run")
    assert code == 0, err
    code, _, err = invoke("validate", d / "iiwa.h5", "--schedule", d / "schedule.toml")
    assert code == 0, err
    return d


def fresh(base: Path, tmp: Path) -> Path:
    work = tmp / f"case{len(list(tmp.iterdir()))}"
    shutil.copytree(base, work)
    run_dir = work / "run"
    prov = json.loads((run_dir / "provenance.json").read_text())
    prov["schedule"] = str(work / "schedule.toml")
    (run_dir / "provenance.json").write_text(json.dumps(prov))
    return work


@FUZZ
@given(data=st.data())
def test_mutated_schedules(base, tmp_path_factory, data):
    work = fresh(base, tmp_path_factory.mktemp("s"))
    path = work / "schedule.toml"
    path.write_bytes(data.draw(text_mutations(SCHEDULE)))
    out = work / "out"
    check_outcome(invoke("simulate", "--schedule", path, "--out", out), out, [path])
    result = invoke("validate", work / "iiwa.h5", "--schedule", path)
    check_outcome(result, None, [path])


@FUZZ
@given(data=st.data())
def test_mutated_grids(base, tmp_path_factory, data):
    work = fresh(base, tmp_path_factory.mktemp("g"))
    path = work / "grid.toml"
    path.write_bytes(data.draw(text_mutations(GRID)))
    out = work / "out"
    result = invoke("sweep", "--schedule", work / "schedule.toml", "--grid", path,
                       "--out", out, "--workers", "1")
    check_outcome(result, out, [path])


@settings(FUZZ, max_examples=max(EXAMPLES // 4, 5))
@given(data=st.data())
def test_mutated_recipes(base, tmp_path_factory, data):
    work = fresh(base, tmp_path_factory.mktemp("r"))
    path = work / "recipe.toml"
    path.write_bytes(data.draw(text_mutations(RECIPE)))
    out = work / "out" / "lib.h5"
    result = invoke("build-library", path, "--out", out)
    check_outcome(result, out.parent, [path])


def _h5_items(h5) -> list[str]:
    names: list[str] = []
    h5.visit(names.append)
    return names


@st.composite
def h5_mutation(draw, path: Path):
    """Damage an HDF5 file: bytes flipped, truncated, an item deleted, a dataset overwritten
    with NaN, inf or huge values, an attribute replaced by a wrong type."""
    kind = draw(st.sampled_from(["flip", "truncate", "delete", "overwrite", "attribute"]))
    if kind in ("flip", "truncate"):
        data = bytearray(path.read_bytes())
        # positions as fractions of the length: file sizes vary with the paths inside
        if kind == "truncate":
            data = data[:int(draw(st.floats(0, 1)) * (len(data) - 1))]
        else:
            start = int(draw(st.floats(0, 1)) * (len(data) - 1))
            for _ in range(draw(st.integers(1, 64))):
                j = min(start + draw(st.integers(0, 2048)), len(data) - 1)
                data[j] ^= draw(st.integers(1, 255))
        path.write_bytes(bytes(data))
        return kind
    with h5py.File(path, "r+") as h5:
        items = _h5_items(h5)
        name = draw(st.sampled_from(items))
        obj = h5[name]
        if kind == "delete":
            del h5[name]
        elif (kind == "overwrite" and isinstance(obj, h5py.Dataset) and obj.dtype.kind == "f"
              and obj.size > 0):
            value = draw(st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1.0, 0.0]))
            arr = obj[()]
            if np.ndim(arr) == 0:
                obj[()] = value
            else:
                flat = np.array(arr, dtype=float).ravel()
                flat[int(draw(st.floats(0, 1)) * (flat.size - 1))] = value
                obj[...] = flat.reshape(np.shape(arr))
        else:
            keys = list(obj.attrs) or ["format"]
            key = draw(st.sampled_from(keys))
            obj.attrs[key] = draw(st.sampled_from([np.nan, -7, "garbage", b"\xff\xfe",
                                                   np.zeros(3)]))
    if draw(st.booleans()):
        # a structurally valid file with wrong contents, sealed again as if written by a
        # faulty tool: the reader's own checks (not the digest) must catch it
        seal(path)
    return kind


@FUZZ
@given(data=st.data())
def test_mutated_libraries(base, tmp_path_factory, data):
    work = fresh(base, tmp_path_factory.mktemp("l"))
    lib = work / "iiwa.h5"
    data.draw(h5_mutation(lib))
    result = invoke("validate", lib)
    check_outcome(result, None, [lib])
    out = work / "out"
    result = invoke("simulate", "--schedule", work / "schedule.toml", "--out", out)
    check_outcome(result, out, [work / "schedule.toml"])


@st.composite
def provenance_mutation(draw, path: Path):
    prov = json.loads(path.read_text())
    key = draw(st.sampled_from(sorted(prov)))
    kind = draw(st.sampled_from(["drop", "value", "text"]))
    if kind == "drop":
        del prov[key]
    elif kind == "value":
        prov[key] = draw(st.sampled_from([None, 3, -1.5, "x", [], {}, [1, 2], True]))
    if kind == "text":
        text = json.dumps(prov)
        cut = int(draw(st.floats(0, 1)) * len(text))
        path.write_bytes(text[:cut].encode() + draw(st.sampled_from([b"", b"\xff", b"]}"])))
    else:
        path.write_text(json.dumps(prov))


@FUZZ
@given(data=st.data())
def test_mutated_run_folders(base, tmp_path_factory, data):
    work = fresh(base, tmp_path_factory.mktemp("o"))
    run_dir = work / "run"
    if data.draw(st.booleans()):
        data.draw(provenance_mutation(run_dir / "provenance.json"))
    else:
        data.draw(h5_mutation(run_dir / "run.h5"))
    out = work / "report"
    result = invoke("report", run_dir, "--out", out)
    check_outcome(result, out, [run_dir / "provenance.json", run_dir / "run.h5",
                                   work / "schedule.toml", run_dir])


def test_the_fuzz_inputs_are_valid_to_start_with(base):
    """The mutations start from inputs every command accepts (so a refusal is the mutation's)."""
    out = base / "report"
    assert invoke("report", base / "run", "--out", out)[0] == 0
    assert invoke("sweep", "--schedule", base / "schedule.toml", "--grid", base / "grid.toml",
                  "--out", base / "sweep", "--workers", "1")[0] == 0
    assert invoke("build-library", base / "recipe.toml", "--out", base / "lib.h5")[0] == 0
    assert re.search(r"fig0?3_condition16\.png", " ".join(p.name for p in out.iterdir()))
