"""Hostile input, round 2 (issue 25): names that reach generated code, special files, parser
noise, libraries damaged after their seal was taken off, checks shared by validate and
simulate, budgets on long work, and global options after the command.

Each test asserts the documented outcome: the export compiles (``-Werror``) and no raw
hostile name reaches its code; everything else is refused in one line ``error: FILE: ...``
with exit status 2, fast, with nothing written."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from cli_runner import invoke

from cpgtool import CpgtoolError, JointLimits, Motion
from cpgtool.core.names import c_string_literal, name_problem
from cpgtool.files.hdf5_integrity import seal
from cpgtool.library.store import MotionLibrary

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "libraries" / "iiwa.h5"
SCHEDULE = ROOT / "experiments" / "iiwa_rehab.toml"
CC = shutil.which("cc") or shutil.which("gcc")

#: valid names a hostile user would choose: quotes, backslashes, comment and trigraph
#: openers, format strings, code, YAML's special words and non-ASCII text
HOSTILE_NAMES = [
    'a"b',
    "back\\slash",
    "end* *x",
    "??=trigraph",
    "%s%n",
    "x\\",
    '"); system("echo pwned"); int x = (1',
    "{}",
    "yes",
    "#3",
    "j: 2",
    "é-ünï",
    "日本",
    "emoji😀",
    "~",
    "null",
    "[x]",
    "1e3",
]
#: names the one rule refuses, with what it must say
BAD_NAMES = [
    ("", "empty"),
    (".", "'.'"),
    ("..", "'.'"),
    ("a/b", "'/'"),
    ("a\nb", "U+000A"),
    ("a\tb", "U+0009"),
    (" a", "space"),
    ("a ", "space"),
    ("a\u202eb", "U+202E"),
    ("a\x00b", "U+0000"),
    ("x" * 129, "at most 128"),
    ("e\u0301", "NFC"),
    ("a\u2028b", "U+2028"),
]


def one_error_line(result, file) -> str:
    assert result.exit_code == 2, (result.exit_code, result.stderr)
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"error: {file}"), lines[0]
    return lines[0]


def hostile_library(names=HOSTILE_NAMES, joints=('A"1', "A\\2*/")) -> MotionLibrary:
    limits = JointLimits([-1.0, -2.0], [1.0, 2.0], [1.0, 1.5], list(joints))
    motions = [
        Motion.fourier(name, 4.0 + k, [0.1, -0.2], [[0.2], [0.3]], [[0.1], [0.0]])
        for k, name in enumerate(names)
    ]
    return MotionLibrary('lib"name\\', 'robot "x" */', limits, motions)


# -- names --------------------------------------------------------------------------------------
@pytest.mark.skipif(CC is None, reason="no C compiler")
def test_hostile_names_compile_and_never_reach_the_c_unescaped(tmp_path):
    from cpgtool.export.c_export import export_c

    lib = hostile_library()
    out = tmp_path / "c"
    export_c(lib, out, progress=lambda m: None)
    (out / "names.txt").write_bytes(b"".join(n.encode() + b"\n" for n in HOSTILE_NAMES))
    (out / "check.c").write_text(
        '#include <stdio.h>\n#include <string.h>\n#include "cpg.h"\n'
        "int main(int argc, char **argv) {\n"
        '    char line[1024]; int i = 0, bad = 0; FILE *f = argc > 1 ? fopen(argv[1], "rb") : 0;\n'
        "    if (argc < 2 || !f) return 2;\n"
        "    while (fgets(line, sizeof line, f)) {\n"
        '        line[strcspn(line, "\\n")] = 0;\n'
        "        if (cpg_motion_index(line) != i) ++bad;\n"
        "        if (strcmp(cpg_motion_name(i), line) != 0) ++bad;\n"
        "        ++i;\n    }\n"
        '    printf("%d %d\\n", i, bad);\n    return bad != 0;\n}\n'
    )
    build = subprocess.run(
        [
            CC,
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-O0",
            "check.c",
            "cpg.c",
            "-lm",
            "-o",
            "check",
        ],
        cwd=out,
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr
    run = subprocess.run(["./check", "names.txt"], cwd=out, capture_output=True, text=True)
    assert run.stdout.split() == [str(len(HOSTILE_NAMES)), "0"], run.stdout
    # every byte of a name outside the safe set reaches the code as an octal escape: with
    # the escapes blanked out, no name with such a byte is left anywhere in the C or README
    texts = {f: (out / f).read_text() for f in ("cpg.c", "cpg.h", "README.md")}
    safe = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_ .,:;=+/-")
    for file, text in texts.items():
        blanked = re.sub(r"\\[0-7]{3}", "\0", text)
        for name in [*HOSTILE_NAMES, *lib.joint_names, lib.name, lib.robot]:
            if set(name) - safe:
                assert name not in blanked, (file, name)
        for name in HOSTILE_NAMES:
            assert c_string_literal(name) in text or file == "cpg.h", (file, name)
    example = subprocess.run(
        [
            CC,
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "example.c",
            "cpg.c",
            "-lm",
            "-o",
            "example",
        ],
        cwd=out,
        capture_output=True,
        text=True,
    )
    assert example.returncode == 0, example.stderr


def test_c_string_literal_is_the_utf8_bytes_of_the_name():
    for name in HOSTILE_NAMES:
        literal = c_string_literal(name)
        assert literal[0] == literal[-1] == '"'
        body = literal[1:-1]
        assert '"' not in body and "\n" not in body and "*/" not in body and "??" not in body
        # octal escapes decode back to the UTF-8 bytes
        decoded = body.encode("ascii").decode("unicode_escape").encode("latin-1")
        assert decoded == name.encode("utf-8")


def test_ros2_yaml_keeps_hostile_joint_names_strings():
    from cpgtool.export.ros2_trajectory import JointSamples, trajectory_yaml

    names = ("yes", "no", "j: 2", "#3", 'a"b', "~", "null", "1e3", "[x]", "é", "x\\y")
    t = np.linspace(0, 1, 3)
    z = np.zeros((3, len(names)))
    docs = list(yaml.safe_load_all(trajectory_yaml(JointSamples(names, t, z, z, z))))
    assert docs[0]["joint_names"] == list(names)


@pytest.mark.parametrize("name,why", BAD_NAMES)
def test_the_one_name_rule_refuses(name, why):
    assert why in name_problem(name, group=True)
    with pytest.raises(CpgtoolError, match="name|character|space|NFC|'.'|'/'"):
        Motion.constant(name, [0.0])


def test_joint_names_twice_or_alike_are_refused():
    with pytest.raises(CpgtoolError, match="'A1' appears twice"):
        JointLimits([-1] * 3, [1] * 3, [1] * 3, ["A1", "A1", "A2"])
    with pytest.raises(CpgtoolError, match="appears twice"):
        hostile_library(names=["walk", "Walk"])
    with pytest.raises(CpgtoolError, match="appears twice"):
        hostile_library(names=["walk", "ｗａｌｋ"])


def _recipe_text(motion_name: str) -> str:
    text = (ROOT / "tests" / "test_fuzz_inputs.py").read_text()
    recipe = text.split('RECIPE = """', 1)[1].split('"""', 1)[0]
    return recipe.replace('name = "circle"', f"name = {motion_name}", 1).replace(
        'center_of = "circle"', "position = [0.55, 0.0, 0.6]"
    )


@pytest.mark.parametrize("toml_name", ['""', '"."', '"a/b"', '"a\\nb"', '"walk\\u202e"'])
def test_a_recipe_with_a_bad_motion_name_is_refused_before_any_solve(tmp_path, toml_name):
    recipe = tmp_path / "r.toml"
    recipe.write_text(_recipe_text(toml_name))
    out = tmp_path / "lib.h5"
    t0 = time.perf_counter()
    line = one_error_line(invoke("build-library", recipe, "--out", out), recipe)
    assert "motion[0].name" in line
    assert time.perf_counter() - t0 < 30
    assert not out.exists()


@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda h5: h5.move("motions/horizontal_circle", "motions/a\tb"), "U+0009"),
        (
            lambda h5: h5.copy("motions/horizontal_circle", "motions/Horizontal_Circle"),
            "appears twice",
        ),
    ],
)
def test_a_library_file_with_a_crafted_motion_name_fails_validate(tmp_path, edit, message):
    """A name the rule refuses, or two motions of one name, written by another tool and
    sealed again: refused by the reader itself."""
    path = tmp_path / "lib.h5"
    shutil.copy(LIBRARY, path)
    with h5py.File(path, "r+") as h5:
        edit(h5)
    seal(path)
    assert message in one_error_line(invoke("validate", path), path)


# -- special files ------------------------------------------------------------------------------
def _cpgtool(*args, cwd=None, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", "from cpgtool.cli import main; main()", *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "CPGTOOL_DEBUG": ""},
    )


def test_fifos_devices_and_loops_are_one_line_refusals_not_hangs(tmp_path):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    loop = tmp_path / "loop.h5"
    loop.symlink_to(tmp_path / "loop.h5")
    cases = [
        (("simulate", "--schedule", fifo, "--out", tmp_path / "o1"), fifo, "FIFO"),
        (("validate", LIBRARY, "--schedule", fifo), fifo, "FIFO"),
        (("build-library", fifo, "--out", tmp_path / "o2.h5"), fifo, "FIFO"),
        (
            ("simulate", "--schedule", "/dev/zero", "--out", tmp_path / "o3"),
            "/dev/zero",
            "character device",
        ),
        (
            ("build-library", "/dev/urandom", "--out", tmp_path / "o4.h5"),
            "/dev/urandom",
            "character device",
        ),
        (("validate", loop), loop, "loop of symbolic links"),
        (("export", "c", loop, "--out", tmp_path / "o5"), loop, "loop of symbolic links"),
        (("validate", tmp_path), tmp_path, "folder"),
    ]
    for args, file, what in cases:
        t0 = time.perf_counter()
        proc = _cpgtool(*args, cwd=tmp_path)
        assert time.perf_counter() - t0 < 60
        lines = proc.stderr.splitlines()
        assert proc.returncode == 2 and len(lines) == 1, (args, proc.stderr)
        assert lines[0].startswith(f"error: {file}") and what in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo.toml", "loop.h5"]


def test_fifo_limits_file_and_recording_are_refused(tmp_path):
    fifo = tmp_path / "limits.yaml"
    os.mkfifo(fifo)
    recipe = tmp_path / "r.toml"
    recipe.write_text(_recipe_text('"circle"'))
    proc = _cpgtool("build-library", recipe, "--out", tmp_path / "o.h5", "--limits", fifo)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr
    assert "FIFO" in proc.stderr and str(fifo) in proc.stderr
    csv = tmp_path / "rec.csv"
    os.mkfifo(csv)
    text = _recipe_text('"circle"') + (
        '\n[[motion]]\nname = "rec"\ntype = "joint_samples"\ncsv = "rec.csv"\nunits = "deg"\n'
    )
    recipe.write_text(text)
    proc = _cpgtool("build-library", recipe, "--out", tmp_path / "o.h5")
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr
    assert "FIFO" in proc.stderr and "motion[2].csv" in proc.stderr


@pytest.mark.parametrize(
    "kind,text,what",
    [
        ("toml", "a = " + "[" * 5000 + "]" * 5000, "nested more than 32"),
        ("toml", "x = 1\n" * 300_000, "larger than 1 MiB"),
        ("yaml", "[" * 5000 + "]" * 5000, "YAML"),
        (
            "yaml",
            "a: &a [x,x,x,x,x,x,x,x,x]\n"
            + "".join(
                f"{chr(98 + i)}: &{chr(98 + i)} [" + ",".join(["*" + chr(97 + i)] * 9) + "]\n"
                for i in range(8)
            ),
            "nodes (aliases expanded)",
        ),
    ],
)
def test_nesting_size_and_alias_bombs_are_bounded_before_parsing(tmp_path, kind, text, what):
    from cpgtool.files.input_files import read_toml, read_yaml

    path = tmp_path / f"bomb.{kind}"
    path.write_text(text)
    t0 = time.perf_counter()
    with pytest.raises(CpgtoolError, match=what.replace("(", r"\(").replace(")", r"\)")) as err:
        (read_toml if kind == "toml" else read_yaml)(path)
    assert err.value.file == str(path)
    assert time.perf_counter() - t0 < 5


def test_vendor_degrees_tag_and_bad_flags_in_a_limits_file(tmp_path):
    from cpgtool.files.input_files import read_yaml

    path = tmp_path / "joint_limits.yaml"
    path.write_text(
        "joint_limits:\n  A1: {has_position_limits: true, max_position: "
        "!degrees 90.0, min_position: !degrees -90.0}\n"
    )
    doc = read_yaml(path, {"!degrees": lambda s: np.radians(float(s))})
    assert doc["joint_limits"]["A1"]["max_position"] == pytest.approx(np.pi / 2)
    recipe = tmp_path / "r.toml"
    recipe.write_text(_recipe_text('"circle"'))
    path.write_text('joint_limits:\n  A1: {has_position_limits: "no"}\n')
    line = one_error_line(
        invoke("build-library", recipe, "--out", tmp_path / "o.h5", "--limits", path), path
    )
    assert "joint_limits.A1.has_position_limits" in line
    path.write_text("joint_limits:\n  A9: {has_velocity_limits: true, max_velocity: 1}\n")
    line = one_error_line(
        invoke("build-library", recipe, "--out", tmp_path / "o.h5", "--limits", path), path
    )
    assert "no joint 'A9'" in line


# -- parser noise -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "urdf",
    [
        "<robot name='r'><link name='a'/><link name='b'/><joint name='j' type='revolute'>",
        "<robot name='r'><link name='a'/><link name='b'><inertial><mass value='1'/><inertia "
        "ixx='1' ixy='0' ixz='0' iyy='1' iyz='0' izz='1'/></inertial></link><joint name='j' "
        "type='revolute'><parent link='a'/><child link='b'/><origin xyz='nan 0 0'/><axis "
        "xyz='0 0 1'/><limit lower='-1' upper='1' velocity='1' effort='1'/></joint></robot>",
        "<robot name='r'><link name='a'/><link name='b'/><joint name='j&#10;x' type='revolute'>"
        "<parent link='a'/><child link='b'/><axis xyz='0 0 1'/><limit lower='-1' upper='1' "
        "velocity='1' effort='1'/></joint></robot>",
    ],
)
def test_urdfdom_messages_become_one_line_naming_the_urdf(tmp_path, urdf):
    (tmp_path / "bad.urdf").write_text(urdf)
    recipe = tmp_path / "r.toml"
    recipe.write_text(_recipe_text('"circle"').replace('robot = "iiwa14"', 'robot = "bad.urdf"'))
    proc = _cpgtool("build-library", recipe, "--out", tmp_path / "o.h5")
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"error: {tmp_path / 'bad.urdf'}: "), lines[0]


# -- damage without the seal, shared checks -----------------------------------------------------
def _unsealed_copy(tmp_path) -> Path:
    """The shipped library saved by this cpgtool, then copied object by object into a plain
    HDF5 file: every object and digest kept, the whole-file seal gone."""
    fresh = tmp_path / "fresh.h5"
    MotionLibrary.load(LIBRARY).save(fresh)
    path = tmp_path / "unsealed.h5"
    with (
        h5py.File(fresh) as a,
        h5py.File(path, "w", libver=("earliest", "v110"), track_order=True) as b,
    ):
        for k, v in a.attrs.items():
            b.attrs[k] = v
        for k in a:
            a.copy(a[k], b, k)
    return path


def _content(path: Path) -> dict:
    out = {}
    with h5py.File(path) as f:

        def record(name, obj):
            out[name] = repr(sorted((k, repr(v)) for k, v in obj.attrs.items()))
            if isinstance(obj, h5py.Dataset):
                out[name + "#"] = repr(obj[()].tolist())

        record("/", f)
        f.visititems(record)
    return out


def test_unsealed_library_damage_is_caught_by_the_per_object_digests(tmp_path):
    path = _unsealed_copy(tmp_path)
    assert invoke("--quiet", "validate", path).exit_code == 0
    good, data = _content(path), path.read_bytes()
    rng = np.random.default_rng(25)
    flipped = tmp_path / "flipped.h5"
    refused = silent = 0
    for pos in rng.integers(0, len(data), 120):
        damaged = bytearray(data)
        damaged[pos] ^= 1 << int(rng.integers(8))
        flipped.write_bytes(bytes(damaged))
        result = invoke("--quiet", "validate", flipped)
        assert result.exit_code in (0, 1, 2) and "Traceback" not in result.stderr
        if result.exit_code == 2:
            refused += 1
            continue
        silent += 1  # accepted: then nothing a reader sees may have changed
        assert _content(flipped) == good, f"byte {pos}: damage accepted"
    assert refused > silent


def test_unsealed_edits_of_attributes_and_unknown_objects_are_refused(tmp_path):
    path = _unsealed_copy(tmp_path)
    edits = [
        lambda h5: h5["motions/horizontal_circle"].attrs.__setitem__("nominal_period", 5.0),
        lambda h5: h5.attrs.__setitem__("recipe", "[library]\n"),
        lambda h5: h5["joints"].create_dataset("extra", data=[1.0]),
        lambda h5: h5["motions/horizontal_circle"].attrs.__setitem__("surprise", 1),
        lambda h5: h5["motions/horizontal_circle/condition16/margin"].__setitem__(0, 0.9),
    ]
    for k, edit in enumerate(edits):
        copy = tmp_path / f"edit{k}.h5"
        shutil.copy(path, copy)
        with h5py.File(copy, "r+") as h5:
            edit(h5)
        one_error_line(invoke("validate", copy), copy)


def _schedule_with(tmp_path, extra_initial: str = "", plant: str = "") -> Path:
    text = SCHEDULE.read_text().replace('"../libraries/iiwa.h5"', f'"{LIBRARY}"')
    if extra_initial:
        text = text.replace("[initial]\n", f"[initial]\n{extra_initial}\n", 1)
    path = tmp_path / "s.toml"
    path.write_text(text + plant)
    return path


@pytest.mark.parametrize(
    "extra_initial,plant,field",
    [
        ("y = [0, 0, 0, 0, 0, 0, 0]", "", "initial.y"),
        ("", "\n[plant]\nkp = [100, 100, 100]\nkd = [10, 10, 10]\n", "plant.kp"),
        ("phi = 1e300", "", "initial.phi"),
    ],
)
def test_simulate_and_validate_refuse_the_same_schedule_keys(tmp_path, extra_initial, plant, field):
    sched = _schedule_with(tmp_path, extra_initial, plant)
    for args in (
        ("simulate", "--schedule", sched, "--out", tmp_path / "o"),
        ("validate", LIBRARY, "--schedule", sched),
    ):
        line = one_error_line(invoke(*args), sched)
        assert f": {field}:" in line, line
    assert not (tmp_path / "o").exists()


# -- budgets ------------------------------------------------------------------------------------
def test_a_run_estimated_too_long_is_refused_before_work(tmp_path):
    text = SCHEDULE.read_text().replace('"../libraries/iiwa.h5"', f'"{LIBRARY}"')
    sched = tmp_path / "s.toml"
    assert "method" not in text
    sched.write_text('method = "rk4"\nstep_rate = 1e7\n' + text)
    t0 = time.perf_counter()
    line = one_error_line(invoke("simulate", "--schedule", sched, "--out", tmp_path / "o"), sched)
    assert "time_budget" in line and time.perf_counter() - t0 < 30
    sched.write_text(sched.read_text().replace("step_rate = 1e7", "step_rate = 1e6"))
    line = one_error_line(invoke("simulate", "--schedule", sched, "--out", tmp_path / "o"), sched)
    assert "--yes" in line
    assert not (tmp_path / "o").exists()


def test_a_run_past_its_time_budget_stops_with_a_located_error():
    from cpgtool.engine.integrator import Integrator, TimeBudget
    from cpgtool.runs.schedule import Schedule

    s = Schedule.load(SCHEDULE)
    integ = Integrator(s.library.limits, s.gains, s.library.max_harmonics)
    budget = TimeBudget(0.0)
    with pytest.raises(CpgtoolError, match="budget of 0 s") as err:
        integ.run(s.segments, s.x0, s.times, method="rk4", dt=1e-3, budget=budget)
    assert err.value.field == "time_budget"


@pytest.mark.parametrize(
    "change,field",
    [
        (("double_support = 0.3", "double_support = 1"), "design.double_support"),
        (('robot = "biped7"', 'robot = "iiwa14"'), "library.robot"),
        (('near = "walk_L50_T2"', 'near = "nowhere"'), "stand.near"),
        (('name = "walk_L50_T1"', 'name = "Walk_L50_T2"'), "gait[1].name"),
    ],
)
def test_biped_recipes_are_checked_whole_before_the_first_solve(tmp_path, change, field):
    recipe = tmp_path / "biped.toml"
    recipe.write_text((ROOT / "libraries" / "biped.toml").read_text().replace(*change, 1))
    t0 = time.perf_counter()
    result = invoke("build-library", recipe, "--out", tmp_path / "o.h5")
    line = one_error_line(result, recipe)
    assert f": {field}:" in line, line
    assert time.perf_counter() - t0 < 10
    assert "solving" not in result.stderr


def test_an_ipopt_budget_that_runs_out_is_a_located_error(tmp_path):
    recipe = tmp_path / "r.toml"
    recipe.write_text(
        _recipe_text('"circle"').replace(
            'description = "one small circle and its centre"',
            'description = "x"\nmax_solver_iterations = 1',
        )
    )
    line = one_error_line(
        invoke("--quiet", "build-library", recipe, "--out", tmp_path / "o.h5"), recipe
    )
    assert "library.max_solver_iterations" in line and "budget of 1 iterations" in line


# -- global options -----------------------------------------------------------------------------
def test_global_options_work_after_the_command(tmp_path):
    result = invoke("simulate", "-h")
    assert result.exit_code == 0 and "--schedule" in result.stdout
    sched = _schedule_with(tmp_path, "y = [0, 0, 0, 0, 0, 0, 0]")
    result = invoke("simulate", "--schedule", sched, "--out", tmp_path / "o", "--quiet")
    one_error_line(result, sched)
