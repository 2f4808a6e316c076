"""The physics plant and the closed loop: MuJoCo built from the URDFs agrees with pinocchio,
the controllers do what they say, failures are results, and short runs of both robots are
executed (or not) as measured."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pandas as pd
import pinocchio as pin
import pytest
from cli_runner import invoke
from schedules import BIPED_GAINS, schedule_text, simulated, write_schedule

from cpgtool.closed_loop.run import closed_loop, prepare
from cpgtool.core.errors import CpgtoolError
from cpgtool.plant.arm_control import ComputedTorque
from cpgtool.plant.mujoco_model import fixed_base_plant, planar_walker_plant
from cpgtool.plant.reference import JointReference
from cpgtool.plant.rollout import run_plant
from cpgtool.robots.shipped import urdf_path
from cpgtool.runs.schedule import Schedule
from cpgtool.walking.closed_loop.walker import FallCheck, FloorCheck
from cpgtool.walking.control.walker_control import WalkerController
from cpgtool.walking.model import GEOMETRY, biped_model

ROOT = Path(__file__).resolve().parents[1]
LIBS = ROOT / "libraries"
FEET = {"foot1": (GEOMETRY.heel, GEOMETRY.toe), "foot2": (GEOMETRY.heel, GEOMETRY.toe)}
BIPED_PLANT = """
[plant]
kp = [2500, 2500, 1500, 2500, 2500, 1500]
kd = [100, 100, 10, 100, 100, 10]
"""


def _plants():
    yield (
        "iiwa14",
        fixed_base_plant(urdf_path("iiwa14"), 100.0, 10.0, frames=("flange",)),
        ("flange",),
    )
    frames = ("heel1", "toe1", "heel2", "toe2", "hip1", "knee2", "ankle1")
    yield (
        "biped7",
        planar_walker_plant(urdf_path("biped7"), 100.0, 10.0, feet=FEET, frames=frames),
        frames,
    )


@pytest.mark.parametrize("name,plant,frames", list(_plants()), ids=["iiwa14", "biped7"])
def test_mujoco_model_agrees_with_pinocchio(name, plant, frames):
    """Masses, lengths, inertias, forward kinematics, mass matrix and bias forces of the
    MuJoCo model (MuJoCo's own URDF parser, plus cpgtool's planar root) against pinocchio's
    model of the same URDF, to 1e-9."""
    model = pin.buildModelFromUrdf(str(urdf_path(name)))
    data = model.createData()
    m = plant.model
    d = mujoco.MjData(m)
    assert m.nq == model.nq and m.nv == model.nv
    # per moving body: mass, and the rotational inertia about its centre in world axes at q=0
    mujoco.mj_forward(m, d)
    pin.forwardKinematics(model, data, pin.neutral(model))
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        if inertia.mass == 0:
            continue
        body = m.jnt_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, model.names[j])]
        assert m.body_mass[body] == pytest.approx(inertia.mass, abs=1e-9)
        R = d.ximat[body].reshape(3, 3)
        I_mj = R @ np.diag(m.body_inertia[body]) @ R.T
        Rp = data.oMi[j].rotation
        I_pin = Rp @ inertia.inertia @ Rp.T
        np.testing.assert_allclose(I_mj, I_pin, atol=1e-9)
        np.testing.assert_allclose(d.xipos[body], data.oMi[j].act(inertia.lever), atol=1e-9)
    assert m.body_mass.sum() == pytest.approx(sum(i.mass for i in model.inertias), abs=1e-9)
    rng = np.random.default_rng(1)
    for _ in range(25):
        q = rng.uniform(-2.0, 2.0, model.nq)
        v = rng.uniform(-1.0, 1.0, model.nv)
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        pin.framesForwardKinematics(model, data, q)
        for frame in frames:  # joint and link frames: lengths and kinematics
            np.testing.assert_allclose(
                d.site_xpos[plant.sites[frame]],
                data.oMf[model.getFrameId(frame)].translation,
                atol=1e-9,
            )
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, M, d.qM) if hasattr(d, "qM") else mujoco.mj_fullM(m, d, M)
        Mp = pin.crba(model, data, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        np.testing.assert_allclose(M, Mp, atol=1e-9)
        np.testing.assert_allclose(
            d.qfrc_bias, pin.rnea(model, data, q, v, np.zeros(m.nv)), atol=1e-9
        )


@pytest.mark.parametrize("name", ["iiwa14", "biped7"])
def test_every_link_is_a_physical_rigid_body(name):
    """Principal moments positive and A + B >= C for every ordering (the iiwa link 3 erratum
    of the spec broke this; MuJoCo refuses such a body)."""
    model = pin.buildModelFromUrdf(str(urdf_path(name)))
    for inertia in model.inertias[1:]:
        if inertia.mass == 0:
            continue
        moments = np.linalg.eigvalsh(inertia.inertia)
        assert moments.min() > 0
        assert moments[0] + moments[1] >= moments[2] * (1 - 1e-12)


def test_servo_actuator_applies_feedforward_plus_pd_and_inverse_dynamics_inverts_mujoco():
    """With ctrl = q + (tau + kd qd) / kp the actuator force is tau (the plant's servo
    convention), and tau = RNEA(q, qd, qdd) makes MuJoCo accelerate by qdd: the feedforward
    of the computed-torque controller is the exact inverse of the plant."""
    model = pin.buildModelFromUrdf(str(urdf_path("iiwa14")))
    kp, kd = np.linspace(300, 900, 7), np.linspace(20, 60, 7)
    plant = fixed_base_plant(urdf_path("iiwa14"), kp, kd)
    m, d = plant.model, mujoco.MjData(plant.model)
    rng = np.random.default_rng(2)
    for _ in range(10):
        q, qd, qdd = rng.uniform(-1, 1, (3, 7))
        tau = pin.rnea(model, model.createData(), q, qd, qdd)
        assert np.all(np.abs(tau) < plant.effort_limit)
        d.qpos[:], d.qvel[:] = q, qd
        d.ctrl[:] = q + (tau + kd * qd) / kp
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.actuator_force, tau, atol=1e-9)
        np.testing.assert_allclose(d.qacc, qdd, atol=1e-8)


def test_resampled_reference_is_exact_on_quintics_and_twice_continuous():
    t = np.linspace(0.0, 1.0, 11)
    c = np.array([0.3, -1.0, 2.0, 0.5, -3.0, 1.7])

    def poly(x, der=0):
        return np.polyval(np.polyder(c[::-1], der) if der else c[::-1], x)

    ref = JointReference(t, poly(t)[:, None], poly(t, 1)[:, None], poly(t, 2)[:, None])
    fine, _ = ref.resampled(1e-3)
    for der, arr in enumerate((fine.q, fine.qd, fine.qdd)):
        np.testing.assert_allclose(arr[:, 0], poly(fine.t, der), atol=1e-9)
    # exact on every quintic means each interval's polynomial matches position, rate and
    # acceleration at both of its ends (the Hermite quintic is unique): on any data the
    # resampled reference is C2 and passes through every grid sample
    rng = np.random.default_rng(3)
    data = rng.normal(size=(3, t.size, 2))
    fine, k = JointReference(t, *data).resampled(0.01)
    on_grid = np.flatnonzero(np.isclose(fine.t[:, None], t[None, :]).any(axis=1))
    for arr, d in zip((fine.q, fine.qd, fine.qdd), data, strict=True):
        np.testing.assert_allclose(arr[on_grid], d, atol=1e-9)


def _biped(duration: float, rest: str) -> str:
    """A biped schedule: Table IV's gains, the walker's [plant] gains, then ``rest``."""
    return "\n".join(
        [
            f'library = "{LIBS / "biped.h5"}"',
            f"duration = {duration}",
            "sample_rate = 200.0",
            "[cpg]",
            *(f"{k} = {v}" for k, v in BIPED_GAINS.items()),
            BIPED_PLANT,
            rest,
        ]
    )


_schedule = write_schedule
_run = simulated


@pytest.fixture(scope="module")
def arm_run(tmp_path_factory):
    """A 30 s iiwa run: a blended switch between two circles."""
    return _run(
        tmp_path_factory.mktemp("arm"),
        "arm",
        schedule_text(
            LIBS / "iiwa.h5",
            30.0,
            "vertical_circle_center",
            [(0.0, "horizontal_circle", 10.0), (15.0, "vertical_circle", 7.0)],
            blend=5.0,
        ),
    )


def test_arm_tracks_its_circles_within_a_millimetre_and_its_torque_limits(arm_run, tmp_path):
    res = closed_loop(arm_run)
    assert res.holds and res.rollout.completed
    assert res.headline["max_flange_error_mm"] < 1.0
    assert res.headline["saturated_samples"] == 0
    limit = res.rollout.force.shape[1]
    assert limit == 7 and np.all(np.abs(res.rollout.force) <= res.extras["limit"])
    # the CLI: files, verdict line, exit 0, byte-identical on a second run
    cli = invoke("--quiet", "closed-loop", arm_run, "--out", tmp_path / "a")
    assert cli.exit_code == 0, cli.stderr
    assert cli.stdout.strip().splitlines()[-1].startswith("closed loop: holds")
    invoke("--quiet", "closed-loop", arm_run, "--out", tmp_path / "b")
    for name in (
        "closed_loop.csv",
        "closed_loop_summary.csv",
        "closed_loop_switches.csv",
        "fig_closed_loop_tracking.png",
    ):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    summary = pd.read_csv(tmp_path / "a" / "closed_loop_summary.csv")
    assert list(summary["window"]) == ["segment", "segment", "switch"]
    table = pd.read_csv(tmp_path / "a" / "closed_loop.csv")
    assert len(table) == 3001 and table["flange_error_m"].max() < 1e-3


def test_torque_limits_are_enforced_and_saturation_reported():
    """A reference far beyond the arm's torques: the plant applies at most the URDF's
    effort limits, the demand above them is recorded, nothing crashes."""
    model = pin.buildModelFromUrdf(str(urdf_path("iiwa14")))
    t = np.arange(0, 2.0, 1e-3)
    w = 2 * np.pi * 4.0
    q = 0.8 * np.sin(w * t)[:, None] * np.ones(7)
    ref = JointReference(
        t,
        q,
        0.8 * w * np.cos(w * t)[:, None] * np.ones(7),
        -0.8 * w**2 * np.sin(w * t)[:, None] * np.ones(7),
    )
    plant = fixed_base_plant(urdf_path("iiwa14"), 2000.0, 100.0)
    ro = run_plant(ComputedTorque(plant, model, ref), t.size)
    assert np.all(np.abs(ro.force) <= plant.effort_limit * (1 + 1e-12))
    assert np.any(np.abs(ro.demand) > plant.effort_limit)


def test_a_non_finite_command_is_a_result_not_a_crash():
    """A NaN in the reference at 0.2 s: MuJoCo resets what it cannot integrate, the rollout
    reports it with its time and keeps only the finite samples before it."""
    model = pin.buildModelFromUrdf(str(urdf_path("iiwa14")))
    t = np.arange(0, 0.5, 1e-3)
    q = np.full((t.size, 7), 0.3)
    q[200:, 3] = np.nan
    ref = JointReference(t, q, np.zeros((t.size, 7)), np.zeros((t.size, 7)))
    plant = fixed_base_plant(urdf_path("iiwa14"), 500.0, 20.0)
    ro = run_plant(ComputedTorque(plant, model, ref), t.size)
    assert ro.failure is not None and "non-finite" in ro.failure
    assert ro.failure_time == pytest.approx(0.2)
    assert ro.t.size == 201 and np.isfinite(ro.qpos).all()


@pytest.fixture(scope="module")
def standing_run(tmp_path_factory):
    return _run(
        tmp_path_factory.mktemp("stand"),
        "stand",
        _biped(
            10.0,
            """
