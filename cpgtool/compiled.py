"""Code generation of CasADi Functions to C, compiled once and cached on disk.

Two consumers: CasADi's CVODES interface loads the library as an ``external`` Function (its
Jacobian is generated alongside as ``jac_<name>``), and the online stepper calls a generated
function directly through ctypes, with preallocated buffers, for microsecond-scale steps.

The cache lives in ``$CPGTOOL_CACHE`` (default ``~/.cache/cpgtool``), keyed by a hash of the
generated source and compiler command. Set ``CPGTOOL_COMPILE=0`` to use CasADi's virtual
machine instead (slower, same numbers to rounding); without a C compiler that happens anyway,
with a warning.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

CFLAGS = ("-O2", "-fPIC", "-shared", "-fno-fast-math")


def cache_dir() -> Path:
    root = os.environ.get("CPGTOOL_CACHE") or Path.home() / ".cache" / "cpgtool"
    return Path(root)


def compiler() -> str | None:
    """The C compiler to use, or None where compilation is off or impossible."""
    if os.environ.get("CPGTOOL_COMPILE", "1") == "0":
        return None
    cc = os.environ.get("CC", "cc")
    return shutil.which(cc) or shutil.which("gcc")


_warned = False


def compile_functions(name: str, functions: list[ca.Function],
                      jacobians: tuple[str, ...] = ()) -> Path | None:
    """Generate C for ``functions`` (plus the Jacobians of those named) and build a shared
    library; return its path, or None (with one warning) where no compiler is available."""
    global _warned
    cc = compiler()
    if cc is None:
        if not _warned and os.environ.get("CPGTOOL_COMPILE", "1") != "0":
            warnings.warn("no C compiler found: cpgtool runs its models in CasADi's virtual "
                          "machine (slower)", RuntimeWarning, stacklevel=3)
            _warned = True
        return None
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / f"{name}.c"
        cg = ca.CodeGenerator(src.name, {"with_header": False})
        for fn in functions:
            cg.add(fn)
            if fn.name() in jacobians:
                cg.add(fn.jacobian())
        cwd = os.getcwd()
        os.chdir(tmp)
        try:
            cg.generate()
        finally:
            os.chdir(cwd)
        code = src.read_bytes()
        key = hashlib.sha256(code + " ".join((cc, *CFLAGS, ca.__version__)).encode())
        target = cache_dir() / f"{name}_{key.hexdigest()[:20]}.so"
        if target.exists():
            return target
        target.parent.mkdir(parents=True, exist_ok=True)
        out = Path(tmp) / "out.so"
        proc = subprocess.run([cc, *CFLAGS, str(src), "-o", str(out), "-lm"],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            warnings.warn(f"compiling {name} failed, using CasADi's virtual machine: "
                          f"{proc.stderr.strip()[:300]}", RuntimeWarning, stacklevel=3)
            return None
        fd, partial = tempfile.mkstemp(dir=target.parent, suffix=".so.part")
        os.close(fd)
        shutil.copyfile(out, partial)
        os.replace(partial, target)
        return target


class CFunction:
    """A generated CasADi function called through ctypes with fixed, preallocated buffers.

    ``inputs[i]`` and ``outputs[j]`` are NumPy arrays (dense, column-major order of the
    CasADi shapes) owned by this object: write the inputs, call, read the outputs.
    """

    def __init__(self, library: Path, fn: ca.Function):
        self._lib = ctypes.CDLL(str(library))
        name = fn.name()
        self._fn = getattr(self._lib, name)
        int_size = getattr(self._lib, f"{name}_casadi_int_size", None)
        itype = ctypes.c_longlong
        if int_size is not None and int_size() == 4:
            itype = ctypes.c_int
        for i in range(fn.n_in()):
            if fn.sparsity_in(i).nnz() != fn.numel_in(i):
                raise ValueError(f"{name}: input {i} is not dense")
        for i in range(fn.n_out()):
            if fn.sparsity_out(i).nnz() != fn.numel_out(i):
                raise ValueError(f"{name}: output {i} is not dense")
        self.inputs = [np.zeros(fn.numel_in(i)) for i in range(fn.n_in())]
        self.outputs = [np.zeros(fn.numel_out(i)) for i in range(fn.n_out())]
        dptr = ctypes.POINTER(ctypes.c_double)
        self._arg = (dptr * max(fn.sz_arg(), 1))(*[a.ctypes.data_as(dptr) for a in self.inputs])
        self._res = (dptr * max(fn.sz_res(), 1))(*[r.ctypes.data_as(dptr) for r in self.outputs])
        self._iw = (itype * max(fn.sz_iw(), 1))()
        self._w = (ctypes.c_double * max(fn.sz_w(), 1))()
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        self._args = (ctypes.addressof(self._arg), ctypes.addressof(self._res),
                      ctypes.addressof(self._iw), ctypes.addressof(self._w), 0)

        #: the bare call, returning the generated function's status (0 on success): no
        #: Python frame, for loops where a call costs microseconds
        self.call_status = functools.partial(self._fn, *self._args)

    def __call__(self) -> None:
        if self._fn(*self._args):
            raise FloatingPointError("generated function reported an error")


class VMFunction:
    """The same calling convention as :class:`CFunction`, on CasADi's virtual machine."""

    def __init__(self, fn: ca.Function):
        self._fn = fn
        self.inputs = [np.zeros(fn.numel_in(i)) for i in range(fn.n_in())]
        self.outputs = [np.zeros(fn.numel_out(i)) for i in range(fn.n_out())]

    def __call__(self) -> None:
        res = self._fn.call(self.inputs)
        for buf, r in zip(self.outputs, res, strict=True):
            buf[:] = np.asarray(r).ravel(order="F")

    def call_status(self) -> int:
        self()
        return 0
