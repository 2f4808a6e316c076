"""Robots as vendors ship them (issue 26): continuous joints, libraries the CPG cannot play or
the robot cannot execute at their nominal period refused with what would work, and Kinova's
Jaco2 from example-robot-data built and played unedited."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest
import vendor_arms
from cli_runner import invoke
from planar_arm import planar_urdf
from schedules import ARM_GAINS, schedule_text, write_schedule

from cpgtool.core.conditions import check_motion
from cpgtool.core.errors import CpgtoolError
from cpgtool.library.build import build_library
from cpgtool.library.playability import condition16_period
from cpgtool.robots.shipped import CONTINUOUS_RANGE, continuous_joints, load_model, urdf_model


def _urdf(path: Path, types=("revolute",) * 3, effort=50.0, continuous_bounds="") -> Path:
    return planar_urdf(path, types, effort=effort, continuous_bounds=continuous_bounds)


def _recipe(tmp_path: Path, urdf: Path, *, period=8.0, library="", joints="") -> Path:
    path = tmp_path / "recipe.toml"
    path.write_text(
        textwrap.dedent(f"""
        [library]
        name = "planar"
        builder = "arm_paths"
        robot = "{urdf.name}"
        {library}
        [joints]
        {joints}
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
        nominal_period = {period}
        [[motion]]
        name = "rest"
        type = "posture"
        center_of = "circle"
        """)
    )
    return path


def _quiet(_: str) -> None:
    pass


def test_continuous_joints_are_one_angle_each_with_bounds_of_one_turn(tmp_path):
    """pinocchio would give a continuous joint two coordinates (cos, sin); cpgtool reads it
    as one angle, bounded by one turn each way, or by the bounds its <limit> writes."""
    urdf = _urdf(tmp_path / "arm.urdf", ("continuous", "revolute", "continuous"))
    model = urdf_model(urdf)
    assert model.nq == model.nv == 3
    assert continuous_joints(urdf) == ("j1", "j3")
    np.testing.assert_array_equal(model.lowerPositionLimit[[0, 2]], CONTINUOUS_RANGE[0])
    np.testing.assert_array_equal(model.upperPositionLimit[[0, 2]], CONTINUOUS_RANGE[1])
    given = _urdf(
        tmp_path / "given.urdf", ("continuous",) * 3, continuous_bounds='lower="-3" upper="3" '
    )
    np.testing.assert_array_equal(urdf_model(given).upperPositionLimit, 3.0)
    empty = _urdf(
        tmp_path / "empty.urdf", ("continuous",) * 3, continuous_bounds='lower="0" upper="0" '
    )
    np.testing.assert_array_equal(urdf_model(empty).upperPositionLimit, CONTINUOUS_RANGE[1])
    # held at any angle: the reduced model's tip is where the angle puts it
    import pinocchio as pin

    reduced = load_model(str(urdf), joints=["j2", "j3"], held={"j1": 5.0})
    data = reduced.createData()
    pin.framesForwardKinematics(reduced, data, np.zeros(2))
    tip = data.oMf[reduced.getFrameId("tip")].translation
    np.testing.assert_allclose(tip[:2], 0.9 * np.array([math.cos(5.0), math.sin(5.0)]), atol=1e-12)


def test_a_library_with_continuous_joints_builds_and_plays(tmp_path):
    urdf = _urdf(tmp_path / "planar3.urdf", ("continuous", "revolute", "revolute"))
    notes = []
    lib = build_library(_recipe(tmp_path, urdf), notes.append)
    assert lib.metadata["continuous_joints"] == ["j1"]
    assert any("continuous joints j1: bounds [-360, 360] deg" in n for n in notes)
    assert lib.limits.upper[0] == 2 * math.pi
    for name in lib.names:
        assert check_motion(lib[name], lib.limits).inside_bounds


@pytest.mark.parametrize("seed", range(4))
def test_the_period_condition_16_needs_is_where_its_margin_crosses_zero(seed):
    """:func:`condition16_period` from the closed form, against check_motion's own margin on
    a dense grid: (16) holds just above the period and fails just below it."""
    from cpgtool.core.limits import JointLimits
    from cpgtool.core.motion import Motion

    rng = np.random.default_rng(seed)
    n, H = 3, 3
    a0 = rng.uniform(-0.3, 0.3, n)
    a, b = rng.uniform(-0.3, 0.3, (H, n)), rng.uniform(-0.3, 0.3, (H, n))
    motion = Motion("m", "fourier", a0, a, b, 4.0)
    limits = JointLimits(-np.full(n, 2.0), np.full(n, 2.0), np.full(n, 1.0), ["a", "b", "c"])
    T16 = condition16_period(motion, limits, 4096)
    assert 0 < T16 < math.inf
    assert check_motion(motion, limits, T16 * (1 + 1e-4)).condition16
    assert not check_motion(motion, limits, T16 * (1 - 1e-3)).condition16


def test_a_motion_eq11_cannot_play_is_refused_with_the_period_that_works(tmp_path):
    urdf = _urdf(tmp_path / "planar3.urdf")
    with pytest.raises(CpgtoolError) as err:
        build_library(_recipe(tmp_path, urdf, period=0.9), _quiet)
    assert err.value.field == "motion[0].nominal_period"
    assert (
        "breaks condition (16)" in err.value.message and 'cpg_model = "eq17"' in err.value.message
    )
    needed = float(err.value.message.split("periods of at least ")[1].split(" s")[0])
    lib = build_library(_recipe(tmp_path, urdf, period=needed), _quiet)
    assert check_motion(lib["circle"], lib.limits).condition16
    lib = build_library(_recipe(tmp_path, urdf, period=0.9, library='cpg_model = "eq17"'), _quiet)
    assert lib.metadata["cpg_model"] == "eq17"
    assert not check_motion(lib["circle"], lib.limits).condition16
    with pytest.raises(CpgtoolError, match="faster than its speed limit") as err:
        build_library(_recipe(tmp_path, urdf, period=0.2, library='cpg_model = "eq17"'), _quiet)
    assert err.value.field == "motion[0].nominal_period"
    with pytest.raises(CpgtoolError, match="expected one of eq11, eq17") as err:
        build_library(_recipe(tmp_path, urdf, library='cpg_model = "eq12"'), _quiet)
    assert err.value.field == "library.cpg_model"


def test_a_motion_over_the_effort_limits_is_refused_unless_asked(tmp_path):
    """RNEA at the nominal period against the URDF's effort limits: the planar arm moves in
    its horizontal plane (no gravity torque about z), so a short period is the load."""
    urdf = _urdf(tmp_path / "planar3.urdf", effort=0.05)
    with pytest.raises(CpgtoolError, match="over its effort limit of 0.05 N m") as err:
        build_library(_recipe(tmp_path, urdf, period=3.0), _quiet)
    assert "a longer nominal_period lowers the inertial part" in err.value.message
    lib = build_library(_recipe(tmp_path, urdf, period=3.0, joints="check_effort = false"), _quiet)
    assert "peak_torque_nm" not in lib["circle"].metadata["achieved"]
    lib = build_library(_recipe(tmp_path, urdf, period=30.0), _quiet)
    assert lib["circle"].metadata["achieved"]["peak_torque_over_effort_limit"] < 1


def _robots() -> Path:
    return vendor_arms.ROBOTS


@pytest.mark.skipif(not _robots().is_dir(), reason="example-robot-data is not installed")
def test_kinova_jaco2_unedited_builds_validates_and_simulates(tmp_path):
    """Three of its six joints are continuous; its ellipse breaks (16) at 8 s (the builder
    says so and at which period it would not), so the library is built for eq. (17) and
    played with cpg.p through a blended switch."""
    urdf = _robots() / "kinova_description" / "robots" / "kinova.urdf"
    names = [f"j2s6s200_joint_{i}" for i in range(1, 7)]
    recipe = tmp_path / "kinova.toml"
    recipe.write_text(
        textwrap.dedent(f"""
        [library]
        name = "kinova"
        builder = "arm_paths"
        robot = "{urdf}"
        cpg_model = "eq17"
        [joints]
        names = {names}
        [ik]
        frame = "j2s6s200_end_effector"
        orientation_rpy_deg = [-3.5, 27.1, -105]
        reference_posture_deg = [270, 160, 57, 240, 83, 75]
        joint_margin_deg = 5
        [[motion]]
        name = "ellipse"
        type = "ellipse"
        center = [0.10, -0.22, 0.47]
        normal = [0, 0, 1]
        start = [1, 0, 0]
        radii = [0.08, 0.05]
        nominal_period = 8.0
        [[motion]]
        name = "rest"
        type = "posture"
        center_of = "ellipse"
        """)
    )
    cli = invoke("--quiet", "build-library", recipe, "--out", tmp_path / "kinova.h5")
    assert cli.exit_code == 0, cli.stderr
    from cpgtool.library.store import MotionLibrary

    lib = MotionLibrary.load(tmp_path / "kinova.h5")
    assert lib.metadata["continuous_joints"] == [names[0], names[3], names[5]]
    assert lib["ellipse"].metadata["achieved"]["peak_torque_over_effort_limit"] < 1
    sched = write_schedule(
        tmp_path,
        "kinova_run",
        schedule_text(
            tmp_path / "kinova.h5",
            30.0,
            "rest",
            [(0.0, "ellipse", None)],
            blend=6.0,
            sample_rate=50.0,
            gains={**ARM_GAINS, "p": 1.0},
        ),
    )
    cli = invoke("--quiet", "validate", tmp_path / "kinova.h5", "--schedule", sched)
    assert cli.exit_code == 0, cli.stdout + cli.stderr
    cli = invoke("--quiet", "simulate", "--schedule", sched, "--out", tmp_path / "run")
    assert cli.exit_code == 0, cli.stderr
    from cpgtool.runs.simulation import load_result

    result = load_result(tmp_path / "run")
    assert np.all(result.y < lib.limits.upper) and np.all(result.y > lib.limits.lower)
    assert np.all(np.abs(result.ydot) < lib.limits.velocity)


def _bad_urdf(path: Path, dynamics: str = "") -> Path:
    """Two links; the second an 'antenna' whose URDF inertia has a negative principal moment
    (as Tiago's antenna links do); joint 1 with ``dynamics``."""
    path.write_text(f"""<?xml version="1.0"?>
<robot name="bad">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" velocity="2" effort="50"/>
    {dynamics}</joint>
  <link name="l1"><inertial><origin xyz="0.15 0 0"/><mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0085" iyz="0" izz="0.0085"/></inertial></link>
  <joint name="j2" type="fixed"><parent link="l1"/><child link="antenna"/>
    <origin xyz="0.3 0 0"/></joint>
  <link name="antenna"><inertial><origin xyz="0.05 0 0"/><mass value="0.1"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-4" iyz="2e-4" izz="1e-6"/></inertial></link>
</robot>
""")
    return path


def test_an_inertia_mujoco_refuses_is_repaired_and_named(tmp_path):
    from cpgtool.plant.mujoco_model import fixed_base_plant

    plant = fixed_base_plant(_bad_urdf(tmp_path / "bad.urdf"), 100.0, 10.0)
    assert len(plant.notes) == 1 and plant.notes[0].startswith("link antenna:")
    body = plant.model.nbody - 1
    A, B, C = np.sort(plant.model.body_inertia[body])
    assert A > 0 and A + B >= C
    # the antenna (on a fixed joint, so fused into its parent by MuJoCo) keeps its mass
    assert plant.model.body_mass[body] == pytest.approx(1.1)


def test_urdf_damping_and_friction_are_in_the_feedforward(tmp_path):
    """MuJoCo plays the URDF's <dynamics damping friction>; RNEA alone does not know them.
    With them in the feedforward the tracking error of a 1 Hz swing falls to the PD's own;
    without, the joint lags by the losses over the servo's stiffness."""
    import pinocchio as pin

    from cpgtool.plant.arm_control import ComputedTorque
    from cpgtool.plant.mujoco_model import fixed_base_plant
    from cpgtool.plant.reference import JointReference
    from cpgtool.plant.rollout import run_plant

    urdf = _bad_urdf(tmp_path / "lossy.urdf", '<dynamics damping="2.0" friction="1.0"/>')
    model = pin.buildModelFromUrdf(str(urdf))
    t = np.arange(0, 2.0, 1e-3)
    w = 2 * np.pi
    ref = JointReference(
        t,
        0.5 * np.sin(w * t)[:, None],
        0.5 * w * np.cos(w * t)[:, None],
        -0.5 * w**2 * np.sin(w * t)[:, None],
    )
    plant = fixed_base_plant(urdf, 200.0, 5.0)
    assert any(
        "joint j1: the URDF's damping 2 N m s/rad and friction 1 N m" in n for n in plant.notes
    )
    errors = {}
    for losses in (True, False):
        lossless = model.copy()
        if not losses:
            lossless.damping[:] = 0.0
            lossless.friction[:] = 0.0
        ro = run_plant(ComputedTorque(plant, lossless, ref), t.size)
        q = ro.qpos[:, plant.qpos_index[0]]
        errors[losses] = np.abs(q[500:] - ref.q[ro.rows[500:], 0]).max()
    assert errors[True] < 0.2 * errors[False], errors


def test_mimic_joints_are_held_where_their_masters_are(tmp_path):
    import pinocchio as pin

    urdf = _urdf(tmp_path / "arm.urdf")
    urdf.write_text(
        urdf.read_text().replace(
            '<joint name="j3" type="revolute">',
            '<joint name="j3" type="revolute"><mimic joint="j2" multiplier="2" offset="0.1"/>',
        )
    )
    model = load_model(str(urdf), joints=["j1"], held={"j2": 0.3})
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.zeros(1))
    a2, a3 = 0.3, 0.3 + (2 * 0.3 + 0.1)
    tip = 0.3 * np.array([1 + math.cos(a2) + math.cos(a3), math.sin(a2) + math.sin(a3)])
    np.testing.assert_allclose(data.oMf[model.getFrameId("tip")].translation[:2], tip, atol=1e-12)
    for joints, held, field, what in (
        (["j1"], {"j2": 0.3, "j3": 0.2}, "joints.hold.j3", "held at 0.7, not 0.2"),
        (["j1", "j2"], {}, "joints.names", "which the CPG drives"),
        (["j1", "j3"], {"j2": 0.0}, "joints.names", "cpgtool holds mimic joints"),
    ):
        with pytest.raises(CpgtoolError, match=what) as err:
            load_model(str(urdf), joints=joints, held=held)
        assert err.value.field == field


