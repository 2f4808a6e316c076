"""The committed iiwa library: acceptance on a dense grid with pinocchio, rebuild, file format."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pinocchio as pin
import pytest

from cpgtool import CpgtoolError, check_motion
from cpgtool.files.fields import Fields
from cpgtool.files.hdf5_integrity import seal
from cpgtool.files.input_files import read_toml
from cpgtool.library.build import build_library_file
from cpgtool.library.store import MotionLibrary
from cpgtool.library.task_paths import path_from_entry
from cpgtool.robots.shipped import load_model

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "libraries" / "iiwa.toml"
LIBRARY = ROOT / "libraries" / "iiwa.h5"
DENSE = 2400  # phases per period


@pytest.fixture(scope="module")
def lib():
    return MotionLibrary.load(LIBRARY)


@pytest.fixture(scope="module")
def recipe():
    table, _ = read_toml(RECIPE)
    return Fields(table, RECIPE)


def circle_of(recipe, name):
    for m in recipe.tables("motion"):
        if m.string("name") == name:
            return path_from_entry(m)
    raise KeyError(name)


def flange_poses(motion, phi):
    model = load_model("iiwa14")
    data = model.createData()
    fid = model.getFrameId("flange")
    q, _, _ = motion.evaluate(phi)
    out = []
    for qk in q:
        pin.framesForwardKinematics(model, data, qk)
        out.append((data.oMf[fid].translation.copy(), data.oMf[fid].rotation.copy()))
    return out


def test_library_interface(lib):
    assert lib.names == ["horizontal_circle", "vertical_circle", "vertical_circle_center"]
    assert lib.joint_names == [f"A{i}" for i in range(1, 8)]
    np.testing.assert_allclose(lib.upper, np.radians([170, 120, 170, 120, 170, 120, 170]))
    np.testing.assert_allclose(lib.lower, -lib.upper)
    np.testing.assert_allclose(lib.velocity_limit, np.radians(40))
    f, df, ddf = lib["horizontal_circle"].evaluate(np.linspace(0, 10, 5), period=7.0)
    assert f.shape == df.shape == ddf.shape == (5, 7)
    with pytest.raises(CpgtoolError, match="unknown motion 'spiral'"):
        lib["spiral"]


@pytest.mark.parametrize(
    "name,normal", [("horizontal_circle", [0, 0, 1]), ("vertical_circle", [1, 0, 0])]
)
def test_circles_tracked_within_half_a_millimetre_and_degree(lib, recipe, name, normal):
    motion = lib[name]
    circle = circle_of(recipe, name)
    R_des = pin.rpy.rpyToMatrix(*np.radians(recipe.subtable("ik").vector("orientation_rpy_deg", 3)))
    phi = np.arange(DENSE) * motion.nominal_period / DENSE
    poses = flange_poses(motion, phi)
    c = np.asarray(circle.center)
    n = np.asarray(normal, float)
    for p, R in poses:
        d = p - c
        # distance to the circle: out-of-plane part and in-plane radial part
        out_of_plane = d @ n
        radial = np.linalg.norm(d - out_of_plane * n) - circle.spec["radius"]
        assert np.hypot(out_of_plane, radial) < 0.5e-3
        angle = np.degrees(np.arccos(np.clip((np.trace(R_des.T @ R) - 1) / 2, -1, 1)))
        assert angle < 0.5
    # the flange goes all the way round, in phase with the circle parametrisation
    np.testing.assert_allclose(np.array([p for p, _ in poses]), circle.points(phi), atol=0.5e-3)
    f, df, _ = motion.evaluate(phi)
    assert np.degrees(np.minimum(f - lib.lower, lib.upper - f).min()) >= 5.0
    assert np.degrees(np.abs(df).max()) < 40.0


def test_centre_posture_within_a_tenth_of_a_millimetre(lib, recipe):
    motion = lib["vertical_circle_center"]
    assert motion.is_constant
    ((p, R),) = flange_poses(motion, [0.0])
    np.testing.assert_allclose(p, circle_of(recipe, "vertical_circle").center, atol=1e-4)
    assert np.degrees(np.minimum(motion.a0 - lib.lower, lib.upper - motion.a0).min()) >= 5.0


def test_condition16_margins_are_stored_and_hold_at_the_scheduled_periods(lib):
    with h5py.File(LIBRARY, "r") as h5:
        for m in lib:
            g = h5["motions"][m.name]["condition16"]
            report = check_motion(m, lib.limits)
            np.testing.assert_allclose(
                g["margin"][()], [j.condition16_margin for j in report.joints]
            )
            assert bool(g.attrs["holds"]) == report.condition16
    for name in ("horizontal_circle", "vertical_circle"):
        for period in (7.0, 10.0, 15.0):  # Table II
            assert check_motion(lib[name], lib.limits, period).condition16


def test_rebuild_reproduces_the_committed_library(tmp_path, lib):
    a = build_library_file(RECIPE, tmp_path / "a.h5", progress=lambda m: None)
    build_library_file(RECIPE, tmp_path / "b.h5", progress=lambda m: None)
    assert (tmp_path / "a.h5").read_bytes() == (tmp_path / "b.h5").read_bytes()
    assert a.names == lib.names
    for m in lib:
        np.testing.assert_allclose(a[m.name].a0, m.a0, atol=1e-9)
        np.testing.assert_allclose(a[m.name].a, m.a, atol=1e-9)
        np.testing.assert_allclose(a[m.name].b, m.b, atol=1e-9)
    with h5py.File(LIBRARY, "r") as h5:
        assert h5.attrs["recipe"] == RECIPE.read_text()


def test_file_is_self_describing():
    with h5py.File(LIBRARY, "r") as h5:
        assert h5.attrs["format"] == "cpgtool.motion_library"
        assert "rad" in h5.attrs["units"]
        assert h5["joints/lower"].attrs["units"] == "rad"
        assert h5["joints/velocity_limit"].attrs["units"] == "rad/s"
        g = h5["motions/horizontal_circle"]
        assert g.attrs["kind"] == "fourier" and g.attrs["nominal_period"] == 10.0
        assert "Solve_Succeeded" in g.attrs["provenance"]
        assert g["preview/q"].shape == (200, 7)
        for key in ("cpgtool", "casadi", "pinocchio"):
            assert key in h5.attrs["software"]


def corrupt_copy(tmp_path, edit):
    path = tmp_path / "bad.h5"
    path.write_bytes(LIBRARY.read_bytes())
    with h5py.File(path, "r+") as h5:
        edit(h5)
    seal(path)  # as if a faulty tool wrote it: the reader's structural checks must name it
    return path


@pytest.mark.parametrize(
    "edit,field",
    [
        (lambda h5: h5.attrs.__setitem__("format_version", 99), "/@format_version"),
        (lambda h5: h5["motions/vertical_circle"].__delitem__("a0"), "/motions/vertical_circle/a0"),
        (
            lambda h5: h5["motions/vertical_circle/b"].__setitem__((0, 0), np.nan),
            "/motions/vertical_circle/b",
        ),
        (
            lambda h5: h5["motions/vertical_circle"].attrs.__setitem__("nominal_period", -1.0),
            "/motions/vertical_circle@nominal_period",
        ),
        (
            lambda h5: h5["motions/vertical_circle"].attrs.__delitem__("kind"),
            "/motions/vertical_circle@kind",
        ),
        (lambda h5: h5["joints"].__delitem__("upper"), "/joints/upper"),
    ],
)
def test_load_names_file_and_field_of_a_fault(tmp_path, edit, field):
    path = corrupt_copy(tmp_path, edit)
    with pytest.raises(CpgtoolError) as err:
        MotionLibrary.load(path)
    assert err.value.file == str(path)
    assert err.value.field == field


def test_load_refuses_a_truncated_or_edited_file_before_hdf5_reads_it(tmp_path):
    path = tmp_path / "cut.h5"
    path.write_bytes(LIBRARY.read_bytes()[:5000])
    with pytest.raises(CpgtoolError, match="damaged") as err:
        MotionLibrary.load(path)
    assert err.value.file == str(path)
    edited = tmp_path / "edited.h5"
    edited.write_bytes(LIBRARY.read_bytes())
    with h5py.File(edited, "r+") as h5:  # a valid HDF5 edit, not re-sealed
        h5["motions/vertical_circle/b"][0, 0] = 0.5
    with pytest.raises(CpgtoolError, match="SHA-256"):
        MotionLibrary.load(edited)


def test_save_is_atomic_even_when_the_process_is_killed(tmp_path):
    target = tmp_path / "lib.h5"
    target.write_bytes(LIBRARY.read_bytes())
    before = target.read_bytes()
    script = f"""
import os, signal
from cpgtool.library.store import MotionLibrary
lib = MotionLibrary.load({str(LIBRARY)!r})
original = MotionLibrary._write
def dying_write(self, h5):
    original(self, h5)
    h5.flush()
    os.kill(os.getpid(), signal.SIGKILL)
MotionLibrary._write = dying_write
lib.save({str(target)!r})
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True)
    assert proc.returncode == -9
    assert target.read_bytes() == before
    MotionLibrary.load(target)


def test_build_library_cli_reports_a_bad_recipe_in_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(RECIPE.read_text().replace("radius = 0.10", "radius = -0.1", 1))
    out = tmp_path / "out.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "cpgtool", "build-library", str(bad), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert (
        proc.stderr.strip().splitlines()[-1]
        == f"error: {bad}: motion[0].radius: must be positive, got -0.1"
    )
    assert "Traceback" not in proc.stderr
    assert not out.exists()
