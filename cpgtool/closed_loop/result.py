"""What a closed-loop run produces, and the pieces every robot kind shares: the run
resampled onto the controller's clock, the segment and switch windows of the summary, and
the verdict line (see :mod:`cpgtool.closed_loop.run`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from cpgtool.files.atomic_files import write_text
from cpgtool.files.tables import write_table
from cpgtool.library.store import canonical_json, software_versions
from cpgtool.plant.reference import JointReference
from cpgtool.plant.rollout import Rollout
from cpgtool.plant.settings import PlantSettings
from cpgtool.runs.simulation import TRANSITION_TAIL, SimulationResult, recorded_inputs


@dataclass
class ClosedLoopResult:
    """A closed-loop run: per controller sample ``table`` (t, errors, torques, contacts...),
    per segment and switch ``summary``, the headline ``figures`` and the ``verdict``."""

    kind: str  # "arm" or "walker"
    run: SimulationResult
    settings: PlantSettings
    rollout: Rollout
    table: pd.DataFrame
    summary: pd.DataFrame
    headline: dict
    holds: bool
    verdict: str
    extras: dict = field(default_factory=dict)  # arrays the figures draw
    timing: dict = field(default_factory=dict)  # wall time, real-time factor (not data)
    plant_notes: list = field(default_factory=list)  # what the plant repaired or modelled

    def provenance(self, folder: str | Path | None = None) -> dict:
        """What the closed loop ran; with ``folder`` (where it is written) its inputs also by
        their paths relative to it."""
        s = self.run.schedule
        hashes = s.input_hashes()
        return {
            "software": software_versions(),
            "inputs_sha256": hashes,
            **({} if folder is None else {"inputs": recorded_inputs(s, Path(folder), hashes)}),
            "schedule": str(s.path) if s.path else None,
            "plant": self.settings.to_dict(),
            "kind": self.kind,
            "headline": self.headline,
            "verdict": self.verdict,
            "timing": self.timing,
            "holds": self.holds,
            "failure": self.rollout.failure,
            "failure_time_s": self.rollout.failure_time,
            **({"plant_notes": self.plant_notes} if self.plant_notes else {}),
        }

    def write(self, out: str | Path, every: int | None = None) -> list[Path]:
        """closed_loop.csv (every ``every``-th controller sample: by default the run's output
        grid), closed_loop_summary.csv and closed_loop.json (provenance and verdict)."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if every is None:
            every = max(
                1, int(round(1.0 / (self.run.schedule.sample_rate * self.settings.timestep)))
            )
        paths = [
            write_table(self.table.iloc[::every], out / "closed_loop.csv"),
            write_table(self.summary, out / "closed_loop_summary.csv"),
        ]
        write_text(
            out / "closed_loop.json",
            json.dumps(json.loads(canonical_json(self.provenance(out))), indent=2, sort_keys=True)
            + "\n",
        )
        return [*paths, out / "closed_loop.json"]


@dataclass
class ControllerClock:
    """The run resampled onto the controller's clock."""

    reference: JointReference  # library coordinates
    phi: np.ndarray
    segment: np.ndarray
    blend_progress: np.ndarray  # NaN outside blends
    motion_names: np.ndarray  # per segment

    @classmethod
    def of(cls, result: SimulationResult, dt: float) -> ControllerClock:
        tr = result.trajectory
        ref, k = JointReference(tr.t, tr.y, tr.ydot, tr.yddot).resampled(dt)
        phase = (
            JointReference(tr.t, tr.phi[:, None], tr.phidot[:, None], np.zeros((tr.t.size, 1)))
            .resampled(dt)[0]
            .q[:, 0]
        )
        # a switch may map the phase (a transition's window, a blend's entry): over a grid
        # interval that a switch ends, the phase is the left sample's, carried on at its rate
        # (interpolating across the jump would sweep through phases of neither motion)
        nxt = np.minimum(k + 1, tr.t.size - 1)
        # the interpolant may overshoot its samples (by 1e-11 s where the tempo starts from
        # rest: phi = -1e-11 put the stance on the other foot for 3 ms): held between them
        lo, hi = np.minimum(tr.phi[k], tr.phi[nxt]), np.maximum(tr.phi[k], tr.phi[nxt])
        phase = np.clip(phase, lo, hi)
        across = tr.segment[k] != tr.segment[nxt]
        phase[across] = tr.phi[k[across]] + tr.phidot[k[across]] * (ref.t - tr.t[k])[across]
        sigma = tr.blend_progress
        if sigma is None:
            sigma1 = np.full(ref.t.size, np.nan)
        else:
            frac = (ref.t - tr.t[k]) / (tr.t[nxt] - tr.t[k] + (nxt == k))
            inside = np.isfinite(sigma[k]) & np.isfinite(sigma[nxt])
            sigma1 = np.where(inside, sigma[k] + (sigma[nxt] - sigma[k]) * frac, sigma[k])
        return cls(
            ref, phase, tr.segment[k], sigma1, np.array([seg.motion.name for seg in tr.segments])
        )

    def sample_columns(self, rows: np.ndarray, t: np.ndarray) -> dict:
        """The first columns of closed_loop.csv at the controller steps ``rows``."""
        return {
            "t": t,
            "segment": self.segment[rows],
            "motion": self.motion_names[self.segment[rows]],
        }