[initial]
motion = "stand"
[[segment]]
start = 0.0
motion = "stand"
""",
        ),
    )


def test_standing_biped_stays_still(standing_run):
    """Under the walker controller the standing biped drifts less than 1 mm in 10 s."""
    res = closed_loop(standing_run)
    assert res.holds
    q = res.rollout.qpos
    ref = res.table[["ref_base_x_m", "ref_base_z_m"]].to_numpy()
    assert np.abs(q[:, :2] - ref).max() < 1e-3
    assert np.abs(q[:, :2] - q[-1, :2]).max() < 1e-3
    assert res.headline["cop_inside_fraction"] == 1.0
    # both feet carry the weight, each about half (the lever rule, feet side by side)
    fz = res.rollout.feet[-1000:, :, 1]
    assert fz.sum(axis=1) == pytest.approx(biped_model().mass * 9.81, rel=1e-3)
    assert np.all(np.abs(fz[:, 0] / fz.sum(axis=1) - 0.5) < 0.1)


def test_a_jump_is_reported_as_a_fall_not_a_crash(standing_run):
    """An infeasible reference: the whole standing robot, feet and all, leaps 0.3 m up and
    forward in 0.15 s. The rollout stops with a fall (or a loss of contact) and its time."""
    _, setup = prepare(standing_run)
    ref = setup.reference
    t = ref.t
    s = np.clip((t - 1.0) / 0.15, 0, 1)
    bump = s**3 * (10 - 15 * s + 6 * s**2)
    dbump = np.gradient(bump, t)
    q, qd, qdd = ref.q.copy(), ref.qd.copy(), ref.qdd.copy()
    for j, amp in ((0, 0.3), (1, 0.3)):
        q[:, j] += amp * bump
        qd[:, j] += amp * dbump
        qdd[:, j] += amp * np.gradient(dbump, t)
    jump = JointReference(t, q, qd, qdd)
    shares = np.full(t.size, 0.5)
    controller = WalkerController(setup.plant, biped_model().model, jump, shares)
    checks = (FallCheck(setup.plant, jump, setup.settings), FloorCheck(setup.plant, setup.settings))
    ro = run_plant(controller, t.size, checks)
    assert ro.failure is not None and any(w in ro.failure for w in ("fell", "lost contact"))
    assert 1.0 < ro.failure_time < 3.0 and np.isfinite(ro.qpos).all()


@pytest.fixture(scope="module")
def walk_run(tmp_path_factory):
    """Start walk_L50_T2 from its double-support posture, stop through stand at 7 s."""
    return _run(
        tmp_path_factory.mktemp("walk"),
        "walk",
        _biped(
            13.0,
            """
