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

from cpgtool.core.errors import printable
from cpgtool.files.hdf5_integrity import seal

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = int(os.environ.get("CPGTOOL_FUZZ_EXAMPLES", "40"))
FUZZ = settings(
    max_examples=EXAMPLES,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=list(HealthCheck),
)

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

VALUES = [
    "nan",
    "inf",
    "-inf",
    "1e300",
    "-1e300",
    "1e-300",
    "-1",
    "0",
    '"text"',
    "[]",
    "{}",
    "true",
    "[1, 2, 3]",
    "1000000000000000000000000000000",
    '"../../etc/passwd"',
    "[nan, 1]",
    "-0.0",
    "2.5",
]


def check_outcome(result, out: Path | None, files: list[Path]):
    code, stderr = result.exit_code, result.stderr
    assert code in (0, 1, 2), (code, stderr)
    assert "Traceback" not in stderr
    if code == 2:
        errors = [line for line in stderr.splitlines() if line.startswith("error:")]
        assert len(errors) == 1, stderr
        assert printable(errors[0]) == errors[0], errors[0]  # no raw control character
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
    result = invoke(
        "sweep",
        "--schedule",
        work / "schedule.toml",
        "--grid",
        path,
        "--out",
        out,
        "--workers",
        "1",
    )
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
    with NaN, inf or huge values, an attribute replaced by a wrong type; and (round 3) a group
    emptied, a dataset replaced by a huge one, a group renamed with a control character."""
    kind = draw(
        st.sampled_from(
            ["flip", "truncate", "delete", "overwrite", "attribute", "empty", "huge", "rename"]
        )
    )
    if kind in ("flip", "truncate"):
        data = bytearray(path.read_bytes())
        # positions as fractions of the length: file sizes vary with the paths inside
        if kind == "truncate":
            data = data[: int(draw(st.floats(0, 1)) * (len(data) - 1))]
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
        groups = [n for n in items if isinstance(h5[n], h5py.Group)]
        datasets = [n for n in items if isinstance(h5[n], h5py.Dataset) and h5[n].ndim == 2]
        if kind == "empty" and groups:
            group = h5[draw(st.sampled_from(groups))]
            for key in list(group):
                del group[key]
        elif kind == "huge" and datasets:
            name = draw(st.sampled_from(datasets))
            rows = h5[name].shape[0]
            del h5[name]
            h5[name] = np.zeros((rows, draw(st.sampled_from([600, 20_000, 200_000]))))
        elif kind == "rename" and groups:
            name = draw(st.sampled_from(groups))
            mark = draw(st.sampled_from(["\n", "\t", "\x1b[2J", "\u202e", "\r"]))
            h5.move(name, name + mark + "x")
        elif kind == "delete":
            del h5[name]
        elif (
            kind == "overwrite"
            and isinstance(obj, h5py.Dataset)
            and obj.dtype.kind == "f"
            and obj.size > 0
        ):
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
            obj.attrs[key] = draw(
                st.sampled_from([np.nan, -7, "garbage", b"\xff\xfe", np.zeros(3)])
            )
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


@pytest.mark.slow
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
    check_outcome(
        result,
        out,
        [run_dir / "provenance.json", run_dir / "run.h5", work / "schedule.toml", run_dir],
    )


def test_the_fuzz_inputs_are_valid_to_start_with(base):
    """The mutations start from inputs every command accepts (so a refusal is the mutation's)."""
    out = base / "report"
    assert invoke("report", base / "run", "--out", out)[0] == 0
    assert (
        invoke(
            "sweep",
            "--schedule",
            base / "schedule.toml",
            "--grid",
            base / "grid.toml",
            "--out",
            base / "sweep",
            "--workers",
            "1",
        )[0]
        == 0
    )
    assert invoke("build-library", base / "recipe.toml", "--out", base / "lib.h5")[0] == 0
    assert re.search(r"fig0?3_condition16\.png", " ".join(p.name for p in out.iterdir()))


# -- round 2 (issue 25): names, special files, parser noise, unsealed damage ------------------
@FUZZ
@given(name=st.text(st.characters(codec="utf-8"), max_size=140))
def test_fuzzed_names_are_refused_or_survive_every_writer(tmp_path_factory, name):
    """Any string: refused by the one rule in one line, or written into HDF5, C and YAML and
    read back exactly (the C literal decodes to the name's UTF-8 bytes)."""
    import yaml

    from cpgtool import CpgtoolError, JointLimits, Motion
    from cpgtool.core.names import c_string_literal, name_problem, yaml_string
    from cpgtool.library.store import MotionLibrary

    problem = name_problem(name, group=True)
    if problem is not None:
        with pytest.raises(CpgtoolError) as err:
            Motion.constant(name, [0.0])
        assert "\n" not in str(err.value)
        return
    body = c_string_literal(name)[1:-1]
    assert set(body) <= set(
        "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_ .,:;=+/-\\"
    )
    assert body.encode().decode("unicode_escape").encode("latin-1") == name.encode()
    assert yaml.safe_load(yaml_string(name)) == name
    path = tmp_path_factory.mktemp("n") / "lib.h5"
    lib = MotionLibrary(
        "fuzz", "iiwa14", JointLimits([-1.0], [1.0], [1.0], [name]), [Motion.constant(name, [0.0])]
    )
    lib.save(path)
    back = MotionLibrary.load(path)
    assert back.names == [name] and back.joint_names == [name]


SPECIAL = ["fifo", "dev_zero", "folder", "symlink_loop", "dangling_symlink", "socket"]


def _special(kind: str, path: Path) -> Path:
    import socket

    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "dev_zero":
        path.symlink_to("/dev/zero")
    elif kind == "folder":
        path.mkdir()
    elif kind == "symlink_loop":
        path.symlink_to(path)
    elif kind == "dangling_symlink":
        path.symlink_to(path.parent / "nowhere")
    else:
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(path))
        sock.close()
    return path


