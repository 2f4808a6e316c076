"""A controller tick compiled with the closed loop's step (``native_rollout.c``): blocks of
control steps, MuJoCo's included, in one call with no Python between steps.

:func:`tick_library` compiles a :class:`~cpgtool.plant.controller_tick.ControllerTick`'s
generated function together with the C loop (against the headers the ``mujoco`` wheel ships,
its ``mj_step`` and ``mj_rnePostConstraint`` taken from the library the bindings loaded), once
per generated code, in the compile cache. :class:`TickCall` is one step of the tick from
Python (what a controller's ``apply`` calls); :class:`NativeSteps` runs blocks of the rollout
(what :func:`cpgtool.plant.rollout.run_plant` uses where it can). Both read the same delayed,
noisy measurements (:mod:`cpgtool.plant.measurement`): the noise is drawn beforehand from
the same generator in the same order, so the two paths give the same numbers.

Without a C compiler, without MuJoCo's headers or library, or with ``CPGTOOL_COMPILE=0``,
there is no native rollout: the tick runs on CasADi's virtual machine through
:class:`TickCall` and ``run_plant`` steps in Python, as before.
"""

from __future__ import annotations

import ctypes
import functools
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from cpgtool.engine.compiled import CFunction, VMFunction, compile_functions
from cpgtool.plant.controller_tick import TICK_NAME, ControllerTick
from cpgtool.plant.measurement import SensorModel

SOURCE = Path(__file__).resolve().parent / "native_rollout.c"
RUN_NAME = "cpgtool_native_run"
#: what a block ended on (native_rollout.c's enum): MuJoCo's warning, the tick's error, or
#: a failure check's watch
FAILURES = {1: "acceleration", 2: "velocity", 3: "position", 4: "actuator command"}
TICK_FAILED, WATCHED = 5, 6


@dataclass(frozen=True)
class Watched:
    """What a failure check watches, so a compiled block stops at the step it may fail at
    (its own ``scan`` then says whether it did): qpos coordinates ``index`` inside per-step
    bounds ``lower``, ``upper`` ((steps, len(index)), on the controller's clock), the
    deepest contact ``depth`` m into the floor, at most ``flight`` steps without a contact
    (-1: not watched)."""

    index: tuple[int, ...] = ()
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    depth: float = float("inf")
    flight: int = -1


class _Watch(ctypes.Structure):
    _fields_ = [
        ("n", ctypes.c_long),
        ("index", ctypes.c_void_p),
        ("lower", ctypes.c_void_p),
        ("upper", ctypes.c_void_p),
        ("depth", ctypes.c_double),
        ("flight", ctypes.c_long),
        ("airborne", ctypes.c_void_p),
    ]


@functools.cache
def _mujoco_native() -> tuple[Path, int, int] | None:
    """(MuJoCo's include folder, the addresses of mj_step and mj_rnePostConstraint) from the
    installed wheel, or None where it ships no headers or no library to call."""
    package = Path(mujoco.__file__).resolve().parent
    include = package / "include"
    libraries = sorted(
        (p for pattern in ("libmujoco.so*", "libmujoco*.dylib") for p in package.glob(pattern)),
        key=lambda p: len(p.name),
    )
    if not (include / "mujoco" / "mujoco.h").is_file() or not libraries:
        return None
    try:
        lib = ctypes.CDLL(str(libraries[-1]))
        step, post = lib.mj_step, lib.mj_rnePostConstraint
    except (OSError, AttributeError):
        return None
    address = ctypes.cast(step, ctypes.c_void_p).value
    post_address = ctypes.cast(post, ctypes.c_void_p).value
    if not address or not post_address:
        return None
    return include, address, post_address


def _driver_source() -> str:
    return (
        f"#define NATIVE_TICK {TICK_NAME}\n#define NATIVE_RUN {RUN_NAME}\n"
        f"/* MuJoCo {mujoco.__version__} */\n" + SOURCE.read_text()
    )


