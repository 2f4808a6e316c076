"""The ``[comparison]`` table of a schedule (Fig. 16's AS/AOS experiment, run by
:mod:`cpgtool.runs.comparison`): read and checked with the rest of the schedule, so that every
command that reads a schedule (``simulate``, ``validate``, ``sweep``, ``report``) refuses the
same values."""

from __future__ import annotations

from dataclasses import dataclass

from cpgtool.files.fields import Fields
from cpgtool.library.robot_kinds import kind_hook

#: The keys of ``[comparison]`` and their ranges (docs/schedule_format.md).
KEYS = {"window", "match_effort", "convergence_tolerance"}


@dataclass(frozen=True)
class ComparisonSettings:
    window: float = 10.0
    match_effort: bool = True
    convergence_tolerance: float = 0.01
    scale_range: tuple[float, float] = (0.1, 10.0)
    effort_rtol: float = 1e-3

    @classmethod
    def from_fields(
        cls, f: Fields, *, duration: float, library_kind: str, library_name: str
    ) -> ComparisonSettings:
        """``[comparison]`` checked against its schedule: a library whose robot kind gives
        joint torques along a run (the effort: for biped gaits the biped's inverse dynamics)
        and a window inside the run."""
        f.reject_unknown(KEYS)
        if kind_hook(library_kind, "joint_torques") is None:
            raise f.error(
                "the AS/AOS effort comparison needs joint torques along the run, which the "
                f"schedule's {library_kind} library {library_name!r} does not give (a library of "
                "biped gaits does)"
            )
        settings = cls(
            window=f.number("window", 10.0, positive=True),
            match_effort=f.boolean("match_effort", True),
            convergence_tolerance=f.number(
                "convergence_tolerance", 0.01, positive=True, maximum=1.0
            ),
        )
        if settings.window > duration:
            raise f.error(
                f"must be at most the schedule's duration {duration:g} s, got {settings.window:g}",
                "window",
            )
        return settings
