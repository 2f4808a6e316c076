"""Reading the text files users give cpgtool (schedules, recipes, grids, provenance): as bytes,
decoded as UTF-8 and parsed, every failure a one-line :class:`CpgtoolError` naming the file."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from cpgtool.core.errors import CpgtoolError

#: Largest text input read (bytes): schedules, recipes and grids are a few kB.
MAX_TEXT_BYTES = 16 * 2**20


def read_text(path: str | Path) -> str:
    """The UTF-8 text of ``path``; a missing, unreadable, oversized or non-UTF-8 file raises."""
    path = Path(path)
    try:
        if path.is_dir():
            raise CpgtoolError("is a folder, not a file", file=str(path))
        if path.is_file() and path.stat().st_size > MAX_TEXT_BYTES:
            raise CpgtoolError(f"larger than {MAX_TEXT_BYTES // 2**20} MiB: not a cpgtool "
                               "input file", file=str(path))
        data = path.read_bytes()
    except FileNotFoundError:
        raise CpgtoolError("no such file", file=str(path)) from None
    except OSError as err:
        raise CpgtoolError(f"cannot read ({err.strerror or err})", file=str(path)) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[:err.start].count(b"\n") + 1
        raise CpgtoolError(f"not UTF-8 text (byte {err.start}, line {line}: "
                           f"{data[err.start:err.start + 1]!r})", file=str(path)) from None


def read_toml(path: str | Path) -> tuple[dict, str]:
    """(parsed table, raw text) of a TOML file; unreadable or malformed files raise one line."""
    text = read_text(path)
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as err:
        raise CpgtoolError(f"invalid TOML: {err}", file=str(path)) from None
    except RecursionError:
        raise CpgtoolError("invalid TOML: nested too deeply", file=str(path)) from None


def read_json(path: str | Path) -> Any:
    """The parsed JSON of ``path``; unreadable or malformed files raise one line."""
    text = read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise CpgtoolError(f"invalid JSON: {err}", file=str(path)) from None
    except RecursionError:
        raise CpgtoolError("invalid JSON: nested too deeply", file=str(path)) from None