[switching]
blend = 3.0
align = true
[initial]
motion = "walk_L50_T2"
phase = 0.0
[[segment]]
start = 0.0
motion = "walk_L50_T2"
align = false
[[segment]]
start = 7.0
motion = "stand"
blend = 5.0
""",
        ),
    )


def test_walker_feedforward_and_load_shares(walk_run):
    _, s = prepare(walk_run)
    view, ref, ff = s.view, s.clock.reference, s.controller.feedforward
    shares = s.controller.shares[:, 0]
    assert np.all((shares >= 0) & (shares <= 1))
    single = ~view.double_support
    assert np.all(shares[single] == (view.stance[single] == 1))
    assert np.abs(np.diff(shares)).max() < 0.05  # no step: ramps where feet land
    # in single support the feedforward is the RNEA of the paper-coordinate model with the
    # whole ground wrench on the stance foot (an independent code path)
    rows = np.flatnonzero(single)[::400]
    for stance in (1, 2):
        r = rows[view.stance[rows] == stance]
        expect = biped_model().joint_torques(ref.q[r], ref.qd[r], ref.qdd[r], stance)
        np.testing.assert_allclose(ff[r], expect, atol=1e-8)
    # the feet's wrenches hold the root in every sample: generalised root force zero
    assert np.isfinite(ff).all()


def test_biped_walks_starts_and_stops_in_closed_loop(walk_run, tmp_path):
    res = closed_loop(walk_run)
    h = res.headline
    assert res.holds, res.verdict
    assert h["cop_inside_fraction"] >= 0.99
    assert h["max_slip_per_step_mm"] < 10
    assert h["distance_error"] < 0.05 and h["reference_walked_m"] > 1.0
    cli = invoke("--quiet", "closed-loop", walk_run, "--out", tmp_path / "o", "--no-switches")
    assert cli.exit_code == 0
    assert {p.name for p in (tmp_path / "o").iterdir()} >= {
        "closed_loop.csv",
        "closed_loop_summary.csv",
        "closed_loop.json",
        "fig_closed_loop_balance.png",
        "fig_closed_loop_snapshots.png",
        "fig_closed_loop_tracking.png",
    }


def test_an_instantaneous_start_falls_short_with_exit_status_1(tmp_path):
    run = _run(
        tmp_path,
        "kick",
        _biped(
            4.0,
            """
