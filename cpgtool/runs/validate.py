"""``cpgtool validate``: a library (and a schedule) against the bounds, the speed limits,
condition (16) and assumption A3.2, as one table with a verdict per row."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from cpgtool.core.blend_check import check_blend, shortest_blend
from cpgtool.core.conditions import acceleration_minimum_period, check_acceleration, check_motion
from cpgtool.core.limits import JointLimits
from cpgtool.core.oscillator import uses_relaxed_psi, variant_for
from cpgtool.library.robot_kinds import kind_hook
from cpgtool.library.store import MotionLibrary
from cpgtool.runs.schedule import Schedule


@dataclass
class ValidationReport:
    motions: pd.DataFrame  # one row per motion, period and joint
    gains: pd.DataFrame  # one row per joint (A3.2), empty without a schedule
    relaxed: bool  # the schedule uses eq. (17)
    blends: pd.DataFrame = field(default_factory=pd.DataFrame)  # one row per blended switch
    limits: JointLimits | None = None  # the library's: the units each joint is shown in
    transitions: pd.DataFrame = field(default_factory=pd.DataFrame)  # one per transition

    @property
    def ok(self) -> bool:
        return bool(
            self.motions["ok"].all()
            and (self.gains.empty or self.gains["ok"].all())
            and (self.blends.empty or self.blends["ok"].all())
            and (self.transitions.empty or self.transitions["ok"].all())
        )

    def failures(self) -> list[str]:
        out = [
            f"{r.motion} (T = {r.period:g} s) joint {r.joint}: {r.verdict}"
            for r in self.motions.itertuples()
            if not r.ok
        ]
        out += [f"gains joint {r.joint}: {r.verdict}" for r in self.gains.itertuples() if not r.ok]
        out += [
            f"segment[{r.segment}] blend {r.blend:g} s ({r.source} -> {r.target}): {r.verdict}"
            for r in self.blends.itertuples()
            if not r.ok
        ]
        out += [
            f"segment[{r.segment}] transition {r.transition} ({r.source} -> {r.target}): "
            f"{r.verdict}"
            for r in self.transitions.itertuples()
            if not r.ok
        ]
        return out

    def text(self) -> str:
        m = self.motions.copy()
        lim = self.limits
        mixed = lim is not None and bool(lim.prismatic.any())
        if mixed:  # prismatic joints in m and m/s, revolute in deg and deg/s
            assert lim is not None
            slide = m["joint"].map(dict(zip(lim.names, lim.prismatic, strict=True))).to_numpy()
        else:
            slide = np.zeros(len(m), dtype=bool)

        def shown(values, digits: str) -> list[str]:
            return [
                format(v, ".4g") if metres else format(np.degrees(v), digits)
                for v, metres in zip(np.asarray(values, dtype=float), slide, strict=True)
            ]

        unit, rate = ("deg or m", "deg/s or m/s") if mixed else ("deg", "deg/s")
        table = pd.DataFrame(
            {
                "motion": m["motion"],
                "T (s)": m["period"].map(lambda v: f"{v:g}"),
                "joint": m["joint"],
                **({"unit": np.where(slide, "m", "deg")} if mixed else {}),
                f"bound margin ({unit})": shown(
                    np.minimum(m["lower_margin"], m["upper_margin"]), ".2f"
                ),
                f"peak speed ({rate})": shown(m["peak_speed"], ".2f"),
                f"limit ({rate})": shown(m["speed_limit"], ".0f"),
                "(16) margin": m["condition16_margin"].map(lambda v: f"{v:.4f}"),
                "at phase (s)": m["condition16_phase"].map(lambda v: f"{v:.3f}"),
                **(
                    {
                        "|f''| / a_max": m["acceleration_share"].map(lambda v: f"{v:.3f}"),
                        "envelope use": m["envelope_share"].map(lambda v: f"{v:.3f}"),
                    }
                    if m["acceleration_share"].notna().any()
                    else {}
                ),
                "verdict": m["verdict"],
            }
        )
        parts = [table.to_string(index=False)]
        if not self.gains.empty:
            g = self.gains
            parts.append(
                pd.DataFrame(
                    {
                        "joint": g["joint"],
                        "B": g["B"],
                        "K": g["K"],
                        "D": g["D"],
                        "KD/B - B": g["a32_margin"].map(lambda v: f"{v:.4g}"),
                        "verdict": g["verdict"],
                    }
                ).to_string(index=False)
            )
        if not self.blends.empty:
            b = self.blends
            parts.append(
                pd.DataFrame(
                    {
                        "segment": b["segment"],
                        "from": b["source"],
                        "to": b["target"],
                        "blend (s)": b["blend"].map(lambda v: f"{v:g}"),
                        "speed margin (deg/s)": np.degrees(b["speed_margin"]).map(
                            lambda v: f"{v:.2f}"
                        ),
                        "(16) margin": b["condition16_margin"].map(lambda v: f"{v:.4f}"),
                        **(
                            {
                                "|f''| / a_max": b["acceleration_share"].map(lambda v: f"{v:.3f}"),
                                "envelope use": b["envelope_share"].map(lambda v: f"{v:.3f}"),
                            }
                            if b["acceleration_share"].notna().any()
                            else {}
                        ),
                        "shortest (s)": b["shortest"].map(
                            lambda v: "none" if np.isnan(v) else f"{v:.3g}"
                        ),
                        "verdict": b["verdict"],
                    }
                ).to_string(index=False)
                + "\nshortest: the shortest blend whose target keeps the speed limit and "
                "condition (16) (and, under a_max, the acceleration margins; a walker's "
                "balance is the report's ZMP check)"
            )
        if not self.transitions.empty:
            tr = self.transitions
            parts.append(
                pd.DataFrame(
                    {
                        "segment": tr["segment"],
                        "from": tr["source"],
                        "to": tr["target"],
                        "at (s)": tr["start"].map(lambda v: f"{v:g}"),
                        "window (s)": tr["window"].map(lambda v: f"{v:g}"),
                        "ZMP margin (cm)": (100 * tr["zmp_margin"]).map(lambda v: f"{v:.2f}"),
                        "clearance (cm)": (100 * tr["clearance"]).map(lambda v: f"{v:.2f}"),
                        "torque / gaits'": tr["torque_ratio"].map(lambda v: f"{v:.2f}"),
                        "|qdd| / gaits'": tr["acceleration_ratio"].map(lambda v: f"{v:.2f}"),
                        "verdict": tr["verdict"],
                    }
                ).to_string(index=False)
                + "\nZMP margin: the least of both zero moment points inside the support "
                "polygon (in double support also in the rear foot's frame), on 2000 samples "
                "a step"
            )
        fails = self.failures()
        parts.append(
            "all checks hold"
            if not fails
            else f"{len(fails)} check(s) fail:\n  " + "\n  ".join(fails)
        )
        return "\n\n".join(parts)


#: Largest difference between a library's stored preview samples and its coefficients
#: evaluated again (both are float64 evaluations of the same series: equal to rounding).
PREVIEW_TOLERANCE = 1e-9


def validate(
    library: MotionLibrary,
    schedule: Schedule | None = None,
    progress: Callable[[str], None] | None = None,
) -> ValidationReport:
    """Every motion at its nominal period and at every period the schedule plays it, and
    every blended switch of the schedule with the shortest blend that works (``progress``
    hears of each: the search takes seconds)."""
    periods: dict[str, set] = {m.name: {m.nominal_period} for m in library}
    # the schedule's motions that are not the library's (a gait family's commanded members)
    motions = list(library)
    relaxed = False
    gains_rows = []
    a_max = None
    if schedule is not None:
        relaxed = uses_relaxed_psi(variant_for(schedule.gains))
        a_max = schedule.gains.for_joints(library.limits.n).a_max
        for seg in schedule.segments:
            if seg.motion.name not in periods:
                motions.append(seg.motion)
                periods[seg.motion.name] = {seg.motion.nominal_period}
            periods[seg.motion.name].add(seg.played_period)
        g = schedule.gains.for_joints(library.limits.n)
        margin = g.a32_margin()
        for j, name in enumerate(library.joint_names):
            ok = bool(g.B[j] > 0 and g.K[j] > 0 and g.D[j] > 0 and margin[j] > 0)
            gains_rows.append(
                {
                    "joint": name,
                    "B": g.B[j],
                    "K": g.K[j],
                    "D": g.D[j],
                    "a32_margin": margin[j],
                    "ok": ok,
                    "verdict": "A3.2 holds" if ok else "A3.2 FAILS (K D <= B^2)",
                }
            )
    rows = []
    for m in motions:
        for period in sorted(periods[m.name], key=lambda v: -1 if v is None else v):
            rep = check_motion(m, library.limits, period)
            room = None if a_max is None else check_acceleration(m, library.limits, period, a_max)
            for j, jc in enumerate(rep.joints):
                problems = []
                if jc.lower_margin <= 0 or jc.upper_margin <= 0:
                    problems.append("leaves its bounds")
                if jc.speed_margin <= 0:
                    problems.append("over the speed limit")
                preview = library.preview_error.get(m.name, 0.0)
                if preview > PREVIEW_TOLERANCE:
                    problems.append(
                        f"stored preview differs from its coefficients by "
                        f"{preview:.2g}: damaged file"
                    )
                if room is not None and room.margin[j] <= 0:
                    shortest = acceleration_minimum_period(m, library.limits, a_max)
                    problems.append(
                        f"over the acceleration limit (|f''| {room.acceleration_share[j]:.3g} "
                        f"of a_max, speed {room.envelope_share[j]:.3g} of the braking "
                        "envelope): "
                        + (
                            "no period fits"
                            if shortest is None
                            else f"the shortest period that fits is {shortest:.4g} s"
                        )
                    )
                c16 = jc.condition16
                if not c16 and not relaxed:
                    problems.append("breaks (16): needs eq. (17), set cpg.p")
                verdict = (
                    "; ".join(problems)
                    if problems
                    else ("ok" if c16 else "breaks (16), eq. (17) in use")
                )
                rows.append(
                    {
                        "motion": m.name,
                        "period": np.nan if period is None else period,
                        "joint": library.joint_names[j],
                        "lower_margin": jc.lower_margin,
                        "upper_margin": jc.upper_margin,
                        "peak_speed": jc.peak_speed,
                        "speed_limit": library.velocity_limit[j],
                        "condition16_margin": jc.condition16_margin,
                        "condition16_phase": jc.condition16_phase,
                        "preview_error": preview,
                        "acceleration_share": (
                            np.nan if room is None else room.acceleration_share[j]
                        ),
                        "envelope_share": np.nan if room is None else room.envelope_share[j],
                        "ok": not problems,
                        "verdict": verdict,
                    }
                )
    blends = (
        pd.DataFrame(_blend_rows(schedule, relaxed, progress))
        if schedule is not None
        else (pd.DataFrame())
    )
    # the transitions a schedule plays, checked by the library's robot kind (a biped: balance,
    # feet and torques on a fine grid: cpgtool.walking.hooks.transition_rows)
    check = kind_hook(library.kind, "transition_rows") if schedule is not None else None
    transitions = pd.DataFrame(check(schedule, progress) if check else [])
    return ValidationReport(
        pd.DataFrame(rows), pd.DataFrame(gains_rows), relaxed, blends, library.limits, transitions
    )


def _blend_rows(
    schedule: Schedule, relaxed: bool, progress: Callable[[str], None] | None = None
) -> list[dict]:
    """The blended target of every blended switch over its whole window (entry shift 0; an
    aligned switch's shift is chosen from the state and checked again when integrating)."""
    lim = schedule.library.limits
    a_max = schedule.gains.for_joints(lim.n).a_max
    rows = []
    for i, blend in schedule.blends():
        seg, source = schedule.segments[i], blend.source
        if progress:
            progress(
                f"checking the blend into segment {i} ({source.name} -> "
                f"{seg.motion.name}) and its shortest"
            )
        rep = check_blend(blend, lim, a_max)
        ok = rep.ok(relaxed)
        shortest = shortest_blend(blend, lim, relaxed, a_max=a_max)
        if ok:
            verdict = "ok" + (" (aligned: checked again when integrating)" if seg.align else "")
        elif rep.speed_margin <= 0:
            verdict = "over the speed limit"
        elif not rep.acceleration_fits:
            verdict = (
                f"over the acceleration limit (|f''| {rep.acceleration_share:.3g} of a_max, "
                f"speed {rep.envelope_share:.3g} of the braking envelope)"
            )
        else:
            verdict = f"breaks (16) at joint {rep.joint}"
        if not ok:
            verdict += (
                "; no blend up to 600 s works"
                if shortest is None
                else f"; the shortest blend that works is {shortest:.3g} s"
            )
        rows.append(
            {
                "segment": i,
                "source": source.name,
                "target": seg.motion.name,
                "blend": seg.blend,
                "speed_margin": rep.speed_margin,
                "condition16_margin": rep.condition16_margin,
                "acceleration_share": rep.acceleration_share,
                "envelope_share": rep.envelope_share,
                "shortest": np.nan if shortest is None else shortest,
                "ok": ok,
                "verdict": verdict,
            }
        )
    return rows