@FUZZ
@given(
    kind=st.sampled_from(SPECIAL),
    role=st.sampled_from(["schedule", "recipe", "grid", "library", "limits", "run"]),
)
def test_special_files_in_every_input_role(base, tmp_path_factory, kind, role):
    """A FIFO, /dev/zero, a folder, a symlink loop, a dangling link or a socket where a file
    goes: one line naming it, exit 2, at once (an alarm turns a hang into a failure)."""
    import signal

    work = fresh(base, tmp_path_factory.mktemp("x"))
    special = _special(kind, work / f"special.{'h5' if role == 'library' else 'toml'}")
    out = work / "out"
    args = {
        "schedule": ("simulate", "--schedule", special, "--out", out),
        "recipe": ("build-library", special, "--out", out / "lib.h5"),
        "grid": (
            "sweep",
            "--schedule",
            work / "schedule.toml",
            "--grid",
            special,
            "--out",
            out,
            "--workers",
            "1",
        ),
        "library": ("validate", special),
        "limits": (
            "build-library",
            work / "recipe.toml",
            "--out",
            out / "lib.h5",
            "--limits",
            special,
        ),
        "run": ("report", special, "--out", out),
    }[role]

    def hung(signum, frame):
        raise TimeoutError(f"{role} as {kind} hung")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(60)
    try:
        result = invoke(*args)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    check_outcome(result, out, [special])
    assert result.exit_code == 2


URDF = """<robot name="r"><link name="base"/><link name="l1"><inertial><mass value="1"/>
<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
<origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" velocity="1" effort="10"/></joint></robot>
"""


@FUZZ
@given(data=st.data())
def test_mutated_urdfs_print_nothing_but_cpgtools_line(tmp_path_factory, capfd, data):
    """urdfdom's own messages never reach the terminal: a mutated URDF is read, or refused
    with one CpgtoolError naming it; nothing is written to fd 1 or 2 either way."""
    from cpgtool import CpgtoolError
    from cpgtool.robots.shipped import urdf_model

    text = bytearray(URDF.encode())
    for _ in range(data.draw(st.integers(1, 6))):
        j = data.draw(st.integers(0, len(text) - 1))
        text[j] = data.draw(st.sampled_from(b"<>\"'/=0n a&\x00\xff"))
    path = tmp_path_factory.mktemp("u") / "robot.urdf"
    path.write_bytes(bytes(text))
    capfd.readouterr()
    try:
        urdf_model(path)
    except CpgtoolError as err:
        assert err.file == str(path) and "\n" not in str(err)
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == "", captured


def test_unsealed_library_damage_fuzz_count(tmp_path):
    """The unsealed-damage class at the fuzz test's count: every flipped byte of a library
    without its seal is refused, or changed nothing a reader sees."""
    import h5py

    from cpgtool.library.store import MotionLibrary

    fresh_lib = tmp_path / "fresh.h5"
    MotionLibrary.load(ROOT / "libraries" / "iiwa.h5").save(fresh_lib)
    path = tmp_path / "unsealed.h5"
    with h5py.File(fresh_lib) as a, h5py.File(path, "w", track_order=True) as b:
        for k, v in a.attrs.items():
            b.attrs[k] = v
        for k in a:
            a.copy(a[k], b, k)
    reference = MotionLibrary.load(path, check_previews=True)
    data = path.read_bytes()
    rng = np.random.default_rng(2025)
    for pos in rng.integers(0, len(data), EXAMPLES):
        damaged = bytearray(data)
        damaged[pos] ^= int(rng.integers(1, 256))
        path.write_bytes(bytes(damaged))
        try:
            lib = MotionLibrary.load(path, check_previews=True)
        except Exception as err:  # noqa: BLE001 - only a CpgtoolError is allowed
            assert type(err).__name__ == "CpgtoolError", repr(err)
            continue
        assert lib.names == reference.names and lib.joint_names == reference.joint_names
        assert lib.recipe == reference.recipe and lib.metadata == reference.metadata
        for m in reference:
            other = lib[m.name]
            assert np.array_equal(other.a, m.a) and np.array_equal(other.b, m.b)
            assert np.array_equal(other.a0, m.a0)
            assert other.nominal_period == m.nominal_period or (
                other.nominal_period is None and m.nominal_period is None
            )
            assert other.metadata == m.metadata
        assert lib.preview_error == reference.preview_error


