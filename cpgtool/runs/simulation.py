"""``cpgtool simulate``: run a schedule and write its trajectory, everything, and a summary."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cpgtool.core.blend_check import require_blend_playable
from cpgtool.core.conditions import require_playable
from cpgtool.core.errors import CpgtoolError
from cpgtool.core.gains import Gains
from cpgtool.core.oscillator import VARIANTS, uses_relaxed_psi, variant_for
from cpgtool.core.reference_timeline import ReferenceTimeline
from cpgtool.engine.integrator import Integrator, TimeBudget, Trajectory
from cpgtool.files.atomic_files import atomic_path, write_text
from cpgtool.files.hdf5_integrity import sealed_hdf5_bytes, verify
from cpgtool.files.input_files import check_input_file, read_json, resolved
from cpgtool.files.tables import write_table
from cpgtool.library.store import (
    canonical_json,
    dataset_digest,
    read_dataset,
    software_versions,
)
from cpgtool.runs.convergence import time_to_converge
from cpgtool.runs.schedule import Schedule


@dataclass
class SimulationResult:
    """A simulated schedule: the trajectory plus the desired motion along it."""

    schedule: Schedule
    trajectory: Trajectory
    desired: np.ndarray  # f(phi) of the active motion, (N, n)
    desired_dot: np.ndarray  # f'(phi)

    @property
    def t(self) -> np.ndarray:
        return self.trajectory.t

    @property
    def phi(self) -> np.ndarray:
        return self.trajectory.phi

    @property
    def y(self) -> np.ndarray:
        return self.trajectory.y

    @property
    def ydot(self) -> np.ndarray:
        return self.trajectory.ydot

    @property
    def joint_names(self) -> list[str]:
        return self.schedule.library.joint_names

    def tracking_error(self) -> np.ndarray:
        """max over joints of |y - f(phi)| per sample (rad): distance to the desired orbit."""
        return np.abs(self.y - self.desired).max(axis=1)

    def summary(self) -> pd.DataFrame:
        tr, sched = self.trajectory, self.schedule
        lim = sched.library.limits
        tol = sched.convergence_tolerance
        err = self.tracking_error()
        rows = []
        for i, seg in enumerate(tr.segments):
            idx = np.flatnonzero(tr.segment == i)
            if idx.size == 0:
                continue
            end = tr.segments[i + 1].start if i + 1 < len(tr.segments) else sched.duration
            bd = tr.bound_distance[idx]
            k, j = np.unravel_index(np.argmin(bd), bd.shape)
            ratio = np.abs(tr.ydot[idx]) / lim.velocity
            peak_acc = np.abs(tr.yddot[idx]).max(axis=0)
            a_max = sched.gains.for_joints(lim.n).a_max
            conv = time_to_converge(tr.t[idx], err[idx], tol, seg.start)
            # on the new motion's orbit: converged, and the blend (if any) over
            orbit_err = np.where(tr.t[idx] < seg.blend_end, np.inf, err[idx])
            window = transition_rows(tr.t, idx, seg, end)
            acc = tr.yddot[window]
            jerk = np.abs(np.diff(acc, axis=0)) / np.diff(tr.t[window])[:, None]
            rows.append(
                {
                    "start": seg.start,
                    "end": end,
                    "motion": seg.motion.name,
                    "period": np.nan if seg.played_period is None else seg.played_period,
                    "closest_bound_distance_rad": float(bd.min()),
                    "closest_bound_joint": lim.names[j],
                    "closest_bound_time": float(tr.t[idx[k]]),
                    "peak_speed_ratio": float(ratio.max()),
                    # the speed limit less the peak |ydot| (positive: under the limit)
                    "speed_margin_rad_s": float((lim.velocity - np.abs(tr.ydot[idx])).min()),
                    "peak_acceleration_rad_s2": float(peak_acc.max()),
                    # the bounded-acceleration model's limit, only where there is one
                    **(
                        {}
                        if a_max is None
                        else {"peak_acceleration_ratio": float((peak_acc / a_max).max())}
                    ),
                    "converge_time_s": conv,
                    "convergence_tolerance_rad": tol,
                    "final_tracking_error_rad": float(err[idx[-1]]),
                    "final_phi_minus_t": float(tr.phi[idx[-1]] - tr.t[idx[-1]]),
                    "blend_s": seg.blend,
                    "time_to_orbit_s": time_to_converge(tr.t[idx], orbit_err, tol, seg.start),
                    "transition_peak_yddot_rad_s2": float(np.abs(acc).max()),
                    "transition_peak_jerk_rad_s3": float(jerk.max()) if jerk.size else np.nan,
                }
            )
        return pd.DataFrame(rows)

    def blend_progress_column(self) -> np.ndarray:
        """Per sample, the blend progress sigma in [0, 1) inside a blend, -1 outside."""
        sigma = self.trajectory.blend_progress
        if sigma is None:
            return np.full(self.t.size, -1.0)
        return np.where(np.isfinite(sigma), sigma, -1.0)

    def trajectory_table(self) -> pd.DataFrame:
        cols = {"t": self.t, "phi": self.phi, "motion": self.trajectory.motion_names}
        for j, name in enumerate(self.joint_names):
            cols[name] = self.y[:, j]
            cols[f"{name}_dot"] = self.ydot[:, j]
        return pd.DataFrame(cols)

    def provenance(self, folder: str | Path | None = None) -> dict:
        """What the run was made from; with ``folder`` (where it is written) its inputs also
        by their paths relative to it (``inputs``), so a moved folder finds them."""
        s = self.schedule
        hashes = s.input_hashes()
        return {
            "software": software_versions(),
            "inputs_sha256": hashes,
            **({} if folder is None else {"inputs": recorded_inputs(s, Path(folder), hashes)}),
            "schedule": str(s.path) if s.path else None,
            "library": str(s.library_path) if s.library_path else None,
            "method": s.method,
            "rtol": s.rtol,
            "atol": s.atol,
            "gains": s.gains.to_dict(),
            "variant": self.trajectory.variant,
            "solver_stats": self.trajectory.stats,
            "blends": self.trajectory.blends,
        }

    def write(self, out: str | Path) -> list[Path]:
        """trajectory.csv, summary.csv, run.h5 and provenance.json in ``out`` (atomically);
        the inputs' paths are recorded relative to ``out`` too (a staging folder beside the
        target has the target's relative paths)."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        paths = [
            out / "trajectory.csv",
            out / "summary.csv",
            out / "run.h5",
            out / "provenance.json",
        ]
        write_table(self.trajectory_table(), paths[0])
        write_table(self.summary(), paths[1])
        self._write_h5(paths[2])
        write_text(
            paths[3],
            json.dumps(json.loads(canonical_json(self.provenance(out))), indent=2, sort_keys=True)
            + "\n",
        )
        return paths

    def _write_h5(self, path: Path) -> None:
        data = sealed_hdf5_bytes(self._write_h5_data, libver=("earliest", "v110"), track_order=True)
        with atomic_path(path) as tmp:
            tmp.write_bytes(data)

    def _write_h5_data(self, h5) -> None:
        import h5py

        tr = self.trajectory
        h5.attrs["format"] = "cpgtool.run"
        h5.attrs["format_version"] = 1
        h5.attrs["schedule"] = self.schedule.text
        h5.attrs["provenance"] = canonical_json(self.provenance())
        h5.attrs["units"] = canonical_json(
            {"t": "s", "phi": "s", "y": "rad", "ydot": "rad/s", "yddot": "rad/s^2"}
        )
        h5.create_dataset(
            "joint_names",
            data=np.array(self.joint_names, dtype=object),
            dtype=h5py.string_dtype(),
            track_times=False,
        )
        h5.create_dataset(
            "motion_names",
            data=np.array([s.motion.name for s in tr.segments], dtype=object),
            dtype=h5py.string_dtype(),
            track_times=False,
        )
        arrays = {
            "t": tr.t,
            "x": tr.x,
            "segment": tr.segment,
            "desired": self.desired,
            "desired_dot": self.desired_dot,
            "segment_start": [s.start for s in tr.segments],
            "blend_progress": self.blend_progress_column(),
        }
        arrays.update(tr.outputs)
        for name, value in arrays.items():
            d = h5.create_dataset(name, data=np.asarray(value), track_times=False)
            d.attrs["sha256"] = dataset_digest(np.asarray(value, dtype=float))


