"""A walker's robustness cases (``cpgtool robustness``, :mod:`cpgtool.closed_loop.robustness`):
the floor's friction, pushes on the torso at mid single support of each gait
(:func:`push_times`), a combined case, and the push ladder, which finds the largest push
survived per gait and direction: each impulse of ``PUSH_LADDER`` on its own, over the gait's
segment and the next (the robot starts on the reference 1 s before the segment), survived
when the robot does not fall."""

from __future__ import annotations

import numpy as np
import pandas as pd

#: N s: the impulses of the push ladder (each direction)
PUSH_LADDER = (10.0, 20.0, 30.0, 40.0, 60.0)
#: N s: the pushes of the fixed cases (each gait, each direction, over the whole run)
CASE_PUSH = 20.0


def push_times(setup) -> list[tuple[int, str, float]]:
    """Per walking segment of a walker's run: (segment, gait, time) of the middle of its
    second whole single-support interval after its blend (its first where it has only
    one)."""
    view, segs = setup.view, setup.result.trajectory.segments
    duration = setup.result.schedule.duration
    single = ~view.double_support & (np.abs(np.gradient(view.stance_x)) < 1e-9)
    edges = np.flatnonzero(np.diff(np.r_[0, single.astype(int), 0]))
    intervals = [(view.t[a], view.t[b - 1]) for a, b in zip(edges[::2], edges[1::2], strict=True)]
    out = []
    for i, seg in enumerate(segs):
        if seg.motion.is_constant:
            continue
        end = segs[i + 1].start if i + 1 < len(segs) else duration
        inside = [(a, b) for a, b in intervals if a >= seg.start + seg.blend and b < end]
        if inside:
            a, b = inside[min(1, len(inside) - 1)]
            out.append((i, seg.motion.name, round(0.5 * (a + b), 3)))
    return out


def walker_cases(setup) -> list[dict]:
    """The walker's own cases of the documented set (``docs/closed_loop.md``)."""
    cases: list[dict] = [{"case": "friction 0.4", "changes": {"friction": 0.4}}]
    pushes = push_times(setup)
    for _, gait, t in pushes:
        for sign, word in ((1, "forward"), (-1, "backward")):
            cases.append(
                {
                    "case": f"push {CASE_PUSH:g} N s {word}, {gait} at {t:g} s",
                    "changes": {"push": [[t, sign * CASE_PUSH, 0.1]]},
                }
            )
    cases.append(
        {
            "case": "combined: delay 2 ms, masses x1.1, noise 0.002 rad, a 20 N s push",
            "changes": {
                "delay": 0.002,
                "mass_scale": 1.1,
                "joint_noise": 0.002,
                "push": [[pushes[0][2], CASE_PUSH, 0.1]] if pushes else [],
            },
        }
    )
    return cases


def ladder_cases(setup, through_next: bool = True) -> list[dict]:
    """The push ladder of a walker: every impulse of PUSH_LADDER, each direction, at each
    gait's push time, over that gait's segment (and the next with ``through_next``: a fall
    can come after the gait has ended, in the stop that follows it: a push late in a short
    transition step can fall in the gait after it, which the segment alone does not see)."""
    segs = setup.result.trajectory.segments
    duration = setup.result.schedule.duration
    out = []
    last = 2 if through_next else 1
    for i, gait, t in push_times(setup):
        end = segs[i + last].start if i + last < len(segs) else duration
        for sign in (1, -1):
            for impulse in PUSH_LADDER:
                out.append(
                    {
                        "case": f"ladder {gait} at {t:g} s {sign * impulse:+g} N s",
                        "gait": gait,
                        "push_time_s": t,
                        "impulse": sign * impulse,
                        "window": [max(0.0, segs[i].start - 1.0), end],
                        "changes": {"push": [[t, sign * impulse, 0.1]]},
                    }
                )
    return out


def largest_pushes(rows: pd.DataFrame) -> pd.DataFrame:
    """Per gait and direction, the largest impulse of the ladder survived with every smaller
    one survived too (no fall), and the smallest that made the robot fall."""
    out = []
    keys = ["gait", "push_time_s", rows["impulse"] > 0]
    for (gait, when, forward), g in rows.groupby(keys, sort=False):
        g = g.assign(size=g["impulse"].abs()).sort_values("size")
        survived, first_fall = 0.0, float("nan")
        for _, r in g.iterrows():
            if r["fell"]:
                first_fall = float(r["size"])
                break
            survived = float(r["size"])
        out.append(
            {
                "gait": gait,
                "push_time_s": when,
                "direction": "forward" if forward else "backward",
                "largest_survived_N_s": survived,
                "smallest_fall_N_s": first_fall,
            }
        )
    return pd.DataFrame(out)
