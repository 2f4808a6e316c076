"""Recorded motions (issue 26): the period of 1.3-6 cycles (whole numbers of cycles too) with
jitter, dropped samples and noise; the fit's tolerance on its RMS residual, with a reason that
says whether more harmonics can help; extra CSV columns ignored with a note."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from cpgtool.core.errors import CpgtoolError
from cpgtool.files.fields import Fields
from cpgtool.library.recorded_motion import estimate_period, motion_from_recording


def recording(seed: int, noise_deg: float | None = None):
    """A random 3-joint periodic motion (1-4 harmonics, T in [1.5, 10] s), recorded over
    1.3-6 cycles (every fourth one a whole number of cycles) at 50-250 Hz with 20 % timing
    jitter, 5 % of the samples dropped and 0.02-0.3 deg of noise."""
    rng = np.random.default_rng(seed)
    n, H = 3, int(rng.integers(1, 5))
    T = rng.uniform(1.5, 10.0)
    cycles = rng.uniform(1.3, 6.0) if seed % 4 else float(rng.integers(2, 7))
    rate = rng.uniform(50, 250)
    N = int(cycles * T * rate)
    t = np.arange(N) / rate + rng.uniform(-0.2, 0.2, N) / rate
    t = np.sort(t[rng.uniform(size=N) > 0.05])
    k = np.arange(1, H + 1)
    a = rng.normal(0, 0.3, (H, n)) / k[:, None]
    b = rng.normal(0, 0.3, (H, n)) / k[:, None]
    ang = np.outer(t, k * 2 * np.pi / T)
    q = np.cos(ang) @ a + np.sin(ang) @ b
    sd = np.radians(rng.uniform(0.02, 0.3) if noise_deg is None else noise_deg)
    return t, q + sd * rng.standard_normal(q.shape), T


def test_the_period_of_100_recordings_within_a_tenth_of_a_percent():
    """Before: the global autocorrelation maximum gave 2T or 3T for whole-cycle recordings
    (82 of the first 200 of these recordings off by more than 0.1 %); now none is."""
    errors = []
    for seed in range(100):
        t, q, T = recording(seed)
        errors.append(abs(estimate_period(t, q, 8) - T) / T)
    assert max(errors) < 1e-3, (int(np.argmax(errors)), max(errors))


def _entry(tmp_path, t, q, columns=("t", "a", "b", "c"), **keys):
    data = np.column_stack([t, np.degrees(q), *([np.zeros_like(t)] * (len(columns) - 4))])
    np.savetxt(tmp_path / "rec.csv", data, delimiter=",", header=",".join(columns), comments="")
    extra = "".join(f"{k} = {v}\n" for k, v in keys.items())
    table = {"name": "rec", "type": "joint_samples", "csv": "rec.csv", "units": "deg"}
    import tomllib

    table.update(tomllib.loads(textwrap.dedent(extra)))
    return Fields(table, str(tmp_path / "recipe.toml"), "motion[0]")


def test_extra_columns_are_ignored_with_a_note(tmp_path):
    t, q, T = recording(1)
    notes = []
    m = motion_from_recording(
        _entry(tmp_path, t, q, ("t", "a", "b", "c", "gripper")),
        tmp_path,
        ["a", "b", "c"],
        8,
        notes.append,
    )
    assert abs(m.nominal_period - T) / T < 1e-3
    assert any("columns gripper are not library joints: ignored" in n for n in notes)


def test_noise_is_refused_as_noise_and_a_rich_shape_as_needing_harmonics(tmp_path):
    t, q, _ = recording(2, noise_deg=2.0)
    with pytest.raises(CpgtoolError, match="do no better .* noise") as err:
        motion_from_recording(_entry(tmp_path, t, q), tmp_path, ["a", "b", "c"], 8, print)
    assert err.value.field == "motion[0].csv" and "RMS" in err.value.message
    t, q, _ = recording(3, noise_deg=0.01)
    with pytest.raises(CpgtoolError, match="more harmonics fit it closer"):
        motion_from_recording(_entry(tmp_path, t, q), tmp_path, ["a", "b", "c"], 1, print)