def test_simulate_checks_its_blends_before_it_compiles(tmp_path, monkeypatch):
    """A blend that cannot be played is refused before the model is built (a first use of a
    model compiles for seconds): the same located error the integrator gives, sooner."""
    import cpgtool.runs.simulation as simulation
    from cpgtool.runs.schedule import Schedule

    libs = Path(__file__).resolve().parents[1] / "libraries"
    sched = write_schedule(
        tmp_path,
        "short_blend",
        schedule_text(
            libs / "iiwa.h5",
            20.0,
            "horizontal_circle",
            [(0.0, "horizontal_circle", None), (5.0, "vertical_circle", None)],
            blend=0.05,
        ),
    )

    def built(*args, **kwargs):
        raise AssertionError("the model was built before the blends were checked")

    monkeypatch.setattr(simulation, "Integrator", built)
    with pytest.raises(CpgtoolError) as err:
        simulation.simulate(Schedule.load(sched))
    assert err.value.field == "segment[0].blend" and err.value.file == str(sched)
    assert "the shortest blend that works" in err.value.message


def test_prismatic_joints_are_in_metres_everywhere(tmp_path):
    """A prismatic joint (a torso lift, a linear axis): its bounds and speeds stay in m and
    m/s in the library (``/joints/kinds``), the recipe (``_deg`` keys give m for it), the
    IK margin (``joint_margin_mm``) and validate's table."""
    from cpgtool.library.store import MotionLibrary

    urdf = _urdf(tmp_path / "planar3.urdf")
    text = urdf.read_text().replace(
        '<joint name="j1" type="revolute">', '<joint name="j1" type="prismatic">'
    )
    urdf.write_text(text.replace('<axis xyz="0 0 1"/>', '<axis xyz="1 0 0"/>', 1))
    recipe = _recipe(
        tmp_path,
        urdf,
        joints="lower_deg = [-0.1, -120, -120]\nupper_deg = [0.1, 120, 120]\n"
        "velocity_limit_deg = [0.2, 90, 90]",
    )
    recipe.write_text(
        recipe.read_text()
        .replace(
            "joint_margin_deg = 5",
            "joint_margin_deg = 5\njoint_margin_mm = 10\nreference_posture_deg = [0.0, 40, -80]",
        )
        .replace("center = [0.5, 0.2, 0.0]", "center = [0.75, 0.15, 0.0]")
    )
    lib = build_library(recipe, _quiet)
    assert lib.limits.kinds == ("prismatic", "revolute", "revolute")
    np.testing.assert_allclose(lib.limits.upper, [0.1, math.radians(120), math.radians(120)])
    np.testing.assert_allclose(lib.limits.velocity[0], 0.2)
    f, _, _ = lib["circle"].evaluate(lib["circle"].phase_grid(512))
    # the 10 mm margin at the IK samples (the series between them within a millimetre of it);
    # read in rad, 5 deg would have left the slide 13 mm
    assert 0.08 < np.abs(f[:, 0]).max() <= 0.1 - 0.010 + 1e-3
    achieved = lib["circle"].metadata["achieved"]
    assert "min_joint_limit_margin_m" in achieved and "max_speed_at_nominal_period_m_s" in achieved
    lib.save(tmp_path / "lib.h5")
    back = MotionLibrary.load(tmp_path / "lib.h5")
    assert back.limits.kinds == lib.limits.kinds
    cli = invoke("validate", tmp_path / "lib.h5")
    rows = [line.split() for line in cli.stdout.splitlines()[1:4]]
    assert "bound margin (deg or m)" in cli.stdout.splitlines()[0]
    assert rows[0][2:4] == ["j1", "m"] and rows[1][2:4] == ["j2", "deg"]
    assert float(rows[0][6]) == pytest.approx(0.2)  # the speed limit in m/s