def segment_windows(result: SimulationResult, t_start: float, t_end: float) -> list[dict]:
    """Per segment [start, end) and per switch the transition (blend and TRANSITION_TAIL s
    after it), those that overlap [t_start, t_end] (what the closed loop covered)."""
    segs = result.trajectory.segments
    rows: list[dict] = []
    for i, seg in enumerate(segs):
        end = segs[i + 1].start if i + 1 < len(segs) else result.schedule.duration
        rows.append(
            {
                "window": "segment",
                "index": i,
                "motion": seg.motion.name,
                "start_s": seg.start,
                "end_s": end,
            }
        )
        if i > 0:
            rows.append(
                {
                    "window": "switch",
                    "index": i,
                    "motion": seg.motion.name,
                    "start_s": seg.start,
                    "end_s": min(end, seg.blend_end + TRANSITION_TAIL),
                }
            )
    return [r for r in rows if r["start_s"] <= t_end and r["end_s"] > t_start]


def windows_of(result: SimulationResult, t: np.ndarray):
    """(summary row to fill, boolean mask of ``t``) per window of :func:`segment_windows`
    that holds samples of ``t`` (the closed loop's times)."""
    if t.size == 0:
        return
    for w in segment_windows(result, t[0], t[-1]):
        mask = (t >= w["start_s"]) & (t < w["end_s"])
        if mask.any():
            yield dict(w), mask


def verdict_line(holds: bool, parts: list[str], failure: str | None, when: float | None) -> str:
    head = "closed loop: holds" if holds else "closed loop: falls short"
    if failure:
        parts = [f"{failure} at {when:.3f} s", *parts]
    return f"{head} ({'; '.join(parts)})"


class Actuation:
    """What every robot's closed loop reports about its joints: tracking error, torque
    against the effort limits, saturation (asked for more than a limit)."""

    def __init__(
        self, ro: Rollout, names: tuple[str, ...], limit: np.ndarray, joint_error: np.ndarray
    ):
        self.names, self.limit, self.error, self.force = names, limit, joint_error, ro.force
        self.ratio = np.abs(ro.force) / limit
        self.saturated = np.any(np.abs(ro.demand) > limit * (1 + 1e-9), axis=1)

    def error_columns(self) -> dict:
        return {f"{name}_error_rad": self.error[:, j] for j, name in enumerate(self.names)}

    def torque_columns(self) -> dict:
        return {f"{name}_torque_Nm": self.force[:, j] for j, name in enumerate(self.names)}

    def limit_columns(self) -> dict:
        return {
            "peak_torque_ratio": self.ratio.max(axis=1) if self.ratio.size else np.empty(0),
            "saturated": self.saturated.astype(int),
        }

    def window(self, rows: np.ndarray) -> dict:
        """The summary columns over the samples ``rows`` (a boolean mask)."""
        return {
            "max_joint_error_rad": float(np.abs(self.error[rows]).max()),
            "peak_torque_ratio": float(self.ratio[rows].max()),
            "saturated_samples": int(self.saturated[rows].sum()),
        }

    @property
    def peak_ratio(self) -> np.ndarray:
        return self.ratio.max(axis=0) if self.ratio.size else np.zeros(len(self.names))

    def headline(self) -> dict:
        n = self.error.shape[0]
        peak_force = np.abs(self.force).max(axis=0) if n else np.zeros(len(self.names))
        return {
            "max_joint_error_rad": float(np.abs(self.error).max()) if n else float("nan"),
            "saturated_samples": int(self.saturated.sum()),
            "peak_torque_ratio": {
                nm: round(float(p), 4) for nm, p in zip(self.names, self.peak_ratio, strict=True)
            },
            "peak_torque_Nm": {
                nm: round(float(p), 1) for nm, p in zip(self.names, peak_force, strict=True)
            },
        }
