"""A function of one sample evaluated along a whole trajectory, in generated code: its
``map`` over :data:`ROW_BLOCK` samples compiled once (:mod:`cpgtool.engine.compiled`) and
called a block at a time, the last block padded with its last sample.

What a closed loop computes ahead along its reference (a feedforward, Jacobians, inertias at
each of 100,000 controller steps) costs a generated call per 512 samples instead of a Python
call per sample."""

from __future__ import annotations

from collections.abc import Callable, Hashable

import casadi as ca
import numpy as np

from cpgtool.engine.compiled import compiled_callables

#: samples per generated call
ROW_BLOCK = 512

#: the row maps made in this process, by name and what they were made from
_MADE: dict[tuple, RowMap] = {}


def row_map(name: str, key: Hashable, function: Callable[[], ca.Function]) -> RowMap:
    """The :class:`RowMap` of ``function()`` made once per process for ``key`` (what the
    function is built from: a model's fingerprint, a frame): a closed loop evaluated case
    after case builds, generates and loads it once."""
    if (name, key) not in _MADE:
        _MADE[name, key] = RowMap(name, function())
    return _MADE[name, key]


class RowMap:
    """``fn`` (column vector inputs and outputs) along rows: ``along(*tables)`` takes one
    (N, n_in) array per input and gives one (N, n_out) array per output."""

    def __init__(self, name: str, fn: ca.Function, block: int = ROW_BLOCK):
        for i in range(fn.n_in()):
            if fn.size2_in(i) != 1:
                raise ValueError(f"{fn.name()}: input {i} is not a column")
        self.block = block
        self._sizes = [fn.numel_out(i) for i in range(fn.n_out())]
        args = [ca.SX.sym(f"in{i}", fn.sparsity_in(i)) for i in range(fn.n_in())]
        dense = ca.Function(fn.name(), args, [ca.densify(r) for r in fn.call(args)])  # zero rows
        # one sample's function and a loop: compiled in a fraction of a second, unannounced
        # (a command's up-front checks may need it before they refuse)
        (self._fn,) = compiled_callables(name, [dense.map(block)], announced=False)

    def along(self, *tables: np.ndarray) -> list[np.ndarray]:
        n = tables[0].shape[0]
        out = [np.empty((n, size)) for size in self._sizes]
        fn, block = self._fn, self.block
        for start in range(0, n, block):
            rows = np.arange(start, min(start + block, n))
            taken = np.pad(rows, (0, block - rows.size), mode="edge")
            for buf, table in zip(fn.inputs, tables, strict=True):
                buf[:] = np.asarray(table, dtype=float)[taken].ravel()  # column-major (n, block)
            fn()
            for table, res, size in zip(out, fn.outputs, self._sizes, strict=True):
                table[rows] = res.reshape(block, size)[: rows.size]
        return out
