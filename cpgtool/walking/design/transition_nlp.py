"""Transition steps between two gaits of the seven-link biped, by the gait NLP's machinery.

A change of gait while walking cannot be a blend in joint space: the feet stand a step length
apart in double support, so blending two step lengths slides them, and one gait's shape
played at the other's tempo leaves the support polygon (``docs/biped_gaits.md``,
"Transitions"). A transition is instead a motion of its own, designed like a gait but not
periodic: ``steps`` steps that start on gait A at the start of its step 1 (phase 0: double
support, foot 1 in front and standing, the rear foot L_A behind) and end on gait B at the
start of its step ``steps + 1`` (phase ``steps`` T_B), matching A and B there in q, qd and qdd
exactly (linear equalities on the coefficients), so the target of the oscillator is twice
continuously differentiable through both switches.

Step j (j = 0 .. steps - 1) lasts T_j and lands its swing foot L_{j+1} ahead of its stance
foot; its double support holds the rear foot L_j behind (L_0 = L_A, L_steps = L_B; lengths
and times in between interpolated linearly). Each step carries the gait NLP's constraints as
if it were step 1 of a gait of length L_j and time T_j, on the posture seen from its stance
foot (odd steps: S(q), the mirror image): both zero moment points inside the support polygon,
the closed chain in double support, swing clearance, the bounds, speeds and condition (16).

The motion is stored as a Fourier series of period 2 (T_0 + .. + T_{steps-1}); only its first
half is ever played (the window). The second half is free, kept inside the bounds, under the
speeds and inside condition (16) so that the series as a whole is a playable motion.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from cpgtool.core.motion import Motion
from cpgtool.walking.design.gait_nlp import (
    OUTPUT,
    lifting,
    sample_bounds,
    sample_function,
    sample_times,
    solve_lifted,
    zmp_band,
)
from cpgtool.walking.gaits import MIRROR_P, GaitDesign, fourier_rows, mirror

#: unconstrained samples a step over the free half of the period
FREE_SAMPLES = 40
#: the seed's smoothness weight on harmonic k (times k^4) against the window's samples
SEED_SMOOTHING = 1e-6


@dataclass(frozen=True)
class TransitionDesign:
    """A transition of ``steps`` steps from gait A (``source``) to gait B (``target``)."""

    name: str
    source: GaitDesign
    target: GaitDesign
    steps: int = 1

    @property
    def step_lengths(self) -> np.ndarray:
        """L_0 .. L_steps: the rear foot's distance in each step's double support, then the
        landing of the last."""
        s = np.arange(self.steps + 1) / self.steps
        return self.source.step_length + (self.target.step_length - self.source.step_length) * s

    @property
    def step_times(self) -> np.ndarray:
        s = (np.arange(self.steps) + 0.5) / self.steps
        return self.source.step_time + (self.target.step_time - self.source.step_time) * s

    @property
    def duration(self) -> float:
        """The window: the time from A's step boundary to B's."""
        return float(self.step_times.sum())

    @property
    def period(self) -> float:
        return 2 * self.duration

    @property
    def harmonics(self) -> int:
        """As many harmonics per step as the gaits have per step."""
        return int(np.ceil(self.source.harmonics * self.steps))

    def step_design(self, j: int) -> GaitDesign:
        """Step j as step 1 of a gait: its rear foot's distance and its time."""
        return dataclasses.replace(
            self.source,
            name=f"{self.name}_step{j}",
            step_length=float(self.step_lengths[j]),
            step_time=float(self.step_times[j]),
        )

    @property
    def target_phase(self) -> float:
        """Where B is entered at the end of the window: the start of its step steps + 1."""
        return float(self.steps * self.target.step_time % self.target.stride)


@dataclass
class TransitionSolution:
    motion: Motion
    status: str
    iterations: int
    success: bool


def transition_samples(design: TransitionDesign) -> dict[str, np.ndarray]:
    """The constrained times over the window (each step's gait sample times from its start)
    and over the free half, with each sample's step, whether it is mirrored, its parameters
    and bounds."""
    times, mirrored, bands, lows, highs = [], [], [], [], []
    t0 = 0.0
    for j in range(design.steps):
        step = design.step_design(j)
        local = sample_times(step)
        lo, hi = sample_bounds(step, local)
        times.append(t0 + local)
        mirrored.append(np.full(local.size, j % 2 == 1))
        bands.append(zmp_band(step, local))
        lows.append(lo)
        highs.append(hi)
        t0 += step.step_time
    n_free = FREE_SAMPLES * design.steps
    free = design.duration + (np.arange(n_free) + 0.5) * design.duration / n_free
    lo, hi = sample_bounds(design.step_design(0), np.full(n_free, 0.5 * design.step_times[0]))
    only = np.zeros(lo.shape[1], dtype=bool)
    for key in ("q", "qd", "condition16"):
        only[OUTPUT[key]] = True
    lo[:, ~only], hi[:, ~only] = -np.inf, np.inf
    times.append(free)
    mirrored.append(np.zeros(n_free, dtype=bool))
    bands.append(zmp_band(design.step_design(0), np.full(n_free, design.step_times[0])))
    lows.append(lo)
    highs.append(hi)
    return {
        "t": np.concatenate(times),
        "mirrored": np.concatenate(mirrored),
        "band": np.concatenate(bands, axis=1),
        "lo": np.concatenate(lows),
        "hi": np.concatenate(highs),
    }


