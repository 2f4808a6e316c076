"""Export: a run as ROS 2 JointTrajectory YAML (read back with a YAML parser)."""

from __future__ import annotations

import c_build as c_build_helpers
import numpy as np
import pytest
import yaml
from cli_runner import invoke
from schedules import schedule_text
from test_closed_loop import LIBS, _biped, _run

from cpgtool.runs.simulation import load_result
from cpgtool.walking.model import biped_model
from cpgtool.walking.walks.walking_view import walking_view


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
    return _run(
        tmp_path_factory.mktemp("export_arm"),
        "arm",
        schedule_text(
            LIBS / "iiwa.h5",
            12.0,
            "vertical_circle_center",
            [(0.0, "horizontal_circle", 10.0)],
            blend=5.0,
        ),
    )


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
        for d in docs[1:]:  # streamed chunks: each point after its stamp, <= chunk
            tfs = [
                p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"]
                for p in d["points"]
            ]
            assert 0 < tfs[0] and tfs[-1] <= chunk + 0.01 + 1e-9  # the last holds the end
    else:
        assert len(docs) == 1


def test_biped_run_in_urdf_joints(tmp_path):
    run_dir = _run(
        tmp_path,
        "walk",
        _biped(
            6.0,
            """
[initial]
motion = "walk_L50_T2"
phase = 0.0
[[segment]]
start = 0.0
motion = "walk_L50_T2"
""",
        ),
    )
    out = tmp_path / "walk.yaml"
    assert invoke("--quiet", "export", "ros2", run_dir, "--out", out).exit_code == 0
    _, names, t, q, qd, qdd = _read(out)
    assert names == ("hip1", "knee1", "ankle1", "hip2", "knee2", "ankle2")
    run = load_result(run_dir)
    view = walking_view(run)
    bm = biped_model()
    for k in range(0, t.size, 97):  # the per-sample map, not the mapped one
        qp, vp, ap = bm.pinocchio_state(
            run.y[k],
            run.ydot[k],
            run.trajectory.yddot[k],
            int(view.stance[k]),
            float(view.stance_x[k]),
        )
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


# -- export c ----------------------------------------------------------------------------------

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "cpg.h"
/* driver SCRIPT: 1 = a blended and an instantaneous switch, 2 = from just inside a bound,
 * 3 = an aligned instantaneous switch, 4 = the joint table, 5 = phase feedback: a reset
 * at 2 s, a shift at 4 s and a resync at 6 s */
