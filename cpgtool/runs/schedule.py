"""Switching schedules: which motion of a library the CPG tracks when, with which gains.

TOML format (paths relative to the schedule file; see ``docs/schedule_format.md``)::

    library = "../libraries/iiwa.h5"
    duration = 120.0                # s
    sample_rate = 100.0             # Hz, output grid
    method = "cvodes"               # or "rk4" (fixed step, dt = 1 / step_rate), or "dopri5"
    [cpg]
    B = 15.0                        # a number, or one per joint
    K = 10.0
    D = 25.0
    gamma = 10.0
    # p = 20                        # optional: eq. (17) instead of eq. (11)
    [initial]
    motion = "vertical_circle_center"   # at rest on a motion's posture at phase phi (0) ...
    # y = [...]; ydot = [...]; phi = 0  # ... or an explicit robot state (rad, rad/s)
    [switching]                     # optional: how every switch is made
    blend = 5.0                     # s: the target moves in over this time (0: instantaneous)
    align = false                   # choose each periodic motion's entry phase from the state
    [[segment]]
    start = 0.0
    motion = "horizontal_circle"
    period = 10.0                   # s; omit for the nominal period (or a posture)
    # blend = 3.0; align = true     # per segment, over [switching]
    [plant]                         # optional: the closed-loop run (docs/closed_loop.md)
    timestep = 0.001                # s
    kp = [2500, 2500, 1500, 2500, 2500, 1500]   # or bandwidth = 5.0 (Hz)
    kd = [150, 150, 20, 150, 150, 20]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.initial_state import state_from_robot
from cpgtool.core.motion import Motion
from cpgtool.core.oscillator import Blend
from cpgtool.core.reference_timeline import Segment
from cpgtool.engine.integrator import METHODS
from cpgtool.files.fields import Fields
from cpgtool.files.input_files import file_sha256, read_toml, resolved
from cpgtool.library.robot_kinds import kind_hook
from cpgtool.library.store import MotionLibrary
from cpgtool.plant.settings import PlantSettings
from cpgtool.runs.comparison_settings import ComparisonSettings
from cpgtool.runs.planned_transitions import place_transitions

#: Documented ranges of a schedule's numbers (docs/schedule_format.md), checked before any work.
MAX_DURATION = 1e6  # s
MAX_SAMPLE_RATE = 1e5  # Hz
MAX_STEP_RATE = 1e7  # Hz (RK4)
MAX_SAMPLES = 5e6  # duration x sample_rate: the rows of trajectory.csv
TOLERANCE_RANGE = (1e-14, 1e-2)  # rtol and atol of CVODES
MAX_BLEND = 600.0  # s, a switch's blend time
#: The wall-clock budget of one run (s): ``time_budget``, default and range.
TIME_BUDGET, TIME_BUDGET_RANGE = 3600.0, (1.0, 1e7)
#: Above this estimated time (s) a run needs ``--yes``.
CONFIRM_SECONDS = 600.0
#: What the estimate assumes (measured on a 2-core machine, cpgtool 0.1): one RK4 step of
#: the guarded stepper, one output sample of CVODES on a non-stiff motion.
RK4_STEP_SECONDS, CVODES_SAMPLE_SECONDS = 15e-6, 3e-4

TOP_KEYS = {
    "library",
    "duration",
    "sample_rate",
    "method",
    "rtol",
    "atol",
    "step_rate",
    "title",
    "cpg",
    "initial",
    "segment",
    "convergence_tolerance",
    "clip_margin",
    "comparison",
    "switching",
    "plant",
    "time_budget",
}


@dataclass
class Schedule:
    """A run of the CPG: a library, gains, an initial state and segments."""

    library: MotionLibrary
    gains: Gains
    segments: list[Segment]
    x0: np.ndarray
    duration: float
    sample_rate: float = 100.0
    method: str = "cvodes"
    rtol: float = 1e-10
    atol: float = 1e-10
    step_rate: float = 1000.0
    title: str = ""
    convergence_tolerance: float = 1e-3
    path: Path | None = None
    library_path: Path | None = None
    initial: dict = field(default_factory=dict)
    text: str = ""
    comparison: ComparisonSettings | None = None
    plant: PlantSettings = field(default_factory=PlantSettings)
    time_budget: float = TIME_BUDGET

    def estimated_seconds(self) -> float:
        """A rough wall-clock estimate of the run, known before it starts: RK4 steps or
        CVODES output samples times their measured cost (a stiff eq. (17) run can take
        longer: the time budget catches it)."""
        if self.method == "rk4":
            return self.duration * self.step_rate * RK4_STEP_SECONDS
        return self.duration * self.sample_rate * CVODES_SAMPLE_SECONDS

    def check_cost(self, confirmed: bool = False) -> None:
        """Refuse, before any work, a run whose estimate passes its time budget, or passes
        :data:`CONFIRM_SECONDS` without ``confirmed`` (``--yes``)."""
        estimate = self.estimated_seconds()
        where = str(self.path) if self.path else None
        what = (
            f"{self.duration * self.step_rate:.3g} RK4 steps"
            if self.method == "rk4"
            else f"{self.duration * self.sample_rate:.3g} CVODES samples"
        )
        if estimate > self.time_budget:
            raise CpgtoolError(
                f"{what}, estimated {estimate:.3g} s, more than the run's "
                f"budget of {self.time_budget:g} s (raise time_budget, or "
                "shorten the run)",
                file=where,
                field="time_budget",
            )
        if estimate > CONFIRM_SECONDS and not confirmed:
            raise CpgtoolError(
                f"{what}, estimated {estimate / 60:.3g} min: give --yes to "
                f"run more than {CONFIRM_SECONDS / 60:g} min",
                file=where,
                field="duration",
            )

    @property
    def times(self) -> np.ndarray:
        n = int(round(self.duration * self.sample_rate))
        return np.arange(n + 1) / self.sample_rate

    def blends(self) -> list[tuple[int, Blend]]:
        """Every blended switch (segment index, blend): from the previous segment's motion,
        or into the first segment from the posture the initial state is at, entered at the
        cycle fraction (shift 0: an aligned switch's shift is chosen from the state when it
        is integrated)."""
        lim = self.library.limits
        out = []
        for i, seg in enumerate(self.segments):
            if seg.blend <= 0:
                continue
            if i == 0:
                posture = lim.center + lim.half_range * np.tanh(self.x0[: lim.n])
                source, period = Motion.constant("initial posture", posture), None
            else:
                source, period = self.segments[i - 1].motion, self.segments[i - 1].period
            blend = Blend(
                source, period, seg.motion, seg.period, seg.blend, 0.0, None, seg.tempo_with_shape
            )
            out.append((i, blend))
        return out

    def input_hashes(self) -> dict[str, str]:
        out = {}
        if self.path is not None:
            out[str(self.path)] = file_sha256(self.path, "toml")
        if self.library_path is not None:
            out[str(self.library_path)] = file_sha256(self.library_path, "hdf5")
        return out

    @classmethod
    def load(cls, path: str | Path, *, library: MotionLibrary | None = None) -> Schedule:
        """A schedule file, every table checked (unknown keys refused) before anything runs;
        ``library``: the motion library to use instead of the one the file names."""
        path = Path(path)
        table, text = read_toml(path)
        f = Fields(table, path)
        f.reject_unknown(TOP_KEYS)
        lib_path = None
        if library is None:
            library, lib_path = _library_of(f, path)
        n = library.limits.n
        duration = f.number("duration", positive=True, maximum=MAX_DURATION)
        gains = _gains_of(f, n, path, library.limits.acceleration)
        segments, wanted, commands = _segments_of(f, library, duration, path)
        x0, initial = _initial_state_of(f, library, path, gains.a_max)
        if any(wanted) or any(c is not None for c in commands):
            lim = library.limits
            segments = place_transitions(
                segments,
                wanted,
                list(library),
                float(x0[-1]),
                lim.output(x0[: lim.n], x0[lim.n : 2 * lim.n])[0],  # as the first switch sees it
                lim,
                path,
                commands,
            )
            if segments[-1].blend_end >= duration:
                raise CpgtoolError(
                    f"the last change of gait ends at {segments[-1].blend_end:g} s, after the end "
                    f"({duration:g} s)",
                    file=str(path),
                    field="duration",
                )
        sample_rate = f.number("sample_rate", 100.0, positive=True, maximum=MAX_SAMPLE_RATE)
        if duration * sample_rate > MAX_SAMPLES:
            raise f.error(
                f"{duration:g} s at {sample_rate:g} Hz is {duration * sample_rate:.3g} "
                f"samples, more than the {MAX_SAMPLES:g} a run may hold",
                "sample_rate",
            )
        step_rate = f.number("step_rate", 1000.0, positive=True, maximum=MAX_STEP_RATE)
        method = f.string("method", "cvodes")
        if method not in METHODS:
            raise f.error(f"unknown method {method!r} ({', '.join(METHODS)})", "method")
        return cls(
            library=library,
            gains=gains,
            segments=segments,
            x0=x0,
            duration=duration,
            sample_rate=sample_rate,
            method=method,
            rtol=f.number("rtol", 1e-10, minimum=TOLERANCE_RANGE[0], maximum=TOLERANCE_RANGE[1]),
            atol=f.number("atol", 1e-10, minimum=TOLERANCE_RANGE[0], maximum=TOLERANCE_RANGE[1]),
            step_rate=step_rate,
            title=f.string("title", ""),
            convergence_tolerance=f.number(
                "convergence_tolerance", 1e-3, positive=True, maximum=1.0
            ),
            path=resolved(path),
            library_path=lib_path,
            initial=initial,
            text=text,
            comparison=(
                ComparisonSettings.from_fields(
                    f.subtable("comparison"),
                    duration=duration,
                    library_kind=library.kind,
                    library_name=library.name,
                )
                if f.has("comparison")
                else None
            ),
            time_budget=f.number(
                "time_budget",
                TIME_BUDGET,
                minimum=TIME_BUDGET_RANGE[0],
                maximum=TIME_BUDGET_RANGE[1],
            ),
            plant=PlantSettings.from_fields(f.subtable("plant") if f.has("plant") else None, n),
        )


def _library_of(f: Fields, path: Path) -> tuple[MotionLibrary, Path]:
    """The library the schedule names (relative to the schedule's folder), and its path."""
    lib_path = resolved(path.parent / f.string("library"))
    try:
        return MotionLibrary.load(lib_path), lib_path
    except CpgtoolError as err:
        raise CpgtoolError(
            f"library {lib_path}: {err.one_line()}", file=str(path), field="library"
        ) from None


def _gains_of(f: Fields, n: int, path: Path, library_acceleration=None) -> Gains:
    """``[cpg]``: B, K, D (one for all joints or one per joint), gamma and p, A3.2 checked;
    a_max (rad/s^2, one or per joint, or "library": the library's acceleration limits)
    selects the bounded-acceleration variant."""
    cpg = f.subtable("cpg")
    cpg.reject_unknown({"B", "K", "D", "gamma", "p", "a_max"})
    a_max = None
    if cpg.has("a_max") and isinstance(cpg.table["a_max"], str):
        if cpg.string("a_max") != "library":
            raise cpg.error('expected a number, one per joint, or "library"', "a_max")
        if library_acceleration is None:
            raise cpg.error(
                "the library has no acceleration limits (build it from a recipe with "
                "acceleration_limit_deg, or a limits file with max_acceleration)",
                "a_max",
            )
        a_max = library_acceleration
    try:
        gains = Gains(
            cpg.vector("B", n, allow_scalar=True),
            cpg.vector("K", n, allow_scalar=True),
            cpg.vector("D", n, allow_scalar=True),
            cpg.number("gamma", minimum=0.0),
            cpg.number("p", None, positive=True) if cpg.has("p") else None,
            a_max=(
                a_max
                if a_max is not None or not cpg.has("a_max")
                else cpg.vector("a_max", n, allow_scalar=True)
            ),
        )
        gains.check()
    except CpgtoolError as err:
        if err.file:
            raise
        raise CpgtoolError(err.message, file=str(path), field=err.field) from None
    return gains


def _segments_of(
    f: Fields, library: MotionLibrary, duration: float, path: Path
) -> tuple[list[Segment], list[bool], list]:
    """``[switching]`` and the ``[[segment]]`` tables: motions of the library, starts that
    increase from 0 and end before ``duration``, blends that end before the next switch; and
    which segments change through a transition, and the commanded gaits of a family
    (``motion = {step_length, step_time}``), both placed by :func:`place_transitions`."""
    blend, align, transition = 0.0, False, False
    if f.has("switching"):
        sw = f.subtable("switching")
        sw.reject_unknown({"blend", "align", "transition"})
        blend = sw.number("blend", 0.0, minimum=0.0, maximum=MAX_BLEND)
        align = sw.boolean("align", False)
        transition = sw.boolean("transition", False)
    segments: list[Segment] = []
    wanted: list[bool] = []
    commands: list = []
    for seg in f.tables("segment"):
        seg.reject_unknown({"start", "motion", "period", "blend", "align", "transition"})
        if isinstance(seg.raw("motion"), dict):
            segments.append(_commanded_gait(seg, library, path, commands))
            wanted.append(False)
            continue
        commands.append(None)
        name = seg.string("motion")
        if name not in library:
            raise seg.error(
                f"unknown motion {name!r} (library has: {', '.join(library.names)})", "motion"
            )
        motion = library[name]
        period = seg.number("period", None, positive=True) if seg.has("period") else None
        if period is not None and motion.is_constant:
            raise seg.error(f"{name} is a posture: it has no period", "period")
        segments.append(
            Segment(
                seg.number("start", minimum=0.0),
                motion,
                period,
                seg.number("blend", blend, minimum=0.0, maximum=MAX_BLEND),
                seg.boolean("align", align),
            )
        )
        wanted.append(seg.boolean("transition", transition))
    for i, (a, b) in enumerate(zip(segments, segments[1:], strict=False)):
        if not b.start > a.start:
            raise CpgtoolError(
                f"starts must increase ({a.start} then {b.start})",
                file=str(path),
                field=f"segment[{i + 1}].start",
            )
        if a.blend_end > b.start:
            raise CpgtoolError(
                f"the blend ends at {a.blend_end:g} s, after the next switch ({b.start:g} s)",
                file=str(path),
                field=f"segment[{i}].blend",
            )
    if segments[0].start != 0.0:
        raise CpgtoolError(
            "the first segment must start at 0", file=str(path), field="segment[0].start"
        )
    if segments[-1].start >= duration:
        raise CpgtoolError(
            f"starts at {segments[-1].start} s, after the end ({duration} s)",
            file=str(path),
            field=f"segment[{len(segments) - 1}].start",
        )
    return segments, wanted, commands


def _commanded_gait(seg: Fields, library: MotionLibrary, path: Path, commands: list) -> Segment:
    """``motion = {...}``: a motion the library's robot kind plans from a command (for a
    biped's gait family ``{step_length = L, step_time = T}``: the member at (L, T), reached
    from the previous gait by swing blends), through its ``commanded_motion`` hook
    (:mod:`cpgtool.library.robot_kinds`)."""
    commanded = kind_hook(library.kind, "commanded_motion")
    if commanded is None:
        raise seg.error(
            f"library {library.name!r} ({library.kind}) plans no motion from a table: name one "
            "of its motions",
            "motion",
        )
    for key in ("period", "blend", "align", "transition"):
        if seg.has(key):
            raise seg.error(
                f"a commanded motion (a gait family's member) is reached by its planner's swing "
                f"blends: it takes no {key}",
                key,
            )
    planner, command, motion = commanded(seg.subtable("motion"), library)
    commands.append((planner, command))
    return Segment(seg.number("start", minimum=0.0), motion)


def _initial_state_of(
    f: Fields, library: MotionLibrary, path: Path, a_max=None
) -> tuple[np.ndarray, dict[str, object]]:
    """``[initial]``: a motion at a phase, or a state (y, ydot); the oscillator state x0 and
    what the schedule said (for the provenance)."""
    n = library.limits.n
    init = f.subtable("initial")
    init.reject_unknown({"motion", "phase", "y", "ydot", "phi"})
    clip = f.number("clip_margin", None, positive=True)
    if clip is not None and clip >= 1:  # a fraction of the half-range, in (0, 1)
        raise f.error(f"must be below 1, got {clip:g}", "clip_margin")
    phi0 = init.number("phi", 0.0, minimum=-MAX_DURATION, maximum=MAX_DURATION)
    state_keys = [k for k in ("y", "ydot") if init.has(k)]
    if init.has("motion") and state_keys:
        raise init.error(
            "give a motion (with its phase) or a state (y, ydot), not both", state_keys[0]
        )
    if init.has("phase") and not init.has("motion"):
        raise init.error("a phase belongs to an initial motion", "phase")
    try:
        if init.has("motion"):
            name = init.string("motion")
            if name not in library:
                raise init.error(f"unknown motion {name!r}", "motion")
            q, _, _ = library[name].evaluate([init.number("phase", 0.0)])
            y0, v0 = q[0], np.zeros(n)
            initial: dict[str, object] = {"motion": name}
        else:
            y0, v0 = init.vector("y", n), init.vector("ydot", n, np.zeros(n).tolist())
            initial = {"y": y0.tolist(), "ydot": v0.tolist()}
        x0 = state_from_robot(y0, v0, library.limits, phi0, clip_margin=clip, a_max=a_max)
    except CpgtoolError as err:
        if err.file:
            raise
        raise CpgtoolError(err.message, file=str(path), field=err.field) from None
    return x0, initial