def _end_states(
    design: TransitionDesign, source: Motion, target: Motion
) -> tuple[np.ndarray, np.ndarray]:
    """(q, qd, qdd) of A at phase 0 and of B at its entry phase, (3, 6) each."""
    a = np.stack([v[0] for v in source.evaluate(np.array([0.0]))])
    b = np.stack([v[0] for v in target.evaluate(np.array([design.target_phase]))])
    return a, b


def _boundary_equalities(
    design: TransitionDesign, source: Motion, target: Motion
) -> tuple[ca.DM, np.ndarray]:
    """E c = e: (q, qd, qdd) of the series equal A's at t = 0 and B's at the window's end."""
    H, w = design.harmonics, 2 * np.pi / design.period
    start, end = _end_states(design, source, target)
    rows, rhs = [], []
    for t, state in ((0.0, start), (design.duration, end)):
        F = np.stack(fourier_rows(np.array([t]), H, w), axis=1)[0]  # (3, ncoef)
        rows.append(np.kron(F, np.eye(6)))
        rhs.append(state.ravel())
    return ca.sparsify(ca.DM(np.concatenate(rows))), np.concatenate(rhs)


def seed_transition(design: TransitionDesign, source: Motion, target: Motion) -> np.ndarray:
    """The NLP's start, (6, 2H + 1): over the window, step j at fraction s is the blend
    (1 - w) A + w B of the two gaits' own step j at that fraction (w a smoothstep of the
    progress (j + s) / steps), which starts on A and ends on B; fitted with a small
    smoothness weight, which fills the free half."""
    H, w = design.harmonics, 2 * np.pi / design.period
    ts, qs = [], []
    t0 = 0.0
    for j, T in enumerate(design.step_times):
        s = np.arange(200) / 200
        u = (j + s) / design.steps
        weight = (u**3 * (10 - 15 * u + 6 * u**2))[:, None]
        qa = source.evaluate((j + s) * design.source.step_time)[0]
        qb = target.evaluate((j + s) * design.target.step_time)[0]
        ts.append(t0 + s * T)
        qs.append((1 - weight) * qa + weight * qb)
        t0 += T
    t = np.concatenate(ts)
    q = np.concatenate(qs)
    F = fourier_rows(t, H, w)[0]
    k = np.r_[0.0, np.arange(1, H + 1), np.arange(1, H + 1)]
    G = F.T @ F + SEED_SMOOTHING * t.size * np.diag(k**4)
    return np.linalg.solve(G, F.T @ q).T


def design_transition(
    design: TransitionDesign,
    source: Motion,
    target: Motion,
    progress: Callable[[str], None] | None = None,
    solver_options: dict | None = None,
) -> TransitionSolution:
    """Solve the transition NLP of the module docstring with IPOPT: the gait NLP's lifted
    problem (:func:`cpgtool.walking.design.gait_nlp.solve_lifted`) with the boundary
    equalities in place of the stride's symmetry and the odd steps' samples mirrored."""
    H, w = design.harmonics, 2 * np.pi / design.period
    samples = transition_samples(design)
    F = np.stack(fourier_rows(samples["t"], H, w), axis=1)
    C0 = seed_transition(design, source, target)
    c, st = solve_lifted(
        sample_function(design.source),
        samples["band"],
        (samples["lo"], samples["hi"]),
        lifting(F, samples["mirrored"]),
        _boundary_equalities(design, source, target),
        C0.ravel(order="F"),
        "transition",
        progress,
        solver_options,
    )
    C = c.reshape(6, 2 * H + 1, order="F")
    motion = Motion.fourier(design.name, design.period, C[:, 0], C[:, 1 : H + 1], C[:, H + 1 :])
    return TransitionSolution(motion, st["return_status"], st["iter_count"], bool(st["success"]))


def mirrored_motion(motion: Motion, name: str, metadata: dict | None = None) -> Motion:
    """S(q(t)) as a series: the same transition starting from the other foot."""
    return Motion.fourier(
        name,
        motion.nominal_period,
        mirror(motion.a0),
        MIRROR_P.T @ motion.a,
        MIRROR_P.T @ motion.b,
        metadata,
    )
