"""The README's demo command: its figure is byte-reproducible and its run stays bounded."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from cpgtool.reports.demo import run_demo


def test_demo_run_stays_inside_bounds():
    tr = run_demo()
    lim = tr.limits
    assert np.all(tr.y > lim.lower) and np.all(tr.y < lim.upper)
    assert np.all(np.abs(tr.ydot) < lim.velocity)


def test_demo_figure_is_byte_identical_across_runs(tmp_path):
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        proc = subprocess.run(
            [sys.executable, "-m", "cpgtool", "demo", "--out", str(out)],
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0, proc.stderr
        outs.append(out)
    for name in ("demo.png", "demo.pdf"):
        a, b = ((o / name).read_bytes() for o in outs)
        assert a == b, name
    assert not list(outs[0].glob("*.part"))
