"""The gait and transition tables of docs/biped_gaits.md are the committed library's (issue 41:
a number a build produces cannot drift from the docs): every cell is formatted from the
`achieved` metadata ``verify_gait`` stored in ``libraries/biped.h5``, to the digits the page
prints, so a rebuild that changes a gait fails here until the page says so."""

from __future__ import annotations

from pathlib import Path

import pytest

from cpgtool.library.store import MotionLibrary

ROOT = Path(__file__).resolve().parents[1]
PAGE = (ROOT / "docs" / "biped_gaits.md").read_text()


@pytest.fixture(scope="module")
def library():
    return MotionLibrary.load(ROOT / "libraries" / "biped.h5")


def _rows(header: str) -> list[list[str]]:
    lines = PAGE.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows


def _shown(value: float, like: str) -> str:
    """``value`` with as many decimals as the page's cell ``like``."""
    decimals = len(like.split(".")[1]) if "." in like else 0
    return f"{value:.{decimals}f}"


def test_the_gait_table_is_the_librarys(library):
    rows = _rows("| gait | iterations |")
    assert len(rows) == 5
    cm = (
        "zmp_min_margin_m",
        "zmp_full_min_margin_m",
        "zmp_double_support_other_frame_min_margin_m",
        "zmp_full_double_support_other_frame_min_margin_m",
        "zmp_double_support_frame_difference_max_m",
        "swing_foot_mid_swing_clearance_m",
        "swing_heel_toe_min_height_middle_60_m",
    )
    for row in rows:
        meta = library[row[0]].metadata
        got = meta["achieved"]
        want = [str(meta["iterations"])]
        want += [_shown(100 * got[key], cell) for key, cell in zip(cm, row[2:9], strict=True)]
        acc, angular = row[9].split(", ")
        want.append(
            f"{_shown(got['double_support_foot_acceleration_max_m_s2'], acc)}, "
            f"{_shown(got['double_support_foot_angular_acceleration_max_rad_s2'], angular)}"
        )
        want.append(_shown(got["condition16_min_margin"], row[10]))
        assert row[1:] == want, row[0]


def test_the_transition_table_is_the_librarys(library):
    rows = _rows("| transition | window (s) |")
    assert len(rows) == 5
    for row in rows:
        source, target = row[0].split(" -> ")
        meta = library[f"{source}_to_{target}"].metadata
        got = meta["achieved"]
        want = [
            _shown(meta["transition"]["window"], row[1]),
            str(meta["iterations"]),
            _shown(100 * got["zmp_min_margin_m"], row[3]),
            _shown(100 * got["zmp_double_support_other_frame_min_margin_m"], row[4]),
            _shown(100 * got["swing_foot_mid_swing_clearance_m"], row[5]),
            f"{_shown(got['torque_peak_ratio'], row[6].removesuffix(' x'))} x",
            f"{_shown(got['acceleration_peak_ratio'], row[7].removesuffix(' x'))} x",
        ]
        assert row[1:] == want, row[0]