def tick_library(tick: ControllerTick) -> tuple[Path | None, bool]:
    """(the compiled library of the tick, whether it holds the native rollout): the tick with
    the C loop where MuJoCo's headers and library are at hand, else the tick alone; (None,
    False) without a compiler (a warning says so)."""
    native = _mujoco_native()
    if native is not None:
        library = compile_functions(
            tick.name,
            [tick.function],
            written_units=(_driver_source(),),
            include_dirs=(str(native[0]),),
        )
        if library is not None:
            return library, True
    return compile_functions(tick.name, [tick.function]), False


class TickCall:
    """One step of a :class:`ControllerTick` from Python, on fixed buffers. The tick is
    compiled at its first use (a run refused up front compiles nothing)."""

    def __init__(self, tick: ControllerTick):
        self.tick = tick

    @functools.cached_property
    def _compiled(self) -> tuple[Path | None, bool, CFunction | VMFunction]:
        library, native = tick_library(self.tick)
        fn = self.tick.function
        return library, native, CFunction(library, fn) if library else VMFunction(fn)

    @property
    def library(self) -> Path | None:
        return self._compiled[0]

    @property
    def native(self) -> bool:
        """Whether the library holds the compiled blocks (:class:`NativeSteps`)."""
        return self._compiled[1]

    def __call__(self, k: int, qpos, qvel, feet, ctrl: np.ndarray) -> None:
        """Step k: write the commands into ``ctrl``, move the tick's state on."""
        fn = self._compiled[2]
        fn.inputs[0][:], fn.inputs[1][:] = qpos, qvel
        fn.inputs[2][:] = np.ravel(feet)
        fn.inputs[3][:] = self.tick.table[k]
        fn.inputs[4][:] = self.tick.parameters
        fn.inputs[5][:] = self.tick.state
        fn()
        ctrl[:] = fn.outputs[0]
        self.tick.state[:] = fn.outputs[1]


def _pointer(a: np.ndarray | None) -> int | None:
    return None if a is None else a.ctypes.data


