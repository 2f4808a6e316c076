"""The paper's experiments end to end: schedules, validate, simulate, report."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pinocchio as pin
import pytest

from cpgtool.reports.reproduce import reproduce
from cpgtool.runs.schedule import Schedule
from cpgtool.runs.simulation import load_result

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"
#: the module's fixture reproduces every experiment twice (3 minutes): `-m "not slow"` skips it
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    base = tmp_path_factory.mktemp("repro")
    outs = [base / "a", base / "b"]
    # the second time without the closed loop (its byte-reproducibility is tested in
    # test_closed_loop on shorter runs): every file both wrote must be identical
    for out, closed in zip(outs, (True, False), strict=True):
        reproduce(out, closed_loop=closed, progress=lambda m: None)
    return outs


def test_pipeline_is_byte_reproducible(results):
    a, b = results
    files = sorted(p.relative_to(b) for p in b.rglob("*") if p.suffix in (".csv", ".png", ".txt"))
    assert len(files) >= 20
    for rel in files:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    assert not list(a.rglob("*.part"))


def test_closed_loop_of_the_paper_runs(results):
    """Table II's runs are executed by the simulated iiwa (flange within 1 mm, no torque
    saturation), Table IV's smooth run by the simulated biped (no fall, centre of pressure
    inside on >= 99 % of samples, slip < 10 mm per step, distance within 5 %); the paper's
    instantaneous switches throw the biped off at the start."""
    table = pd.read_csv(results[0] / "closed_loop_comparison.csv").set_index("run")
    for run in ("iiwa_rehab", "iiwa_rehab_instant"):
        row = table.loc[run]
        assert row["holds"] and row["max_flange_error_mm"] < 1.0
        assert row["saturated_samples"] == 0 and row["peak_torque_ratio"] < 1.0
    walk = table.loc["biped_walk"]
    assert walk["holds"] and walk["cop_inside_fraction"] >= 0.99
    assert walk["max_slip_per_step_mm"] < 10 and walk["distance_error"] < 0.05
    assert walk["switches_survived"] == "11/11"
    instant = table.loc["biped_walk_instant"]
    assert not instant["holds"] and instant["failure_time_s"] < 2.0
    switches = pd.read_csv(results[0] / "biped_walk_instant" / "closed_loop_switches.csv")
    # the switches into walk_L50_T1, walk_L50_T2 and walk_L20_T4 throw the robot (the one
    # into walk_L80_T1.7 is caught since the swinging foot is held in the world, the one
    # into the slowest gait, walk_L10_T4, by the capture point feedback of the ankles)
    assert not switches["survived"].iloc[[0, 2, 3]].any()
    for name in ("fig_closed_loop_balance.png", "fig_closed_loop_snapshots.png"):
        assert (results[0] / "biped_walk" / name).is_file()


def test_iiwa_run_stays_inside_and_converges_to_each_circle(results):
    run = load_result(results[0] / "iiwa_rehab")
    lim = run.schedule.library.limits
    assert np.all(run.y > lim.lower) and np.all(run.y < lim.upper)
    assert np.all(np.abs(np.degrees(run.ydot)) < 40.0)
    summary = pd.read_csv(results[0] / "iiwa_rehab" / "summary.csv")
    assert summary["converge_time_s"].notna().all()
    assert (summary["peak_speed_ratio"] < 1).all()
    # after the stated convergence, the flange is on the new desired path (pinocchio)
    model = pin.buildModelFromUrdf(str(ROOT / "cpgtool" / "robots" / "iiwa14.urdf"))
    data = model.createData()
    fid = model.getFrameId("flange")
    for i, row in summary.iterrows():
        idx = np.flatnonzero(
            (run.trajectory.segment == i) & (run.t >= row.start + row.converge_time_s)
        )
        for k in idx[::50]:
            pin.framesForwardKinematics(model, data, run.y[k])
            p = data.oMf[fid].translation.copy()
            pin.framesForwardKinematics(model, data, run.desired[k])
            assert np.linalg.norm(p - data.oMf[fid].translation) < 2e-3


@pytest.mark.parametrize("run", ["biped_walk", "biped_walk_instant"])
def test_biped_zmp_report_covers_every_segment(results, run):
    table = pd.read_csv(results[0] / run / "zmp_margins.csv")
    gaits = [
        "walk_L50_T2",
        "walk_L50_T1",
        "walk_L80_T1.7",
        "walk_L50_T2",
        "walk_L20_T4",
        "walk_L10_T4",
        "stand",
    ]
    motions = list(table["motion"])
    if run == "biped_walk":  # every change of gait through a transition step
        assert motions[::2] == gaits[:-1] and motions[-1] == "stand"
        assert all(
            m.startswith(f"{a}_to_{b}")
            for m, a, b in zip(motions[1:-1:2], gaits[:5], gaits[1:6], strict=True)
        )
    else:
        assert motions == gaits
    # once a gait is tracked (a second after each switch, and after its blend) the zero
    # moment point is inside
    assert (table["min_margin_after_blend_and_one_second_m"].dropna() > 0.015).all()
    if run == "biped_walk":
        # smooth switching keeps it inside through every transition
        assert (table["transition_min_margin_m"] > 0.01).all()
        assert (table["min_margin_m"] > 0.01).all()


def test_as_aos_comparison_matches_effort(results):
    table = pd.read_csv(results[0] / "biped_as_vs_aos" / "comparison.csv").set_index("mode")
    assert table.loc["AS", "gamma"] == 0 and table.loc["AOS", "gamma"] == 10
    aos, as_ = table.loc["AOS", "rms_torque_norm_Nm"], table.loc["AS", "rms_torque_norm_Nm"]
    assert abs(aos - as_) <= 2e-3 * aos
    assert np.isfinite(table["convergence_time_s"]).all()


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "cpgtool", *map(str, args)], capture_output=True, text=True
    )


def bad_schedule(tmp_path, old, new, name="iiwa_rehab"):
    text = (EXPERIMENTS / f"{name}.toml").read_text()
    assert old in text
    path = tmp_path / f"{name}.toml"
    shutil.copy(ROOT / "libraries" / "iiwa.h5", tmp_path / "iiwa.h5")
    path.write_text(text.replace(old, new, 1).replace("../libraries/iiwa.h5", "iiwa.h5"))
    return path


@pytest.mark.parametrize(
    "old,new,field,message",
    [
        ('motion = "vertical_circle"', 'motion = "spiral"', "segment[2].motion", "unknown motion"),
        ("D = 25.0", "D = 10.0", "cpg", "A3.2 fails"),
        ("period = 7.0", "period = nan", "segment[1].period", "finite"),
        ("start = 48.0", "start = 20.0", "segment[2].start", "must increase"),
        (
            'motion = "vertical_circle_center"      # at rest on the rest posture',
            "y = [0, 0, 0, 2.5, 0, 0, 0]",
            "initial.y",
            "on or outside",
        ),
        ("duration = 120.0", "duration = 120.0\nspeed = 3", "speed", "unknown key"),
        ("period = 10.0", "period = 1.0", "segment[0]", "over its limit"),
    ],
)
def test_bad_schedules_get_one_line_errors(tmp_path, old, new, field, message):
    path = bad_schedule(tmp_path, old, new)
    out = tmp_path / "out"
    proc = run_cli("simulate", "--schedule", path, "--out", out)
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith(f"error: {path}: {field}: "), line
    assert message in line
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_validate_exit_status(tmp_path):
    lib = ROOT / "libraries" / "iiwa.h5"
    ok = run_cli("validate", lib, "--schedule", EXPERIMENTS / "iiwa_rehab.toml")
    assert ok.returncode == 0 and "all checks hold" in ok.stdout
    fast = bad_schedule(tmp_path, "period = 15.0", "period = 1.5")
    # a period that breaks the speed limit: validate reports it (exit 1); simulate refuses it
    fails = run_cli("validate", tmp_path / "iiwa.h5", "--schedule", fast)
    assert fails.returncode == 1 and "over the speed limit" in fails.stdout
    broken = tmp_path / "broken.h5"
    broken.write_bytes(b"not hdf5")
    bad = run_cli("validate", broken)
    assert bad.returncode == 2 and bad.stderr.startswith(f"error: {broken}: ")


def test_schedule_api(tmp_path):
    from cpgtool import simulate

    sched = Schedule.load(EXPERIMENTS / "iiwa_rehab.toml")
    assert [s.motion.name for s in sched.segments][:2] == ["horizontal_circle"] * 2
    assert sched.segments[1].period == 7.0
    res = simulate(sched)
    assert res.t.shape == (12001,) and res.y.shape == (12001, 7)
    assert res.phi.shape == res.t.shape and res.ydot.shape == res.y.shape
    res.write(tmp_path / "run")
    header = (tmp_path / "run" / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["t", "phi", "motion", "A1", "A1_dot"]


def test_the_documented_results_are_what_the_runs_give(results):
    """The numbers of docs/results.md's Table II paragraphs and closed-loop table are the runs'
    (issue 41: a number a run produces cannot drift from the docs): each fragment, formatted from
    the reproduced files, is found in the page (whitespace as one space)."""
    text = " ".join((ROOT / "docs" / "results.md").read_text().split())
    out = results[0]
    instant = pd.read_csv(out / "iiwa_rehab_instant" / "summary.csv")
    smooth = pd.read_csv(out / "iiwa_rehab" / "summary.csv")
    loop = pd.read_csv(out / "closed_loop_comparison.csv").set_index("run")
    times = [f"{v:.1f}" for v in instant["converge_time_s"]]
    jerk = instant["transition_peak_jerk_rad_s3"]
    walk = loop.loc["biped_walk"]
    fragments = [
        f"closest approach {instant['closest_bound_distance_rad'].min():.2f} rad",
        f"peak speed {100 * instant['peak_speed_ratio'].max():.0f} % of the limit",
        f"{', '.join(times[:-1])} and {times[-1]} s to within 1e-3 rad",
        f"up to {instant['transition_peak_yddot_rad_s2'].max():.1f} rad/s^2 in one sample",
        f"peak |yddot| {smooth['peak_acceleration_rad_s2'].max():.2f} rad/s^2",
        f"peak jerk in a transition {smooth['transition_peak_jerk_rad_s3'].max():.1f} rad/s^3 "
        f"against {jerk.min():.0f}-{jerk.max():.0f} rad/s^3",
        f"flange error <= {loop.loc['iiwa_rehab_instant', 'max_flange_error_mm']:.2f} mm",
        f"flange error <= {loop.loc['iiwa_rehab', 'max_flange_error_mm']:.2f} mm",
        f"peak {100 * loop.loc['iiwa_rehab_instant', 'peak_torque_ratio']:.0f} % of A2's limit "
        f"({loop.loc['iiwa_rehab_instant', 'peak_torque_Nm']:.0f} N m)",
        f"peak {100 * loop.loc['iiwa_rehab', 'peak_torque_ratio']:.0f} % of A2's limit "
        f"({loop.loc['iiwa_rehab', 'peak_torque_Nm']:.0f} N m)",
        f"joints within {walk['max_joint_error_rad']:.4f} rad | "
        f"peak {walk['peak_torque_Nm']:.0f} N m",
        f"on {100 * walk['cop_inside_fraction']:.2f} % of samples; "
        f"slip <= {walk['max_slip_per_step_mm']:.2f} mm per step",
        f"{walk['walked_m']:.3f} m of {walk['reference_walked_m']:.3f} m "
        f"({100 * walk['distance_error']:.2f} %) | {walk['switches_survived']}",
    ]
    comparison = pd.read_csv(out / "biped_as_vs_aos" / "comparison.csv").set_index("mode")
    aos, as_ = comparison.loc["AOS"], comparison.loc["AS"]
    zmp = pd.read_csv(out / "biped_walk" / "zmp_margins.csv")
    fragments += [
        f"scale {as_['gain_scale']:.3f}, RMS {aos['rms_torque_norm_Nm']:.1f} against "
        f"{as_['rms_torque_norm_Nm']:.1f} N m",
        f"|e1| < 0.01 after {aos['convergence_time_s']:.2f} s against "
        f"{as_['convergence_time_s']:.2f} s",
        f">= {100 * zmp['min_margin_m'].min():.2f} cm inside the support polygon at every sample",
    ]
    missing = [f for f in fragments if f not in text]
    assert not missing, missing


def _intervals(text) -> list[tuple[str, str]]:
    """The ``a-b`` intervals of a zmp_margins.csv cell (empty: none)."""
    if not isinstance(text, str) or not text:
        return []
    return [tuple(part.strip().split("-")) for part in text.split(";")]


def _transition_table(validation: str) -> pd.DataFrame:
    """The transitions table `validate` printed into validation.txt (one row per change)."""
    lines = validation.splitlines()
    start = next(i for i, line in enumerate(lines) if "ZMP margin (cm)" in line)
    rows = []
    for line in lines[start + 1 :]:
        cells = line.split()
        if len(cells) != 10 or not cells[0].isdigit():
            break
        rows.append(cells)
    cols = ["segment", "from", "to", "at", "window", "zmp", "clearance", "torque", "qdd", "ok"]
    table = pd.DataFrame(rows, columns=cols)
    return table.astype({c: float for c in cols[3:9]})


def walking_fragments(out: Path) -> list[str]:
    """docs/results.md's Table IV numbers, formatted from a reproduce's files."""
    instant = pd.read_csv(out / "biped_walk_instant" / "zmp_margins.csv")
    offsets = pd.read_csv(out / "biped_walk_instant" / "summary.csv")
    visits = offsets.loc[offsets["motion"] == "walk_L50_T2", "final_phi_minus_t"]
    worst = instant.loc[instant["min_margin_m"].idxmin()]
    cells = [_intervals(c) for c in instant["intervals_outside"]]
    first_ms = [1e3 * (float(b) - float(a)) for a, b in (c[0] for c in cells if c)]
    later = [f"{a}-{b} s" for c in cells for a, b in c[1:]]
    walk = pd.read_csv(out / "biped_walk" / "zmp_margins.csv")
    steps = walk["motion"].str.contains("_to_")
    after = walk["start"].shift(-1)
    windows = (after - walk["start"])[steps]
    starts = [f"{s:g}" for s in walk.loc[steps, "start"]]
    both = walk.loc[steps, ["transition_min_margin_m", "transition_min_full_margin_m"]]
    checked = _transition_table((out / "biped_walk" / "validation.txt").read_text())
    tracking = pd.read_csv(out / "biped_walk" / "summary.csv")["final_tracking_error_rad"]
    return [
        f"({visits.iloc[0]:.2g} s and {visits.iloc[1]:.2g} s for the two visits of walk_L50_T2",
        f"with at least {100 * instant['min_margin_after_blend_and_one_second_m'].min():.2f} cm "
        "margin",
        f"jumps out for {min(first_ms):.0f} to {max(first_ms):.0f} ms",
        f"(smallest margin {worst['min_margin_m']:.2f} m at t = {worst['start']:.1f} s, the "
        f"switch from {instant['motion'].shift(1)[worst.name]} back to {worst['motion']})",
        f"inside two transitions ({', '.join(later[:-1])} and {later[-1]})",
        f"({', '.join(starts[:-1])} and {starts[-1]} s: at most one step later) and lasts one "
        f"step ({windows.min():g}-{windows.max():g} s)",
        f">= {100 * both.to_numpy().min():.2f} cm in every transition step",
        f"on 2000 samples a step, in double support also in the rear foot's frame, >= "
        f"{checked['zmp'].min():.2f} cm",
        f"no sole deeper than {-1e3 * walk['transition_lowest_sole_point_m'].min():.2f} mm",
        f"no standing foot slides more than {1e3 * walk['transition_foot_slide_m'].max():.2f} mm",
        f"the swing foot clears {checked['clearance'].min():.2f} cm at mid-swing, the peak joint "
        f"torque (RNEA) is {checked['torque'].min():.2f}-{checked['torque'].max():.2f} x and the "
        f"peak |yddot| {checked['qdd'].min():.2f}-{checked['qdd'].max():.2f} x the gaits'",
        f"(tracking error <= {tracking.max():.1e} rad)".replace("e-0", "e-"),
    ]


def test_the_documented_walking_results_are_what_the_runs_give(results):
    """docs/results.md's Table IV paragraphs (both walking runs: the ZMP's margins and
    excursions, the transitions' places, windows, margins, feet, torques and accelerations,
    the tracking error) formatted from the reproduced files and found in the page."""
    text = " ".join((ROOT / "docs" / "results.md").read_text().split())
    missing = [f for f in walking_fragments(results[0]) if f not in text]
    assert not missing, missing
