"""Every documented range is the one the code enforces (issue 40): the range tables of the
schedule, ``[plant]``, sweep grid and arm recipe pages are read here, and for every key with a
numeric end a value just past that end is written into a valid file and given to every command
that reads it: each refuses it in one line naming the file and that key, exit 2, nothing
written. A key added to a table is tried without a change here; a range changed in the code
and not in the docs fails."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest
from cli_runner import invoke
from planar_arm import planar_urdf

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
IIWA = ROOT / "libraries" / "iiwa.h5"
BIPED = ROOT / "libraries" / "biped.h5"

_INTERVALS = re.compile(r"([\[(])\s*([^,\[\]()]+?)\s*,\s*([^,\[\]()]+?)\s*([\])])")
_INTERVAL = re.compile(r"^\s*" + _INTERVALS.pattern)


def _number(text: str) -> float | None:
    """A documented bound as a number (``1e-6``, ``2^32 - 1``, ``inf``), or None where the
    bound is not a number (``duration``)."""
    text = text.strip()
    if text in ("inf", "+inf"):
        return math.inf
    if text == "-inf":
        return -math.inf
    if not re.fullmatch(r"[0-9.eE+\-^* ]+", text):
        return None
    try:
        return float(eval(text.replace("^", "**"), {"__builtins__": {}}))  # noqa: S307
    except (SyntaxError, ValueError, TypeError):
        return None


def range_rows(
    page: Path, prefix: str = ""
) -> list[tuple[str, float | None, str, float | None, str]]:
    """(key, low, low bracket, high, high bracket) of every key of the page's tables that
    have a ``range`` column and a numeric interval in it; ``prefix`` goes before each key."""
    rows = []
    column = None
    for line in page.read_text().splitlines():
        if not line.startswith("|"):
            column = None
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if column is None:
            column = cells.index("range") if "range" in cells else -1
            continue
        if column < 0 or set(cells[0]) <= {"-", " "} or column >= len(cells):
            continue
        if not _INTERVAL.match(cells[column]):
            continue
        intervals = list(_INTERVALS.finditer(cells[column]))
        keys = re.findall(r"`([A-Za-z_][A-Za-z0-9_.]*)`", cells[0])
        for i, key in enumerate(keys):  # one interval for all, or one per key
            interval = intervals[i] if len(intervals) == len(keys) else intervals[0]
            low, high = _number(interval.group(2)), _number(interval.group(3))
            rows.append((prefix + key, low, interval.group(1), high, interval.group(4)))
    return rows


def outside(low, low_bracket, high, high_bracket) -> list[float]:
    """Values just past each numeric end of an interval."""
    values = []
    if low is not None and math.isfinite(low):
        values.append(low if low_bracket == "(" else (low / 2 if low > 0 else low - 1))
    if high is not None and math.isfinite(high):
        values.append(high if high_bracket == ")" else (high * 2 if high > 0 else high + 1))
    return values


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f'"{k}" = {toml_value(x)}' for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_text(table: dict, where: str = "") -> str:
    """A TOML document of plain values, tables and arrays of tables."""
    scalars = [
        (k, v)
        for k, v in table.items()
        if not isinstance(v, dict | list)
        or (isinstance(v, list) and not (v and all(isinstance(x, dict) for x in v)))
    ]
    lines = [f'"{k}" = {toml_value(v)}' for k, v in scalars]
    for k, v in table.items():
        name = f"{where}.{k}" if where else k
        if isinstance(v, dict):
            lines += [f"[{name}]", toml_text(v, name)]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                lines += [f"[[{name}]]", toml_text(item, name)]
    return "\n".join(line for line in lines if line) + "\n"


def with_value(table: dict, key: str, value) -> dict:
    """A copy of ``table`` with the dotted ``key`` set (in the first of an array of tables)."""
    out = tomllib.loads(toml_text(table))
    *parents, last = key.split(".")
    node = out
    for part in parents:
        node = node.setdefault(part, {})
        if isinstance(node, list):
            node = node[0]
    node[last] = value
    return out


def field_pattern(key: str) -> re.Pattern:
    """The key as an error names it (``segment.blend`` as ``segment[0].blend``)."""
    parts = [re.escape(p) + r"(\[0\])?" for p in key.split(".")]
    return re.compile(r"\b" + r"\.".join(parts) + r"\b")


def assert_refused(result, file: Path, key: str, written: list[Path]) -> None:
    assert result.exit_code == 2, (key, result.exit_code, result.stdout[-300:], result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, (key, result.stderr)
    assert lines[0].startswith(f"error: {file}"), (key, lines[0])
    assert field_pattern(key).search(lines[0]), (key, lines[0])
    for path in written:
        assert not path.exists(), (key, path)


# -- schedules ---------------------------------------------------------------------------
ARM_SCHEDULE = {
    "library": str(IIWA),
    "duration": 2.0,
    "sample_rate": 100.0,
    "cpg": {"B": 15.0, "K": 10.0, "D": 25.0, "gamma": 10.0},
    "initial": {"motion": "vertical_circle_center"},
    "segment": [{"start": 0.0, "motion": "horizontal_circle", "period": 10.0}],
}
BIPED_SCHEDULE = {
    "library": str(BIPED),
    "duration": 12.0,
    "sample_rate": 100.0,
    "cpg": {"B": 40.0, "K": 30.0, "D": 60.0, "gamma": 10.0},
    "initial": {"motion": "stand"},
    "segment": [{"start": 0.0, "motion": "walk_L50_T2"}],
    "comparison": {"window": 10.0, "match_effort": True},
}
GRID = {"seed": 1, "runs": "grid", "initial_states": 1, "batch": 2, "dt": 0.005}

SCHEDULE_ROWS = range_rows(DOCS / "schedule_format.md") + range_rows(
    DOCS / "closed_loop.md", prefix="plant."
)
SCHEDULE_CASES = [
    (key, value)
    for key, *interval in SCHEDULE_ROWS
    for value in outside(*interval)
    if key != "plant.cpg"
]


def test_the_tables_are_read():
    keys = {key for key, *_ in SCHEDULE_ROWS}
    assert {"duration", "clip_margin", "cpg.B", "segment.blend", "plant.timestep"} <= keys
    assert {"comparison.window", "plant.tempo_feedback"} <= keys
    assert len(SCHEDULE_CASES) > 60


@pytest.mark.parametrize(("key", "value"), SCHEDULE_CASES, ids=lambda v: str(v))
def test_every_schedule_command_refuses_every_documented_range(tmp_path, key, value):
    base = BIPED_SCHEDULE if key.startswith("comparison.") else ARM_SCHEDULE
    library = BIPED if key.startswith("comparison.") else IIWA
    table = with_value(base, key, value)
    schedule = tmp_path / "bad.toml"
    schedule.write_text(toml_text(table))
    grid = tmp_path / "grid.toml"
    grid.write_text(toml_text(GRID))
    out = tmp_path / "out"
    commands = [
        ("validate", library, "--schedule", schedule),
        ("simulate", "--schedule", schedule, "--out", out),
        ("sweep", "--schedule", schedule, "--grid", grid, "--out", out),
    ]
    lines = set()
    for command in commands:
        result = invoke("-q", *command)
        assert_refused(result, schedule, key, [out])
        lines.add(result.stderr.strip())
    assert len(lines) == 1, lines  # one schema: the same refusal from each command


def test_the_base_files_are_valid(tmp_path):
    """The files the range cases start from are accepted as they are."""
    for base, library in ((ARM_SCHEDULE, IIWA), (BIPED_SCHEDULE, BIPED)):
        schedule = tmp_path / "ok.toml"
        schedule.write_text(toml_text(base))
        result = invoke("-q", "validate", library, "--schedule", schedule)
        assert result.exit_code in (0, 1), result.stderr
    grid = tmp_path / "grid.toml"
    grid.write_text(toml_text({**GRID, "parameters": {"gamma": [5.0]}}))
    schedule.write_text(toml_text(ARM_SCHEDULE))
    result = invoke("-q", "sweep", "--schedule", schedule, "--grid", grid, "--out", tmp_path / "s")
    assert result.exit_code == 0, result.stderr


# -- sweep grids -----------------------------------------------------------------------------
GRID_CASES = [
    (key, value)
    for key, *interval in range_rows(DOCS / "sweep_format.md")
    for value in outside(*interval)
]


@pytest.mark.parametrize(("key", "value"), GRID_CASES, ids=lambda v: str(v))
def test_sweep_refuses_every_documented_grid_range(tmp_path, key, value):
    schedule = tmp_path / "s.toml"
    schedule.write_text(toml_text(ARM_SCHEDULE))
    if key.startswith("parameters."):
        value = [value]
    if key in ("seed", "samples", "initial_states", "batch") and float(value).is_integer():
        value = int(value)
    grid = tmp_path / "bad_grid.toml"
    grid.write_text(toml_text(with_value(GRID, key, value)))
    out = tmp_path / "out"
    result = invoke("-q", "sweep", "--schedule", schedule, "--grid", grid, "--out", out)
    assert_refused(result, grid, key, [out])


# -- arm recipes ---------------------------------------------------------------------------
RECIPE = {
    "library": {"name": "planar", "builder": "arm_paths", "robot": "planar3.urdf"},
    "ik": {"frame": "tip", "orientation": "free", "joint_margin_deg": 5.0},
    "motion": [
        {
            "name": "circle",
            "type": "circle",
            "center": [0.5, 0.2, 0.0],
            "normal": [0.0, 0.0, 1.0],
            "start": [1.0, 0.0, 0.0],
            "radius": 0.1,
            "nominal_period": 8.0,
        }
    ],
}
RECIPE_CASES = [
    (key, value)
    for key, *interval in range_rows(DOCS / "recipe_format.md")
    for value in outside(*interval)
    if key != "motion.length"  # a line's key: the base motion is a circle
    and not key.startswith("limits.")  # the limits file's, below
]
LIMITS_CASES = [
    (key.removeprefix("limits."), value)
    for key, *interval in range_rows(DOCS / "recipe_format.md")
    if key.startswith("limits.")
    for value in outside(*interval)
]
LIMITS_FILE = """joint_limits:
  j2:
    has_position_limits: true
    min_position: -2.0
    max_position: 2.0
    has_velocity_limits: true
    max_velocity: 1.5
    has_acceleration_limits: true
    max_acceleration: 5.0