#: The transition after a switch reported in summary.csv: the blend and this much after it.
TRANSITION_TAIL = 1.0


def transition_rows(t: np.ndarray, idx: np.ndarray, seg, end: float) -> np.ndarray:
    """Rows of a switch's transition: the sample before the switch (so a step at the switch
    counts), then the segment's samples up to TRANSITION_TAIL s after its blend ends."""
    stop = min(end, seg.blend_end + TRANSITION_TAIL)
    rows = idx[t[idx] <= stop]
    return np.r_[idx[0] - 1, rows] if idx[0] > 0 else rows


def simulate(schedule: Schedule, progress: Callable[[str], None] | None = None) -> SimulationResult:
    """Run the schedule's segments from its initial state on its output grid."""
    lib = schedule.library
    file = None if schedule.path is None else str(schedule.path)
    relaxed = uses_relaxed_psi(variant_for(schedule.gains))
    try:  # every segment and every blend it can check ahead, before any work (or compiling)
        for i, seg in enumerate(schedule.segments):
            require_playable(
                seg.motion,
                lib.limits,
                seg.period,
                relaxed=relaxed,
                field=f"segment[{i}]",
                a_max=schedule.gains.a_max,
            )
        for i, blend in schedule.blends():
            if not schedule.segments[i].align:
                require_blend_playable(
                    blend,
                    lib.limits,
                    relaxed,
                    field=f"segment[{i}].blend",
                    a_max=schedule.gains.for_joints(lib.limits.n).a_max,
                )
    except CpgtoolError as err:
        raise err.located(file=file) from None
    integ = Integrator(lib.limits, schedule.gains, lib.max_harmonics)
    if progress:
        progress(
            f"simulating {schedule.duration:g} s, {len(schedule.segments)} segments, "
            f"{integ.variant}, {schedule.method}"
        )
    try:
        traj = integ.run(
            schedule.segments,
            schedule.x0,
            schedule.times,
            method=schedule.method,
            rtol=schedule.rtol,
            atol=schedule.atol,
            dt=1.0 / schedule.step_rate,
            budget=TimeBudget(schedule.time_budget, "time_budget"),
        )
    except CpgtoolError as err:
        raise err.located(file=None if schedule.path is None else str(schedule.path)) from None
    desired, desired_dot = ReferenceTimeline(traj.segments).desired(traj.phi, traj.segment)
    if traj.blend_progress is not None:
        # inside a blend the target is the blended one the model tracked
        rows = np.isfinite(traj.blend_progress)
        desired[rows], desired_dot[rows] = traj.f[rows], traj.fp[rows]
    return SimulationResult(schedule, traj, desired, desired_dot)


