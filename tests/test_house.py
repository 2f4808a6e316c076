"""Faults around the numerical core: outputs that appear together or not at all, one writer per
folder, a verified compile cache, resumed sweep rows that are checked, a regular (non-editable)
install that reproduces, and no process-wide side effects."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_runner import invoke

from cpgtool.files.output_paths import output_lock, staged_folder

ROOT = Path(__file__).resolve().parents[1]


def test_a_failed_write_leaves_nothing_and_a_good_one_appears_whole(tmp_path):
    target = tmp_path / "run"
    with pytest.raises(RuntimeError), staged_folder(target) as stage:
        (stage / "trajectory.csv").write_text("half")
        raise RuntimeError("killed mid-write")
    assert not target.exists()
    assert [p.name for p in tmp_path.iterdir() if "staging" in p.name] == []
    with staged_folder(target) as stage:
        (stage / "a.csv").write_text("a")
        (stage / "sub").mkdir()
        (stage / "sub" / "b.csv").write_text("b")
        assert not target.exists()  # nothing visible until the end
    assert (target / "a.csv").read_text() == "a" and (target / "sub" / "b.csv").is_file()


def test_stale_staging_folders_are_cleaned_and_a_second_writer_is_refused(tmp_path):
    target = tmp_path / "run"
    stale = tmp_path / ".run.staging-killed"
    stale.mkdir()
    (stale / "x").write_text("left by a killed process")
    part = tmp_path / ".run.abc123.part"
    part.write_text("a temporary file of a killed writer")
    with output_lock(target):
        assert not stale.exists() and not part.exists()
        script = (
            "import sys; from cpgtool.files.output_paths import output_lock\n"
            "from cpgtool import CpgtoolError\n"
            f"try:\n    output_lock({str(target)!r}).__enter__()\n"
            "except CpgtoolError as e:\n    print(e); sys.exit(7)\n"
        )
        proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
        assert proc.returncode == 7 and "another cpgtool process" in proc.stdout


def test_a_damaged_compile_cache_is_rebuilt(tmp_path, monkeypatch):
    from cpgtool.core.oscillator import oscillator_model
    from cpgtool.engine.compiled_oscillator import CompiledOscillator

    monkeypatch.setenv("CPGTOOL_CACHE", str(tmp_path))
    first = CompiledOscillator(oscillator_model(2, 1, "eq11"))
    assert first.compiled
    so = first.library
    assert {p.suffix for p in tmp_path.iterdir() if p.stem == so.stem} == {
        ".c",
        ".h",
        ".so",
        ".sha256",
    }
    good = so.read_bytes()
    damaged = tmp_path / "damaged"
    damaged.write_bytes(good[: len(good) // 2])  # a truncated library (disk full, kill),
    os.replace(damaged, so)  # a new file: this process maps the old one
    second = CompiledOscillator(oscillator_model(2, 1, "eq11"))
    assert second.library == so and so.read_bytes() == good


def test_an_unusable_cache_falls_back_to_the_virtual_machine(tmp_path, monkeypatch):
    from cpgtool.core.oscillator import oscillator_model
    from cpgtool.engine.compiled_oscillator import CompiledOscillator

    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("CPGTOOL_CACHE", str(blocker / "cache"))
    with pytest.warns(RuntimeWarning, match="unusable"):
        engine = CompiledOscillator(oscillator_model(2, 1, "eq11"))
    assert not engine.compiled


def test_damaged_sweep_rows_are_recomputed_and_non_finite_runs_fail_the_sweep(tmp_path):
    from test_sweep import interrupted, journal_lines

    from cpgtool.runs.sweep import run_sweep

    schedule = ROOT / "experiments" / "iiwa_rehab_instant.toml"
    grid = tmp_path / "grid.toml"
    grid.write_text("batch = 2\ndt = 0.005\n[parameters]\ngamma = [0.0, 10.0]\n")
    out = tmp_path / "sweep"
    full = run_sweep(schedule, grid, out, workers=1)
    lines = journal_lines(full)
    row = json.loads(lines[0])
    row["closest_bound_distance_rad"] = "not a number"
    interrupted(out, json.dumps(row) + "\n" + lines[1] + "\n")
    messages: list[str] = []
    again = run_sweep(schedule, grid, out, workers=1, progress=messages.append)
    assert messages[0] == "2 runs, 1 already done, 1 to run"
    assert "1 cut, damaged or foreign" in messages[1]
    np.testing.assert_array_equal(
        again["closest_bound_distance_rad"], full["closest_bound_distance_rad"]
    )
    # a stored run that is not finite: no convergence time, and the command exits 1
    rows = [json.loads(x) for x in journal_lines(again)]
    rows[0]["finite"] = False
    interrupted(out, "".join(json.dumps(r) + "\n" for r in rows))
    code, _, err = invoke(
        "sweep", "--schedule", schedule, "--grid", grid, "--out", out, "--workers", "1"
    )
    assert code == 1 and "1 of 2 runs are not finite" in err
    table = json.loads(
        json.dumps(run_sweep(schedule, grid, out, workers=1).to_dict("records"), default=str)
    )
    bad = next(r for r in table if not r["finite"])
    assert all(np.isnan(v) for k, v in bad.items() if k.startswith("converge_time_s_"))


def test_version_quiet_and_help_examples():
    code, out, _ = invoke("--version")
    assert code == 0 and out.strip().startswith("cpgtool 0.")
    for command in (
        "simulate",
        "validate",
        "report",
        "sweep",
        "reproduce",
        "build-library",
        "demo",
    ):
        code, out, _ = invoke(command, "--help")
        assert code == 0 and "Example: cpgtool" in out, command
    code, out, err = invoke("--quiet", "validate", ROOT / "libraries" / "iiwa.h5")
    assert code == 0 and err == ""


def test_shell_completion_completes_commands_and_options():
    """Shell completion is on (``cpgtool --install-completion``): bash completes commands,
    subcommands and options of the installed executable."""
    exe = Path(sys.executable).parent / "cpgtool"
    if not exe.exists():
        pytest.skip("cpgtool is not installed beside this Python")

    def complete(words: str) -> list[str]:
        env = {
            **os.environ,
            "_CPGTOOL_COMPLETE": "complete_bash",
            "COMP_WORDS": words,
            "COMP_CWORD": str(len(words.split(" ")) - 1),
        }
        return subprocess.run([exe], env=env, capture_output=True, text=True).stdout.split()

    assert complete("cpgtool sim") == ["simulate", "simulated-robot"]
    assert complete("cpgtool str") == ["stream"]
    assert complete("cpgtool export ") == ["ros2", "c"]
    assert "--schedule" in complete("cpgtool simulate --sch")
    code, out, _ = invoke("--help")
    assert code == 0 and "--install-completion" in out
    code, out, _ = invoke("export", "c", "-h")
    assert code == 0 and "Usage: cpgtool export c" in out


OPTIONAL = ("pandas", "scipy", "pinocchio", "mujoco", "matplotlib", "pyarrow", "yaml")


def _without(tmp_path: Path, modules) -> dict:
    """An environment in which ``modules`` cannot be imported (as if not installed)."""
    for m in modules:
        (tmp_path / "absent" / m).mkdir(parents=True, exist_ok=True)
        (tmp_path / "absent" / m / "__init__.py").write_text(
            f"raise ModuleNotFoundError(\"No module named '{m}'\", name='{m}')\n"
        )
    return {**os.environ, "PYTHONPATH": str(tmp_path / "absent")}


def test_the_base_install_runs_the_online_generator_and_the_c_export(tmp_path):
    """``pip install cpgtool`` (typer, NumPy, CasADi, h5py): OnlineCPG steps and
    ``export c`` writes its files with none of the extras' packages importable; a command
    that needs one says which extra in one line."""
    env = _without(tmp_path, OPTIONAL)
    script = (
        "from cpgtool.core.gains import Gains\n"
        "from cpgtool.engine.online import OnlineCPG\n"
        "from cpgtool.library.store import MotionLibrary\n"
        f"lib = MotionLibrary.load({str(ROOT / 'libraries' / 'iiwa.h5')!r})\n"
        "cpg = OnlineCPG(lib.limits, Gains(15.0, 10.0, 25.0, 10.0), lib['horizontal_circle'])\n"
        "for _ in range(100): y, ydot = cpg.step(0.001)\n"
        "assert (y < lib.limits.upper).all() and (y > lib.limits.lower).all()\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    exe = [sys.executable, "-m", "cpgtool", "--quiet"]
    proc = subprocess.run(
        [*exe, "export", "c", ROOT / "libraries" / "iiwa.h5", "--out", tmp_path / "c"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "c" / "cpg.c").is_file()
    for args, package, extra in (
        (
            [
                "simulate",
                "--schedule",
                ROOT / "experiments" / "iiwa_rehab.toml",
                "--out",
                tmp_path / "r",
            ],
            "pandas",
            "sim",
        ),
        (
            ["build-library", ROOT / "libraries" / "iiwa.toml", "--out", tmp_path / "l.h5"],
            "",
            "build",
        ),
    ):
        proc = subprocess.run([*exe, *args], env=env, capture_output=True, text=True)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert f"pip install 'cpgtool[{extra}]'" in proc.stderr and package in proc.stderr
    # a base package missing is a broken install: one line, exit 3, no traceback
    env = _without(tmp_path / "broken", ("h5py",))
    proc = subprocess.run(
        [*exe, "validate", ROOT / "libraries" / "iiwa.h5"], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 3 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "internal error (ModuleNotFoundError" in proc.stderr


def test_bad_command_line_usage_is_one_line():
    code, _, err = invoke("simulate", "--schedule")
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.startswith("error: ")
    code, _, err = invoke("sweep", "--workers", "many")
    assert code == 2 and len(err.strip().splitlines()) == 1


def test_no_import_time_side_effects():
    """Importing cpgtool (every layer) switches no matplotlib backend and changes no
    directory."""
    script = (
        "import os, matplotlib; cwd = os.getcwd(); b = matplotlib.get_backend()\n"
        "import cpgtool, cpgtool.cli, cpgtool.reports.report, cpgtool.walking.figures.run_figures\n"
        "assert matplotlib.get_backend() == b and os.getcwd() == cwd\n"
        "import matplotlib.pyplot\n"
    )
    env = dict(os.environ, MPLBACKEND="svg")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
def test_reproduce_from_a_regular_wheel_install(tmp_path):
    """Build a wheel, install it (no editable link, no source tree on the path) and run
    ``cpgtool reproduce`` from an unrelated folder: the shipped experiments and libraries
    are found as package data."""
    source = tmp_path / "source"  # a copy: an in-tree build would leave build/ behind
    shutil.copytree(
        ROOT,
        source,
        symlinks=True,
        ignore=shutil.ignore_patterns(
            ".venv", ".git", "results", "runs", "build", "*.egg-info", "__pycache__", ".*cache"
        ),
    )
    wheels = tmp_path / "wheels"
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(source)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    wheel = next(wheels.glob("cpgtool-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "cpgtool/data/experiments/iiwa_rehab.toml" in names
    assert "cpgtool/data/libraries/biped.h5" in names
    assert "cpgtool/export/c_runtime/cpg_runtime.c" in names  # the C runtime, as files
    site = tmp_path / "site"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "-q",
            "--target",
            str(site),
            str(wheel),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = dict(os.environ, PYTHONPATH=str(site))
    check = subprocess.run(
        [sys.executable, "-c", "import cpgtool; print(cpgtool.__file__)"],
        capture_output=True,
        text=True,
        cwd=elsewhere,
        env=env,
    )
    assert check.stdout.strip().startswith(str(site)), check.stdout
    proc = subprocess.run(
        [sys.executable, "-m", "cpgtool", "--quiet", "reproduce", "--out", "results"],
        capture_output=True,
        text=True,
        cwd=elsewhere,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("iiwa_rehab", "biped_walk", "biped_as_vs_aos"):
        assert (elsewhere / "results" / name / "validation.txt").is_file()
    assert (elsewhere / "results" / "iiwa_rehab" / "fig08_flange_path.png").is_file()


def _interrupt(args, cwd, ready: str, timeout: float = 600.0, sig=None):
    """Start ``cpgtool ARGS``, wait until its progress (stderr) prints a line containing
    ``ready`` (the work has begun: no fixed sleep, so a loaded machine only makes it wait
    longer), press Ctrl-C (or send ``sig``); (exit status, stderr, seconds from the signal to
    the exit)."""
    import signal
    import threading
    import time

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "cpgtool", *map(str, args)],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    seen, lines = threading.Event(), []

    def watch():
        for line in proc.stderr:
            lines.append(line)
            if ready in line:
                seen.set()
        seen.set()  # the command ended first: the assertions say so

    reader = threading.Thread(target=watch, daemon=True)
    reader.start()
    assert seen.wait(timeout), f"no progress line with {ready!r} in {timeout:g} s"
    time.sleep(0.5)  # inside the phase that printed it
    proc.send_signal(signal.SIGINT if sig is None else sig)
    t0 = time.perf_counter()
    try:
        proc.wait(timeout=60)
    finally:
        proc.kill()
    seconds = time.perf_counter() - t0
    reader.join(10)
    return proc.returncode, "".join(lines), seconds


def test_ctrl_c_stops_a_build_at_once_with_nothing_written(tmp_path):
    code, err, seconds = _interrupt(
        ["build-library", ROOT / "libraries" / "biped.toml", "--out", tmp_path / "biped.h5"],
        tmp_path,
        "solving",
    )
    assert code == 130 and err.strip().splitlines()[-1].startswith("interrupted"), err
    assert seconds < 5.0
    assert list(tmp_path.iterdir()) == []  # no library, no temporary file


def test_ctrl_c_stops_a_sweep_and_its_workers(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(
        "batch = 2\ndt = 0.005\ninitial_states = 16\n[parameters]\ngamma = [0.0, 5.0, 10.0, 20.0]\n"
    )
    out = tmp_path / "sweep"
    code, err, seconds = _interrupt(
        [
            "sweep",
            "--schedule",
            ROOT / "experiments" / "iiwa_rehab_instant.toml",
            "--grid",
            grid,
            "--out",
            out,
            "--workers",
            "2",
        ],
        tmp_path,
        "already done",
    )
    assert code == 130, err
    assert seconds < 5.0
    assert not (out / "runs.csv").exists() and not (out / "runs.parquet").exists()
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert str(grid) not in ps  # no worker left computing


@pytest.mark.parametrize("cores", [1, 2])
def test_a_unit_that_does_not_compile_falls_back_to_the_virtual_machine(
    tmp_path, monkeypatch, cores
):
    """The generated C is compiled in units, several at once: one unit the compiler refuses
    stops the others, leaves no compiler running and falls back (a warning, no library)."""
    import casadi as ca

    import cpgtool.engine.compiled as compiled

    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    script = tmp_path / "cc"
    script.write_text(
        f'#!/bin/sh\ncase "$*" in *_1.c*) echo "no: $*" >&2; exit 1;; esac\nexec {cc} "$@"\n'
    )
    script.chmod(0o755)
    monkeypatch.setenv("CC", str(script))
    monkeypatch.setenv("CPGTOOL_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled.os, "cpu_count", lambda: cores)
    x = ca.SX.sym("x", 2)
    functions = [ca.Function(f"f{i}", [x], [ca.sin(x) * (i + 1)]) for i in range(3)]
    with pytest.warns(RuntimeWarning, match="compiling units failed"):
        assert compiled.compile_functions("units", functions) is None
    assert not list((tmp_path / "cache").glob("*.so"))
    monkeypatch.delenv("CC")
    assert compiled.compile_functions("units", functions) is not None