"""


@pytest.mark.parametrize(("key", "value"), LIMITS_CASES, ids=lambda v: str(v))
def test_build_library_refuses_every_documented_limits_file_range(tmp_path, key, value):
    planar_urdf(tmp_path / "planar3.urdf")
    limits = tmp_path / "limits.yaml"
    limits.write_text(LIMITS_FILE.replace(f"    {key}: ", f"    {key}: {value!r} #", 1))
    recipe = tmp_path / "recipe.toml"
    table = with_value(RECIPE, "joints.limits_file", "limits.yaml")
    table["joints"]["acceleration_limit_deg"] = 300.0  # the joints the file leaves out
    recipe.write_text(toml_text(table))
    out = tmp_path / "out.h5"
    result = invoke("-q", "build-library", recipe, "--out", out)
    assert_refused(result, limits, f"joint_limits.j2.{key}", [out])


def test_the_limits_file_table_is_read():
    assert {"max_velocity", "max_acceleration"} <= {key for key, _ in LIMITS_CASES}


@pytest.mark.parametrize(("key", "value"), RECIPE_CASES, ids=lambda v: str(v))
def test_build_library_refuses_every_documented_recipe_range(tmp_path, key, value):
    planar_urdf(tmp_path / "planar3.urdf")
    if key in ("library.max_solver_iterations", "ik.samples", "ik.harmonics"):
        value = int(value) if float(value).is_integer() else value
    recipe = tmp_path / "bad_recipe.toml"
    recipe.write_text(toml_text(with_value(RECIPE, key, value)))
    out = tmp_path / "out.h5"
    result = invoke("-q", "build-library", recipe, "--out", out)
    assert_refused(result, recipe, key, [out])


# -- the biped's recipe -------------------------------------------------------------------
BIPED_RECIPE = ROOT / "libraries" / "biped.toml"
BIPED_CASES = [
    (key, value)
    for key, *interval in range_rows(DOCS / "biped_gaits.md")
    for value in outside(*interval)
]


def test_the_biped_table_is_read():
    assert {"design.harmonics", "design.zmp_margin", "design.torso_weight"} <= {
        key for key, _ in BIPED_CASES
    }


@pytest.mark.parametrize(("key", "value"), BIPED_CASES, ids=lambda v: str(v))
def test_build_library_refuses_every_documented_biped_range(tmp_path, key, value):
    if key in ("design.harmonics", "design.samples") and float(value).is_integer():
        value = int(value)
    recipe = tmp_path / "bad_biped.toml"
    recipe.write_text(toml_text(with_value(tomllib.loads(BIPED_RECIPE.read_text()), key, value)))
    out = tmp_path / "out.h5"
    result = invoke("-q", "build-library", recipe, "--out", out)
    assert_refused(result, recipe, key, [out])