def test_closed_loop_refuses_up_front_a_run_the_arm_cannot_execute(tmp_path):
    """A library built with check_effort = false whose motion needs more torque than the
    URDF allows: closed-loop says so (joint, torque, limit, time) before simulating."""
    urdf = _urdf(tmp_path / "planar3.urdf", effort=0.05)
    recipe = _recipe(tmp_path, urdf, period=3.0, joints="check_effort = false")
    cli = invoke("--quiet", "build-library", recipe, "--out", tmp_path / "lib.h5")
    assert cli.exit_code == 0, cli.stderr
    sched = write_schedule(
        tmp_path,
        "run",
        schedule_text(tmp_path / "lib.h5", 8.0, "rest", [(0.0, "circle", None)], blend=4.0),
    )
    cli = invoke("--quiet", "simulate", "--schedule", sched, "--out", tmp_path / "run")
    assert cli.exit_code == 0, cli.stderr
    cli = invoke("closed-loop", tmp_path / "run")
    assert cli.exit_code == 2 and len(cli.stderr.strip().splitlines()) == 1, cli.stderr
    assert "over its effort limit of 0.05 N m" in cli.stderr
    assert "the arm cannot execute this run" in cli.stderr
    assert not (tmp_path / "run" / "closed_loop.json").exists()


