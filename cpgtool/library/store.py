"""Motion libraries in self-describing HDF5 files.

Schema, format version 1 (documented in ``docs/library_format.md``)::

    /                       attrs: format, format_version, name, robot, description, units (JSON),
                                   series (the Fourier convention), recipe (TOML text),
                                   recipe_sha256, software (JSON versions)
    /joints/names           joint names (strings), library order
    /joints/lower, upper    position bounds, rad            attrs: units
    /joints/velocity_limit  speed limits, rad/s             attrs: units
    /joints/acceleration_limit  (optional) rad/s^2          attrs: units
    /joints/kinds           "revolute" or "prismatic" per joint, only where one is
                            prismatic (its bounds in m, its speed limit in m/s)
    /motions/<name>         attrs: kind ("fourier" | "constant"), nominal_period (s, NaN for
                                   a posture), n_harmonics, index (library order), description,
                                   provenance (JSON: how it was made, solver status, errors)
        a0 (n), a (n, H), b (n, H)                  Fourier coefficients, rad
        preview/phase (N), q, dq, ddq (N, n)        the series sampled over one nominal period
        condition16/margin (n), phase (n)            worst margin of (16) per joint and where,
                                                     at the nominal period; attrs: holds, period
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cpgtool.core.conditions import check_motion
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.limits import JointLimits
from cpgtool.core.motion import CONSTANT, FOURIER, Motion
from cpgtool.core.names import check_name, check_names
from cpgtool.files.atomic_files import atomic_path
from cpgtool.files.hdf5_integrity import (
    check_structure,
    dataset_digest,
    parsed_in_a_child,
    sealed_hdf5_bytes,
    stamp_attributes,
    strings_digest,
    verify,
)
from cpgtool.files.input_files import check_input_file, resolved
from cpgtool.library.robot_kinds import kind_of_builder

FORMAT = "cpgtool.motion_library"
FORMAT_VERSION = 1
PREVIEW_SAMPLES = 200
UNITS = {
    "position": "rad",
    "velocity": "rad/s",
    "acceleration": "rad/s^2",
    "time": "s",
    "phase": "s",
}
SERIES = (
    "f(phi) = a0 + sum_{k=1..H} a_k cos(2 pi k phi / T) + b_k sin(2 pi k phi / T), "
    "phi in s; played with period T (nominal T_n unless a schedule says otherwise)"
)


def software_versions() -> dict[str, str]:
    import casadi
    import h5py
    import pinocchio

    from cpgtool.core.version import __version__

    return {
        "cpgtool": __version__,
        "casadi": getattr(casadi, "__version__", "?"),
        "pinocchio": pinocchio.__version__,
        "numpy": np.__version__,
        "h5py": h5py.__version__,
        "python": platform.python_version(),
    }


def canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=_jsonable)


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


#: The sizes a library may have (``docs/library_format.md#sizes``), checked when one is made
#: and when one is read, before an array is: at least one and at most MAX_MOTIONS motions, at
#: most MAX_JOINTS joints, MAX_HARMONICS harmonics per motion (4096-sample checks keep eight
#: samples on the shortest wave; a recipe builds at most 256) and MAX_PREVIEW_SAMPLES preview
#: samples (cpgtool writes PREVIEW_SAMPLES).
MAX_MOTIONS, MAX_JOINTS, MAX_HARMONICS, MAX_PREVIEW_SAMPLES = 10_000, 256, 512, 100_000
#: The nominal periods a library file may hold (s): float64 evaluates every harmonic there.
PERIOD_RANGE = (1e-6, 1e6)


def _size_problem(what: str, count: int, most: int, least: int = 0) -> str | None:
    if count < least:
        return f"holds no {what}: a library holds at least one"
    if count > most:
        return f"{count} {what}, more than the {most} a library may hold"
    return None


class MotionLibrary:
    """A set of motions for one robot's joints, with their bounds and speed limits."""

    def __init__(
        self,
        name: str,
        robot: str,
        limits: JointLimits,
        motions: Mapping[str, Motion] | list[Motion],
        *,
        description: str = "",
        recipe: str = "",
        metadata: Mapping[str, Any] | None = None,
    ):
        check_name(name, group=True, field="name")
        self.name, self.robot, self.limits = name, robot, limits
        items = list(motions.values()) if isinstance(motions, Mapping) else list(motions)
        for field, problem in (
            ("motions", _size_problem("motions", len(items), MAX_MOTIONS, least=1)),
            ("joints", _size_problem("joints", limits.n, MAX_JOINTS)),
        ):
            if problem:
                raise CpgtoolError(problem, field=field)
        check_names([m.name for m in items], what="motion", group=True, field="motions")
        self._motions: dict[str, Motion] = {}
        for m in items:
            if m.n_joints != limits.n:
                raise CpgtoolError(
                    f"motion has {m.n_joints} joints, the library {limits.n}",
                    field=f"motions/{m.name}",
                )
            problem = _size_problem("harmonics", m.n_harmonics, MAX_HARMONICS)
            if problem:
                raise CpgtoolError(problem, field=f"motions/{m.name}")
            self._motions[m.name] = m
        self.description, self.recipe = description, recipe
        self.metadata = dict(metadata or {})
        #: arm, a registered robot kind (biped) or joints, from the builder its metadata
        #: records (:func:`cpgtool.library.robot_kinds.kind_of_builder`): the one key of every
        #: dispatch
        self.kind: str = kind_of_builder(str(self.metadata.get("builder")))
        #: the file it was read from (set by :meth:`load`)
        self.path: Path | None = None
        #: per motion, the largest difference (rad, rad/s, rad/s^2) between the preview samples
        #: stored in the file and the coefficients evaluated again (filled by :meth:`load`)
        self.preview_error: dict[str, float] = {}

    # -- access -------------------------------------------------------------------------
    def robot_model(self):
        """The pinocchio model of the library's robot, reduced to the library's joints as
        its recipe chose them (the other URDF joints held where the recipe held them)."""
        from cpgtool.robots.shipped import load_model

        joints = self.metadata.get("urdf_joints")
        return load_model(
            self.urdf(), joints=joints, held=self.metadata.get("held_joints") if joints else None
        )

    def urdf(self) -> str:
        """The library's robot: a shipped name, or the path of the URDF it was built from,
        which must still be there (else one line naming the library and that path). A robot
        that is neither (a library made in Python for joints alone) is returned as it is."""
        from cpgtool.robots.shipped import SHIPPED

        path_like = os.path.isabs(self.robot) or self.robot.lower().endswith(".urdf")
        if self.robot in SHIPPED or not path_like or os.path.isfile(self.robot):
            return self.robot
        moved = self._moved_urdf()
        if moved is not None:
            return moved
        raise CpgtoolError(
            f"the robot's URDF {self.robot} is gone (moved or deleted since the library was "
            "built): put it back there, or build the library again",
            file=None if self.path is None else str(self.path),
            field="/@robot",
        )

    def _moved_urdf(self) -> str | None:
        """The URDF where the library and its robot moved together: the path it had relative
        to the library file when that was saved (``urdf_relative``), if the file there is the
        one the library was built from (its SHA-256, where recorded)."""
        from cpgtool.files.input_files import file_sha256

        relative = self.metadata.get("urdf_relative")
        if self.path is None or not isinstance(relative, str):
            return None
        candidate = self.path.parent / relative
        if not candidate.is_file():
            return None
        digest = self.metadata.get("urdf_sha256")
        if digest is not None and file_sha256(candidate, "urdf") != digest:
            return None
        return str(resolved(candidate))

    @property
    def names(self) -> list[str]:
        return list(self._motions)

    def __getitem__(self, name: str) -> Motion:
        try:
            return self._motions[name]
        except KeyError:
            known = ", ".join(self._motions)
            raise CpgtoolError(
                f"unknown motion {name!r} (library has: {known})", field="motion"
            ) from None

    def __contains__(self, name: str) -> bool:
        return name in self._motions

    def __iter__(self) -> Iterator[Motion]:
        return iter(self._motions.values())

    def __len__(self) -> int:
        return len(self._motions)

    @property
    def joint_names(self) -> list[str]:
        return list(self.limits.names)

    @property
    def lower(self) -> np.ndarray:
        return self.limits.lower

    @property
    def upper(self) -> np.ndarray:
        return self.limits.upper

    @property
    def velocity_limit(self) -> np.ndarray:
        return self.limits.velocity

    @property
    def max_harmonics(self) -> int:
        return max((m.n_harmonics for m in self), default=0)

    # -- files --------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the library atomically (a temporary file renamed into place). A robot given
        by its URDF's path is recorded relative to the library file too (``urdf_relative``),
        so that a folder holding both can be moved."""
        path = Path(path)
        from cpgtool.robots.shipped import SHIPPED

        if self.robot not in SHIPPED and os.path.isabs(self.robot):
            self.metadata["urdf_relative"] = os.path.relpath(
                self.robot, os.path.dirname(os.path.abspath(path))
            )
        data = sealed_hdf5_bytes(self._write, libver=("earliest", "v110"), track_order=True)
        with atomic_path(path) as tmp:
            tmp.write_bytes(data)
        return path

    def _write(self, h5) -> None:
        def dset(group, name, data, **attrs):
            data = np.asarray(data, dtype=float)
            d = group.create_dataset(name, data=data, track_times=False)
            for k, v in attrs.items():
                d.attrs[k] = v
            d.attrs["sha256"] = dataset_digest(data)
            return d

        root = h5.attrs
        root["format"] = FORMAT
        root["format_version"] = FORMAT_VERSION
        root["name"] = self.name
        root["robot"] = self.robot
        root["description"] = self.description
        root["units"] = canonical_json(UNITS)
        root["series"] = SERIES
        root["recipe"] = self.recipe
        root["recipe_sha256"] = hashlib.sha256(self.recipe.encode()).hexdigest()
        root["software"] = canonical_json(self.metadata.get("software", software_versions()))
        root["metadata"] = canonical_json(
            {k: v for k, v in self.metadata.items() if k != "software"}
        )
        joints = h5.create_group("joints", track_order=True)
        names = joints.create_dataset(
            "names",
            data=np.array(self.joint_names, dtype=object),
            dtype=_str_dtype(),
            track_times=False,
        )
        names.attrs["sha256"] = strings_digest(self.joint_names)
        mixed = bool(self.limits.prismatic.any())
        rad = "rad (m where /joints/kinds is prismatic)" if mixed else "rad"
        dset(joints, "lower", self.lower, units=rad)
        dset(joints, "upper", self.upper, units=rad)
        speed = "rad/s (m/s where /joints/kinds is prismatic)" if mixed else "rad/s"
        dset(joints, "velocity_limit", self.velocity_limit, units=speed)
        if self.limits.acceleration is not None:  # left out otherwise: older files unchanged
            acc = "rad/s^2 (m/s^2 where /joints/kinds is prismatic)" if mixed else "rad/s^2"
            dset(joints, "acceleration_limit", self.limits.acceleration, units=acc)
        if mixed:
            kinds = joints.create_dataset(
                "kinds",
                data=np.array(self.limits.kinds, dtype=object),
                dtype=_str_dtype(),
                track_times=False,
            )
            kinds.attrs["sha256"] = strings_digest(list(self.limits.kinds))
        motions = h5.create_group("motions", track_order=True)
        for index, m in enumerate(self):
            g = motions.create_group(m.name, track_order=True)
            g.attrs["kind"] = m.kind
            g.attrs["nominal_period"] = np.nan if m.nominal_period is None else m.nominal_period
            g.attrs["n_harmonics"] = m.n_harmonics
            g.attrs["index"] = index
            g.attrs["description"] = str(m.metadata.get("description", ""))
            g.attrs["provenance"] = canonical_json(
                {k: v for k, v in m.metadata.items() if k != "description"}
            )
            dset(g, "a0", m.a0, units="rad")
            dset(g, "a", m.a, units="rad")
            dset(g, "b", m.b, units="rad")
            pv = g.create_group("preview", track_order=True)
            phase = m.phase_grid(PREVIEW_SAMPLES)
            f, df, ddf = m.evaluate(phase)
            dset(pv, "phase", phase, units="s")
            dset(pv, "q", f, units="rad")
            dset(pv, "dq", df, units="rad/s")
            dset(pv, "ddq", ddf, units="rad/s^2")
            report = check_motion(m, self.limits)
            c16 = g.create_group("condition16", track_order=True)
            c16.attrs["holds"] = bool(report.condition16)
            c16.attrs["period"] = np.nan if report.period is None else report.period
            c16.attrs["definition"] = "m = 1 - ((f - y_avg)/dy)^2 - |f'|/dv, >= 0 where (16) holds"
            dset(c16, "margin", [j.condition16_margin for j in report.joints])
            dset(c16, "phase", [j.condition16_phase for j in report.joints], units="s")
        stamp_attributes(h5)

    @classmethod
    def load(cls, path: str | Path, *, check_previews: bool = False) -> MotionLibrary:
        """Read and check a library file; faults name the file and the field. With
        ``check_previews`` (what ``validate`` does) also evaluate every motion at its stored
        preview phases into :attr:`preview_error`."""
        import h5py

        path = Path(path)
        check_input_file(path, "hdf5")
        sealed = verify(path)
        if not sealed:  # nothing vouched for these bytes before HDF5 parses them
            parsed_in_a_child(path, lambda: cls._check_unsealed(path, check_previews))
        try:
            h5 = h5py.File(path, "r")
        except OSError as err:
            raise CpgtoolError(f"not an HDF5 file ({err})", file=str(path)) from None
        try:
            with h5:
                check_structure(h5, LIBRARY_SCHEMA, sealed=sealed)
                lib = cls._read(h5, check_previews)
                lib.path = resolved(path)
                return lib
        except CpgtoolError as err:
            raise err.located(file=str(path)) from None
        except (
            KeyError,
            ValueError,
            TypeError,
            AttributeError,
            OSError,
            RuntimeError,
            json.JSONDecodeError,
            RecursionError,
        ) as err:
            raise CpgtoolError(
                f"damaged or malformed library ({' '.join(str(err).split())})", file=str(path)
            ) from None

    @classmethod
    def _check_unsealed(cls, path: Path, check_previews: bool) -> None:
        import h5py

        with h5py.File(path, "r") as h5:
            check_structure(h5, LIBRARY_SCHEMA, sealed=False)
            cls._read(h5, check_previews)

    @classmethod
    def _read(cls, h5, check_previews: bool) -> MotionLibrary:
        import h5py

        def attr(obj, key, where):
            if key not in obj.attrs:
                raise CpgtoolError("missing attribute", field=f"{where}@{key}")
            v = obj.attrs[key]
            return v.decode() if isinstance(v, bytes) else v

        def text(obj, key, where) -> str:
            v = attr(obj, key, where)
            if not isinstance(v, str):
                raise CpgtoolError(f"expected text, got {v!r:.60}", field=f"{where}@{key}")
            return v

        def number(obj, key, where) -> float:
            v = attr(obj, key, where)
            if isinstance(v, np.ndarray) and v.shape == ():
                v = v.item()
            if isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.number):
                raise CpgtoolError(f"expected a number, got {v!r:.60}", field=f"{where}@{key}")
            return float(v)

        def table(obj, key, where) -> dict:
            raw = text(obj, key, where) if key in obj.attrs else ""
            try:
                v = json.loads(raw or "{}")
            except (json.JSONDecodeError, RecursionError):
                raise CpgtoolError("expected a JSON object", field=f"{where}@{key}") from None
            if not isinstance(v, dict):
                raise CpgtoolError("expected a JSON object", field=f"{where}@{key}")
            return v

        def index(item) -> float:
            name, g = item
            return number(g, "index", f"/motions/{name}") if "index" in g.attrs else 0.0

        def array(group, key, where, ndim):
            v = read_dataset(group, key, where)
            if v.ndim != ndim:
                raise CpgtoolError(
                    f"expected {ndim} dimension(s), got {v.ndim}", field=f"{where}/{key}"
                )
            if not np.all(np.isfinite(v)):
                raise CpgtoolError("contains NaN or inf", field=f"{where}/{key}")
            return v

        if text(h5, "format", "/") != FORMAT:
            raise CpgtoolError(
                f"not a cpgtool motion library (format {h5.attrs['format']!r})", field="/@format"
            )
        version = number(h5, "format_version", "/")
        if version != FORMAT_VERSION:
            raise CpgtoolError(
                f"format version {version:g} is not supported (this cpgtool reads "
                f"{FORMAT_VERSION})",
                field="/@format_version",
            )
        if "joints" not in h5:
            raise CpgtoolError("missing group", field="/joints")
        j = h5["joints"]
        if "names" not in j:
            raise CpgtoolError("missing dataset", field="/joints/names")
        _check_size(j, "names", (("joints", MAX_JOINTS),), "/joints")
        if getattr(j["names"], "shape", None) == (0,):
            raise CpgtoolError(
                "holds no joints: a library drives one at least", field="/joints/names"
            )
        names = [n.decode() if isinstance(n, bytes) else str(n) for n in j["names"][()]]
        if "sha256" in j["names"].attrs and str(
            _text(j["names"].attrs["sha256"])
        ) != strings_digest(names):
            raise CpgtoolError(
                "does not match its stored SHA-256: the file is damaged", field="/joints/names"
            )
        if (
            attr(h5, "recipe_sha256", "/")
            != hashlib.sha256(str(attr(h5, "recipe", "/")).encode()).hexdigest()
        ):
            raise CpgtoolError(
                "does not match the recipe stored with it: the file is damaged",
                field="/@recipe_sha256",
            )
        lower, upper = array(j, "lower", "/joints", 1), array(j, "upper", "/joints", 1)
        velocity = array(j, "velocity_limit", "/joints", 1)
        acceleration = (
            array(j, "acceleration_limit", "/joints", 1) if "acceleration_limit" in j else None
        )
        kinds = None
        if "kinds" in j:
            kinds = [k.decode() if isinstance(k, bytes) else str(k) for k in j["kinds"][()]]
            if str(_text(j["kinds"].attrs.get("sha256", ""))) != strings_digest(kinds):
                raise CpgtoolError(
                    "does not match its stored SHA-256: the file is damaged", field="/joints/kinds"
                )
        try:
            limits = JointLimits(lower, upper, velocity, names, kinds, acceleration)
        except CpgtoolError as err:
            raise CpgtoolError(err.message, field=f"/joints/{err.field}") from None
        if "motions" not in h5:
            raise CpgtoolError("missing group", field="/motions")
        problem = _size_problem("motions", len(h5["motions"]), MAX_MOTIONS, least=1)
        if problem:
            raise CpgtoolError(problem, field="/motions")
        motions = []
        preview_error: dict[str, float] = {}
        groups = sorted(h5["motions"].items(), key=index)
        for name, g in groups:
            where = f"/motions/{name}"
            for key in ("a", "b"):
                _check_size(g, key, ((None, 0), ("harmonics", MAX_HARMONICS)), where)
            preview_link = g.get("preview", getlink=True)
            if check_previews and isinstance(preview_link, h5py.HardLink):
                for key in ("phase", "q", "dq", "ddq"):
                    _check_size(
                        g["preview"], key, (("samples", MAX_PREVIEW_SAMPLES),), f"{where}/preview"
                    )
            kind = text(g, "kind", where)
            period = number(g, "nominal_period", where)
            if kind == FOURIER and not PERIOD_RANGE[0] <= period <= PERIOD_RANGE[1]:
                raise CpgtoolError(
                    f"must be in [{PERIOD_RANGE[0]:g}, {PERIOD_RANGE[1]:g}] s, got {period:g}",
                    field=f"{where}@nominal_period",
                )
            meta = table(g, "provenance", where)
            desc = text(g, "description", where) if "description" in g.attrs else ""
            if desc:
                meta["description"] = desc
            a0 = array(g, "a0", where, 1)
            a, b = array(g, "a", where, 2), array(g, "b", where, 2)
            if a0.size != limits.n or a.shape[0] != limits.n or a.shape != b.shape:
                raise CpgtoolError(
                    f"coefficients do not match the {limits.n} joints", field=f"{where}/a"
                )
            try:
                if kind == FOURIER:
                    m = Motion.fourier(name, period, a0, a, b, meta)
                elif kind == CONSTANT:
                    m = Motion.constant(name, a0, meta)
                else:
                    raise CpgtoolError(f"unknown kind {kind!r}", field=f"{where}@kind")
            except CpgtoolError as err:
                raise CpgtoolError(err.message, field=f"{where}") from None
            motions.append(m)
            if check_previews and "preview" in g:
                preview_error[name] = _preview_error(m, g["preview"], f"{where}/preview")
        meta = table(h5, "metadata", "/")
        meta["software"] = table(h5, "software", "/")
        lib = cls(
            text(h5, "name", "/"),
            text(h5, "robot", "/"),
            limits,
            motions,
            description=str(attr(h5, "description", "/")),
            recipe=str(attr(h5, "recipe", "/")),
            metadata=meta,
        )
        lib.preview_error = preview_error
        return lib


#: What a library file holds (``docs/library_format.md``): for each kind of object, its
#: attributes and members; ``*`` is any motion name. Anything else is refused.
_DATA_ATTRS = {"units", "sha256"}
LIBRARY_SCHEMA = {
    "/": (
        {
            "format",
            "format_version",
            "name",
            "robot",
            "description",
            "units",
            "series",
            "recipe",
            "recipe_sha256",
            "software",
            "metadata",
        },
        {"joints", "motions"},
    ),
    "/joints": (
        set(),
        {"names", "lower", "upper", "velocity_limit", "acceleration_limit", "kinds"},
    ),
    "/joints/*": (_DATA_ATTRS, None),
    "/motions": (set(), {"*"}),
    "/motions/*": (
        {"kind", "nominal_period", "n_harmonics", "index", "description", "provenance"},
        {"a0", "a", "b", "preview", "condition16"},
    ),
    "/motions/*/preview": (set(), {"phase", "q", "dq", "ddq"}),
    "/motions/*/condition16": ({"holds", "period", "definition"}, {"margin", "phase"}),
    "/motions/*/*": (_DATA_ATTRS, None),
    "/motions/*/*/*": (_DATA_ATTRS, None),
}


def _text(v):
    return v.decode() if isinstance(v, bytes) else v


def _check_size(group, key: str, bounds: tuple[tuple[str | None, int], ...], where: str) -> None:
    """Refuse, from its shape alone (nothing read), a dataset ``where/key`` with more entries
    along an axis than ``bounds`` allows: (what the axis counts, its largest size) per axis,
    None where the axis is left to the other checks. Anything but a dataset behind a hard
    link is left to :func:`read_dataset` to refuse."""
    import h5py

    if not isinstance(group.get(key, getlink=True), h5py.HardLink):
        return
    shape = getattr(group[key], "shape", None) or ()
    for size, (what, most) in zip(shape, bounds, strict=False):
        problem = None if what is None else _size_problem(what, int(size), most)
        if problem:
            raise CpgtoolError(problem, field=f"{where}/{key}")


def read_dataset(group, key: str, where: str) -> np.ndarray:
    """A float dataset ``where/key``, refused (located) if missing, behind a soft or external
    link, unreadable, or not matching the SHA-256 stored when it was written."""
    import h5py

    field = f"{where}/{key}"
    link = group.get(key, getlink=True)
    if link is None:
        raise CpgtoolError("missing dataset", field=field)
    if not isinstance(link, h5py.HardLink):
        raise CpgtoolError(f"is a {type(link).__name__}, expected a dataset", field=field)
    try:
        obj = group[key]
        if not isinstance(obj, h5py.Dataset):
            raise CpgtoolError("is a group, expected a dataset", field=field)
        v = np.asarray(obj[()], dtype=float)
        stored = obj.attrs.get("sha256")
    except (OSError, RuntimeError, KeyError, ValueError, TypeError) as err:
        raise CpgtoolError(f"cannot be read ({' '.join(str(err).split())})", field=field) from None
    if stored is not None:
        stored = stored.decode() if isinstance(stored, bytes) else str(stored)
        if stored != dataset_digest(v):
            raise CpgtoolError(
                "does not match its stored SHA-256: the file is damaged", field=field
            )
    return v


def _preview_error(motion: Motion, group, where: str) -> float:
    """max |stored preview - motion evaluated at the stored phases| over q, dq and ddq."""
    phase = read_dataset(group, "phase", where)
    f, df, ddf = motion.evaluate(phase)
    worst = 0.0
    for key, value in (("q", f), ("dq", df), ("ddq", ddf)):
        stored = read_dataset(group, key, where)
        if stored.shape != value.shape:
            raise CpgtoolError(
                f"shape {stored.shape}, expected {value.shape}", field=f"{where}/{key}"
            )
        worst = max(worst, float(np.abs(stored - value).max(initial=0.0)))
    return worst


def _str_dtype():
    import h5py

    return h5py.string_dtype(encoding="utf-8")