#: the inputs a run records by role (``provenance.json``'s ``inputs``)
INPUT_ROLES = ("schedule", "library")


def recorded_inputs(
    schedule: Schedule, folder: Path, hashes: dict[str, str]
) -> dict[str, dict[str, str]]:
    """Per input of the run (its schedule and library): the absolute path, the path relative
    to the run ``folder``, and the SHA-256 (from ``hashes``, the schedule's
    :meth:`~cpgtool.runs.schedule.Schedule.input_hashes`)."""
    out = {}
    for role, path in (("schedule", schedule.path), ("library", schedule.library_path)):
        if path is not None:
            out[role] = {
                "path": str(path),
                "relative": os.path.relpath(path, os.path.abspath(folder)),
                "sha256": hashes[str(path)],
            }
    return out


def _schedule_of_run(prov: dict, run_dir: Path, prov_path: Path) -> Path:
    """The schedule a run was made from: at the absolute path its provenance records, or,
    where that is gone, at the relative one from the run folder (a folder moved together with
    its inputs)."""
    recorded = Path(prov["schedule"])
    inputs = prov.get("inputs")
    if not os.path.lexists(recorded) and isinstance(inputs, dict):
        entry = inputs.get("schedule")
        relative = entry.get("relative") if isinstance(entry, dict) else None
        if isinstance(relative, str) and os.path.lexists(run_dir / relative):
            return Path(resolved(run_dir / relative))
    return recorded


def _check_inputs_unchanged(prov: dict, schedule: Schedule, prov_path: Path) -> None:
    """The schedule and library a run was made from are the ones on disk now (their
    SHA-256 as the provenance records them); else one line naming the changed file."""
    recorded = prov.get("inputs_sha256", {})
    if not isinstance(recorded, dict):
        raise CpgtoolError("expected a table", file=str(prov_path), field="inputs_sha256")
    recorded = dict(recorded)
    inputs = prov.get("inputs", {})
    if not isinstance(inputs, dict):
        raise CpgtoolError("expected a table", file=str(prov_path), field="inputs")
    now = {"schedule": schedule.path, "library": schedule.library_path}
    for role in INPUT_ROLES:  # by role: a moved input has another path, the same bytes
        entry = inputs.get(role)
        if isinstance(entry, dict) and isinstance(entry.get("sha256"), str) and now[role]:
            recorded[str(now[role])] = entry["sha256"]
    for path, digest in schedule.input_hashes().items():
        if path in recorded and recorded[path] != digest:
            raise CpgtoolError(
                f"changed since the run {prov_path.parent} was made (its "
                "SHA-256 differs from the one in provenance.json): simulate "
                "again",
                file=path,
            )


