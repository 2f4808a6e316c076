"""Code generation of CasADi Functions to C, compiled once and cached on disk.

Two consumers: CasADi's CVODES interface loads the library as an ``external`` Function (its
Jacobian is generated alongside as ``jac_<name>``), and the online stepper calls a generated
function directly through ctypes, with preallocated buffers, for microsecond-scale steps.

The cache lives in ``$CPGTOOL_CACHE`` (default ``$XDG_CACHE_HOME/cpgtool``, else
``~/.cache/cpgtool``), keyed by a hash of the generated source and compiler command, each
library verified against its recorded digest before use. Set ``CPGTOOL_COMPILE=0`` to use
CasADi's virtual machine instead (slower, same numbers to rounding); without a C compiler, or
with an unusable cache, that happens anyway, with a warning.
"""

from __future__ import annotations

import contextvars
import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np

from cpgtool.files.atomic_files import atomic_path, write_text

CFLAGS = ("-O2", "-fPIC", "-shared", "-fno-fast-math")
#: Where a compilation is announced (the command line's progress): a first use of a model
#: compiles for seconds to minutes, which a user should see, not a silent wait.
compile_progress: contextvars.ContextVar[Callable[[str], None] | None] = contextvars.ContextVar(
    "compile_progress", default=None
)


def cache_dir() -> Path:
    """``$CPGTOOL_CACHE``, else ``$XDG_CACHE_HOME/cpgtool``, else ``~/.cache/cpgtool``."""
    if os.environ.get("CPGTOOL_CACHE"):
        return Path(os.environ["CPGTOOL_CACHE"])
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "cpgtool"


def compiler() -> str | None:
    """The C compiler to use, or None where compilation is off or impossible."""
    if os.environ.get("CPGTOOL_COMPILE", "1") == "0":
        return None
    cc = os.environ.get("CC", "cc")
    return shutil.which(cc) or shutil.which("gcc")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _cached(target: Path) -> bool:
    """The cached library exists and matches the digest recorded when it was built."""
    digest = target.with_suffix(".sha256")
    try:
        return target.is_file() and digest.read_text().strip() == _digest(target)
    except OSError:
        return False


def _fall_back(message: str) -> None:
    warnings.warn(
        f"{message}: cpgtool runs this model in CasADi's virtual machine (slower, "
        "same numbers to rounding)",
        RuntimeWarning,
        stacklevel=4,
    )


#: The flags of the units of functions that rarely run (a fallback): compiled in a quarter of
#: the time, at about half the speed, to the same bits (no flag changes IEEE arithmetic here).
RARELY_RUN_FLAGS = ("-O0",)


def compile_functions(
    name: str,
    functions: list[ca.Function],
    jacobians: tuple[str, ...] = (),
    rarely_run: tuple[str, ...] = (),
    written_units: tuple[str, ...] = (),
    include_dirs: tuple[str, ...] = (),
    announced: bool = True,
) -> Path | None:
    """Generate C for ``functions`` (plus the Jacobians of those named) and build a shared
    library in the cache; return its path, or None (with a warning) where no compiler is
    available or the library cannot be built or loaded. ``written_units``: C sources written
    by hand that call the generated functions (a driver), compiled into the same library;
    ``include_dirs``: where their headers are (``-I``; the paths are part of the cache key).
    ``announced=False`` compiles without a word to :data:`compile_progress` (code that
    compiles in a fraction of a second, before a command's up-front checks).

    The cache keeps ``<name>_<key>.c``, ``.h``, ``.so`` and ``.sha256`` (the digest of the
    ``.so``) side by side; the key hashes the generated source, the compiler command and the
    CasADi version. A library whose digest does not match (damaged, truncated) is rebuilt.
    The functions named in ``rarely_run`` are compiled with :data:`RARELY_RUN_FLAGS`."""
    cc = compiler()
    if cc is None:
        if os.environ.get("CPGTOOL_COMPILE", "1") != "0":
            _fall_back("no C compiler found")
        return None
    with tempfile.TemporaryDirectory() as tmp:
        tmp_dir = Path(tmp)
        units = _generated_units(tmp_dir, name, functions, jacobians)
        slow = {u for u, fn in zip(units, functions, strict=True) if fn.name() in rarely_run}
        for i, text in enumerate(written_units):
            unit = tmp_dir / f"{name}_written_{i}.c"
            unit.write_text(text)
            unit.with_suffix(".h").write_text("")
            units.append(unit)
        code = b"".join(u.read_bytes() for u in units)
        key = hashlib.sha256(
            code
            + " ".join((cc, *CFLAGS, getattr(ca, "__version__", "?"), *include_dirs)).encode()
            + " ".join(f"{u.name}:{' '.join(RARELY_RUN_FLAGS)}" for u in sorted(slow)).encode()
        )
        target = cache_dir() / f"{name}_{key.hexdigest()[:20]}.so"
        if _cached(target):
            return target
        out = tmp_dir / "out.so"
        announce = compile_progress.get() if announced else None
        if announce is not None:
            announce(
                f"  compiling {name} ({len(code) // 1024} kB of C in {len(units)} units, first "
                f"use of this model; cached in {target.parent}) ..."
            )
        started = time.perf_counter()
        failure = _build(cc, units, out, slow, tuple(f"-I{d}" for d in include_dirs))
        if announce is not None and failure is None:
            announce(f"  compiled {name} in {time.perf_counter() - started:.1f} s")
        if failure is not None:
            _fall_back(f"compiling {name} failed ({failure[:300]})")
            return None
        src = tmp_dir / f"{name}.c"
        src.write_bytes(code)
        (tmp_dir / f"{name}.h").write_bytes(
            b"".join(u.with_suffix(".h").read_bytes() for u in units)
        )
        try:
            for built, dest in (
                (src, target.with_suffix(".c")),
                (tmp_dir / f"{name}.h", target.with_suffix(".h")),
                (out, target),
            ):
                with atomic_path(dest) as partial:
                    shutil.copyfile(built, partial)
            write_text(target.with_suffix(".sha256"), _digest(out) + "\n")
            ctypes.CDLL(str(target))
        except OSError as err:
            _fall_back(f"the compile cache {target.parent} is unusable ({err})")
            return None
        return target