def test_an_unreachable_path_names_its_worst_point_and_the_nearest_reach(tmp_path):
    """IPOPT's bare 'Infeasible_Problem_Detected' becomes where and by how much: the worst
    sample, its distance to the nearest pose inside the bounds less the margin, and the
    joints on a bound there."""
    urdf = _urdf(tmp_path / "planar3.urdf")
    recipe = _recipe(tmp_path, urdf)
    recipe.write_text(
        recipe.read_text().replace("center = [0.5, 0.2, 0.0]", "center = [0.85, 0.2, 0.0]")
    )
    with pytest.raises(CpgtoolError) as err:
        build_library(recipe, _quiet)
    assert err.value.field == "motion[0].type" and err.value.file == str(recipe)
    gap = float(err.value.message.split(" mm out of reach")[0].split()[-1])
    # the circle's farthest point is |(0.85, 0.2)| + 0.1 = 0.9732 m out; the arm reaches 0.9 m
    assert 72.5 < gap < 73.3, err.value.message
    # within reach of the links, but not with joints 2 and 3 kept inside [-10, 10] deg
    recipe = _recipe(
        tmp_path, urdf, joints="lower_deg = [-140, -10, -10]\nupper_deg = [140, 10, 10]"
    )
    recipe.write_text(recipe.read_text().replace("joint_margin_deg = 5", "joint_margin_deg = 1"))
    with pytest.raises(CpgtoolError, match="out of reach .* with j\\d(, j\\d)* on a bound"):
        build_library(recipe, _quiet)