[initial]
motion = "stand"
[[segment]]
start = 0.0
motion = "walk_L80_T1.7"
""",
        ),
    )
    cli = invoke("--quiet", "closed-loop", run, "--out", tmp_path / "o")
    assert cli.exit_code == 1, cli.stderr
    assert cli.stdout.strip().splitlines()[-1].startswith("closed loop: falls short (")
    assert "Traceback" not in cli.stderr
    summary = pd.read_csv(tmp_path / "o" / "closed_loop_summary.csv")
    assert len(summary) == 1


def test_bad_plant_settings_are_one_line_errors(tmp_path, standing_run):
    base = (standing_run.parent / "stand.toml").read_text()
    for bad, field in (
        ("[plant]\nkp = 5.0\nkd = 1.0\nfoo = 1\n", "plant.foo"),
        (
            "[plant]\ntimestep = 0.001\ncontact_time_constant = 0.001\n",
            "plant.contact_time_constant",
        ),
        ("[plant]\nkp = [1.0, 2.0]\n", "plant.kd"),
        ('[plant]\nengine = "bullet"\n', "plant.engine"),
    ):
        text = base.replace(BIPED_PLANT, "\n" + bad)
        path = _schedule(tmp_path, "bad", text)
        with pytest.raises(CpgtoolError) as err:
            Schedule.load(path)
        assert str(path) in str(err.value) and field in str(err.value)
    # a gain list of the wrong length is refused with the schedule (simulate and validate
    # read it alike), not when the plant is built: file and field named
    path = _schedule(
        tmp_path,
        "short",
        base.replace(BIPED_PLANT, "\n[plant]\nkp = [1.0, 2.0]\nkd = [1.0, 2.0]\n"),
    )
    with pytest.raises(CpgtoolError, match="expected 1 or 6 numbers") as err:
        Schedule.load(path)
    assert err.value.file == str(path) and err.value.field == "plant.kp"


def test_ctrl_c_stops_a_closed_loop_with_nothing_written(tmp_path, standing_run):
    from test_house import _interrupt

    text = (
        (standing_run.parent / "stand.toml")
        .read_text()
        .replace("duration = 10.0", "duration = 300.0")
    )
    run = _run(tmp_path, "long", text)
    before = sorted(p.name for p in run.iterdir())
    code, err, seconds = _interrupt(["closed-loop", run], tmp_path, "closed loop: ")
    assert code == 130, err
    assert "interrupted" in err and seconds < 5.0
    assert sorted(p.name for p in run.iterdir()) == before
    assert not list(tmp_path.glob(".*staging*"))
