"""Every script of ``examples/`` runs as a user runs it (a fresh interpreter, from the clone)
and prints what it claims (issue 41)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.ros2_graph import LOOPBACK

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("[0-9][0-9]_*.py"))
#: what each script prints, as a pattern its output must match
CLAIMS = {
    "01_online_cpg_loop.py": r"largest yddot change a tick at the switch: 0\.00\d+ rad/s\^2",
    "02_switching_blends_alignment.py": r"blended\s+largest yddot step near the switch\s+0\.\d+",
    "03_your_arm_from_urdf.py": r"after 20 s the arm is \d\.\d+e-(1\d|0[6-9]) rad",
    "04_walking_on_command.py": r"playing walk_L0\.3_T2\.5 at the end",
    "05_exported_c_in_a_loop.py": r"C and Python agree to \d\.\de-1[4-9] rad",
    "06_sweep.py": r"20 runs; every one strictly inside the bounds: True",
    "07_stream_to_ros2.py": r"refused: switch vertical_circle_center blend=2: blend: .*the "
    r"shortest blend that works is 3\.\d+ s\nok: switch vertical_circle_center blend=4\n"
    r"(.|\n)*flange within 0\.\d+ mm of the reference",
}


def test_every_example_has_a_claim_and_a_row_in_the_examples_readme():
    readme = (EXAMPLES / "README.md").read_text()
    assert [p.name for p in SCRIPTS] == sorted(CLAIMS)
    for script in SCRIPTS:
        assert f"`{script.name}`" in readme
        assert len(script.read_text().splitlines()) <= 90  # a few dozen lines


#: examples that run against the clock with another process (see the `realtime` marker)
REALTIME = {"07_stream_to_ros2.py"}


@pytest.mark.parametrize(
    "script",
    [pytest.param(p, marks=pytest.mark.realtime) if p.name in REALTIME else p for p in SCRIPTS],
    ids=lambda p: p.stem,
)
def test_example_runs_and_shows_what_it_says(script, tmp_path):
    if script.name.startswith("05") and not (shutil.which("cc") or shutil.which("gcc")):
        pytest.skip("no C compiler")
    args = [sys.executable, str(script)]
    if "[FOLDER]" in script.read_text():
        args.append(str(tmp_path))
    # DDS on loopback with unicast discovery (a CI machine may have no multicast)
    env = dict(os.environ, CYCLONEDDS_URI=LOOPBACK)
    proc = subprocess.run(args, capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert re.search(CLAIMS[script.name], proc.stdout), proc.stdout


def test_the_readme_control_loop_runs():
    """The README's Python example, with its robot bound: 3 s of ticks, a switch at 1 s; the
    references stay inside the bounds and limits."""
    import numpy as np

    readme = (EXAMPLES.parent / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", readme, re.S).group(1)

    class Ticks:  # `while running:` for 3000 ticks
        def __init__(self):
            self.k = 0

        def __bool__(self):
            self.k += 1
            return self.k <= 3000

    running = Ticks()
    sent = []

    class Switch:  # `if switch_requested:` once, at 1 s
        def __bool__(self):
            return running.k == 1000

    scope = {
        "measured_joints": [0.9, 1.45],
        "running": running,
        "switch_requested": Switch(),
        "send_to_drives": lambda y, ydot: sent.append(np.concatenate([y, ydot])),
    }
    exec(compile(code, "README.md", "exec"), scope)  # noqa: S102 (the README's own code)
    refs = np.array(sent)
    limits = scope["limits"]
    assert len(refs) == 3000 and scope["cpg"].motion.name == "wave"
    assert np.all((refs[:, :2] > limits.lower) & (refs[:, :2] < limits.upper))
    assert np.all(np.abs(refs[:, 2:]) < limits.velocity)
