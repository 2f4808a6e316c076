"""The reference timeline: which segment is tracked at t, and how an output grid is cut at the
switches (every consumer of a switch asks it)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cpgtool import CpgtoolError, Motion, ReferenceTimeline, Segment

MOTIONS = [
    Motion.fourier("a", 2.0, [0.1, -0.2], [[0.3], [0.1]], [[0.0], [0.2]]),
    Motion.constant("b", [0.4, 0.0]),
]


@settings(max_examples=60, derandomize=True, deadline=None)
@given(
    gaps=st.lists(st.floats(0.01, 3.0), min_size=1, max_size=5),
    rate=st.sampled_from([10.0, 33.0, 100.0]),
    duration=st.floats(0.5, 12.0),
)
def test_pieces_cover_the_grid_once_and_stop_at_every_switch_inside_it(gaps, rate, duration):
    starts = np.concatenate([[0.0], np.cumsum(gaps)])
    timeline = ReferenceTimeline([Segment(float(s), MOTIONS[i % 2]) for i, s in enumerate(starts)])
    grid = np.arange(int(duration * rate) + 1) / rate
    owner = timeline.index_at(grid)
    seen = np.zeros(grid.size, dtype=int)
    for piece in timeline.pieces(grid):
        seen[piece.rows] += 1
        assert np.all(owner[piece.rows] == piece.index)
        # the rows' times are exactly [start_i, start_{i+1}) of the grid
        assert np.all(grid[piece.rows] >= starts[piece.index])
        if piece.index + 1 < starts.size:
            nxt = starts[piece.index + 1]
            assert np.all(grid[piece.rows] < nxt)
            assert (nxt in piece.stop_times) == (nxt <= grid[-1])
    assert np.all(seen == 1)
    # a sample exactly on a switch belongs to the new segment
    for i, s in enumerate(starts):
        assert timeline.index_at(s) == i


def test_desired_is_each_sample_s_own_segment():
    timeline = ReferenceTimeline([Segment(0.0, MOTIONS[0], 3.0), Segment(1.0, MOTIONS[1])])
    phi = np.linspace(0.0, 2.0, 21)
    owner = timeline.index_at(phi)
    f, df = timeline.desired(phi, owner)
    fa, dfa, _ = MOTIONS[0].evaluate(phi[phi < 1.0], 3.0)
    np.testing.assert_array_equal(f[phi < 1.0], fa)
    np.testing.assert_array_equal(df[phi < 1.0], dfa)
    np.testing.assert_array_equal(f[phi >= 1.0], np.tile([0.4, 0.0], ((phi >= 1.0).sum(), 1)))
    scaled = timeline.with_periods_scaled(2.0)
    assert scaled[0].played_period == 6.0 and scaled[1].period is None


def test_starts_must_increase():
    with pytest.raises(CpgtoolError, match="must increase") as err:
        ReferenceTimeline([Segment(0.0, MOTIONS[0]), Segment(0.0, MOTIONS[1])])
    assert err.value.field == "segment[1].start"