class NativeSteps:
    """The rollout of one run in compiled blocks: the plant, the tick's table from the run's
    first step ``start``, the sensors' delay line and their noise drawn for ``n_steps``."""

    def __init__(
        self,
        call: TickCall,
        plant,
        sensors: SensorModel,
        start: int,
        n_steps: int,
        push_force: np.ndarray | None,
        watched: tuple[Watched, ...] = (),
    ):
        assert call.native and call.library is not None
        native = _mujoco_native()
        assert native is not None
        tick, fn, m = call.tick, call.tick.function, plant.model
        self._run = getattr(ctypes.CDLL(str(call.library)), RUN_NAME)
        self._run.restype = ctypes.c_long
        self._step, self._post = native[1], native[2]
        self.tick, self.plant = tick, plant
        self._table = tick.table[start:]
        self._state_next = np.zeros_like(tick.state)
        self._iw = np.zeros(max(fn.sz_iw(), 1), dtype=np.int64)
        self._w = np.zeros(max(fn.sz_w(), 1))
        self._qidx = np.ascontiguousarray(plant.qpos_index, dtype=np.int32)
        self._vidx = np.ascontiguousarray(plant.dof_index, dtype=np.int32)
        feet = np.array([m.geom_bodyid[g] for g in plant.feet.values()], dtype=np.int32)
        self._feet = feet
        self._roots = np.ascontiguousarray(m.body_rootid[feet], dtype=np.int32)
        self._delay = sensors.delay_steps
        self._sample = m.nq + m.nv + 3 * feet.size
        self._line = np.zeros((self._delay + 2, self._sample))
        self._noise_q, self._noise_v = _drawn_noise(sensors, n_steps, self._qidx.size)
        self._push = None if push_force is None else np.ascontiguousarray(push_force)
        self._failure = ctypes.c_int()
        self._watch = self._watched(watched, start, n_steps)

    def _watched(self, watched: tuple[Watched, ...], start: int, n_steps: int) -> _Watch:
        """The checks' watches as one: their coordinates side by side from step ``start``,
        the smallest depth and flight."""
        index = [i for w in watched for i in w.index]
        rows = slice(start, start + n_steps)
        empty = np.zeros((n_steps, 0))
        self._index = np.array(index, dtype=np.int32)
        bounded = [
            (w.lower, w.upper)
            for w in watched
            if w.index and w.lower is not None and w.upper is not None
        ]
        assert len(bounded) == sum(1 for w in watched if w.index), "a watch without bounds"
        self._lower = np.ascontiguousarray(np.hstack([empty, *(lo[rows] for lo, _ in bounded)]))
        self._upper = np.ascontiguousarray(np.hstack([empty, *(hi[rows] for _, hi in bounded)]))
        flights = [w.flight for w in watched if w.flight >= 0]
        self._airborne = np.zeros(1, dtype=np.int64)
        return _Watch(
            len(index),
            self._index.ctypes.data,
            self._lower.ctypes.data,
            self._upper.ctypes.data,
            min((w.depth for w in watched), default=float("inf")),
            min(flights, default=-1),
            self._airborne.ctypes.data,
        )

    def start(self, d: mujoco.MjData, feet_now: np.ndarray) -> None:
        """Before the first step (as Sensors.start): the line holds the state at the start."""
        first = np.concatenate([d.qpos, d.qvel, feet_now.ravel()])
        self._line[: self._delay + 1] = first

    def run(self, d, first: int, count: int, Q, V, U, F, FT, CT, feet_now) -> tuple[int, int]:
        """Steps first .. first + count - 1 of the rollout into the records (CT: per step
        the contacts' count and the deepest one's distance); (steps done, failure code: 0, a
        key of FAILURES or TICK_FAILED)."""
        m, tick = self.plant.model, self.tick
        for a in (Q, V, U, F, FT, CT, feet_now, tick.state):
            assert a.flags.c_contiguous and a.dtype == np.float64
        done = self._run(
            ctypes.c_void_p(m._address),
            ctypes.c_void_p(d._address),
            ctypes.c_void_p(self._step),
            ctypes.c_void_p(self._post),
            ctypes.c_long(first),
            ctypes.c_long(count),
            ctypes.c_void_p(self._table.ctypes.data),
            ctypes.c_long(self._table.shape[1]),
            ctypes.c_void_p(tick.parameters.ctypes.data),
            ctypes.c_void_p(tick.state.ctypes.data),
            ctypes.c_void_p(self._state_next.ctypes.data),
            ctypes.c_long(tick.state.size),
            ctypes.c_void_p(self._line.ctypes.data),
            ctypes.c_long(self._delay),
            ctypes.c_void_p(_pointer(self._noise_q)),
            ctypes.c_void_p(_pointer(self._noise_v)),
            ctypes.c_void_p(self._qidx.ctypes.data),
            ctypes.c_void_p(self._vidx.ctypes.data),
            ctypes.c_long(self._qidx.size),
            ctypes.c_void_p(_pointer(self._push)),
            ctypes.c_int(self.plant.push_body),
            ctypes.c_long(self._feet.size),
            ctypes.c_void_p(self._feet.ctypes.data),
            ctypes.c_void_p(self._roots.ctypes.data),
            ctypes.c_void_p(feet_now.ctypes.data),
            ctypes.c_void_p(Q.ctypes.data),
            ctypes.c_void_p(V.ctypes.data),
            ctypes.c_void_p(U.ctypes.data),
            ctypes.c_void_p(F.ctypes.data),
            ctypes.c_void_p(FT.ctypes.data),
            ctypes.c_void_p(CT.ctypes.data),
            ctypes.byref(self._watch),
            ctypes.c_void_p(self._iw.ctypes.data),
            ctypes.c_void_p(self._w.ctypes.data),
            ctypes.byref(self._failure),
        )
        return int(done), int(self._failure.value)


def _drawn_noise(
    sensors: SensorModel, n_steps: int, n_joints: int
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The encoder noise of every step, (n_steps, joints) for the angles and the rates (None
    where there is none): Sensors.read draws per step the angles' then the rates', which is
    one draw of both side by side."""
    q_sigma, v_sigma = sensors.joint_noise, sensors.joint_rate_noise
    if q_sigma == 0 and v_sigma == 0:
        return None, None
    width = n_joints * ((q_sigma > 0) + (v_sigma > 0))
    z = np.random.default_rng(sensors.seed).standard_normal((n_steps, width))
    q = np.ascontiguousarray(q_sigma * z[:, :n_joints]) if q_sigma > 0 else None
    v = np.ascontiguousarray(v_sigma * z[:, width - n_joints :]) if v_sigma > 0 else None
    return q, v
