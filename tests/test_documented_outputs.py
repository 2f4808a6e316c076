"""The documentation says what the tool does: every Markdown table renders as the table it means
(no row that swallows the next paragraph, no cell count off), and every command writes and
prints what the table of ``docs/outputs.md`` says, file by file and line by line."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from cli_runner import invoke

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md")) + [
    ROOT / "README.md",
    ROOT / "cpgtool" / "data" / "README.md",
]
LIBRARY = ROOT / "libraries" / "iiwa.h5"


def _cells(row: str) -> list[str]:
    """The cells of a GitHub-flavoured Markdown table row: split at every ``|`` not escaped
    by a backslash (code spans included: GFM splits there too)."""
    body = row.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return [c.strip() for c in re.split(r"(?<!\\)\|", body)]


DELIMITER = re.compile(r" {0,3}\|?(\s*:?-+:?\s*\|)*\s*:?-+:?\s*\|?\s*")


def _tables(text: str) -> list[tuple[int, list[str]]]:
    """(first line number, rows) of each table in Markdown text as GitHub renders it: a line
    with a ``|`` followed by a delimiter row starts a table, which then takes every line up to
    the next blank one (outside code fences)."""
    lines = text.splitlines() + [""]
    out, fenced, i = [], False, 0
    while i < len(lines) - 1:
        line = lines[i]
        if line.lstrip().startswith("```"):
            fenced = not fenced
        if (
            not fenced
            and re.match(r" {0,3}\S", line)
            and "|" in line
            and DELIMITER.fullmatch(lines[i + 1])
            and "-" in lines[i + 1]
        ):
            start, rows = i + 1, []
            while lines[i].strip():
                rows.append(lines[i])
                i += 1
            out.append((start, rows))
            continue
        i += 1
    return out


@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_markdown_table_renders_as_written(path):
    tables = _tables(path.read_text(encoding="utf-8"))
    for start, rows in tables:
        width = len(_cells(rows[0]))
        for k, row in enumerate(rows):
            where = f"{path.name}:{start + k}"
            # a line that does not start with | right after a table is one more row of it
            assert row.lstrip().startswith("|"), f"{where}: a paragraph inside the table"
            assert len(_cells(row)) == width, (
                f"{where}: {len(_cells(row))} cells, the header has {width}: {row[:80]}"
            )


# -- what each command writes and prints ------------------------------------------------------
def _documented() -> dict[str, tuple[list[str], str]]:
    """Command (its first words) -> (files, the 'also printed' cell) from docs/outputs.md."""
    text = (ROOT / "docs" / "outputs.md").read_text(encoding="utf-8")
    section = text.split("## What each command writes and prints", 1)[1].split("\n## ", 1)[0]
    rows = _tables(section)[0][1]
    out = {}
    for row in rows[2:]:
        command, files, printed = _cells(row)
        words = re.match(r"`([a-z0-9 -]+?)(?: [A-Z-]|`)", command).group(1).strip()
        out[words] = (re.findall(r"`([^`]+)`", files), printed)
    return out


def _pattern(span: str) -> re.Pattern:
    """A documented line as a pattern: ``...`` and the placeholders N, T, NAMES stand for
    anything."""
    regex = re.escape(span.replace("\\|", "|"))
    regex = regex.replace(re.escape("..."), ".*")
    regex = re.sub(r"\b(N|T|NAMES|F|D)\b", ".+", regex)
    return re.compile(regex)


def _printed(cell: str) -> tuple[str | None, list[re.Pattern]]:
    """(where: before / after / instead / None, the patterns of the lines) of a cell."""
    where = next((w for w in ("before", "after", "instead") if cell.startswith(w)), None)
    return where, [_pattern(s) for s in re.findall(r"`([^`]+)`", cell)]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("documented")
    schedule = base / "s.toml"
    schedule.write_text(
        f'library = "{LIBRARY}"\nduration = 12.0\nsample_rate = 20.0\n'
        "[cpg]\nB = 15.0\nK = 10.0\nD = 25.0\ngamma = 10.0\n"
        '[initial]\nmotion = "vertical_circle_center"\n'
        '[[segment]]\nstart = 0.0\nmotion = "horizontal_circle"\n'
        'period = 10.0\n[[segment]]\nstart = 6.0\nmotion = "vertical_circle"\n'
        "period = 10.0\nblend = 5.0\n"
    )
    grid = base / "g.toml"
    grid.write_text('runs = "grid"\ndt = 0.01\n[parameters]\ngamma = [0.0, 10.0]\n')
    recipe = base / "r.toml"
    recipe.write_text(
        (ROOT / "libraries" / "iiwa.toml").read_text().split("[[motion]]")[0]
        + '[[motion]]\nname = "rest"\ntype = "posture"\n'
        "position = [0.55, 0.0, 0.60]\n"
    )
    run = base / "run"
    assert invoke("--quiet", "simulate", "--schedule", schedule, "--out", run).exit_code == 0
    return {
        "S": schedule,
        "G": grid,
        "RECIPE": recipe,
        "RUN": run,
        "LIBRARY": LIBRARY,
        "base": base,
    }


def _case(command: str, inputs: dict, out: Path) -> list:
    """The command line of a row, with the inputs and ``out`` in place of its names."""
    run = inputs["RUN"]
    if command in ("report", "closed-loop", "robustness"):  # into a copy of the run
        import shutil

        shutil.copytree(run, out)
        return [command, out]
    return {
        "demo": ["demo", "--out", out],
        "simulate": ["simulate", "--schedule", inputs["S"], "--out", out],
        "export ros2": ["export", "ros2", run, "--out", out],
        "export c": ["export", "c", LIBRARY, "--out", out],
        "validate": ["validate", LIBRARY, "--csv", out],
        "sweep": [
            "sweep",
            "--schedule",
            inputs["S"],
            "--grid",
            inputs["G"],
            "--out",
            out,
            "--workers",
            "1",
        ],
        "build-library": ["build-library", inputs["RECIPE"], "--out", out],
    }[command]


ROWS = _documented()


@pytest.mark.parametrize("command", [c for c in ROWS if c != "reproduce"])
def test_each_command_writes_and_prints_what_the_docs_say(command, inputs):
    files, cell = ROWS[command]
    single = files == ["F"]
    suffix = {"export ros2": ".yaml", "validate": ".csv", "build-library": ".h5"}
    out = inputs["base"] / command.replace(" ", "_") / f"out{suffix.get(command, '')}"
    out.parent.mkdir()
    args = _case(command, inputs, out)
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")} if out.exists() else {}
    result = invoke(*args)
    # robustness says 1 when a perturbation case does not hold: the files are its result
    assert result.exit_code in ((0, 1) if command == "robustness" else (0,)), result.stderr[-2000:]
    expected = [out] if single else [out / f for f in files]
    if single:
        assert out.is_file() and sorted(out.parent.iterdir()) == [out]
    else:
        changed = sorted(
            p
            for p in out.rglob("*")
            if p.is_file() and p.name[0] != "." and before.get(p) != p.stat().st_mtime_ns
        )
        assert changed == sorted(expected), command
    lines = [line for line in result.stdout.splitlines() if line.strip()]
    wrote = [i for i, line in enumerate(lines) if line.startswith("wrote ")]
    where, patterns = _printed(cell)
    if where == "instead":
        # "instead of `wrote F`: `THE LINE`"
        assert len(lines) == 1 and patterns[-1].fullmatch(lines[0]), lines
        assert lines[0].startswith(f"wrote {out}")
        return
    assert [lines[i] for i in wrote] == [f"wrote {p}" for p in expected], lines
    assert wrote == list(range(wrote[0], wrote[0] + len(expected))), "wrote lines together"
    others = [line for i, line in enumerate(lines) if i not in wrote]
    if where is None:
        assert others == [], others
        return
    if where == "before":
        assert all(i > j for i in wrote for j, line in enumerate(lines) if line in others)
    else:
        assert all(i < j for i in wrote for j, line in enumerate(lines) if line in others)
    assert any(p.fullmatch(o) for p in patterns for o in others), (cell, others)
