"""Typed reading of TOML files (recipes, schedules) with errors that name the file and field."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.names import check_names, name_problem

_MISSING = object()


class Fields:
    """A TOML table with typed getters; ``where`` is the dotted path of the table in its file."""

    def __init__(self, table: Any, file: str | Path, where: str = ""):
        self.file, self.where = str(file), where
        if not isinstance(table, dict):
            raise self.error("expected a table")
        self.table = table

    def _path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def error(self, message: str, key: str | None = None) -> CpgtoolError:
        field = self._path(key) if key else (self.where or None)
        return CpgtoolError(message, file=self.file, field=field)

    def has(self, key: str) -> bool:
        return key in self.table

    def raw(self, key: str, default=_MISSING):
        if key not in self.table:
            if default is _MISSING:
                raise self.error("missing", key)
            return default
        return self.table[key]

    def string(self, key: str, default=_MISSING) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.error(f"expected a string, got {v!r}", key)
        return v

    def name(self, key: str, default=_MISSING, *, group: bool = True) -> str:
        """A motion, library or joint name (:mod:`cpgtool.core.names`): ``group`` for one
        that becomes an HDF5 group name (motions, libraries)."""
        v = self.string(key, default)
        problem = name_problem(v, group=group)
        if problem:
            raise self.error(problem, key)
        return v

    def names(self, key: str, default=_MISSING, *, what: str = "joint") -> list[str]:
        """A list of distinct names (joints)."""
        v = self.strings(key, default)
        try:
            return check_names(v, what=what)
        except CpgtoolError as err:
            raise self.error(err.message, key) from None

    def number(
        self, key: str, default=_MISSING, *, positive=False, minimum=None, maximum=None
    ) -> Any:
        """A number (float), or None where the key is absent and ``default`` is None."""
        v = self.raw(key, default)
        if v is None and default is None:
            return None
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.error(f"expected a number, got {v!r}", key)
        v = float(v)
        if not np.isfinite(v):
            raise self.error("must be finite", key)
        if positive and v <= 0:
            raise self.error(f"must be positive, got {v:g}", key)
        if minimum is not None and v < minimum:
            raise self.error(f"must be >= {minimum:g}, got {v:g}", key)
        if maximum is not None and v > maximum:
            raise self.error(f"must be <= {maximum:g}, got {v:g}", key)
        return v

    def boolean(self, key: str, default=_MISSING) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.error(f"expected true or false, got {v!r}", key)
        return v

    def integer(self, key: str, default=_MISSING, *, minimum=None, maximum=None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(f"expected an integer, got {v!r}", key)
        if minimum is not None and v < minimum:
            raise self.error(f"must be >= {minimum}, got {v}", key)
        if maximum is not None and v > maximum:
            raise self.error(f"must be <= {maximum}, got {v}", key)
        return v

    def vector(
        self, key: str, size: int | None = None, default=_MISSING, *, allow_scalar=False
    ) -> np.ndarray:
        v = self.raw(key, default)
        if allow_scalar and isinstance(v, int | float) and not isinstance(v, bool):
            v = [v] * (size or 1)
        if not isinstance(v, list) or not all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in v
        ):
            raise self.error("expected a list of numbers", key)
        arr = np.asarray(v, dtype=float)
        if size is not None and arr.size != size:
            raise self.error(f"expected {size} numbers, got {arr.size}", key)
        if not np.all(np.isfinite(arr)):
            raise self.error("values must be finite", key)
        return arr

    def strings(self, key: str, default=_MISSING) -> list[str]:
        v = self.raw(key, default)
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise self.error("expected a list of strings", key)
        return list(v)

    def subtable(self, key: str, default=_MISSING) -> Fields:
        v = self.raw(key, default)
        return Fields(v, self.file, self._path(key))

    def tables(self, key: str) -> list[Fields]:
        v = self.raw(key)
        if not isinstance(v, list) or not v:
            raise self.error("expected one or more [[tables]]", key)
        return [Fields(t, self.file, f"{self._path(key)}[{i}]") for i, t in enumerate(v)]

    def reject_unknown(self, known: set[str]) -> None:
        extra = sorted(set(self.table) - known)
        if extra:
            raise self.error(
                f"unknown key {extra[0]!r} (known: {', '.join(sorted(known))})", extra[0]
            )
