"""Export: a run as ROS 2 JointTrajectory YAML (read back with a YAML parser)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from cli_runner import invoke
from test_closed_loop import LIBS, _biped, _run

from cpgtool.robots.biped_model import biped_model
from cpgtool.runs.simulation import load_result
from cpgtool.runs.walking_view import walking_view


def _read(path):
    docs = list(yaml.safe_load_all(path.read_text()))
    names = {tuple(d["joint_names"]) for d in docs}
    assert len(names) == 1
    t, q, qd, qdd = [], [], [], []
    for d in docs:
        stamp = d["header"]["stamp"]["sec"] + 1e-9 * d["header"]["stamp"]["nanosec"]
        for p in d["points"]:
            tfs = p["time_from_start"]
            t.append(stamp + tfs["sec"] + 1e-9 * tfs["nanosec"])
            q.append(p["positions"])
            qd.append(p["velocities"])
            qdd.append(p["accelerations"])
            assert p["effort"] == []
    return docs, names.pop(), np.array(t), np.array(q), np.array(qd), np.array(qdd)


@pytest.fixture(scope="module")
def arm_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("export_arm"), "arm", f"""
library = "{LIBS / 'iiwa.h5'}"
duration = 12.0
sample_rate = 100.0
[switching]
blend = 5.0
[cpg]
B = 15.0
K = 10.0
D = 25.0
gamma = 10.0
[initial]
motion = "vertical_circle_center"
[[segment]]
start = 0.0
motion = "horizontal_circle"
period = 10.0
""")


@pytest.mark.parametrize("chunk", [None, 0.5])
def test_arm_run_as_joint_trajectory(arm_run, tmp_path, chunk):
    out = tmp_path / "traj.yaml"
    args = ["--quiet", "export", "ros2", arm_run, "--out", out]
    cli = invoke(*args, *(["--chunk", chunk] if chunk else []))
    assert cli.exit_code == 0, cli.stderr
    docs, names, t, q, qd, qdd = _read(out)
    run = load_result(arm_run)
    assert names == ("A1", "A2", "A3", "A4", "A5", "A6", "A7")
    # every sample, exactly (shortest round-trip floats), at its time (to the nanosecond)
    np.testing.assert_array_equal(q, run.y)
    np.testing.assert_array_equal(qd, run.ydot)
    np.testing.assert_array_equal(qdd, run.trajectory.yddot)
    np.testing.assert_allclose(t, run.t, atol=1e-9)
    if chunk:
        assert len(docs) == 24
        for d in docs[1:]:          # streamed chunks: each point after its stamp, <= chunk
            tfs = [p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"]
                   for p in d["points"]]
            assert 0 < tfs[0] and tfs[-1] <= chunk + 0.01 + 1e-9   # the last holds the end
    else:
        assert len(docs) == 1


def test_biped_run_in_urdf_joints(tmp_path):
    run_dir = _run(tmp_path, "walk", _biped(6.0, """
[initial]
motion = "walk_L50_T2"
phase = 0.0
[[segment]]
start = 0.0
motion = "walk_L50_T2"
"""))
    out = tmp_path / "walk.yaml"
    assert invoke("--quiet", "export", "ros2", run_dir, "--out", out).exit_code == 0
    _, names, t, q, qd, qdd = _read(out)
    assert names == ("hip1", "knee1", "ankle1", "hip2", "knee2", "ankle2")
    run = load_result(run_dir)
    view = walking_view(run)
    bm = biped_model()
    for k in range(0, t.size, 97):          # the per-sample map, not the mapped one
        qp, vp, ap = bm.pinocchio_state(run.y[k], run.ydot[k], run.trajectory.yddot[k],
                                        int(view.stance[k]), float(view.stance_x[k]))
        np.testing.assert_allclose(q[k], qp[3:], atol=1e-12)
        np.testing.assert_allclose(qd[k], vp[3:], atol=1e-12)
        np.testing.assert_allclose(qdd[k], ap[3:], atol=1e-9)
    # rates and accelerations are the derivatives of the positions (central differences),
    # away from a change of stance foot, where the joints step by at most the double-support
    # closure band of the gaits (0.3 mrad: the paper's coordinates assume the stance foot flat)
    h = t[1] - t[0]
    st = view.stance
    same = np.flatnonzero((st[:-2] == st[1:-1]) & (st[2:] == st[1:-1]))
    fd = (q[2:] - q[:-2]) / (2 * h)
    np.testing.assert_allclose(fd[same], qd[1:-1][same], atol=2e-3)
    fd = (qd[2:] - qd[:-2]) / (2 * h)
    np.testing.assert_allclose(fd[same], qdd[1:-1][same], atol=0.1)
    flips = np.flatnonzero(np.diff(st)) + 1
    assert flips.size >= 4
    assert np.abs(q[flips] - q[flips - 1] - h * qd[flips]).max() < 1e-3


def test_export_refuses_bad_options_in_one_line(arm_run, tmp_path):
    for args, field in ((["--chunk", "0"], "--chunk"), (["--chunk", "nan"], "--chunk")):
        cli = invoke("export", "ros2", arm_run, "--out", tmp_path / "x.yaml", *args)
        assert cli.exit_code == 2 and field in cli.stderr
        assert len(cli.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "x.yaml").exists()
    cli = invoke("export", "ros2", tmp_path, "--out", tmp_path / "x.yaml")
    assert cli.exit_code == 2 and "not a run folder" in cli.stderr