int main(int argc, char **argv)
{
    cpg_t c;
    double y[CPG_JOINTS], yd[CPG_JOINTS], ydd[CPG_JOINTS], y0[CPG_JOINTS], v0[CPG_JOINTS];
    const double dt = 0.001;
    long k, n;
    int j, script;
    if (argc < 2) return 2;
    script = atoi(argv[1]);
    if (script == 4) {
        for (j = 0; j < CPG_JOINTS; ++j)
            printf("%s %.17g %.17g %.17g\n", cpg_joints[j].name, cpg_joints[j].lower,
                   cpg_joints[j].upper, cpg_joints[j].velocity);
        return 0;
    }
    if (script == 1 || script == 3 || script == 5 || script == 6) {
        cpg_init(&c, 0, 0.0, 0.0);
        n = 14000;
    } else {
        for (j = 0; j < CPG_JOINTS; ++j) { y0[j] = atof(argv[2 + j]); v0[j] = 0.0; }
        if (cpg_init_state(&c, 0, 0.0, y0, v0, 0.0) != CPG_OK) return 3;
        n = 2000;
    }
    for (k = 0; k < n; ++k) {
        if (script == 1 && k == 2000) cpg_switch(&c, 1, 0.0, 5.0);
        if (script == 1 && k == 9000) cpg_switch(&c, 2, 0.0, 0.0);
        if (script == 3 && k == 3000) cpg_switch_as(&c, CPG_SWITCH_ALIGNED, 1, 0.0, 0.0);
        if (script == 5 && k == 2000) cpg_phase_reset(&c, 1.25, 0.5, 0.0, NULL);
        if (script == 5 && k == 4000) cpg_shift_phase(&c, -0.3);
        if (script == 6 && k % 1000 == 999) {  /* a phase correction from joint 2 */
            double found;
            if (cpg_nearest_phase(&c, 2, 0.9 * y[2], 0.8 * yd[2], 1.5, &found) != CPG_OK) return 4;
            fprintf(stderr, "%.17g\n", found);
            cpg_shift_phase(&c, 0.5 * (found - c.z[2 * CPG_JOINTS]));
        }
        if (script == 5 && k == 6000) {
            for (j = 0; j < CPG_JOINTS; ++j) { y0[j] = 0.9 * y[j]; v0[j] = 0.5 * yd[j]; }
            cpg_resync(&c, y0, v0);
        }
        if (cpg_step(&c, dt, y, yd, ydd) != CPG_OK) return 1;
        for (j = 0; j < CPG_JOINTS; ++j) printf("%.17g,", y[j]);
        for (j = 0; j < CPG_JOINTS; ++j) printf("%.17g,", yd[j]);
        for (j = 0; j < CPG_JOINTS; ++j) printf("%.17g%s", ydd[j], j + 1 < CPG_JOINTS ? "," : "\n");
    }
    fprintf(stderr, "%ld %ld\n", c.rk4_rejected, c.substeps);
    return 0;
}
"""


@pytest.fixture(scope="module")
def c_build(tmp_path_factory):
    out = tmp_path_factory.mktemp("cexport") / "cpg"
    cli = invoke("--quiet", "export", "c", LIBS / "iiwa.h5", "--out", out)
    assert cli.exit_code == 0, cli.stderr
    return c_build_helpers.build(out, {"example": None, "driver": DRIVER})


_c_rows = c_build_helpers.rows


def _python_rows(cpg, steps, dt=0.001, switches=None):
    rows = []
    for k in range(steps):
        if switches and k in switches:
            cpg.switch(*switches[k][:2], blend=switches[k][2], align=switches[k][3:] == (True,))
        rows.append(np.concatenate(cpg.step(dt, acceleration=True)))
    return np.array(rows)


def _switching_reference(lib, gains):
    """OnlineCPG through the driver's script 1: a 5 s blended switch at step 2000 and an
    instantaneous one at 9000 (rows of y, ydot, yddot)."""
    from cpgtool.engine.online import OnlineCPG

    m = [lib[name] for name in lib.names]
    return _python_rows(
        OnlineCPG(lib.limits, gains, m[0]),
        14000,
        switches={2000: (m[1], None, 5.0), 9000: (m[2], None, 0.0)},
    )


def _feedback_reference(lib, gains):
    """OnlineCPG through the driver's script 5: a phase reset, a phase shift and a resync."""
    from cpgtool.engine.online import OnlineCPG

    cpg = OnlineCPG(lib.limits, gains, lib[lib.names[0]])
    ref = []
    for k in range(14000):
        if k == 2000:
            cpg.phase_reset(1.25, gain=0.5)
        if k == 4000:
            cpg.shift_phase(-0.3)
        if k == 6000:
            cpg.resync(0.9 * ref[-1][:7], 0.5 * ref[-1][7:14])
        ref.append(np.concatenate(cpg.step(0.001, acceleration=True)))
    return np.array(ref)


def test_exported_c_builds_warning_free_and_matches_the_online_generator(c_build):
    """``example SECONDS DT`` (the README's build: C99, -Wall -Wextra -Werror) against
    OnlineCPG from rest at the first motion's phase-0 position, default gains: 1e-9 rad."""
    from cpgtool.core.gains import Gains
    from cpgtool.engine.online import OnlineCPG
    from cpgtool.library.store import MotionLibrary

    assert (
        "cc -std=c99 -Wall -Wextra -Werror -O2 example.c cpg.c -lm"
        in (c_build / "README.md").read_text()
    )
    rows, _ = _c_rows(c_build, "example", 10, 0.001)
    lib = MotionLibrary.load(LIBS / "iiwa.h5")
    cpg = OnlineCPG(lib.limits, Gains(15.0, 10.0, 25.0, 10.0, n=7), lib[lib.names[0]])
    ref = _python_rows(cpg, 10000)
    np.testing.assert_allclose(rows[:, 0], 0.001 * np.arange(1, 10001), atol=1e-12)
    assert np.abs(rows[:, 1:] - ref).max() < 1e-9