UR_LIMITS = """\
# as ur_description/config/ur5/joint_limits.yaml ships it
joint_limits:
  shoulder_pan_joint:
    has_acceleration_limits: false
    has_effort_limits: true
    has_position_limits: true
    has_velocity_limits: true
    max_effort: 150.0
    max_position: !degrees  360.0
    max_velocity: !degrees  180.0
    min_position: !degrees -360.0
  shoulder_lift_joint:
    has_effort_limits: true
    has_position_limits: true
    has_velocity_limits: true
    max_effort: 150.0
    max_position: !degrees  360.0
    max_velocity: !degrees  180.0
    min_position: !degrees -360.0
  elbow_joint:
    has_effort_limits: true
    has_position_limits: true
    has_velocity_limits: true
    max_effort: 150.0
    max_position: !degrees  180.0
    max_velocity: !degrees  180.0
    min_position: !degrees -180.0
  wrist_1_joint:
    has_effort_limits: true
    has_position_limits: true
    has_velocity_limits: true
    max_effort: 28.0
    max_position: !degrees  360.0
    max_velocity: !degrees  180.0
    min_position: !degrees -360.0
  wrist_2_joint:
    has_effort_limits: true
    has_position_limits: true
    has_velocity_limits: true
    max_effort: 28.0
    max_position: !degrees  360.0
    max_velocity: !degrees  180.0
    min_position: !degrees -360.0
  wrist_3_joint:
    has_effort_limits: true
    has_position_limits: true
    has_velocity_limits: true
    max_effort: 28.0
    max_position: !degrees  360.0
    max_velocity: !degrees  180.0
    min_position: !degrees -360.0
"""


