"""Outputs that never harm and data that never lies (issue 29): the output policy (which
folders and files a command may write or replace), output sets replaced whole, no lock or
partial file left, a full disk, Ctrl-C from the first line of cpgtool's code, the recipe's
joint order, stale run inputs, and errors that name the file a value came from."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_runner import invoke

from cpgtool.core.limits import JointLimits
from cpgtool.files.output_paths import MARKER
from cpgtool.library.store import MotionLibrary

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "libraries" / "iiwa.h5"


def one_error_line(result, file) -> str:
    assert result.exit_code == 2, (result.exit_code, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert lines[0].startswith(f"error: {file}"), lines[0]
    return lines[0]


def leftovers(folder: Path) -> list[str]:
    """Locks, staging folders and partial files anywhere under ``folder``."""
    return sorted(
        str(p.relative_to(folder))
        for p in folder.rglob(".*")
        if p.name.endswith((".lock", ".part")) or ".staging-" in p.name or ".replaced-" in p.name
    )


@pytest.fixture
def schedule(tmp_path) -> Path:
    """A 12 s iiwa schedule with its own copy of the library."""
    lib = tmp_path / "inputs" / "iiwa.h5"
    lib.parent.mkdir()
    shutil.copy(LIBRARY, lib)
    path = tmp_path / "inputs" / "s.toml"
    path.write_text(
        'library = "iiwa.h5"\nduration = 12.0\nsample_rate = 20.0\n'
        "[cpg]\nB = 15.0\nK = 10.0\nD = 25.0\ngamma = 10.0\n"
        '[initial]\nmotion = "vertical_circle_center"\n'
        '[[segment]]\nstart = 0.0\nmotion = "horizontal_circle"\nperiod = 10.0\n'
    )
    return path


# -- where cpgtool writes ----------------------------------------------------------------------
@pytest.mark.parametrize("out", ["/", "/etc", "/usr/cpgtool-test-run", "/dev/shm"])
def test_root_and_system_folders_are_refused_even_with_force(schedule, out):
    for args in (
        ("simulate", "--schedule", schedule, "--out", out),
        ("--force", "simulate", "--schedule", schedule, "--out", out),
    ):
        line = one_error_line(invoke(*args), out)
        assert "system folder" in line
    assert not Path("/usr/cpgtool-test-run").exists()
    assert not (Path("/") / "trajectory.csv").exists()


def test_a_foreign_folder_is_refused_unless_forced(schedule, tmp_path):
    foreign = tmp_path / "photos"
    foreign.mkdir()
    (foreign / "holiday.jpg").write_bytes(b"\xff\xd8")
    line = one_error_line(invoke("simulate", "--schedule", schedule, "--out", foreign), foreign)
    assert "not made by cpgtool" in line and "--force" in line
    assert sorted(p.name for p in foreign.iterdir()) == ["holiday.jpg"]
    result = invoke("--quiet", "simulate", "--schedule", schedule, "--out", foreign, "--force")
    assert result.exit_code == 0, result.stderr
    assert (foreign / "holiday.jpg").read_bytes() == b"\xff\xd8"  # theirs is kept
    assert (foreign / "run.h5").is_file() and (foreign / MARKER).is_file()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert invoke("--quiet", "simulate", "--schedule", schedule, "--out", empty).exit_code == 0
    assert leftovers(tmp_path) == []


def _special_outputs(tmp_path) -> dict[str, Path]:
    out = {}
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    out["fifo"] = fifo
    link = tmp_path / "link.yaml"
    link.symlink_to(tmp_path / "elsewhere.yaml")
    out["symlink"] = link
    try:
        dev = tmp_path / "null.yaml"
        os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        out["device"] = dev
    except PermissionError:
        pass
    return out


def test_devices_fifos_and_symlinks_are_never_replaced(schedule, tmp_path):
    run = tmp_path / "run"
    assert invoke("--quiet", "simulate", "--schedule", schedule, "--out", run).exit_code == 0
    recipe = ROOT / "libraries" / "iiwa.toml"
    for kind, target in _special_outputs(tmp_path).items():
        before = os.lstat(target)
        for args in (
            ("export", "ros2", run, "--out", target),
            ("validate", LIBRARY, "--csv", target),
            ("build-library", recipe, "--out", target),
        ):
            line = one_error_line(invoke(*args), target)
            assert "replaces only regular files" in line, (kind, line)
            after = os.lstat(target)
            assert (after.st_mode, after.st_ino) == (before.st_mode, before.st_ino), kind
    assert not (tmp_path / "elsewhere.yaml").exists()
    assert leftovers(tmp_path) == []


def test_a_new_run_replaces_the_whole_output_set(schedule, tmp_path):
    run = tmp_path / "run"
    assert invoke("--quiet", "simulate", "--schedule", schedule, "--out", run).exit_code == 0
    assert invoke("--quiet", "report", run).exit_code == 0
    figures = sorted(p.name for p in run.glob("fig*.png"))
    assert figures
    assert invoke("--quiet", "report", run).exit_code == 0  # the report's own set
    assert sorted(p.name for p in run.glob("fig*.png")) == figures
    other = schedule.with_name("other.toml")
    other.write_text(schedule.read_text().replace("period = 10.0", "period = 12.0"))
    assert invoke("--quiet", "simulate", "--schedule", other, "--out", run).exit_code == 0
    assert sorted(p.name for p in run.iterdir()) == sorted(
        [MARKER, "provenance.json", "run.h5", "summary.csv", "trajectory.csv"]
    )
    assert leftovers(tmp_path) == []


def test_no_lock_or_partial_file_is_left_after_success_or_refusal(schedule, tmp_path):
    out = tmp_path / "lib.h5"
    bad = tmp_path / "bad.toml"
    bad.write_text("[library]\nname = 3\n")
    assert invoke("--quiet", "build-library", bad, "--out", out).exit_code == 2
    assert invoke("--quiet", "export", "c", LIBRARY, "--out", tmp_path / "c").exit_code == 0
    assert (
        invoke("--quiet", "simulate", "--schedule", schedule, "--out", tmp_path / "r").exit_code
        == 0
    )
    assert leftovers(tmp_path) == []


# -- a full disk ------------------------------------------------------------------------------
@pytest.fixture
def small_disk(tmp_path):
    """A 384 KiB tmpfs (root only; skipped where mounting is not allowed)."""
    mount = tmp_path / "small"
    mount.mkdir()
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=384k", "tmpfs", str(mount)], capture_output=True
    )
    if proc.returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)


def test_a_full_disk_is_one_line_naming_the_output_and_leaves_nothing(
    schedule, tmp_path, small_disk
):
    run = tmp_path / "run"
    long = schedule.with_name("long.toml")
    long.write_text(
        schedule.read_text()
        .replace("duration = 12.0", "duration = 120.0")
        .replace("sample_rate = 20.0", "sample_rate = 100.0")
    )
    assert invoke("--quiet", "simulate", "--schedule", long, "--out", run).exit_code == 0
    cases = [
        (("simulate", "--schedule", long, "--out", small_disk / "run"), "run"),
        (("report", run, "--out", small_disk / "report"), "report"),
        (("export", "c", LIBRARY, "--out", small_disk / "c"), "c"),
        (("export", "ros2", run, "--out", small_disk / "run.yaml"), "run.yaml"),
    ]
    for args, name in cases:
        result = invoke("--quiet", *args)
        line = one_error_line(result, small_disk / name)
        assert "No space left on device" in line, line
        assert sorted(p.name for p in small_disk.iterdir()) == [], (name, line)
    short = tmp_path / "short"
    assert invoke("--quiet", "simulate", "--schedule", schedule, "--out", short).exit_code == 0
    grid = tmp_path / "g.toml"
    grid.write_text('runs = "grid"\ndt = 0.01\n[parameters]\ngamma = [0.0, 10.0]\n')
    fd = os.open(small_disk / "ballast", os.O_WRONLY | os.O_CREAT)  # not a byte left
    with contextlib.suppress(OSError):
        while True:
            os.write(fd, b"\0" * 4096)
    os.close(fd)
    cases = [
        (("demo", "--out", small_disk / "demo"), "demo"),
        (("validate", LIBRARY, "--csv", small_disk / "v.csv"), "v.csv"),
        (("closed-loop", short, "--out", small_disk / "cl"), "cl"),
        (
            (
                "sweep",
                "--schedule",
                schedule,
                "--grid",
                grid,
                "--out",
                small_disk / "sw",
                "--workers",
                "1",
            ),
            "sw",
        ),
        (("reproduce", "--out", small_disk / "rep", "--no-closed-loop"), "rep"),
    ]
    for args, name in cases:
        result = invoke("--quiet", *args)
        line = one_error_line(result, small_disk / name)
        assert "No space left on device" in line, line
        assert sorted(p.name for p in small_disk.iterdir()) == ["ballast"], (name, line)
    (small_disk / "ballast").unlink()
    lib = MotionLibrary.load(LIBRARY)
    (small_disk / "ballast").write_bytes(b"\0" * (384 * 1024 - 64 * 1024))
    big = MotionLibrary(lib.name, lib.robot, lib.limits, list(lib), recipe="x" * 200_000)
    with pytest.raises(Exception) as err:
        big.save(small_disk / "lib.h5")
    assert type(err.value).__name__ == "CpgtoolError" and "No space" in str(err.value)
    assert sorted(p.name for p in small_disk.iterdir()) == ["ballast"]


# -- Ctrl-C from the first line of cpgtool -------------------------------------------------------
@pytest.mark.parametrize("ready", ["cpgtool.entry_point", "numpy", "casadi"])
def test_ctrl_c_while_starting_exits_130_in_one_line(ready):
    """SIGINT once the given module has been imported (read off ``-X importtime``, so the
    signal waits on the program's progress, not on a clock)."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-X",
            "importtime",
            "-c",
            "from cpgtool.entry_point import main; main()",
            "validate",
            str(LIBRARY),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a Ctrl-C the child can hear: a shell's background job inherits SIGINT ignored,
        # and a program started so keeps ignoring it (as cpgtool does, by design)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if line.startswith("import time:") and line.rstrip().split("|")[-1].strip() == ready:
            break
    proc.send_signal(signal.SIGINT)
    rest = proc.stderr.read()
    proc.wait(timeout=60)
    messages = [m for m in (lines + rest.splitlines(True)) if not m.startswith("import time:")]
    assert proc.returncode == 130, "".join(messages)
    assert [m.strip() for m in messages] == ["interrupted: nothing half-written is left"]


# -- data that cannot lie ----------------------------------------------------------------------
def _recipe(names: list[str]) -> str:
    text = (ROOT / "tests" / "test_fuzz_inputs.py").read_text()
    recipe = text.split('RECIPE = """', 1)[1].split('"""', 1)[0]
    return recipe.replace(
        'names = ["A1", "A2", "A3", "A4", "A5", "A6", "A7"]',
        "names = [" + ", ".join(f'"{n}"' for n in names) + "]",
    )


@pytest.mark.parametrize(
    "names,what",
    [
        (["A2", "A1", "A3", "A4", "A5", "A6", "A7"], "URDF order"),
        (["A1", "A1", "A3", "A4", "A5", "A6", "A7"], "appears twice"),
        ([], "at least one joint"),
    ],
)
def test_joint_order_and_duplicates_in_a_recipe(tmp_path, names, what):
    recipe = tmp_path / "r.toml"
    recipe.write_text(_recipe(names))
    line = one_error_line(invoke("build-library", recipe, "--out", tmp_path / "o.h5"), recipe)
    assert "joints.names" in line and what in line, line
    assert not (tmp_path / "o.h5").exists()


def test_a_library_with_joints_all_named_alike_is_refused(tmp_path):
    with pytest.raises(Exception, match="appears twice"):
        JointLimits([-1] * 7, [1] * 7, [1] * 7, ["A1"] * 7)


def test_a_run_whose_library_changed_is_refused_by_every_reader(schedule, tmp_path):
    run = tmp_path / "run"
    assert invoke("--quiet", "simulate", "--schedule", schedule, "--out", run).exit_code == 0
    lib_path = schedule.parent / "iiwa.h5"
    lib = MotionLibrary.load(lib_path)
    halved = JointLimits(lib.lower, lib.upper, lib.velocity_limit / 2, lib.joint_names)
    MotionLibrary(
        lib.name, lib.robot, halved, list(lib), recipe=lib.recipe, metadata=lib.metadata
    ).save(lib_path)
    for args in (("report", run), ("export", "ros2", run, "--out", tmp_path / "t.yaml")):
        line = one_error_line(invoke(*args), lib_path)
        assert "changed since the run" in line
    assert not (tmp_path / "t.yaml").exists()


def test_limits_file_faults_name_the_limits_file(tmp_path):
    recipe = tmp_path / "r.toml"
    recipe.write_text(_recipe(["A1", "A2", "A3", "A4", "A5", "A6", "A7"]))
    limits = tmp_path / "joint_limits.yaml"
    for text, field in (
        (
            "joint_limits:\n  A2: {has_position_limits: true, min_position: 1.0, "
            "max_position: -1.0}\n",
            "joint_limits.A2.max_position",
        ),
        (
            "joint_limits:\n  A2: {has_velocity_limits: true, max_velocity: .nan}\n",
            "joint_limits.A2.max_velocity",
        ),
        ("joint_limits:\n  A2: {has_velocity_limits: true}\n", "joint_limits.A2.max_velocity"),
    ):
        limits.write_text(text)
        line = one_error_line(
            invoke("build-library", recipe, "--out", tmp_path / "o.h5", "--limits", limits), limits
        )
        assert field in line, line


def test_a_saved_library_carries_digests_of_every_object(tmp_path):
    import h5py

    path = tmp_path / "lib.h5"
    MotionLibrary.load(LIBRARY).save(path)
    with h5py.File(path) as h5:
        objects = [h5]
        h5.visititems(lambda name, obj: objects.append(obj))
        assert all("attrs_sha256" in o.attrs for o in objects)
        assert "sha256" in h5["joints/names"].attrs
    again = tmp_path / "again.h5"
    MotionLibrary.load(path).save(again)
    assert again.read_bytes() == path.read_bytes()  # byte-identical
    assert np.array_equal(
        MotionLibrary.load(again)["horizontal_circle"].a,
        MotionLibrary.load(LIBRARY)["horizontal_circle"].a,
    )


# -- checks before work, errors at their source ------------------------------------------------
def _must_not_run(*_, **__):
    raise AssertionError("the work started before the check")


def test_a_sweep_folder_is_refused_before_a_run_replaces_it(schedule, tmp_path, monkeypatch):
    from cpgtool.files.output_paths import claim_folder

    folder = claim_folder(tmp_path / "sweep", "sweep")
    (folder / "runs.csv").write_text("run\n0\n")
    monkeypatch.setattr("cpgtool.runs.simulate_file.simulate", _must_not_run)
    for args in (
        ("simulate", "--schedule", schedule, "--out", folder),
        ("export", "c", LIBRARY, "--out", folder),
        ("demo", "--out", folder),
    ):
        line = one_error_line(invoke("--quiet", *args), folder)
        assert "holds the results of cpgtool sweep" in line, line
    assert (folder / "runs.csv").read_text() == "run\n0\n"


def test_a_comparison_is_checked_before_its_first_run(schedule, tmp_path, monkeypatch):
    monkeypatch.setattr("cpgtool.runs.comparison.simulate", _must_not_run)
    monkeypatch.setattr("cpgtool.runs.simulate_file.simulate", _must_not_run)
    for extra, field, what in (
        ("[comparison]\nwindow = 5.0\n", "comparison", "biped gaits"),
        ("[comparison]\nwindow = 5.0\nspeed = 1\n", "comparison", "speed"),
    ):
        path = schedule.with_name("c.toml")
        path.write_text(schedule.read_text() + extra)
        line = one_error_line(invoke("simulate", "--schedule", path, "--out", tmp_path / "o"), path)
        assert f"{field}" in line and what in line, line
    biped = tmp_path / "b.toml"
    biped.write_text(
        (ROOT / "experiments" / "biped_as_vs_aos.toml")
        .read_text()
        .replace("../libraries", str(ROOT / "libraries"))
        .replace("window = 10.0", "window = 100.0")
    )
    line = one_error_line(invoke("simulate", "--schedule", biped, "--out", tmp_path / "o"), biped)
    assert "comparison.window" in line and "duration 12 s" in line, line


def test_a_sweep_point_with_bad_p_names_the_grid(schedule, tmp_path):
    grid = tmp_path / "g.toml"
    grid.write_text('runs = "grid"\n[parameters]\np = [-1.0]\n')
    line = one_error_line(
        invoke("sweep", "--schedule", schedule, "--grid", grid, "--out", tmp_path / "sw"), grid
    )
    assert "parameters.p" in line and "grid point" in line, line
    assert not (tmp_path / "sw").exists()


def test_a_run_file_of_another_run_is_named_as_such(schedule, tmp_path):
    other = schedule.with_name("other.toml")
    other.write_text(schedule.read_text().replace("period = 10.0", "period = 12.0"))
    a, b = tmp_path / "a", tmp_path / "b"
    for s, out in ((schedule, a), (other, b)):
        assert invoke("--quiet", "simulate", "--schedule", s, "--out", out).exit_code == 0
    shutil.copy(b / "run.h5", a / "run.h5")
    line = one_error_line(invoke("report", a), a / "run.h5")
    assert f"was not made from {schedule}" in line, line


def test_validate_reports_the_shortest_blend_of_every_blended_switch():
    from cpgtool.core.blend_check import check_blend
    from cpgtool.core.motion import Motion
    from cpgtool.core.oscillator import Blend
    from cpgtool.runs.schedule import Schedule
    from cpgtool.runs.validate import validate

    sched = Schedule.load(ROOT / "experiments" / "iiwa_rehab.toml")
    lim = sched.library.limits
    blends = validate(sched.library, sched).blends
    assert len(blends) == 5 and blends["ok"].all()
    for row in blends.itertuples():
        seg, prev = sched.segments[row.segment], sched.segments[row.segment - 1]
        source, period = (
            (prev.motion, prev.period)
            if row.segment
            else (
                Motion.constant(
                    "initial posture", lim.center + lim.half_range * np.tanh(sched.x0[: lim.n])
                ),
                None,
            )
        )
        assert 0 < row.shortest <= row.blend
        at_floor = row.shortest / 1.25 < 0.01  # passes down to the search's floor
        for tau, passes in ((row.shortest, True), (0.95 * row.shortest, False)):
            if passes or not at_floor:
                blend = Blend(source, period, seg.motion, seg.period, tau)
                assert check_blend(blend, lim).ok(False) is passes, (row.segment, tau)
    result = invoke("validate", LIBRARY, "--schedule", ROOT / "experiments" / "iiwa_rehab.toml")
    assert result.exit_code == 0
    assert "4.59" in result.stdout  # the README's "4.6 s is the shortest" is what it says


def test_export_c_refuses_a_motion_unplayable_at_its_period(tmp_path):
    from cpgtool.export.c_export import export_c

    lib = MotionLibrary.load(LIBRARY)
    slow = JointLimits(lib.lower, lib.upper, lib.velocity_limit * 0.3, lib.joint_names)
    slow_lib = MotionLibrary(
        lib.name, lib.robot, slow, list(lib), recipe=lib.recipe, metadata=lib.metadata
    )
    with pytest.raises(Exception) as err:
        export_c(slow_lib, tmp_path / "c", library_path=Path("slow.h5"), progress=lambda m: None)
    assert type(err.value).__name__ == "CpgtoolError"
    assert err.value.file == "slow.h5" and err.value.field.startswith("motion "), err.value
    assert not (tmp_path / "c").exists()


def test_a_finished_sweep_leaves_no_journal_and_is_not_computed_again(
    schedule, tmp_path, monkeypatch
):
    grid = tmp_path / "g.toml"
    grid.write_text('runs = "grid"\ndt = 0.01\n[parameters]\ngamma = [0.0, 10.0]\n')
    out = tmp_path / "sw"
    args = ("sweep", "--schedule", schedule, "--grid", grid, "--out", out, "--workers", "1")
    assert invoke("--quiet", *args).exit_code == 0
    assert not (out / "runs.partial.jsonl").exists() and leftovers(out) == []
    first = (out / "runs.csv").read_bytes()
    monkeypatch.setattr("cpgtool.runs.sweep_executors.run_specs", _must_not_run)
    result = invoke(*args)
    assert result.exit_code == 0 and "2 already done, 0 to run" in result.stderr
    assert (out / "runs.csv").read_bytes() == first
    assert not (out / "runs.partial.jsonl").exists()


def test_a_killed_command_leaves_no_lock_and_nothing_of_its_output(schedule, tmp_path):
    """SIGKILL (no clean-up possible) while the work runs: the locks and staging folders
    exist only while a set is being written, so nothing is left of the command."""
    from test_house import _interrupt

    long = schedule.with_name("long.toml")
    long.write_text(
        schedule.read_text()
        .replace("duration = 12.0", "duration = 3000.0")
        .replace("sample_rate = 20.0", "sample_rate = 100.0")
    )
    minute = schedule.with_name("minute.toml")  # a closed loop of seconds, not a blink
    minute.write_text(schedule.read_text().replace("duration = 12.0", "duration = 120.0"))
    run = tmp_path / "run"
    assert invoke("--quiet", "simulate", "--schedule", minute, "--out", run).exit_code == 0
    before = sorted(p.name for p in run.iterdir())
    for args, ready in (
        (("simulate", "--schedule", long, "--out", tmp_path / "new"), "simulating"),
        (("closed-loop", run), "closed loop: "),
    ):
        code, err, _ = _interrupt(args, tmp_path, ready, sig=signal.SIGKILL)
        assert code == -signal.SIGKILL, err
        assert not (tmp_path / "new").exists()
        assert leftovers(tmp_path) == [], args
    assert sorted(p.name for p in run.iterdir()) == before


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_outputs_get_the_users_umask(tmp_path, umask):
    """Folders and files appear as the user's umask makes them (the private modes of the
    staging folder and of temporary files do not survive their rename into place)."""
    from cpgtool.files.atomic_files import write_text
    from cpgtool.files.output_paths import claim_folder, staged_folder

    old = os.umask(umask)
    try:
        with staged_folder(tmp_path / "run", "simulate") as stage:
            write_text(stage / "summary.csv", "a\n")  # through a temporary file
            (stage / "figures").mkdir()
            (stage / "figures" / "f.svg").write_text("<svg/>")  # as h5py or matplotlib write
        claimed = claim_folder(tmp_path / "sweep", "sweep")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "run").stat().st_mode) == 0o777 & ~umask
    assert stat.S_IMODE(claimed.stat().st_mode) == 0o777 & ~umask
    for f in ("summary.csv", "figures/f.svg", MARKER):
        assert stat.S_IMODE((tmp_path / "run" / f).stat().st_mode) == 0o666 & ~umask, f
    assert stat.S_IMODE((tmp_path / "run" / "figures").stat().st_mode) == 0o777 & ~umask