def test_exported_c_switches_and_guards_like_the_online_generator(c_build):
    """A 5 s blended switch and an instantaneous one, and a start 1e-9 rad inside a bound
    (RK4 refused, RODAS3 substeps): the C code follows OnlineCPG to 1e-9 rad."""
    from cpgtool.core.gains import Gains
    from cpgtool.engine.online import OnlineCPG
    from cpgtool.library.store import MotionLibrary

    lib = MotionLibrary.load(LIBS / "iiwa.h5")
    gains = Gains(15.0, 10.0, 25.0, 10.0, n=7)
    m = [lib[name] for name in lib.names]
    rows, _ = _c_rows(c_build, "driver", 1)
    assert np.abs(rows - _switching_reference(lib, gains)).max() < 1e-9
    y0 = m[0].evaluate([0.0])[0][0]
    y0[1] = lib.limits.upper[1] - 1e-9
    rows, stats = _c_rows(c_build, "driver", 2, *y0)
    cpg = OnlineCPG(lib.limits, gains, m[0], y0=y0)
    ref = _python_rows(cpg, 2000)
    assert np.abs(rows - ref).max() < 1e-9
    rejected, substeps = map(int, stats.split())
    assert rejected == cpg.stats["rk4_rejected"] > 0 and substeps == cpg.stats["substeps"]
    assert np.all(rows[:, :7] < lib.limits.upper) and np.all(rows[:, :7] > lib.limits.lower)


def test_exported_c_hears_the_robot_like_the_online_generator(c_build):
    """Phase feedback and resync in C (cpg_phase_reset, cpg_shift_phase, cpg_resync) follow
    OnlineCPG's phase_reset, shift_phase and resync to 1e-9 rad, and every output stays
    inside the bounds and speed limits across them."""
    from cpgtool.core.gains import Gains
    from cpgtool.library.store import MotionLibrary

    lib = MotionLibrary.load(LIBS / "iiwa.h5")
    rows, _ = _c_rows(c_build, "driver", 5)
    ref = _feedback_reference(lib, Gains(15.0, 10.0, 25.0, 10.0, n=7))
    assert np.abs(rows - ref).max() < 1e-9
    assert np.all(rows[:, :7] < lib.limits.upper) and np.all(rows[:, :7] > lib.limits.lower)
    assert np.all(np.abs(rows[:, 7:14]) < lib.limits.velocity)


def test_exported_c_estimates_the_phase_like_the_online_generator(c_build):
    """``cpg_nearest_phase`` finds the phase OnlineCPG.nearest_phase finds (the same grid, to
    1e-12 s) from a measured coordinate off the motion, and a phase correction driven by it
    follows OnlineCPG to 1e-9 rad, inside the bounds and speed limits."""
    from cpgtool.core.gains import Gains
    from cpgtool.engine.online import OnlineCPG
    from cpgtool.library.store import MotionLibrary

    lib = MotionLibrary.load(LIBS / "iiwa.h5")
    rows, err = _c_rows(c_build, "driver", 6)
    found_c = np.array([float(v) for v in err.split("\n")[:-2]])
    cpg = OnlineCPG(lib.limits, Gains(15.0, 10.0, 25.0, 10.0, n=7), lib[lib.names[0]])
    ref, found = [], []
    for k in range(14000):
        if k % 1000 == 999:
            y, yd = ref[-1][:7], ref[-1][7:14]
            found.append(cpg.nearest_phase(2, 0.9 * y[2], 0.8 * yd[2], 1.5))
            cpg.shift_phase(0.5 * (found[-1] - cpg.phi))
        ref.append(np.concatenate(cpg.step(0.001, acceleration=True)))
    assert found_c.size == 14 and np.abs(found_c - np.array(found)).max() < 1e-12
    assert np.abs(np.array(found) - 0.001 * (np.arange(14) * 1000 + 999)).max() > 0.05
    assert np.abs(rows - np.array(ref)).max() < 1e-9
    assert np.all(rows[:, :7] < lib.limits.upper) and np.all(rows[:, :7] > lib.limits.lower)
    assert np.all(np.abs(rows[:, 7:14]) < lib.limits.velocity)