@pytest.mark.skipif(not _robots().is_dir(), reason="example-robot-data is not installed")
def test_ur5_with_its_vendor_limits_file(tmp_path):
    """UR's own joint_limits.yaml (!degrees, effort and acceleration keys) given with
    --limits on the unedited UR5 URDF: its bounds are the library's; a key ros2_control
    does not know is refused naming the limits file, not the recipe."""
    recipe = vendor_arms.recipe(tmp_path, "ur5", vendor_arms.ARMS["ur5"][3][0])
    limits = tmp_path / "joint_limits.yaml"
    limits.write_text(UR_LIMITS)
    cli = invoke(
        "--quiet", "build-library", recipe, "--out", tmp_path / "ur5.h5", "--limits", limits
    )
    assert cli.exit_code == 0, cli.stderr
    from cpgtool.library.store import MotionLibrary

    lib = MotionLibrary.load(tmp_path / "ur5.h5")
    np.testing.assert_allclose(lib.limits.upper[2], math.pi)
    np.testing.assert_allclose(lib.limits.velocity, math.pi)
    limits.write_text(UR_LIMITS.replace("max_effort: 28.0", "max_efort: 28.0", 1))
    cli = invoke("build-library", recipe, "--out", tmp_path / "x.h5", "--limits", limits)
    assert cli.exit_code == 2 and str(limits) in cli.stderr
    assert "joint_limits.wrist_1_joint.max_efort" in cli.stderr and "unknown key" in cli.stderr


