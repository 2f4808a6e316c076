"""Any robot: a URDF that is not shipped (a 3-link planar arm written here, and the Franka
Panda of example-robot-data with its asymmetric limits and its fingers held), task paths
beyond circles, recorded motions, strict recipes; built, verified with pinocchio, simulated
and reported end to end."""

from __future__ import annotations

import sysconfig
import textwrap
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from cli_runner import invoke
from planar_arm import planar_urdf
from schedules import schedule_text, write_schedule

from cpgtool.core.errors import CpgtoolError
from cpgtool.library.build import build_library, build_library_file
from cpgtool.library.store import MotionLibrary

DENSE = 2000
ROOT = Path(__file__).resolve().parents[1]


def _recipe(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(textwrap.dedent(text))
    return path


def _frame_path(model, frame, motion, phi) -> np.ndarray:
    data = model.createData()
    fid = model.getFrameId(frame)
    q, _, _ = motion.evaluate(phi)
    out = []
    for qk in q:
        pin.framesForwardKinematics(model, data, qk)
        out.append(data.oMf[fid].translation.copy())
    return np.array(out), q


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("planar")
    urdf = planar_urdf(tmp / "planar3.urdf")
    t = np.sort(np.random.default_rng(4).uniform(0, 23.7, 1500))
    T = 7.3
    rec = np.stack(
        [
            0.4 * np.sin(2 * np.pi * t / T),
            0.8 + 0.3 * np.cos(2 * np.pi * t / T),
            -0.6 + 0.2 * np.sin(4 * np.pi * t / T + 0.3),
        ],
        axis=1,
    )
    rec += np.radians(0.05) * np.random.default_rng(5).standard_normal(rec.shape)  # sensor noise
    np.savetxt(
        tmp / "recorded.csv",
        np.column_stack([t, np.degrees(rec)]),
        delimiter=",",
        header="t,j1,j2,j3",
        comments="",
    )
    (tmp / "limits.yaml").write_text(
        textwrap.dedent("""
        joint_limits:
          j3:
            has_position_limits: true
            min_position: -2.0
            max_position: 1.5
            has_velocity_limits: true
            max_velocity: 1.5
        """)
    )
    recipe = _recipe(
        tmp,
        "planar",
        """
        [library]
        name = "planar"
        builder = "arm_paths"
        robot = "planar3.urdf"
        [joints]
        limits_file = "limits.yaml"
        [ik]
        frame = "tip"
        orientation = "free"
        joint_margin_deg = 5
        [[motion]]
        name = "circle"
        type = "circle"
        center = [0.5, 0.2, 0.0]
        normal = [0, 0, 1]
        start = [1, 0, 0]
        radius = 0.1
        nominal_period = 8.0
        [[motion]]
        name = "line"
        type = "line"
        center = [0.5, 0.2, 0.0]
        direction = [0, 1, 0]
        length = 0.2
        nominal_period = 6.0
        [[motion]]
        name = "recorded"
        type = "joint_samples"
        csv = "recorded.csv"
        units = "deg"
        [[motion]]
        name = "rest"
        type = "posture"
        center_of = "circle"
        """,
    )
    out = tmp / "planar.h5"
    build_library_file(recipe, out, progress=lambda m: None)
    return tmp, urdf, MotionLibrary.load(out), T


def test_planar_arm_with_a_free_orientation(planar):
    tmp, urdf, lib, T = planar
    model = pin.buildModelFromUrdf(str(urdf))
    assert lib.robot == str(urdf.resolve())
    # limits from the URDF, joint 3 from the ros2_control joint_limits.yaml
    np.testing.assert_allclose(lib.lower, [-2.6, -2.4, -2.0])
    np.testing.assert_allclose(lib.upper, [2.6, 2.4, 1.5])
    np.testing.assert_allclose(lib.velocity_limit, [2.0, 2.0, 1.5])
    c = np.array([0.5, 0.2, 0.0])
    for name in ("circle", "line"):
        m = lib[name]
        phi = np.arange(DENSE) * m.nominal_period / DENSE
        p, q = _frame_path(model, "tip", m, phi)
        th = 2 * np.pi * phi / m.nominal_period
        want = (
            c + 0.1 * np.stack([np.cos(th), np.sin(th), 0 * th], axis=1)
            if name == "circle"
            else c + 0.1 * np.stack([0 * th, np.cos(th), 0 * th], axis=1)
        )
        assert np.linalg.norm(p - want, axis=1).max() < 0.5e-3
        assert np.all(q > lib.lower) and np.all(q < lib.upper)


def test_limits_from_the_command_line(planar, tmp_path):
    """``build-library --limits FILE`` reads a joint_limits.yaml over the recipe's, and the
    library records which file (and its hash)."""
    tmp = planar[0]
    (tmp_path / "tight.yaml").write_text(
        "joint_limits:\n  j1:\n    has_position_limits: "
        "true\n    min_position: -1.0\n    max_position: "
        "1.2\n"
    )
    cli = invoke(
        "--quiet",
        "build-library",
        tmp / "planar.toml",
        "--out",
        tmp_path / "t.h5",
        "--limits",
        tmp_path / "tight.yaml",
    )
    assert cli.exit_code == 0, cli.stderr
    lib = MotionLibrary.load(tmp_path / "t.h5")
    np.testing.assert_allclose([lib.lower[0], lib.upper[0]], [-1.0, 1.2])
    assert lib.metadata["limits_file"]["path"] == str((tmp_path / "tight.yaml").resolve())
    cli = invoke(
        "build-library",
        ROOT / "libraries" / "biped.toml",
        "--out",
        tmp_path / "b.h5",
        "--limits",
        tmp_path / "tight.yaml",
    )
    assert cli.exit_code == 2 and "--limits" in cli.stderr


def test_a_recording_is_fitted_over_all_its_cycles_with_its_period_estimated(planar):
    _, _, lib, T = planar
    m = lib["recorded"]
    assert abs(m.nominal_period - T) / T < 1e-3  # the period within 0.1 %
    assert m.metadata["task"]["period_estimated"] and m.metadata["task"]["cycles"] > 3
    assert m.metadata["achieved"]["max_fit_error_deg"] < 0.5  # the noise, 0.05 deg rms
    phi = np.linspace(0, T, 50)
    want = np.stack(
        [
            0.4 * np.sin(2 * np.pi * phi / T),
            0.8 + 0.3 * np.cos(2 * np.pi * phi / T),
            -0.6 + 0.2 * np.sin(4 * np.pi * phi / T + 0.3),
        ],
        axis=1,
    )
    np.testing.assert_allclose(m.evaluate(phi)[0], want, atol=np.radians(0.05))


def test_any_robot_library_is_simulated_and_reported(planar, tmp_path):
    tmp, _, lib, _ = planar
    sched = write_schedule(
        tmp_path,
        "s",
        schedule_text(
            tmp / "planar.h5",
            30.0,
            "rest",
            [(0.0, "circle", None), (15.0, "line", None)],
            sample_rate=50.0,
            blend=4.0,
        ),
    )
    assert (
        invoke("--quiet", "simulate", "--schedule", sched, "--out", tmp_path / "run").exit_code == 0
    )
    cli = invoke("--quiet", "report", tmp_path / "run")
    assert cli.exit_code == 0, cli.stderr
    for fig in ("fig07_joints.png", "fig08_flange_path.png"):
        assert (tmp_path / "run" / fig).is_file()
    assert invoke("--quiet", "closed-loop", tmp_path / "run").exit_code == 0


@pytest.mark.parametrize(
    "change,field,message",
    [
        (("harmonics = ", "harmonic = 2\nharmonics = "), "ik.harmonic", "unknown key"),
        (('type = "line"', 'type = "spiral"'), "motion[1].type", "unknown motion type"),
        (("joint_margin_deg = 5", "joint_margin_deg = 170"), "ik.joint_margin_deg", "no room"),
        (
            ("limits_file", "lower_deg = 10\nupper_deg = 5\nlimits_file"),
            "joints.upper_deg",
            "not a finite interval",
        ),
        (('robot = "planar3.urdf"', 'robot = "nowhere.urdf"'), "library.robot", "unknown robot"),
        (('frame = "tip"', 'frame = "toe"'), "ik.frame", "no frame"),
        (('units = "deg"', 'units = "grad"'), "motion[2].units", "deg"),
        (("length = 0.2", "length = 0.2\nradius = 1"), "motion[1].radius", "unknown key"),
    ],
)
def test_recipe_mistakes_are_one_line_errors(planar, tmp_path, change, field, message):
    tmp = planar[0]
    text = (tmp / "planar.toml").read_text()
    if "harmonics = " not in text:
        text = text.replace("joint_margin_deg = 5", "joint_margin_deg = 5\nharmonics = 8")
    assert change[0] in text
    bad = tmp / "bad.toml"
    bad.write_text(text.replace(change[0], change[1], 1))
    with pytest.raises(CpgtoolError) as err:
        build_library(bad, progress=lambda m: None)
    assert str(bad) in str(err.value) and field in str(err.value), str(err.value)
    assert message in str(err.value)


def test_a_path_the_series_cannot_follow_is_refused_naming_it(planar, tmp_path):
    tmp = planar[0]
    text = (
        (tmp / "planar.toml")
        .read_text()
        .replace("joint_margin_deg = 5", "joint_margin_deg = 5\nharmonics = 1")
    )
    bad = tmp / "coarse.toml"
    bad.write_text(text.replace("samples", "samples"))
    with pytest.raises(CpgtoolError) as err:
        build_library(bad, progress=lambda m: None)
    assert "harmonics miss the" in str(err.value) and "mm" in str(err.value)


def _panda_urdf() -> Path | None:
    root = (
        Path(sysconfig.get_paths()["purelib"])
        / "cmeel.prefix"
        / "share"
        / "example-robot-data"
        / "robots"
        / "panda_description"
        / "urdf"
        / "panda.urdf"
    )
    return root if root.is_file() else None


@pytest.mark.slow
@pytest.mark.skipif(_panda_urdf() is None, reason="example-robot-data is not installed")
def test_panda_paths_with_asymmetric_limits_and_held_fingers(tmp_path):
    urdf = _panda_urdf()
    recipe = _recipe(
        tmp_path,
        "panda",
        f"""
        [library]
        name = "panda_paths"
        builder = "arm_paths"
        robot = "{urdf}"
        [joints]
        names = ["panda_joint1", "panda_joint2", "panda_joint3", "panda_joint4",
                 "panda_joint5", "panda_joint6", "panda_joint7"]
        hold = {{panda_finger_joint1 = 0.02, panda_finger_joint2 = 0.02}}
        [ik]
        frame = "panda_hand_tcp"
        orientation = [180, 0, 0]
        reference_posture_deg = [0, -20, 0, -120, 0, 100, 45]
        joint_margin_deg = 5
        harmonics = 8
        [[motion]]
        name = "ellipse"
        type = "ellipse"
        center = [0.5, 0.0, 0.35]
        normal = [0, 0, 1]
        start = [1, 0, 0]
        radii = [0.10, 0.06]
        nominal_period = 10.0
        [[motion]]
        name = "eight"
        type = "figure_eight"
        center = [0.5, 0.0, 0.35]
        normal = [0, 0, 1]
        start = [0, 1, 0]
        size = [0.24, 0.10]
        nominal_period = 12.0
        [[motion]]
        name = "line"
        type = "line"
        center = [0.5, 0.0, 0.35]
        direction = [0, 0, 1]
        length = 0.16
        nominal_period = 6.0
        [[motion]]
        name = "loop"
        type = "waypoints"
        points = [[0.45, -0.08, 0.35], [0.55, -0.08, 0.35], [0.55, 0.08, 0.40],
                  [0.45, 0.08, 0.40]]
        nominal_period = 10.0
        [[motion]]
        name = "rest"
        type = "posture"
        center_of = "ellipse"
        """,
    )
    lib = build_library_file(recipe, tmp_path / "panda.h5", progress=lambda m: None)
    sched = write_schedule(
        tmp_path,
        "panda_run",
        schedule_text(
            tmp_path / "panda.h5",
            40.0,
            "rest",
            [(0.0, "ellipse", None), (20.0, "eight", None)],
            sample_rate=50.0,
            blend=5.0,
        ),
    )
    assert (
        invoke("--quiet", "simulate", "--schedule", sched, "--out", tmp_path / "run").exit_code == 0
    )
    assert invoke("--quiet", "report", tmp_path / "run").exit_code == 0
    assert (tmp_path / "run" / "fig08_flange_path.png").is_file()
    # and the Panda executes it in MuJoCo: 7 joints driven, the fingers held there too
    cli = invoke("--quiet", "closed-loop", tmp_path / "run", "--no-switches")
    assert cli.exit_code == 0, cli.stdout + cli.stderr
    import json

    headline = json.loads((tmp_path / "run" / "closed_loop.json").read_text())["headline"]
    assert headline["max_flange_error_mm"] < 1.0 and headline["saturated_samples"] == 0
    full = pin.buildModelFromUrdf(str(urdf))
    model = lib.robot_model()
    assert model.nq == 7 and full.nq == 9
    np.testing.assert_allclose(lib.lower[3], -3.0718) and np.testing.assert_allclose(
        lib.upper[3], -0.0698
    )
    R = pin.rpy.rpyToMatrix(np.pi, 0, 0)
    data = model.createData()
    fid = model.getFrameId("panda_hand_tcp")
    for name in ("ellipse", "eight", "line", "loop"):
        m = lib[name]
        phi = np.arange(DENSE) * m.nominal_period / DENSE
        q, _, _ = m.evaluate(phi)
        assert np.all(q > lib.lower) and np.all(q < lib.upper)
        pts = []
        for qk in q:
            pin.framesForwardKinematics(model, data, qk)
            M = data.oMf[fid]
            pts.append(M.translation.copy())
            assert np.degrees(np.linalg.norm(pin.log3(R.T @ M.rotation))) < 0.5
        pts = np.array(pts)
        achieved = m.metadata["achieved"]
        assert achieved["max_position_error_m"] < 0.5e-3
        th = 2 * np.pi * phi / m.nominal_period
        c = np.array([0.5, 0.0, 0.35])
        if name == "ellipse":
            want = c + np.stack([0.10 * np.cos(th), 0.06 * np.sin(th), 0 * th], axis=1)
        elif name == "eight":
            # long axis u = start = y, across it v = normal x u = -x
            want = c + np.stack([-0.05 * np.sin(2 * th), 0.12 * np.sin(th), 0 * th], axis=1)
        elif name == "line":
            want = c + np.stack([0 * th, 0 * th, 0.08 * np.cos(th)], axis=1)
        else:
            want = None
        if want is not None:
            assert np.linalg.norm(pts - want, axis=1).max() < 0.5e-3
        else:  # the loop passes through its waypoints, in order
            for k, w in enumerate(
                np.array(
                    [
                        [0.45, -0.08, 0.35],
                        [0.55, -0.08, 0.35],
                        [0.55, 0.08, 0.40],
                        [0.45, 0.08, 0.40],
                    ]
                )
            ):
                assert np.linalg.norm(pts - w, axis=1).min() < 0.5e-3, k