def test_exported_c_aligns_a_switch_like_the_online_generator(c_build):
    """``cpg_switch_as(CPG_SWITCH_ALIGNED, ...)``: the phase of least Lyapunov value, chosen
    in C as OnlineCPG chooses it (align with blend 0); the two follow each other to 1e-9
    rad, and the aligned entry is not the plain one."""
    from cpgtool.core.gains import Gains
    from cpgtool.engine.online import OnlineCPG
    from cpgtool.library.store import MotionLibrary

    lib = MotionLibrary.load(LIBS / "iiwa.h5")
    gains = Gains(15.0, 10.0, 25.0, 10.0, n=7)
    m = [lib[name] for name in lib.names]
    rows, _ = _c_rows(c_build, "driver", 3)
    aligned = _python_rows(
        OnlineCPG(lib.limits, gains, m[0]), 14000, switches={3000: (m[1], None, 0.0, True)}
    )
    plain = _python_rows(
        OnlineCPG(lib.limits, gains, m[0]), 14000, switches={3000: (m[1], None, 0.0)}
    )
    assert np.abs(rows - aligned).max() < 1e-9
    assert np.abs(rows - plain).max() > 1e-3


TRANSITION_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "cpg.h"
/* walk_L50_T2 on its orbit (y, ydot given: argv); at 3 s a change to walk_L50_T1 through
 * the nearer copy of the transition, entered where the phase reaches its entry point and
 * left at its window's end (OnlineCPG.change_through) */