def test_the_servo_is_stiff_enough_that_friction_cannot_hold_a_joint_off(tmp_path):
    """The bandwidth rule raises kp where the URDF has Coulomb friction, to f / 1 mrad, not
    above a natural frequency of 0.5 / timestep; a joint without friction keeps I w^2."""
    import pinocchio as pin

    from cpgtool.plant.servo_gains import STICTION_ERROR, ServoGains

    urdf = _bad_urdf(tmp_path / "lossy.urdf", '<dynamics damping="0.5" friction="1.0"/>')
    model = pin.buildModelFromUrdf(str(urdf))
    plain = ServoGains.from_bandwidth(model, np.zeros(1), np.arange(1), 5.0, 1.0)
    raised = ServoGains.from_bandwidth(model, np.zeros(1), np.arange(1), 5.0, 1.0, 1e-3)
    assert plain.kp[0] < 1.0 / STICTION_ERROR
    assert raised.kp[0] == pytest.approx(1.0 / STICTION_ERROR)
    inertia = plain.kp[0] / (2 * np.pi * 5.0) ** 2
    assert raised.kd[0] == pytest.approx(2 * np.sqrt(raised.kp[0] * inertia))  # zeta kept
    capped = ServoGains.from_bandwidth(model, np.zeros(1), np.arange(1), 5.0, 1.0, 0.01)
    assert np.sqrt(capped.kp[0] / inertia) == pytest.approx(0.5 / 0.01)


@pytest.mark.skipif(not _robots().is_dir(), reason="example-robot-data is not installed")
def test_acceleration_limits_from_the_limits_file_reach_the_library_and_the_cpg(tmp_path):
    """has_acceleration_limits / max_acceleration in ros2_control's joint_limits.yaml become
    the library's /joints/acceleration_limit; a schedule's a_max = "library" plays under
    them (the bounded-acceleration model): every sample's |yddot| under its joint's limit."""
    from cpgtool.library.store import MotionLibrary
    from cpgtool.runs.schedule import Schedule
    from cpgtool.runs.simulation import simulate

    recipe = vendor_arms.recipe(tmp_path, "ur5", vendor_arms.ARMS["ur5"][3][0])
    limits = tmp_path / "joint_limits.yaml"
    text = UR_LIMITS.replace("    has_acceleration_limits: false\n", "")
    text = text.replace(
        "    has_effort_limits: true\n",
        "    has_acceleration_limits: true\n    max_acceleration: !degrees 60.0\n"
        "    has_effort_limits: true\n",
    )
    limits.write_text(text)
    cli = invoke(
        "--quiet", "build-library", recipe, "--out", tmp_path / "ur5.h5", "--limits", limits
    )
    assert cli.exit_code == 0, cli.stderr
    lib = MotionLibrary.load(tmp_path / "ur5.h5")
    np.testing.assert_allclose(lib.limits.acceleration, math.radians(60.0))
    schedule = tmp_path / "accel.toml"
    schedule.write_text(
        f'library = "{tmp_path / "ur5.h5"}"\nduration = 30.0\nsample_rate = 200.0\n'
        '[cpg]\nB = 15.0\nK = 10.0\nD = 25.0\ngamma = 10.0\na_max = "library"\n'
        f'[initial]\nmotion = "{lib.names[-1]}"\n'
        f'[[segment]]\nstart = 0.0\nmotion = "{lib.names[0]}"\n'
        f'[[segment]]\nstart = 15.0\nmotion = "{lib.names[1]}"\n'
    )
    run = simulate(Schedule.load(schedule))
    assert run.trajectory.variant == "accel"
    assert np.all(np.abs(run.trajectory.yddot) < lib.limits.acceleration)
    # a library without them: one line naming the schedule and the field
    schedule.write_text(
        schedule.read_text().replace(
            str(tmp_path / "ur5.h5"),
            str(Path(__file__).resolve().parents[1] / "libraries" / "iiwa.h5"),
        )
    )
    with pytest.raises(CpgtoolError, match="no acceleration limits") as err:
        Schedule.load(schedule)
    assert err.value.field == "cpg.a_max" and err.value.file == str(schedule)
    # the flag without its value: the limits file's field
    limits.write_text(text.replace("    max_acceleration: !degrees 60.0\n", "", 1))
    cli = invoke("build-library", recipe, "--out", tmp_path / "x.h5", "--limits", limits)
    assert cli.exit_code == 2 and "joint_limits.shoulder_pan_joint.max_acceleration" in cli.stderr