def _generated_units(
    folder: Path, name: str, functions: list[ca.Function], jacobians: tuple[str, ...]
) -> list[Path]:
    """One C file (and header) per function, with its Jacobian where asked: the units are
    compiled in parallel, and a C compiler's time grows faster than the size of one unit."""
    units = []
    for i, fn in enumerate(functions):
        cg = ca.CodeGenerator(f"{name}_{i}.c", {"with_header": True})
        cg.add(fn)
        if fn.name() in jacobians:
            cg.add(fn.jacobian())
        cg.generate(str(folder) + os.sep)
        units.append(folder / f"{name}_{i}.c")
    return units


def _build(
    cc: str, units: list[Path], out: Path, slow: set[Path], includes: tuple[str, ...] = ()
) -> str | None:
    """Compile the units into objects, as many at once as there are processors (the largest
    first; those in ``slow`` without optimisation), and link them into the shared library
    ``out``; the compiler's message where that fails."""
    flags = [*(f for f in CFLAGS if f != "-shared"), *includes]
    rare = [*(f for f in flags if not f.startswith("-O")), *RARELY_RUN_FLAGS]
    workers = max(1, min(len(units), os.cpu_count() or 1))
    pending = sorted(units, key=lambda u: (u not in slow, u.stat().st_size), reverse=True)
    running: list[subprocess.Popen] = []
    failure = None
    try:
        while pending or running:
            while pending and len(running) < workers and failure is None:
                unit = pending.pop(0)
                running.append(
                    subprocess.Popen(
                        [
                            cc,
                            *(rare if unit in slow else flags),
                            "-c",
                            str(unit),
                            "-o",
                            str(unit.with_suffix(".o")),
                        ],
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.PIPE,
                        text=True,
                    )
                )
            if failure is not None:
                pending.clear()
            if not running:
                break
            proc = running.pop(0)
            _, err = proc.communicate()
            if proc.returncode != 0 and failure is None:
                failure = err.strip() or f"{cc} exited with {proc.returncode}"
    finally:
        for proc in running:  # a Ctrl-C or a failure: no compiler left behind
            proc.kill()
            proc.wait()
    if failure is not None:
        return failure
    link = subprocess.run(
        [cc, *CFLAGS, *(str(u.with_suffix(".o")) for u in units), "-o", str(out), "-lm"],
        capture_output=True,
        text=True,
    )
    return None if link.returncode == 0 else link.stderr.strip()


def compiled_callables(
    name: str, functions: list[ca.Function], announced: bool = True
) -> list[CFunction | VMFunction]:
    """``functions`` compiled together (:func:`compile_functions`) and each wrapped for calls
    on fixed buffers; on CasADi's virtual machine where no library can be built (the same
    calling convention, the same numbers)."""
    library = compile_functions(name, functions, announced=announced)
    return [CFunction(library, f) if library is not None else VMFunction(f) for f in functions]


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
        itype: type[ctypes.c_longlong] | type[ctypes.c_int] = ctypes.c_longlong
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
        self._args = (
            ctypes.addressof(self._arg),
            ctypes.addressof(self._res),
            ctypes.addressof(self._iw),
            ctypes.addressof(self._w),
            0,
        )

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
        fn = self._fn
        args = [  # the buffers are column-major: a matrix input takes its shape back
            buf if fn.size2_in(i) == 1 else buf.reshape(fn.size_in(i), order="F")
            for i, buf in enumerate(self.inputs)
        ]
        res = fn.call(args)
        for buf, r in zip(self.outputs, res, strict=True):
            buf[:] = np.asarray(r).ravel(order="F")

    def call_status(self) -> int:
        self()
        return 0