int main(int argc, char **argv)
{
    cpg_t c;
    double y[CPG_JOINTS], yd[CPG_JOINTS], ydd[CPG_JOINTS], wait, other, entry = 0.0;
    const double dt = 0.001;
    const int a = cpg_motion_index("walk_L50_T2"), b = cpg_motion_index("walk_L50_T1");
    int tr = -1, stage = 0, j;
    long k;
    if (argc < 1 + 2 * CPG_JOINTS) return 2;
    for (j = 0; j < CPG_JOINTS; ++j) { y[j] = atof(argv[1 + j]); yd[j] = atof(argv[7 + j]); }
    if (cpg_init_state(&c, a, 0.0, y, yd, 0.0) != CPG_OK) return 3;
    for (k = 0; k < 9000; ++k) {
        if (k == 3000) {
            tr = cpg_motion_index("walk_L50_T2_to_walk_L50_T1");
            wait = cpg_phase_to_entry(&c, tr);
            other = cpg_phase_to_entry(&c, cpg_motion_index("walk_L50_T2_to_walk_L50_T1_mirrored"));
            if (other < wait) tr = cpg_motion_index("walk_L50_T2_to_walk_L50_T1_mirrored");
            entry = c.z[CPG_NX - 1] + (other < wait ? other : wait);
            stage = 1;
        }
        if (stage == 1 && c.z[CPG_NX - 1] >= entry - 0.5 * dt) {
            if (cpg_switch_as(&c, CPG_SWITCH_STEP_IN, tr, 0.0, 0.0) != CPG_OK) return 4;
            stage = 2;
        } else if (stage == 2 && c.z[CPG_NX - 1] >= cpg_transition_window_of(tr) - 0.5 * dt) {
            if (cpg_switch_as(&c, CPG_SWITCH_STEP_OUT, b, 0.0, 0.0) != CPG_OK) return 5;
            stage = 3;
        }
        if (cpg_step(&c, dt, y, yd, ydd) != CPG_OK) return 1;
        for (j = 0; j < CPG_JOINTS; ++j) printf("%.17g,", y[j]);
        for (j = 0; j < CPG_JOINTS; ++j) printf("%.17g,", yd[j]);
        for (j = 0; j < CPG_JOINTS; ++j) printf("%.17g%s", ydd[j], j + 1 < CPG_JOINTS ? "," : "\n");
    }
    /* a step-out from a motion that is not a transition is refused, nothing changed */
    if (cpg_switch_as(&c, CPG_SWITCH_STEP_OUT, a, 0.0, 0.0) != CPG_BAD_ARGUMENT) return 6;
    fprintf(stderr, "%d %d\n", stage, c.motion == b);
    return 0;
}
"""


@pytest.mark.slow
def test_exported_c_changes_gait_through_a_transition_like_the_online_generator(tmp_path):
    """The biped library exported with its transitions: the C walk (cpg_phase_to_entry,
    CPG_SWITCH_STEP_IN, CPG_SWITCH_STEP_OUT) follows OnlineCPG.change_through (the same
    switches at the same steps: y and ydot to 1e-5), and a step-out from a motion that is not
    a transition is refused."""
    from cpgtool.core.gains import Gains
    from cpgtool.engine.online import OnlineCPG
    from cpgtool.library.store import MotionLibrary

    gains = Gains(40.0, 30.0, 60.0, 10.0, n=6)
    cli = invoke(
        "--quiet",
        "export",
        "c",
        LIBS / "biped.h5",
        "--out",
        tmp_path / "c",
        "--schedule",
        LIBS.parent / "experiments" / "biped_walk.toml",
    )
    assert cli.exit_code == 0, cli.stderr
    lib = MotionLibrary.load(LIBS / "biped.h5")
    y0, v0, _ = (v[0] for v in lib["walk_L50_T2"].evaluate([0.0]))
    rows, stats = _c_rows(
        c_build_helpers.build(tmp_path / "c", {"driver": TRANSITION_DRIVER}),
        "driver",
        *(repr(float(v)) for v in np.r_[y0, v0]),
    )
    assert stats.split() == ["3", "1"]
    cpg = OnlineCPG(lib.limits, gains, lib["walk_L50_T2"], y0=y0, ydot0=v0)
    ref = []
    for k in range(9000):
        if k == 3000:
            copies = [
                m
                for m in lib
                if m.transition is not None
                and (m.transition.source, m.transition.target) == ("walk_L50_T2", "walk_L50_T1")
            ]
            cpg.change_through(copies, lib["walk_L50_T1"])
        ref.append(np.concatenate(cpg.step(0.001, acceleration=True)))
    assert cpg.motion.name == "walk_L50_T1"
    ref = np.array(ref)
    # y and ydot to 1e-5; yddot to 0.1 % of its peak: the biped's guard refuses one RK4 step
    # in ten (RODAS3 substeps), and near the guard's threshold C and Python can decide a step
    # differently (measured: ydot 2e-6 and yddot 0.01 rad/s^2 apart after such a step, back
    # to 1e-9 within a second; the iiwa's runs never meet the threshold and agree to 1e-9)
    assert np.abs(rows[:, :12] - ref[:, :12]).max() < 1e-5
    assert np.abs(rows[:, 12:] - ref[:, 12:]).max() < 1e-3 * np.abs(ref[:, 12:]).max()


def test_export_c_refuses_bad_input_in_one_line(tmp_path):
    cli = invoke("export", "c", LIBS / "iiwa.h5", "--out", tmp_path / "o", "--motion", "nope")
    assert cli.exit_code == 2 and "--motion" in cli.stderr and "nope" in cli.stderr
    assert not (tmp_path / "o").exists()
    cli = invoke("export", "c", tmp_path / "none.h5", "--out", tmp_path / "o")
    assert cli.exit_code == 2 and len(cli.stderr.strip().splitlines()) == 1


def test_exported_c_carries_the_joints_names_bounds_and_speed_limits(c_build):
    """``cpg_joints``: what a controller needs to check the references against its own
    limits, exactly the library's (names in order, bounds and speed limits to the bit)."""
    import subprocess

    from cpgtool.library.store import MotionLibrary

    lib = MotionLibrary.load(LIBS / "iiwa.h5")
    out = subprocess.run([c_build / "driver", "4"], capture_output=True, text=True, check=True)
    rows = [line.split() for line in out.stdout.splitlines()]
    assert [r[0] for r in rows] == list(lib.joint_names)
    table = np.array([[float(v) for v in r[1:]] for r in rows])
    lim = lib.limits
    np.testing.assert_array_equal(table, np.c_[lim.lower, lim.upper, lim.velocity])


@pytest.mark.slow
def test_exported_c_bounded_acceleration_model_matches_the_online_generator(tmp_path):
    """The bounded-acceleration model (a_max = 1 rad/s^2) in C: a blended and an
    instantaneous switch, phase feedback and a resync follow OnlineCPG to 1e-9 (y, ydot and
    the model's own yddot), and |yddot| stays under a_max at every step."""
    from cpgtool.core.gains import Gains
    from cpgtool.export.c_export import export_c
    from cpgtool.library.store import MotionLibrary

    lib = MotionLibrary.load(LIBS / "iiwa.h5")
    gains = Gains(15.0, 10.0, 25.0, 10.0, a_max=1.0, n=7)
    out = tmp_path / "cpg"
    export_c(lib, out, gains=gains, progress=lambda _: None)
    assert "#define CPG_ACCEL 1" in (out / "cpg.h").read_text()
    build = c_build_helpers.build(out, {"driver": DRIVER})
    for script, reference in ((1, _switching_reference), (5, _feedback_reference)):
        rows, _ = _c_rows(build, "driver", script)
        assert np.abs(rows - reference(lib, gains)).max() < 1e-9
        assert np.abs(rows[:, 14:]).max() < 1.0