def load_result(run_dir: str | Path) -> SimulationResult:
    """A written run back as a :class:`SimulationResult` (no re-integration): the schedule is
    re-read from the path its provenance records, the arrays from ``run.h5``. A damaged
    folder (provenance not JSON or missing fields, run.h5 truncated, a dataset missing, not
    finite or not matching its digest) raises a located :class:`CpgtoolError`."""
    import h5py

    from cpgtool.core.oscillator import OUTPUT_NAMES
    from cpgtool.engine.integrator import Trajectory

    run_dir = Path(run_dir)
    prov_path, h5_path = run_dir / "provenance.json", run_dir / "run.h5"
    if not os.path.lexists(prov_path) or not os.path.lexists(h5_path):
        raise CpgtoolError("not a run folder (needs provenance.json and run.h5)", file=str(run_dir))
    check_input_file(h5_path, "hdf5")
    prov = read_json(prov_path)
    if not isinstance(prov, dict):
        raise CpgtoolError("expected a JSON object", file=str(prov_path))
    sched_text = prov.get("schedule")
    if not isinstance(sched_text, str):
        raise CpgtoolError("expected the schedule's path", file=str(prov_path), field="schedule")
    variant = prov.get("variant")
    if variant not in VARIANTS:
        raise CpgtoolError(
            f"expected one of {', '.join(VARIANTS)}", file=str(prov_path), field="variant"
        )
    stats = prov.get("solver_stats", {})
    if not isinstance(stats, dict):
        raise CpgtoolError("expected a table", file=str(prov_path), field="solver_stats")
    sched_path = _schedule_of_run(prov, run_dir, prov_path)
    if not os.path.lexists(sched_path):
        raise CpgtoolError(
            f"the run's schedule {sched_path} is gone", file=str(prov_path), field="schedule"
        )
    try:
        check_input_file(sched_path, "toml")
    except CpgtoolError as err:  # named as the run's: its provenance points there
        raise CpgtoolError(
            f"the run's schedule {sched_path} {err.message}", file=str(prov_path), field="schedule"
        ) from None
    schedule = Schedule.load(sched_path)
    _check_inputs_unchanged(prov, schedule, prov_path)
    if schedule.library.kind == "arm":  # every reader of an arm's run needs its URDF
        schedule.library.urdf()
    gains = Gains.from_dict(prov.get("gains"), schedule.library.limits.n, file=str(prov_path))
    schedule = dataclasses.replace(schedule, gains=gains)
    verify(h5_path)
    try:
        h5 = h5py.File(h5_path, "r")
    except OSError as err:
        raise CpgtoolError(
            f"not a readable HDF5 file ({' '.join(str(err).split())})", file=str(h5_path)
        ) from None
    try:
        with h5:
            if h5.attrs.get("schedule") != schedule.text:
                # the schedule on disk matches provenance.json's hash (checked above), so
                # a run.h5 made from another schedule (another robot) is not this run's
                raise CpgtoolError(
                    f"was not made from {sched_path}, the schedule "
                    "provenance.json names (a run file of another run or "
                    "robot): simulate again",
                    file=str(h5_path),
                )
            arrays = {
                k: read_dataset(h5, k, "")
                for k in ("t", "x", "segment", "desired", "desired_dot", *OUTPUT_NAMES)
            }
            # runs written before blended switches have no blend_progress: none blends
            arrays["blend_progress"] = (
                read_dataset(h5, "blend_progress", "")
                if "blend_progress" in h5
                else np.full(arrays["t"].shape, -1.0)
            )
    except CpgtoolError as err:
        raise err.located(file=str(h5_path)) from None
    except (OSError, RuntimeError, KeyError, ValueError, TypeError) as err:
        raise CpgtoolError(
            f"damaged run file ({' '.join(str(err).split())})", file=str(h5_path)
        ) from None
    n_samples = arrays["t"].shape[0] if arrays["t"].ndim == 1 else -1
    for key, value in arrays.items():
        if value.ndim == 0 or value.shape[0] != n_samples:
            raise CpgtoolError(
                f"has {value.shape[0] if value.ndim else 0} samples, t has {n_samples}",
                file=str(h5_path),
                field=f"/{key}",
            )
        if not np.all(np.isfinite(value)):
            raise CpgtoolError("contains NaN or inf", file=str(h5_path), field=f"/{key}")
    segment = arrays.pop("segment")
    if (
        np.any(segment != np.round(segment))
        or np.any(segment < 0)
        or np.any(segment >= len(schedule.segments))
    ):
        raise CpgtoolError(
            "segment indices do not match the schedule", file=str(h5_path), field="/segment"
        )
    outputs = {k: arrays[k] for k in OUTPUT_NAMES}
    sigma = arrays["blend_progress"]
    blends = prov.get("blends", [])
    if not isinstance(blends, list) or not all(isinstance(b, dict) for b in blends):
        raise CpgtoolError("expected a list of tables", file=str(prov_path), field="blends")
    traj = Trajectory(
        arrays["t"],
        arrays["x"],
        segment.astype(int),
        tuple(schedule.segments),
        schedule.library.limits,
        schedule.gains,
        variant,
        outputs,
        stats,
        np.where(sigma >= 0, sigma, np.nan),
        blends,
    )
    return SimulationResult(schedule, traj, arrays["desired"], arrays["desired_dot"])
