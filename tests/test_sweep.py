"""Sweeps: batched integration against the single-run engine, resuming, Dask, bad grids."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cpgtool import CpgtoolError
from cpgtool.runs.sweep import run_sweep
from cpgtool.runs.sweep_batch import run_batch
from cpgtool.runs.sweep_executors import run_single
from cpgtool.runs.sweep_plan import plan_sweep

ROOT = Path(__file__).resolve().parents[1]
SCHEDULE = ROOT / "experiments" / "iiwa_rehab_instant.toml"

GRID = """
seed = 3
runs = "grid"
initial_states = 2
initial_fraction = 0.95
batch = 4
dt = 0.005
[parameters]
gamma = [0.0, 10.0]
B = [15.0]
K = [10.0]
D = [25.0, 40.0]
"""


@pytest.fixture
def grid(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text(GRID)
    return path


def test_batched_rows_agree_with_the_single_run_engine(grid):
    plan = plan_sweep(SCHEDULE, grid)
    assert len(plan.specs) == 8
    rows = run_batch(str(plan.schedule_path), plan.settings, plan.specs[:4])
    for row, spec in zip(rows, plan.specs[:4], strict=True):
        ref = run_single(str(plan.schedule_path), plan.settings, spec)
        assert row["finite"] and ref["finite"]
        assert row["closest_bound_distance_rad"] == pytest.approx(
            ref["closest_bound_distance_rad"], abs=1e-5
        )
        assert row["speed_margin_rad_s"] == pytest.approx(ref["speed_margin_rad_s"], abs=1e-5)
        assert row["final_phi_minus_t"] == pytest.approx(ref["final_phi_minus_t"], abs=1e-4)
        for i in range(5):
            key = f"converge_time_s_{i}"
            assert row[key] == pytest.approx(ref[key], abs=0.02)  # two output samples
        # bounds hold from random states anywhere inside them
        assert row["closest_bound_distance_rad"] > 0
        assert row["speed_margin_rad_s"] > 0


def test_results_do_not_depend_on_the_batch_they_ran_in(grid):
    plan = plan_sweep(SCHEDULE, grid)
    together = run_batch(str(plan.schedule_path), plan.settings, plan.specs[:4])
    alone = run_batch(str(plan.schedule_path), plan.settings, plan.specs[2:3])
    assert together[2] == alone[0] | {"batch_columns": together[2]["batch_columns"]}


def journal_lines(table: pd.DataFrame) -> list[str]:
    """The rows of a finished sweep as the journal of an unfinished one holds them."""
    return [json.dumps(r, sort_keys=True) for r in table.to_dict("records")]


def interrupted(out, journal: str) -> None:
    """``out`` as an interrupted sweep leaves it: ``journal`` and no table."""
    (out / "runs.partial.jsonl").write_text(journal)
    (out / "runs.parquet").unlink()
    (out / "runs.csv").unlink()


def test_sweep_resumes_without_recomputing(tmp_path, grid):
    out = tmp_path / "sweep"
    full = run_sweep(SCHEDULE, grid, out, workers=2)
    assert len(full) == 8 and (out / "runs.parquet").is_file()
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), full)
    assert not (out / "runs.partial.jsonl").exists()  # finished: the journal is done
    # an interruption after three runs (and half a line): the journal, no table yet
    lines = journal_lines(full)
    interrupted(out, "\n".join(lines[:3]) + "\n" + lines[3][:40])
    messages = []
    again = run_sweep(SCHEDULE, grid, out, workers=1, progress=messages.append)
    assert messages[0] == "8 runs, 3 already done, 5 to run"
    pd.testing.assert_frame_equal(again, full)
    assert len(set(pd.read_parquet(out / "runs.parquet")["key"])) == 8
    messages.clear()
    run_sweep(SCHEDULE, grid, out, workers=1, progress=messages.append)
    assert messages[0] == "8 runs, 8 already done, 0 to run"


def test_dask_local_cluster_gives_the_local_results(tmp_path, grid):
    distributed = pytest.importorskip("distributed")
    local = run_sweep(SCHEDULE, grid, tmp_path / "local", workers=1)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None, processes=True
    ) as cluster:
        remote = run_sweep(SCHEDULE, grid, tmp_path / "dask", scheduler=cluster.scheduler_address)
    pd.testing.assert_frame_equal(remote, local)


def test_bad_grids_name_file_and_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(GRID.replace("D = [25.0, 40.0]", "D = [5.0]"))
    with pytest.raises(CpgtoolError, match="A3.2") as err:
        plan_sweep(SCHEDULE, bad)
    assert err.value.file == str(bad) and err.value.field == "parameters.cpg"
    bad.write_text(GRID.replace("dt = 0.005", "dt = 0.003"))
    with pytest.raises(CpgtoolError, match="divide") as err:
        plan_sweep(SCHEDULE, bad)
    assert err.value.field == "dt"
    bad.write_text(GRID + "\nspeed = 2\n")
    with pytest.raises(CpgtoolError, match="unknown key"):
        plan_sweep(SCHEDULE, bad)


def test_random_sampling_is_seeded(tmp_path):
    path = tmp_path / "random.toml"
    path.write_text(
        GRID.replace('runs = "grid"', 'runs = "random"\nsamples = 3')
        .replace("gamma = [0.0, 10.0]", "gamma = [0.0, 20.0]")
        .replace("D = [25.0, 40.0]", "D = [25.0, 40.0]")
    )
    a, b = plan_sweep(SCHEDULE, path), plan_sweep(SCHEDULE, path)
    assert [s["key"] for s in a.specs] == [s["key"] for s in b.specs]
    gammas = {s["gamma"] for s in a.specs}
    assert len(gammas) == 3 and all(0 <= g <= 20 for g in gammas)
    assert np.all([np.all(np.abs(s["y0"]) < np.radians(170)) for s in a.specs])


def test_single_engine_sweep_rows_match_the_batched_ones(tmp_path, grid):
    single = tmp_path / "single.toml"
    single.write_text('engine = "single"\n' + GRID)
    a = run_sweep(SCHEDULE, grid, tmp_path / "a", workers=1)
    b = run_sweep(SCHEDULE, single, tmp_path / "b", workers=1)
    assert list(a.columns) == list(b.columns)
    assert (b["method"] == "cvodes").all()
    np.testing.assert_allclose(
        a["closest_bound_distance_rad"], b["closest_bound_distance_rad"], atol=1e-5
    )
    for i in range(5):
        np.testing.assert_allclose(a[f"converge_time_s_{i}"], b[f"converge_time_s_{i}"], atol=0.02)


def test_adaptive_engine_rows_match_the_single_run_engine(tmp_path, grid):
    """The compiled Dormand-Prince engine at its default tolerance 1e-6 gives the rows of
    CVODES at the schedule's 1e-10 to the sweep's stated tolerances, and has keys of its
    own (a journal of CVODES rows is not taken for its rows)."""
    single = tmp_path / "single.toml"
    single.write_text('engine = "single"\n' + GRID)
    adaptive = tmp_path / "adaptive.toml"
    adaptive.write_text('engine = "adaptive"\n' + GRID)
    a = run_sweep(SCHEDULE, single, tmp_path / "a", workers=1)
    b = run_sweep(SCHEDULE, adaptive, tmp_path / "b", workers=2)
    assert list(a.columns) == list(b.columns)
    assert (b["method"] == "dopri5").all() and (b["dopri5_steps"] > 0).all()
    assert not set(a["key"]) & set(b["key"])
    for column, tol in (
        ("closest_bound_distance_rad", 1e-5),
        ("speed_margin_rad_s", 1e-5),
        ("peak_acceleration_rad_s2", 1e-3),
        ("final_phi_minus_t", 1e-4),
    ):
        np.testing.assert_allclose(a[column], b[column], atol=tol, err_msg=column)
    for i in range(5):
        np.testing.assert_allclose(a[f"converge_time_s_{i}"], b[f"converge_time_s_{i}"], atol=0.02)
    batched_tolerance = tmp_path / "bad.toml"
    batched_tolerance.write_text("tolerance = 1e-8\n" + GRID)
    with pytest.raises(CpgtoolError, match="only the adaptive engine") as err:
        plan_sweep(SCHEDULE, batched_tolerance)
    assert err.value.field == "tolerance"


def test_per_joint_gains_of_the_schedule_are_swept_per_joint(tmp_path):
    """A schedule with per-joint gains, swept over gamma only, keeps every joint's gains (the
    sweep once kept joint 0's value for all): rows agree with the single-run engine given the
    schedule's own Gains, and differ from a run with joint 0's gains everywhere."""
    from cpgtool.core.gains import Gains
    from cpgtool.engine.integrator import Integrator
    from cpgtool.runs.schedule import Schedule

    text = SCHEDULE.read_text().replace(
        '"../libraries/iiwa.h5"', json.dumps(str(ROOT / "libraries" / "iiwa.h5"))
    )
    text = text.replace(
        "B = 15.0\nK = 10.0\nD = 25.0",
        "B = [15.0, 12.0, 15.0, 9.0, 15.0, 15.0, 6.0]\nK = 10.0\n"
        "D = [25.0, 25.0, 30.0, 25.0, 25.0, 40.0, 25.0]",
    )
    sched_path = tmp_path / "per_joint.toml"
    sched_path.write_text(text)
    grid = tmp_path / "grid.toml"
    grid.write_text("batch = 2\ndt = 0.005\n[parameters]\ngamma = [0.0, 10.0]\n")
    plan = plan_sweep(sched_path, grid)
    sched = Schedule.load(sched_path)
    for spec in plan.specs:
        assert spec["B"] == [15.0, 12.0, 15.0, 9.0, 15.0, 15.0, 6.0]
        assert spec["D"] == [25.0, 25.0, 30.0, 25.0, 25.0, 40.0, 25.0]
    rows = run_batch(str(plan.schedule_path), plan.settings, plan.specs)
    lim = sched.library.limits
    segments = [s for s in sched.segments]
    for row, spec in zip(rows, plan.specs, strict=True):
        assert json.loads(row["B"]) == spec["B"]
        full = Gains(sched.gains.B, sched.gains.K, sched.gains.D, spec["gamma"])
        joint0 = Gains(15.0, 10.0, 25.0, spec["gamma"], n=lim.n)
        ref, wrong = (
            Integrator(lim, g, sched.library.max_harmonics).run(
                segments, sched.x0, sched.times, rtol=1e-10, atol=1e-12
            )
            for g in (full, joint0)
        )
        assert row["closest_bound_distance_rad"] == pytest.approx(
            float(ref.bound_distance.min()), abs=1e-5
        )
        assert row["peak_acceleration_rad_s2"] == pytest.approx(
            float(np.abs(ref.yddot).max()), rel=1e-3
        )
        assert abs(float(np.abs(wrong.yddot).max()) - row["peak_acceleration_rad_s2"]) > 1e-2