# -- round 3 (issue 40): YAML types and duplicates, output paths ----------------------------
LIMITS_YAML = """joint_limits:
  j1:
    has_position_limits: true
    min_position: -2.0
    max_position: 2.0
    has_velocity_limits: true
    max_velocity: 1.5
"""
YAML_VALUES = [
    "true",
    "false",
    "null",
    "~",
    '"1.0"',
    "'x'",
    "[1]",
    "{a: 1}",
    "yes",
    ".nan",
    "-.inf",
    "0x10",
    "1e3",
    "!degrees 90",
    "!degrees x",
    "2001-01-01",
]


@st.composite
def limits_mutations(draw) -> str:
    """The limits file with 1-3 mutations: a value replaced by another YAML type, a key line
    given twice (with another value), or a flag replaced."""
    lines = LIMITS_YAML.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(2, len(lines) - 1))
        key = lines[i].split(":", 1)[0]
        if draw(st.booleans()):
            lines[i] = f"{key}: {draw(st.sampled_from(YAML_VALUES))}"
        else:
            lines.insert(i + 1, f"{key}: {draw(st.sampled_from(YAML_VALUES))}")
    return "\n".join(lines) + "\n"


@settings(FUZZ, max_examples=max(EXAMPLES // 2, 5))
@given(data=st.data())
def test_mutated_limits_files(tmp_path_factory, data):
    """A limits file's values of every YAML type, and keys given twice: one line naming the
    limits file (or a build whose values are all numbers where numbers belong)."""
    from planar_arm import planar_urdf

    work = tmp_path_factory.mktemp("y")
    planar_urdf(work / "arm.urdf")
    limits = work / "limits.yaml"
    text = data.draw(limits_mutations())
    limits.write_text(text)
    (work / "recipe.toml").write_text(
        '[library]\nname = "y"\nbuilder = "arm_paths"\nrobot = "arm.urdf"\n'
        '[joints]\nlimits_file = "limits.yaml"\n'
        '[ik]\nframe = "tip"\norientation = "free"\njoint_margin_deg = 5\nsamples = 16\n'
        'harmonics = 3\n[[motion]]\nname = "p"\ntype = "posture"\nposition = [0.5, 0.2, 0.0]\n'
    )
    out = work / "out" / "lib.h5"
    result = invoke("-q", "build-library", work / "recipe.toml", "--out", out)
    check_outcome(result, out.parent, [limits, work / "recipe.toml"])
    keys = [line.split(":", 1)[0].strip() for line in text.splitlines()[2:]]
    if len(keys) != len(set(keys)):
        assert result.exit_code == 2 and "given twice" in result.stderr, (text, result.stderr)


OUT_PATHS = ["", ".", "./", "..", " ", "\t", "x\ny", "./.", "-", "--", "/", "~"]


@FUZZ
@given(out=st.sampled_from(OUT_PATHS), empty=st.booleans(), command=st.sampled_from(["s", "c"]))
def test_output_paths_empty_dot_and_odd(base, tmp_path_factory, out, empty, command):
    """``--out`` of every odd kind, from a working folder that is empty or holds a user's
    file: refused in one line, or written where the policy allows (never into a folder of
    the user's that cpgtool did not make)."""
    work = fresh(base, tmp_path_factory.mktemp("p"))
    cwd_folder = work / "cwd"
    cwd_folder.mkdir()
    if not empty:
        (cwd_folder / "mine.txt").write_text("the user's")
    args = (
        ("simulate", "--schedule", work / "schedule.toml", "--out", out)
        if command == "s"
        else ("export", "c", work / "iiwa.h5", "--out", out)
    )
    before = os.getcwd()
    try:
        os.chdir(cwd_folder)
        result = invoke("-q", *args)
    finally:
        os.chdir(before)
    assert result.exit_code in (0, 2), result.stderr
    assert "Traceback" not in result.stderr
    if result.exit_code == 2:
        assert len([line for line in result.stderr.splitlines() if line.strip()]) == 1
    if not empty:
        assert (cwd_folder / "mine.txt").read_text() == "the user's"
        if out in (".", "./", "./.", ""):
            assert result.exit_code == 2, result.stderr
    if out == "":
        assert result.exit_code == 2 and os.listdir(cwd_folder) == ([] if empty else ["mine.txt"])
